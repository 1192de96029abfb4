//! The ALOHA insertion env against gym-aloha's own task code (action mapping,
//! reset, reward) on Python `mujoco` of the same wheel: `tools/aloha_parity.py`.

use std::process::Command;

use demo_score_sim::aloha::AlohaInsertion;
use demo_score_sim::aloha_script::{joint_trajectory, variant};
use demo_score_sim::Env;

/// The scripted peg-center demo's joint trajectory: grasps, lifts and
/// inserts, so every reward stage and the contacts behind it are compared.
fn actions(seed: u64) -> Vec<Vec<f32>> {
    let v = variant("peg-center").unwrap();
    joint_trajectory(&v, seed)
        .unwrap()
        .into_iter()
        .take(400)
        .map(|a| a.to_vec())
        .collect()
}

#[test]
fn matches_gym_aloha() {
    let python = std::env::var("DEMO_SCORE_PYTHON").unwrap_or_else(|_| "python3".into());
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let dir = tempfile::tempdir().unwrap();
    let seed = 7;
    let acts = actions(seed);
    let mut env = AlohaInsertion::new().unwrap();
    env.reset(seed);
    let mut ours_q = Vec::new();
    let mut ours_r = Vec::new();
    for a in &acts {
        let s = env.step(a);
        ours_q.push(env.qpos().to_vec());
        ours_r.push(s.reward as f64);
    }
    // f32 actions as exact f64 values, so both sides see the same numbers.
    let as_f64: Vec<Vec<f64>> = acts
        .iter()
        .map(|a| a.iter().map(|&x| x as f64).collect())
        .collect();
    let actions_path = dir.path().join("actions.json");
    std::fs::write(&actions_path, serde_json::to_string(&as_f64).unwrap()).unwrap();
    let out = dir.path().join("python.json");
    let o = Command::new(&python)
        .arg(root.join("tools/aloha_parity.py"))
        .arg(&actions_path)
        .arg(seed.to_string())
        .arg(&out)
        .env("PYTHONPATH", root.join(".deps/mujoco-py"))
        // No rendering: the wheel's GL context module would want glfw.
        .env("MUJOCO_GL", "disable")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let theirs_q: Vec<Vec<f64>> = serde_json::from_value(v["qpos"].clone()).unwrap();
    let theirs_r: Vec<f64> = serde_json::from_value(v["reward"].clone()).unwrap();
    let max_diff = ours_q
        .iter()
        .flatten()
        .zip(theirs_q.iter().flatten())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f64, f64::max);
    let contacts_moved = ours_q.last().unwrap() != &ours_q[0];
    eprintln!(
        "aloha parity (mujoco {}): {} steps of a scripted demo, max reward {}, max |Δqpos| = {max_diff:e}, rewards equal: {}",
        v["mujoco"],
        acts.len(),
        ours_r.iter().cloned().fold(0.0, f64::max),
        ours_r == theirs_r
    );
    assert!(contacts_moved);
    assert_eq!(
        ours_r.iter().cloned().fold(0.0, f64::max),
        4.0,
        "the demo inserts"
    );
    assert_eq!(ours_q.len(), theirs_q.len());
    assert!(
        max_diff <= 1e-12,
        "qpos differs from gym-aloha by {max_diff:e}"
    );
    assert_eq!(ours_r, theirs_r, "rewards differ from gym-aloha");
}
