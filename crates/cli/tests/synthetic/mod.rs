//! Synthetic demos and rollouts (`demo_score_curate::synthetic`) written in
//! each format's layout, for the tests that curate files (`curate.rs`,
//! `trainers.rs`).

use std::path::{Path, PathBuf};

use demo_score_curate::synthetic::{generate, SyntheticConfig};
use demo_score_data::{self as data, Dataset, FeatureSpec, Format};

/// Rollouts as `lerobot-eval` records them: a per-frame `next.success` flag.
pub fn with_next_success(mut ds: Dataset) -> Dataset {
    ds.features.push(FeatureSpec {
        key: "next.success".into(),
        dims: 1,
        dtype: "bool".into(),
        names: None,
    });
    for ep in &mut ds.episodes {
        let mut flag = vec![0.0; ep.len];
        if ep.success == Some(1.0) {
            flag[ep.len - 1] = 1.0;
        }
        ep.features.insert("next.success".into(), flag);
        ep.success = None;
    }
    ds
}

/// robomimic's keys: `obs/<name>`, and the `actions` it requires.
pub fn as_robomimic(mut ds: Dataset) -> Dataset {
    for ep in &mut ds.episodes {
        let s = ep.features.remove("observation.state").unwrap();
        ep.features
            .insert("actions".into(), s.iter().map(|v| v * 0.5).collect());
        ep.features.insert("obs/state".into(), s);
    }
    ds.features = vec![
        FeatureSpec::new("actions", 4),
        FeatureSpec::new("obs/state", 4),
    ];
    ds
}

/// The synthetic sets carry states only; a trainer's dataset has actions.
pub fn with_action(mut ds: Dataset) -> Dataset {
    ds.features.push(FeatureSpec::new("action", 4));
    for ep in &mut ds.episodes {
        let a = ep.features["observation.state"]
            .iter()
            .map(|v| v * 0.5)
            .collect();
        ep.features.insert("action".into(), a);
    }
    ds
}

/// Write the two-strategy demos and rollout sets of `seed` under `dir` in
/// `format` (LeRobot rollouts with `next.success`; LeRobot sets also get an
/// `action` when `lerobot_actions`): (demos, rollout sets).
pub fn write_synthetic(
    dir: &Path,
    format: Format,
    seed: u64,
    lerobot_actions: bool,
) -> (PathBuf, Vec<PathBuf>) {
    let (demos, sets) = generate(&SyntheticConfig::two_strategies(seed));
    let robomimic = format == Format::Robomimic;
    let ext = if robomimic { ".hdf5" } else { "" };
    let layout = |ds: Dataset| match (robomimic, lerobot_actions) {
        (true, _) => as_robomimic(ds),
        (false, true) => with_action(ds),
        (false, false) => ds,
    };
    let demos_path = dir.join(format!("demos{ext}"));
    data::write_new(&layout(demos), format, &demos_path).unwrap();
    let mut paths = Vec::new();
    for (c, s) in sets.into_iter().enumerate() {
        let s = layout(s);
        let s = if format == Format::LeRobot {
            with_next_success(s)
        } else {
            s
        };
        let p = dir.join(format!("rollouts_{c}{ext}"));
        data::write_new(&s, format, &p).unwrap();
        paths.push(p);
    }
    (demos_path, paths)
}
