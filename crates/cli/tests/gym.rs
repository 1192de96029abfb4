//! `eval --env python:MODULE:FACTORY`: a policy trained by demo-score acts in
//! a Python gymnasium environment (the project's own `tools/gym_envs/reach.py`),
//! and an exception in that environment fails the command naming the env,
//! the episode and its seed.

use std::collections::BTreeMap;
use std::process::Command;

use demo_score_data::{Dataset, Episode, FeatureSpec, Format};

fn demo_score(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_demo-score"))
        .args(args)
        .output()
        .unwrap()
}

/// Random demos with the reach env's features (enough to train a policy).
fn demos() -> Dataset {
    let mut ds = Dataset::new(
        Format::LeRobot,
        vec![
            FeatureSpec::new("observation.goal", 2),
            FeatureSpec::new("observation.pos", 2),
            FeatureSpec::new("action", 2),
        ],
    );
    let mut rng = demo_score_data::rng::Xoshiro256pp::new(1);
    for e in 0..4 {
        let len = 20;
        let mut col = || {
            (0..2 * len)
                .map(|_| rng.uniform() * 2.0 - 1.0)
                .collect::<Vec<f32>>()
        };
        ds.episodes.push(Episode {
            source_index: e,
            len,
            features: BTreeMap::from([
                ("observation.goal".to_string(), col()),
                ("observation.pos".to_string(), col()),
                ("action".to_string(), col()),
            ]),
            ..Default::default()
        });
    }
    ds
}

#[test]
fn eval_runs_in_a_python_env_and_names_a_failing_episode() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).display().to_string();
    demo_score_data::write_new(
        &demos(),
        Format::LeRobot,
        dir.path().join("demos").as_path(),
    )
    .unwrap();
    let o = demo_score(&[
        "train",
        "--data",
        &p("demos"),
        "--obs",
        "observation.goal,observation.pos",
        "--steps",
        "20",
        "--batch",
        "16",
        "--out",
        &p("run"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let env = "python:gym_envs.reach:make";
    let o = demo_score(&[
        "eval",
        "--run",
        &p("run"),
        "--env",
        env,
        "--episodes",
        "3",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["result"]["episodes"], 3, "{r}");

    std::fs::write(p("fail.json"), r#"{"kwargs": {"fail_at_step": 2}}"#).unwrap();
    let o = demo_score(&[
        "eval",
        "--run",
        &p("run"),
        "--env",
        env,
        "--env-config",
        &p("fail.json"),
        "--episodes",
        "2",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains(&format!("env {env}, episode 0 (seed 2000000)")),
        "{err}"
    );
    assert!(err.contains("Reach failed on purpose"), "{err}");
    // A config for a built-in task is refused.
    let o = demo_score(&[
        "eval",
        "--run",
        &p("run"),
        "--env",
        "gap-reach",
        "--env-config",
        &p("fail.json"),
    ]);
    assert!(!o.status.success());
}
