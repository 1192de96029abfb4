//! Every scorer on synthetic ground truth: the informative ones rank the
//! reliable strategy above the unreliable one, shuffled rollout labels give
//! the scorers that learn from rollouts no held-out signal, and `auto` then
//! keeps every demo.

use demo_score_curate::job::Inputs;
use demo_score_curate::scorers::Comparison;
use demo_score_curate::synthetic::{generate, SyntheticConfig};
use demo_score_curate::{CurateConfig, CurateResult, OnNoSignal, Scorer};
use demo_score_data::{Dataset, FeatureSpec};

fn fast(scorer: Scorer) -> CurateConfig {
    CurateConfig {
        epochs: Some(150),
        lr: 3e-3,
        batch: 256,
        seed: 3,
        scorer,
        compare_scorers: true,
        bags: 4,
        ..Default::default()
    }
}

fn inputs(demos: Dataset, sets: Vec<Dataset>) -> Inputs {
    Inputs {
        demos,
        sets: sets
            .into_iter()
            .enumerate()
            .map(|(c, d)| (format!("checkpoint-{c}"), d))
            .collect(),
        val_given: false,
    }
}

fn run(i: &Inputs, cfg: &CurateConfig) -> (CurateResult, Comparison) {
    let r = i.curate(cfg, None, &|_| {}).expect("curates");
    let c = r.scorers.clone().expect("the scorers were compared");
    (r, c)
}

/// Does every reliable demo score above every unreliable one?
fn separates(demos: &Dataset, scores: &[f32]) -> bool {
    let (mut lo, mut hi) = (f32::MAX, f32::MIN);
    for (ep, &s) in demos.episodes.iter().zip(scores) {
        match ep.strategy.as_deref() {
            Some("reliable") => lo = lo.min(s),
            _ => hi = hi.max(s),
        }
    }
    lo > hi
}

/// AUROC of the scores for the reliable demos against the others.
fn demo_auroc(demos: &Dataset, scores: &[f32]) -> f64 {
    let good = |e: &demo_score_data::Episode| e.strategy.as_deref() == Some("reliable");
    let (mut wins, mut pairs) = (0.0, 0.0);
    for (a, &x) in demos.episodes.iter().zip(scores) {
        for (b, &y) in demos.episodes.iter().zip(scores) {
            if good(a) && !good(b) {
                pairs += 1.0;
                wins += if x > y {
                    1.0
                } else if x == y {
                    0.5
                } else {
                    0.0
                };
            }
        }
    }
    wins / pairs
}

/// A ground truth for mutual information: actions that follow the state
/// (the next frame's offset) for the reliable demos, noise for the others.
fn with_actions(mut demos: Dataset) -> Dataset {
    let key = demo_score_data::keys::STATE;
    let dims = demos.feature_spec(key).expect("state").dims;
    demos
        .features
        .push(FeatureSpec::new(demo_score_data::keys::ACTION, dims));
    let mut rng = demo_score_data::rng::Xoshiro256pp::new(5);
    for ep in &mut demos.episodes {
        let s = ep.features[key].clone();
        let reliable = ep.strategy.as_deref() == Some("reliable");
        let mut a = vec![0f32; s.len()];
        for t in 0..ep.len {
            for d in 0..dims {
                let next = s[(t + 1).min(ep.len - 1) * dims + d];
                a[t * dims + d] = if reliable {
                    4.0 * (next - s[t * dims + d]) + s[t * dims + d]
                } else {
                    2.0 * rng.normal()
                };
            }
        }
        ep.features
            .insert(demo_score_data::keys::ACTION.to_string(), a);
    }
    demos
}

/// Each set's labels shuffled among its rollouts: the same success rates, no signal.
fn shuffle_labels(sets: &mut [Dataset]) {
    for (k, s) in sets.iter_mut().enumerate() {
        let mut labels: Vec<Option<f32>> = s.episodes.iter().map(|e| e.success).collect();
        demo_score_data::rng::Xoshiro256pp::new(100 + k as u64).shuffle(&mut labels);
        for (e, l) in s.episodes.iter_mut().zip(labels) {
            e.success = l;
        }
    }
}

#[test]
fn informative_scorers_separate_the_strategies_and_auto_picks_one_that_does() {
    let (demos, sets) = generate(&SyntheticConfig::two_strategies(11));
    let i = inputs(with_actions(demos), sets);
    let (r, c) = run(&i, &fast(Scorer::Auto));
    for scorer in [
        Scorer::DemoScore,
        Scorer::Bagged,
        Scorer::RolloutSimilarity,
        Scorer::MutualInfo,
        Scorer::Ensemble,
    ] {
        let s = c.get(scorer).expect("computed");
        assert!(
            separates(&i.demos, &s.scores),
            "{} does not separate",
            scorer.name()
        );
    }
    for scorer in [Scorer::DemoScore, Scorer::Bagged, Scorer::RolloutSimilarity] {
        let h = c
            .get(scorer)
            .and_then(|s| s.held_out.clone())
            .expect("checked");
        assert!(h.auroc_ci90.0 >= 0.6, "{}: {h:?}", scorer.name());
    }
    // The nulls do not separate, and a random ranking's check is near chance.
    assert!(!separates(
        &i.demos,
        &c.get(Scorer::Random).expect("random").scores
    ));
    let random = c
        .get(Scorer::Random)
        .and_then(|s| s.held_out.clone())
        .expect("checked");
    assert!(random.auroc_ci90.0 < 0.6, "{random:?}");
    assert!(c.get(Scorer::Length).expect("length").held_out.is_none());
    // Auto picks an informative scorer, and the outputs hold its keep set.
    assert!(!c.kept_all && !c.chosen.is_null(), "{}", c.reason);
    assert_eq!(Some(r.demo_keep.clone()), c.final_keep());
    let reliable_kept = i
        .demos
        .episodes
        .iter()
        .zip(&r.demo_keep)
        .filter(|(e, &k)| k && e.strategy.as_deref() == Some("reliable"))
        .count();
    let unreliable_kept = r.demo_keep.iter().filter(|&&k| k).count() - reliable_kept;
    assert!(
        reliable_kept >= 27 && unreliable_kept <= 3,
        "of 30 each: {reliable_kept} reliable, {unreliable_kept} unreliable kept"
    );
    // The ranking scorers keep as many demos as demo-score does.
    let ds_kept = c
        .get(Scorer::DemoScore)
        .expect("ds")
        .keep
        .iter()
        .filter(|&&k| k)
        .count();
    for scorer in [
        Scorer::RolloutSimilarity,
        Scorer::MutualInfo,
        Scorer::Length,
    ] {
        let kept = c
            .get(scorer)
            .expect("computed")
            .keep
            .iter()
            .filter(|&&k| k)
            .count();
        assert_eq!(kept, ds_kept, "{}", scorer.name());
    }
}

#[test]
fn shuffled_labels_give_no_held_out_signal_and_auto_keeps_every_demo() {
    let (demos, mut sets) = generate(&SyntheticConfig::two_strategies(11));
    shuffle_labels(&mut sets);
    let i = inputs(with_actions(demos), sets);
    let (r, c) = run(&i, &fast(Scorer::Auto));
    for scorer in [
        Scorer::DemoScore,
        Scorer::Bagged,
        Scorer::RolloutSimilarity,
        Scorer::Ensemble,
    ] {
        let h = c
            .get(scorer)
            .and_then(|s| s.held_out.clone())
            .expect("checked");
        assert!(h.auroc_ci90.0 < 0.6, "{}: {h:?}", scorer.name());
    }
    assert!(c.kept_all, "{}", c.reason);
    assert!(r.kept_all_for_no_signal && r.demo_keep.iter().all(|&k| k));
    // demo-score's γ without signal sets no count: the ranking scorers keep every demo.
    let rs = c.get(Scorer::RolloutSimilarity).expect("computed");
    assert!(rs.keep.iter().all(|&k| k), "{}", rs.keep_rule);
}

#[test]
fn a_weak_or_absent_signal_keeps_every_demo_under_the_recommended_rule() {
    let (demos, mut sets) = generate(&SyntheticConfig::two_strategies(11));
    shuffle_labels(&mut sets);
    let i = inputs(demos, sets);
    let cfg = CurateConfig {
        compare_scorers: false,
        on_no_signal: OnNoSignal::RECOMMENDED,
        ..fast(Scorer::DemoScore)
    };
    let r = i.curate(&cfg, None, &|_| {}).expect("curates");
    assert_ne!(
        r.signal.verdict,
        demo_score_curate::signal::Verdict::Informative
    );
    assert!(r.kept_all_for_no_signal && r.demo_keep.iter().all(|&k| k));
    assert!(r.scorers.is_none());
    // The paper's rule on the same rollouts drops some (noise around γ).
    let paper = CurateConfig {
        on_no_signal: OnNoSignal::Threshold,
        ..cfg
    };
    let p = i.curate(&paper, None, &|_| {}).expect("curates");
    assert!(p.demo_keep.iter().any(|&k| !k));
}

#[test]
fn a_named_scorer_decides_and_the_same_seed_gives_the_same_comparison() {
    let (demos, sets) = generate(&SyntheticConfig::two_strategies(11));
    let i = inputs(demos, sets);
    let cfg = CurateConfig {
        compare_scorers: false,
        ..fast(Scorer::RolloutSimilarity)
    };
    let (r, c) = run(&i, &cfg);
    assert_eq!(c.chosen, Scorer::RolloutSimilarity);
    assert_eq!(c.scorers.len(), 2, "demo-score and the one asked for");
    assert_eq!(
        r.demo_keep,
        c.get(Scorer::RolloutSimilarity).expect("rs").keep
    );
    let (_, again) = run(&i, &cfg);
    assert_eq!(c, again);
    // Mutual information needs actions, and says which field is missing.
    let mi = CurateConfig {
        scorer: Scorer::MutualInfo,
        ..cfg
    };
    let e = i.curate(&mi, None, &|_| {}).expect_err("no actions");
    assert!(e.to_string().contains("action"), "{e}");
}

/// A linear behaviour-cloning policy a = W·[s, 1] fitted by least squares
/// on every demo frame: the policy scorers' contract with a policy whose
/// loss and gradient are exact (the real probe is LibTorch's, in
/// `demo-score-policy`).
struct LinearProbe {
    w: Vec<f64>,
    dims: usize,
}

impl LinearProbe {
    fn rows(ds: &Dataset, e: usize) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
        let key = demo_score_data::keys::STATE;
        let dims = ds.feature_spec(key).expect("state").dims;
        let ep = &ds.episodes[e];
        let s = &ep.features[key];
        let a = &ep.features[demo_score_data::keys::ACTION];
        (0..ep.len)
            .map(|t| {
                let mut x: Vec<f64> = s[t * dims..(t + 1) * dims]
                    .iter()
                    .map(|&v| v as f64)
                    .collect();
                x.push(1.0);
                (
                    x,
                    a[t * dims..(t + 1) * dims]
                        .iter()
                        .map(|&v| v as f64)
                        .collect(),
                )
            })
            .unzip()
    }

    fn fit(demos: &Dataset) -> LinearProbe {
        let dims = demos
            .feature_spec(demo_score_data::keys::STATE)
            .expect("state")
            .dims;
        let k = dims + 1;
        // Normal equations (XᵀX + εI) W_j = Xᵀ a_j, one output at a time.
        let (mut xtx, mut xta) = (vec![0f64; k * k], vec![0f64; k * dims]);
        for e in 0..demos.episodes.len() {
            let (xs, ys) = LinearProbe::rows(demos, e);
            for (x, y) in xs.iter().zip(&ys) {
                for i in 0..k {
                    for j in 0..k {
                        xtx[i * k + j] += x[i] * x[j];
                    }
                    for o in 0..dims {
                        xta[i * dims + o] += x[i] * y[o];
                    }
                }
            }
        }
        let mut w = vec![0f64; dims * k];
        for o in 0..dims {
            let mut a = xtx.clone();
            let mut b: Vec<f64> = (0..k).map(|i| xta[i * dims + o]).collect();
            for i in 0..k {
                a[i * k + i] += 1e-6;
            }
            // Gaussian elimination (k is 5).
            for c in 0..k {
                let p = a[c * k + c];
                for r in c + 1..k {
                    let f = a[r * k + c] / p;
                    for j in c..k {
                        a[r * k + j] -= f * a[c * k + j];
                    }
                    b[r] -= f * b[c];
                }
            }
            for c in (0..k).rev() {
                let mut v = b[c];
                for j in c + 1..k {
                    v -= a[c * k + j] * w[o * k + j];
                }
                w[o * k + c] = v / a[c * k + c];
            }
        }
        LinearProbe { w, dims }
    }

    fn residual(&self, x: &[f64], y: &[f64]) -> Vec<f64> {
        let k = self.dims + 1;
        (0..self.dims)
            .map(|o| y[o] - (0..k).map(|i| self.w[o * k + i] * x[i]).sum::<f64>())
            .collect()
    }
}

impl demo_score_curate::scorers::PolicyProbe for LinearProbe {
    fn frame_losses(
        &self,
        ds: &Dataset,
        episodes: &[usize],
    ) -> Result<Vec<Vec<f32>>, demo_score_data::DataError> {
        Ok(episodes
            .iter()
            .map(|&e| {
                let (xs, ys) = LinearProbe::rows(ds, e);
                xs.iter()
                    .zip(&ys)
                    .map(|(x, y)| self.residual(x, y).iter().map(|r| r * r).sum::<f64>() as f32)
                    .collect()
            })
            .collect())
    }

    fn gradients(
        &self,
        ds: &Dataset,
        episodes: &[usize],
        prefix: Option<usize>,
    ) -> Result<Vec<Vec<f32>>, demo_score_data::DataError> {
        let k = self.dims + 1;
        Ok(episodes
            .iter()
            .map(|&e| {
                let (xs, ys) = LinearProbe::rows(ds, e);
                let n = prefix.map_or(xs.len(), |p| p.min(xs.len())).max(1);
                let mut g = vec![0f64; self.dims * k];
                for (x, y) in xs.iter().zip(&ys).take(n) {
                    for (o, r) in self.residual(x, y).iter().enumerate() {
                        for i in 0..k {
                            g[o * k + i] -= 2.0 * r * x[i] / n as f64;
                        }
                    }
                }
                g.into_iter().map(|v| v as f32).collect()
            })
            .collect())
    }
}

/// The rollouts act as the strategy they follow: state-following actions
/// where it is the reliable one, noise where not (as `with_actions`).
fn rollouts_with_actions(sets: Vec<Dataset>) -> Vec<Dataset> {
    sets.into_iter().map(with_actions).collect()
}

#[test]
fn the_policy_scorers_separate_the_strategies_and_shuffled_labels_leave_gradients_no_signal() {
    let (demos, sets) = generate(&SyntheticConfig::two_strategies(11));
    let demos = with_actions(demos);
    let probe = LinearProbe::fit(&demos);
    let i = inputs(demos, rollouts_with_actions(sets));
    let cfg = fast(Scorer::Auto);
    let r = i.curate(&cfg, Some(&probe), &|_| {}).expect("curates");
    let c = r.scorers.expect("compared");
    assert!(c.skipped.is_empty(), "{:?}", c.skipped);
    // The loss separates outright: the noisy demos are the ones a linear
    // policy cannot fit.
    let loss = c.get(Scorer::PolicyLoss).expect("computed");
    assert!(
        separates(&i.demos, &loss.scores),
        "policy-loss does not separate"
    );
    // Gradient similarity ranks them well but not perfectly: a noisy demo's
    // gradient is large and points anywhere, so some land on either side.
    let g = c.get(Scorer::GradientSimilarity).expect("computed");
    let a = demo_auroc(&i.demos, &g.scores);
    assert!(
        a >= 0.75,
        "gradient similarity ranks the demos at AUROC {a:.3}"
    );
    let h = g.held_out.clone().expect("checked");
    assert!(h.auroc_ci90.0 >= 0.6, "gradient similarity: {h:?}");
    // Compared, never chosen: auto and the ensemble read the state scorers.
    assert!(!c.chosen.needs_policy(), "{}", c.reason);
    // Shuffled labels: the successful-minus-failed direction is noise.
    let (demos, mut sets) = generate(&SyntheticConfig::two_strategies(11));
    shuffle_labels(&mut sets);
    let i = inputs(with_actions(demos), rollouts_with_actions(sets));
    let r = i.curate(&cfg, Some(&probe), &|_| {}).expect("curates");
    let c = r.scorers.expect("compared");
    let h = c
        .get(Scorer::GradientSimilarity)
        .and_then(|s| s.held_out.clone())
        .expect("checked");
    assert!(
        h.auroc_ci90.0 < 0.6,
        "gradient similarity on shuffled labels: {h:?}"
    );
    // Asked for by name without a policy: an error that says what to give.
    let named = CurateConfig {
        compare_scorers: false,
        ..fast(Scorer::GradientSimilarity)
    };
    let e = i.curate(&named, None, &|_| {}).expect_err("no policy");
    assert!(e.to_string().contains("--policy"), "{e}");
}

#[test]
fn at_chunk_level_a_frame_scorer_keeps_its_best_windows_as_many_as_demo_score_does() {
    let (demos, sets) = generate(&SyntheticConfig::two_strategies(11));
    let i = inputs(demos, sets);
    let chunk = |scorer| CurateConfig {
        compare_scorers: false,
        level: demo_score_curate::Level::Chunk,
        chunk_len: 8,
        ..fast(scorer)
    };
    let ds = i
        .curate(&chunk(Scorer::DemoScore), None, &|_| {})
        .expect("curates");
    let (r, c) = run(&i, &chunk(Scorer::RolloutSimilarity));
    assert_eq!(c.chosen, Scorer::RolloutSimilarity);
    assert!(!ds.kept_windows.is_empty() && ds.kept_windows.len() < ds.windows_total);
    // As many windows (ties at the cut may add a few), from its own frames.
    assert!(
        r.kept_windows.len() >= ds.kept_windows.len()
            && r.kept_windows.len() <= ds.kept_windows.len() + 5,
        "{} against {}",
        r.kept_windows.len(),
        ds.kept_windows.len()
    );
    assert_ne!(r.kept_windows, ds.kept_windows);
    let in_reliable = r
        .kept_windows
        .iter()
        .filter(|w| i.demos.episodes[w.episode].strategy.as_deref() == Some("reliable"))
        .count();
    assert!(
        in_reliable * 10 >= r.kept_windows.len() * 9,
        "{in_reliable} of {} windows in reliable demos",
        r.kept_windows.len()
    );
    for (e, w) in r.weights.iter().enumerate() {
        let kept = r.kept_windows.iter().filter(|k| k.episode == e).count();
        assert_eq!(w.iter().filter(|&&x| x > 0.0).count(), kept);
        assert_eq!(r.demo_keep[e], kept > 0);
    }
    // A scorer without frame scores keeps whole demos, and says so.
    let (b, c) = run(
        &i,
        &CurateConfig {
            bags: 3,
            ..chunk(Scorer::Bagged)
        },
    );
    assert!(c.reason.contains("kept whole"), "{}", c.reason);
    let whole: usize = b
        .demo_keep
        .iter()
        .zip(&i.demos.episodes)
        .filter(|(k, _)| **k)
        .map(|(_, e)| e.len)
        .sum();
    assert_eq!(b.kept_windows.len(), whole);
}

#[test]
fn bagging_over_the_informative_bags_counts_them_alone_and_keeps_all_without_them() {
    let (demos, sets) = generate(&SyntheticConfig::two_strategies(11));
    let i = inputs(demos, sets);
    let cfg = CurateConfig {
        compare_scorers: false,
        bag_pool: demo_score_curate::BagPool::Informative,
        bag_keep_frequency: 0.9,
        ..fast(Scorer::Bagged)
    };
    let (_, c) = run(&i, &cfg);
    let b = c.get(Scorer::Bagged).expect("bagged");
    let informative = b.informative_bags.expect("counted");
    assert!(2 * informative >= cfg.bags, "{}", b.keep_rule);
    assert!(b.keep_rule.contains("informative"), "{}", b.keep_rule);
    // Frequencies are shares of the informative bags: multiples of 1/informative.
    for f in b.keep_frequency.as_ref().expect("frequencies") {
        let k = f * informative as f64;
        assert!((k - k.round()).abs() < 1e-9, "{f} of {informative}");
    }
    assert!(separates(&i.demos, &b.scores));
    let kept_reliable = i
        .demos
        .episodes
        .iter()
        .zip(&b.keep)
        .filter(|(e, &k)| k && e.strategy.as_deref() == Some("reliable"))
        .count();
    let kept = b.keep.iter().filter(|&&k| k).count();
    assert!(
        kept > 0 && kept_reliable == kept,
        "{kept_reliable} of {kept} kept are reliable"
    );
    // Shuffled labels: no bag knows anything, so every demo is kept.
    let (demos, mut sets) = generate(&SyntheticConfig::two_strategies(11));
    shuffle_labels(&mut sets);
    let i = inputs(demos, sets);
    let (_, c) = run(&i, &cfg);
    let b = c.get(Scorer::Bagged).expect("bagged");
    assert!(2 * b.informative_bags.expect("counted") < cfg.bags);
    assert!(b.keep.iter().all(|&k| k), "{}", b.keep_rule);
}
