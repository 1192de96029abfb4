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

/// A dataset with the reach env's features: one (goal, pos, action) triple
/// of flat 2-d columns per episode.
fn reach_dataset(episodes: Vec<[Vec<f32>; 3]>) -> Dataset {
    let mut ds = Dataset::new(
        Format::LeRobot,
        vec![
            FeatureSpec::new("observation.goal", 2),
            FeatureSpec::new("observation.pos", 2),
            FeatureSpec::new("action", 2),
        ],
    );
    for (e, [goal, pos, action]) in episodes.into_iter().enumerate() {
        ds.episodes.push(Episode {
            source_index: e as i64,
            len: goal.len() / 2,
            features: BTreeMap::from([
                ("observation.goal".to_string(), goal),
                ("observation.pos".to_string(), pos),
                ("action".to_string(), action),
            ]),
            ..Default::default()
        });
    }
    ds
}

/// Random demos with the reach env's features (enough to train a policy).
fn demos() -> Dataset {
    let mut rng = demo_score_data::rng::Xoshiro256pp::new(1);
    let mut col = || {
        (0..2 * 20)
            .map(|_| rng.uniform() * 2.0 - 1.0)
            .collect::<Vec<f32>>()
    };
    reach_dataset((0..4).map(|_| [col(), col(), col()]).collect())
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

/// Demos of the reach env by a homing expert (the env's own dynamics:
/// pos += 0.1 · clip(action), success within 0.1 of the goal).
fn homing_demos(n: usize) -> Dataset {
    let mut rng = demo_score_data::rng::Xoshiro256pp::new(3);
    let episodes = (0..n)
        .map(|_| {
            let mut u = || rng.uniform() * 2.0 - 1.0;
            let goal = [u(), u()];
            let mut pos = [u(), u()];
            let (mut g, mut p, mut a) = (vec![], vec![], vec![]);
            for _ in 0..40 {
                let act: Vec<f32> = (0..2)
                    .map(|k| ((goal[k] - pos[k]) / 0.1).clamp(-1.0, 1.0))
                    .collect();
                g.extend_from_slice(&goal);
                p.extend_from_slice(&pos);
                a.extend_from_slice(&act);
                for k in 0..2 {
                    pos[k] += 0.1 * act[k];
                }
                if ((pos[0] - goal[0]).powi(2) + (pos[1] - goal[1]).powi(2)).sqrt() < 0.1 {
                    break;
                }
            }
            [g, p, a]
        })
        .collect();
    reach_dataset(episodes)
}

#[test]
fn the_pipeline_runs_in_a_python_env_with_the_users_demos() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).display().to_string();
    demo_score_data::write_new(
        &homing_demos(30),
        Format::LeRobot,
        dir.path().join("demos").as_path(),
    )
    .unwrap();
    std::fs::write(p("reach.json"), r#"{"max_steps": 40, "fps": 10}"#).unwrap();
    let env = "python:gym_envs.reach:make";
    let run = |extra: &[&str]| {
        let mut args = vec![
            "pipeline",
            "--env",
            env,
            "--obs",
            "observation.goal,observation.pos",
            "--steps",
            "1000",
            "--checkpoints",
            "2",
            "--rollouts",
            "16",
            "--eval-episodes",
            "10",
            "--methods",
            "base,demo-score-demos,random",
        ];
        args.extend_from_slice(extra);
        demo_score(&args)
    };
    let o = run(&[
        "--demos",
        &p("demos"),
        "--env-config",
        &p("reach.json"),
        "--out",
        &p("run"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p("run/run.json")).unwrap()).unwrap();
    assert_eq!(record["config"]["task"], env);
    assert_eq!(record["config"]["env"]["max_steps"], 40, "{record}");
    let methods: Vec<&str> = record["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["method"].as_str().unwrap())
        .collect();
    assert_eq!(methods, ["base", "demo-score-demos", "random"]);
    // The rollouts ran in the Python env, 40 steps at most each.
    let rollouts = demo_score_data::open(
        &dir.path().join("run/rollouts/step_0001000"),
        &demo_score_data::ReadOptions::default(),
    )
    .unwrap();
    assert_eq!(rollouts.episodes.len(), 16);
    assert!(rollouts.episodes.iter().all(|e| e.len <= 40));

    // bench over the same demos in the same env: one run per seed, named by
    // the demos' folder, under a folder named after the env.
    let o = demo_score(&[
        "bench",
        "--env",
        env,
        "--env-config",
        &p("reach.json"),
        "--demos",
        &p("demos"),
        "--obs",
        "observation.goal,observation.pos",
        "--scale",
        "smoke",
        "--seeds",
        "2",
        "--methods",
        "base,random",
        "--out",
        &p("bench"),
        "--plan",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let plan: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let runs: Vec<&str> = plan["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["run"].as_str().unwrap())
        .collect();
    assert_eq!(runs, ["demos/seed0", "demos/seed1"]);
    assert!(
        plan["root"]
            .as_str()
            .unwrap()
            .ends_with("bench/python-gym_envs.reach-make/smoke"),
        "{plan}"
    );

    // Without demos, or with a misspelt config field, it refuses before running.
    let o = run(&["--out", &p("nodemos")]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("give its demos"),
        "{err}"
    );
    std::fs::write(p("typo.json"), r#"{"max_step": 30}"#).unwrap();
    let o = run(&[
        "--demos",
        &p("demos"),
        "--env-config",
        &p("typo.json"),
        "--out",
        &p("typo"),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains("typo.json") && err.contains("max_step"),
        "{err}"
    );
}
