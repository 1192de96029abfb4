//! The method on synthetic ground truth: it must drop the unreliable strategy
//! and keep the reliable one, and must not gut a mixture where all are reliable.

use std::collections::BTreeMap;

use demo_score_curate::synthetic::{generate, Strategy, SyntheticConfig};
use demo_score_curate::{curate, ClassifierKind, CurateConfig, OnNoSignal, RolloutSet, Selection};

/// The sets named by checkpoint, as the engine takes them.
fn named_sets(sets: &[demo_score_data::Dataset]) -> Vec<RolloutSet<'_>> {
    sets.iter()
        .enumerate()
        .map(|(c, d)| RolloutSet {
            name: format!("checkpoint-{c}"),
            data: d,
        })
        .collect()
}

/// Curate `demos` with every set but the last as a candidate, the last held out.
fn curate_sets(
    demos: &demo_score_data::Dataset,
    sets: &[demo_score_data::Dataset],
    ccfg: &CurateConfig,
) -> demo_score_curate::CurateResult {
    let named = named_sets(sets);
    let (train, val) = named.split_at(named.len() - 1);
    curate(demos, train, val.first(), ccfg, &|_| {}).unwrap()
}

fn keep_rates(cfg: &SyntheticConfig, ccfg: &CurateConfig) -> BTreeMap<String, f32> {
    let (demos, sets) = generate(cfg);
    let r = curate_sets(&demos, &sets, ccfg);
    let mut kept: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    for (ep, &k) in demos.episodes.iter().zip(&r.demo_keep) {
        let e = kept.entry(ep.strategy.clone().unwrap()).or_default();
        e.0 += k as usize;
        e.1 += 1;
    }
    kept.into_iter()
        .map(|(s, (k, n))| (s, k as f32 / n as f32))
        .collect()
}

/// (lowest reliable demo score, highest unreliable one): the strategies are
/// ranked apart when the first is above the second.
fn score_bounds(
    r: &demo_score_curate::CurateResult,
    demos: &demo_score_data::Dataset,
) -> (f32, f32) {
    let (mut reliable_min, mut unreliable_max) = (f32::MAX, f32::MIN);
    for (score, ep) in r.demo_scores.iter().zip(&demos.episodes) {
        match ep.strategy.as_deref() {
            Some("reliable") => reliable_min = reliable_min.min(*score),
            _ => unreliable_max = unreliable_max.max(*score),
        }
    }
    (reliable_min, unreliable_max)
}

fn fast() -> CurateConfig {
    // Fewer epochs than the paper's 3000, with a larger step, to keep tests fast.
    CurateConfig {
        epochs: Some(150),
        lr: 3e-3,
        batch: 256,
        seed: 3,
        ..Default::default()
    }
}

#[test]
fn drops_the_unreliable_strategy() {
    let rates = keep_rates(&SyntheticConfig::two_strategies(11), &fast());
    assert!(rates["unreliable"] <= 0.10, "{rates:?}");
    assert!(rates["reliable"] >= 0.80, "{rates:?}");
}

#[test]
fn auroc_selection_ranks_the_strategies_apart_and_reports_its_choice() {
    let cfg = SyntheticConfig::two_strategies(11);
    let ccfg = CurateConfig {
        select: Selection::Auc,
        ..fast()
    };
    let (demos, sets) = generate(&cfg);
    let r = curate_sets(&demos, &sets, &ccfg);
    // AUROC judges ranking only, so the check is the ranking: every reliable
    // demo above every unreliable one. (Where γ falls is the threshold's job.)
    let (reliable_min, unreliable_max) = score_bounds(&r, &demos);
    assert!(
        reliable_min > unreliable_max,
        "{reliable_min} vs {unreliable_max}"
    );
    let aucs: Vec<f64> = r
        .candidates
        .iter()
        .map(|c| {
            c.best_auc
                .expect("select = auc records each candidate's AUROC")
        })
        .collect();
    assert!(aucs.iter().all(|a| (0.5..=1.0).contains(a)), "{aucs:?}");
    let best = aucs.iter().cloned().fold(f64::MIN, f64::max);
    assert_eq!(r.candidates[r.chosen].best_auc, Some(best));
    // The BCE reported at the chosen epoch is the curve's value there.
    let c = &r.candidates[r.chosen];
    assert_eq!(c.best_loss, c.curve[c.best_epoch - 1]);
    // The default (loss) does not compute it.
    let by_loss = curate_sets(&demos, &sets, &fast());
    assert!(by_loss.candidates.iter().all(|c| c.best_auc.is_none()));
}

#[test]
fn three_strategies_drop_only_the_unreliable_one() {
    let mut cfg = SyntheticConfig::two_strategies(5);
    cfg.strategies = vec![
        Strategy {
            name: "center".into(),
            demos: 30,
            success_rate: 0.9,
        },
        Strategy {
            name: "offset".into(),
            demos: 20,
            success_rate: 0.2,
        },
        Strategy {
            name: "high".into(),
            demos: 20,
            success_rate: 0.85,
        },
    ];
    cfg.rollouts_per_checkpoint = 60;
    let rates = keep_rates(&cfg, &fast());
    assert!(rates["offset"] <= 0.10, "{rates:?}");
    assert!(
        rates["center"] >= 0.80 && rates["high"] >= 0.80,
        "{rates:?}"
    );
}

#[test]
fn all_reliable_mixture_keeps_most_demos() {
    let mut cfg = SyntheticConfig::two_strategies(8);
    cfg.strategies = vec![
        Strategy {
            name: "a".into(),
            demos: 30,
            success_rate: 0.9,
        },
        Strategy {
            name: "b".into(),
            demos: 30,
            success_rate: 0.9,
        },
    ];
    let rates = keep_rates(&cfg, &fast());
    assert!(rates.values().all(|&r| r >= 0.6), "{rates:?}");
}

#[test]
fn no_cross_val_ablation_runs_on_one_checkpoint() {
    let (demos, sets) = generate(&SyntheticConfig::two_strategies(2));
    let one = [RolloutSet {
        name: "last".into(),
        data: &sets[3],
    }];
    let cfg = CurateConfig {
        cross_val: false,
        ..fast()
    };
    let r = curate(&demos, &one, None, &cfg, &|_| {}).unwrap();
    assert_eq!(r.candidates.len(), 1);
    assert_eq!(
        r.candidates[0].train_rollouts, 20,
        "a 50/50 split of 40 rollouts"
    );
}

#[test]
fn same_seed_same_scores() {
    let (demos, sets) = generate(&SyntheticConfig::two_strategies(4));
    let named: Vec<RolloutSet> = sets
        .iter()
        .map(|d| RolloutSet {
            name: "c".into(),
            data: d,
        })
        .collect();
    let cfg = CurateConfig {
        epochs: Some(20),
        ..fast()
    };
    let a = curate(&demos, &named[..3], Some(&named[3]), &cfg, &|_| {}).unwrap();
    let b = curate(&demos, &named[..3], Some(&named[3]), &cfg, &|_| {}).unwrap();
    assert_eq!(a.demo_scores, b.demo_scores);
    assert_eq!(a.gamma.to_bits(), b.gamma.to_bits());
    let c = curate(
        &demos,
        &named[..3],
        Some(&named[3]),
        &CurateConfig { seed: 99, ..cfg },
        &|_| {},
    )
    .unwrap();
    assert_ne!(a.demo_scores, c.demo_scores, "the seed must matter");
}

#[test]
fn trajectory_classifier_separates_strategies() {
    let cfg = CurateConfig {
        classifier: ClassifierKind::Trajectory,
        epochs: Some(60),
        lr: 1e-2,
        traj_steps: 40,
        ..fast()
    };
    let rates = keep_rates(&SyntheticConfig::two_strategies(11), &cfg);
    assert!(rates["reliable"] > rates["unreliable"] + 0.5, "{rates:?}");
    // Selected by AUROC of the held-out rollouts' probabilities instead.
    let by_auc = CurateConfig {
        select: Selection::Auc,
        epochs: Some(20),
        ..cfg.clone()
    };
    let (demos, sets) = generate(&SyntheticConfig::two_strategies(11));
    let r = curate_sets(&demos, &sets, &by_auc);
    let c = &r.candidates[r.chosen];
    assert!(c.best_auc.is_some_and(|a| a > 0.5), "{:?}", c.best_auc);
    assert_eq!(c.best_loss, c.curve[c.best_epoch - 1]);
    // Candidates train on parallel threads; the result does not depend on how many.
    let short = CurateConfig {
        epochs: Some(8),
        ..cfg
    };
    let two = curate_sets(
        &demos,
        &sets,
        &CurateConfig {
            threads: 2,
            ..short.clone()
        },
    );
    let one = curate_sets(
        &demos,
        &sets,
        &CurateConfig {
            threads: 1,
            ..short
        },
    );
    assert_eq!(one.demo_scores, two.demo_scores);
    let curves = |r: &demo_score_curate::CurateResult| -> Vec<Vec<f64>> {
        r.candidates.iter().map(|c| c.curve.clone()).collect()
    };
    assert_eq!(curves(&one), curves(&two));
}

#[test]
fn demos_of_a_strategy_the_rollouts_never_tried_are_flagged_as_extrapolated() {
    // Rollouts follow two strategies; the demos also hold a third, whose path
    // lies far from both (strategy index 2 is centred 2.4 beyond index 1).
    let two = SyntheticConfig::two_strategies(7);
    let (_, sets) = generate(&two);
    let mut three = two.clone();
    three.strategies.push(Strategy {
        name: "untried".into(),
        demos: 20,
        success_rate: 0.5,
    });
    let (demos, _) = generate(&three);
    let r = curate_sets(&demos, &sets, &fast());
    let flags = r.coverage.extrapolated();
    for (ep, (&x, &d)) in demos
        .episodes
        .iter()
        .zip(flags.iter().zip(&r.coverage.distance))
    {
        let untried = ep.strategy.as_deref() == Some("untried");
        assert_eq!(x, untried, "{:?}: distance {d}", ep.strategy);
    }
}

/// scores.json is a typed contract: what `write_outputs` writes reads back
/// into the same `ScoresFile`, and a strategy label with a comma or a quote
/// survives scores.csv.
#[test]
fn scores_json_and_csv_round_trip() {
    use demo_score_curate::output::{write_outputs, OutputOptions};
    use demo_score_curate::ScoresFile;
    let (mut demos, sets) = generate(&SyntheticConfig::two_strategies(5));
    for ep in &mut demos.episodes {
        if ep.strategy.as_deref() == Some("reliable") {
            ep.strategy = Some("wide, \"safe\"".into());
        }
    }
    let ccfg = CurateConfig {
        epochs: Some(5),
        ..Default::default()
    };
    let named = named_sets(&sets);
    let (train, val) = named.split_at(named.len() - 1);
    let r = curate(&demos, train, val.first(), &ccfg, &|_| {}).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let w = write_outputs(
        &out,
        &demos,
        &named,
        false,
        &r,
        &ccfg,
        &OutputOptions {
            dry_run: true,
            report: false,
        },
    )
    .unwrap();
    let back = ScoresFile::read(&out.join("scores.json")).unwrap();
    assert_eq!(back.summary, w.summary);
    assert_eq!(back.demos.len(), demos.episodes.len());
    assert_eq!(back.summary.options, ccfg);
    let text = std::fs::read_to_string(out.join("scores.csv")).unwrap();
    assert!(text.contains("\"wide, \"\"safe\"\"\""), "{text}");
    let strategy_col = text
        .lines()
        .next()
        .unwrap()
        .split(',')
        .position(|c| c == "strategy")
        .unwrap();
    assert_eq!(strategy_col, 4);
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\"summary\": 3}").unwrap();
    let e = ScoresFile::read(&bad).unwrap_err();
    assert!(
        e.is_bad_input() && e.to_string().contains("bad.json"),
        "{e}"
    );
}

/// The verdict says whether the rollouts carry signal: informative on the
/// ground truth, no signal when the labels are independent of the states.
#[test]
fn the_verdict_tells_signal_from_noise() {
    use demo_score_curate::signal::Verdict;
    let (demos, sets) = generate(&SyntheticConfig::two_strategies(11));
    let r = curate_sets(&demos, &sets, &fast());
    assert_eq!(r.signal.verdict, Verdict::Informative, "{:?}", r.signal);
    assert!(
        r.signal.skill > 0.0 && r.signal.auroc_ci90.0 > 0.6,
        "{:?}",
        r.signal
    );
    // Shuffle each set's labels among its rollouts: same success rates, no signal.
    let mut shuffled = sets.clone();
    for (k, s) in shuffled.iter_mut().enumerate() {
        let mut labels: Vec<Option<f32>> = s.episodes.iter().map(|e| e.success).collect();
        demo_score_data::rng::Xoshiro256pp::new(100 + k as u64).shuffle(&mut labels);
        for (e, l) in s.episodes.iter_mut().zip(labels) {
            e.success = l;
        }
    }
    let r = curate_sets(&demos, &shuffled, &fast());
    assert_eq!(r.signal.verdict, Verdict::NoSignal, "{:?}", r.signal);
    assert!(!r.kept_all_for_no_signal);
    // With --on-no-signal keep-all the same noise keeps every demo and every
    // successful rollout, and says why; the scores and γ are unchanged.
    let keep_all = CurateConfig {
        on_no_signal: OnNoSignal::KeepAll,
        ..fast()
    };
    let k = curate_sets(&demos, &shuffled, &keep_all);
    assert!(k.kept_all_for_no_signal);
    assert!(k.demo_keep.iter().all(|&x| x) && k.rollout_scores.iter().all(|s| s.keep));
    assert_eq!(
        (k.demo_scores.clone(), k.gamma),
        (r.demo_scores.clone(), r.gamma)
    );
    assert!(
        r.demo_keep.iter().any(|&x| !x),
        "the paper's rule dropped some of them"
    );
    // Where there is signal, keep-all changes nothing.
    let g = curate_sets(&demos, &sets, &keep_all);
    assert!(!g.kept_all_for_no_signal && g.demo_keep.iter().any(|&x| !x));
}

/// The calibration-free rule (bias refit on the held-out states), measured
/// against the paper's rule on the ground truth. Printed, and checked only
/// for what holds: it ranks the strategies apart (every reliable demo above
/// every unreliable one). Where γ then falls is the finding (see
/// docs/experiments.md): it is not the default.
#[test]
fn loss_refit_selection_on_the_ground_truth() {
    for seed in [11, 12] {
        let cfg = SyntheticConfig::two_strategies(seed);
        let refit = CurateConfig {
            select: Selection::LossRefit,
            ..fast()
        };
        let (demos, sets) = generate(&cfg);
        let r = curate_sets(&demos, &sets, &refit);
        let p = curate_sets(&demos, &sets, &fast());
        let rates = keep_rates(&cfg, &refit);
        let paper = keep_rates(&cfg, &fast());
        let chosen = |r: &demo_score_curate::CurateResult| {
            (r.chosen, r.candidates[r.chosen].best_epoch, r.gamma)
        };
        eprintln!(
            "seed {seed}: loss-refit keeps {rates:?} (candidate, epoch, γ = {:?}), the paper's loss {paper:?} ({:?})",
            chosen(&r),
            chosen(&p)
        );
        let (reliable_min, unreliable_max) = score_bounds(&r, &demos);
        assert!(
            reliable_min > unreliable_max,
            "seed {seed}: {reliable_min} vs {unreliable_max}"
        );
    }
}

/// The lane kernels and the per-state reference compute the same training up
/// to float rounding: the same chosen candidate and epoch, the same keep set,
/// scores and held-out losses within rounding, on one thread or two.
#[test]
fn lane_kernels_reproduce_the_per_state_reference() {
    use demo_score_curate::Kernel;
    let (demos, sets) = generate(&SyntheticConfig::two_strategies(11));
    let lanes = curate_sets(&demos, &sets, &fast());
    let reference = curate_sets(
        &demos,
        &sets,
        &CurateConfig {
            kernel: Kernel::PerState,
            ..fast()
        },
    );
    let one_thread = curate_sets(
        &demos,
        &sets,
        &CurateConfig {
            threads: 1,
            ..fast()
        },
    );
    assert_eq!(lanes.chosen, reference.chosen);
    assert_eq!(lanes.demo_keep, reference.demo_keep);
    for (a, b) in lanes.candidates.iter().zip(&reference.candidates) {
        assert_eq!(a.best_epoch, b.best_epoch, "{}", a.name);
        let worst = a
            .curve
            .iter()
            .zip(&b.curve)
            .map(|(x, y)| (x - y).abs() / y)
            .fold(0f64, f64::max);
        assert!(
            worst < 1e-4,
            "{}: held-out BCE differs by {worst:e}",
            a.name
        );
    }
    let worst = lanes
        .demo_scores
        .iter()
        .zip(&reference.demo_scores)
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max);
    assert!(worst < 1e-4, "demo scores differ by {worst:e}");
    // The schedule over threads does not touch the arithmetic.
    assert_eq!(lanes.demo_scores, one_thread.demo_scores);
    assert_eq!(lanes.gamma, one_thread.gamma);
}

/// `--stability`: the ground truth's keep set survives subsamples of its
/// rollouts; a keep set drawn from noise (labels shuffled) does not.
#[test]
fn stability_tells_a_stable_keep_set_from_a_moving_one() {
    use demo_score_curate::stability;
    let cfg = CurateConfig {
        stability: 4,
        ..fast()
    };
    let measure = |demos: &demo_score_data::Dataset, sets: &[demo_score_data::Dataset]| {
        let full = curate_sets(demos, sets, &cfg);
        stability::measure(demos, &named_sets(sets), &cfg, &full, &|sub, seed| {
            let (train, val) = sub.split_at(sub.len() - 1);
            let reseeded = CurateConfig {
                seed,
                ..cfg.clone()
            };
            curate(demos, train, val.first(), &reseeded, &|_| {})
        })
        .unwrap()
    };
    let (demos, sets) = generate(&SyntheticConfig::two_strategies(11));
    let st = measure(&demos, &sets);
    eprintln!("ground truth: {}", st.line());
    assert_eq!(st.draws, 4);
    assert_eq!(st.keep_frequency.len(), demos.episodes.len());
    assert!(st.stable, "{st:?}");
    assert_eq!(st.keep_rate_per_strategy["reliable"], vec![1.0; 4]);
    let mut shuffled = sets.clone();
    for (k, s) in shuffled.iter_mut().enumerate() {
        let mut labels: Vec<Option<f32>> = s.episodes.iter().map(|e| e.success).collect();
        demo_score_data::rng::Xoshiro256pp::new(100 + k as u64).shuffle(&mut labels);
        for (e, l) in s.episodes.iter_mut().zip(labels) {
            e.success = l;
        }
    }
    let noise = measure(&demos, &shuffled);
    eprintln!("shuffled labels: {}", noise.line());
    assert!(!noise.stable, "{noise:?}");
    assert!(noise.agreement < st.agreement);
}
