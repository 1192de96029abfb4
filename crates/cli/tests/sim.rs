//! `demo-score tasks` and `collect`.

use std::process::Command;

use demo_score_data::{self as data, ReadOptions};

fn demo_score(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_demo-score"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn tasks_json_lists_strategies() {
    let o = demo_score(&["tasks", "--json"]);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let t = v
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["name"] == "gap-reach")
        .unwrap();
    assert_eq!(t["mujoco"], false);
    let names: Vec<&str> = t["strategies"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, vec!["wide", "wide-loop", "narrow"]);
}

#[test]
fn collect_writes_labelled_demos_in_every_format() {
    let dir = tempfile::tempdir().unwrap();
    for (format, out) in [
        ("lerobot", "lr"),
        ("robomimic", "rm.hdf5"),
        ("aloha", "aloha"),
    ] {
        let out = dir.path().join(out);
        let o = demo_score(&[
            "collect",
            "--task",
            "gap-reach",
            "--strategy",
            "wide=3,narrow",
            "--episodes",
            "5",
            "--seed",
            "2",
            "--out",
            out.to_str().unwrap(),
            "--format",
            format,
        ]);
        assert!(
            o.status.success(),
            "{format}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let ds = data::open(&out, &ReadOptions::default()).unwrap();
        assert_eq!(ds.episodes.len(), 5);
        assert_eq!(
            ds.episodes
                .iter()
                .filter(|e| e.strategy.as_deref() == Some("narrow"))
                .count(),
            2,
            "{format}"
        );
        assert!(
            ds.episodes.iter().all(|e| e.success == Some(1.0)),
            "{format}"
        );
    }
    let o = demo_score(&[
        "collect",
        "--task",
        "gap-reach",
        "--strategy",
        "sideways",
        "--episodes",
        "2",
        "--out",
        dir.path().join("x").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no strategy \"sideways\""));
}

/// `collect --format aloha --episode-len N`: episodes ACT's own loader
/// reads (one length, `observations/qvel`, the `sim` attribute), checked by
/// replaying utils.py's reads with h5py (tools/check_output.py act).
#[test]
fn aloha_episodes_as_act_loads_them() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("aloha");
    let o = demo_score(&[
        "collect",
        "--task",
        "aloha-insertion",
        "--strategy",
        "peg-center=2,peg-offset-2cm=1",
        "--format",
        "aloha",
        "--episode-len",
        "400",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let ds = data::open(&out, &ReadOptions::default()).unwrap();
    assert!(ds.episodes.iter().all(|e| e.len == 400));
    let py =
        std::env::var("DEMO_SCORE_PYTHON").expect("DEMO_SCORE_PYTHON (set by .cargo/config.toml)");
    let script =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tools/check_output.py");
    let o = std::process::Command::new(py)
        .arg(script)
        .args(["act", out.to_str().unwrap(), "3"])
        .env("HDF5_USE_FILE_LOCKING", "FALSE")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let c: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(c["qpos_stack"], serde_json::json!([3, 400, 14]));
    assert_eq!(c["action_stack"], serde_json::json!([3, 400, 14]));
    assert_eq!(c["is_sim"], true);
    // Too short a length is refused, naming the episode.
    let o = demo_score(&[
        "collect",
        "--task",
        "gap-reach",
        "--strategy",
        "wide=1",
        "--format",
        "aloha",
        "--episode-len",
        "5",
        "--out",
        dir.path().join("short").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("already has"));
    // A gap-reach dataset in ALOHA layout keeps its own rate (not ACT's 50 Hz).
    let gap = dir.path().join("gap");
    let o = demo_score(&[
        "collect",
        "--task",
        "gap-reach",
        "--strategy",
        "wide=1",
        "--format",
        "aloha",
        "--out",
        gap.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    assert_eq!(
        data::open(&gap, &ReadOptions::default()).unwrap().fps,
        Some(20.0)
    );
}
