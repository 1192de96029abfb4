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
    let r = i.curate(cfg, &|_| {}).expect("curates");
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
    let r = i.curate(&cfg, &|_| {}).expect("curates");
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
    let p = i.curate(&paper, &|_| {}).expect("curates");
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
    let e = i.curate(&mi, &|_| {}).expect_err("no actions");
    assert!(e.to_string().contains("action"), "{e}");
}
