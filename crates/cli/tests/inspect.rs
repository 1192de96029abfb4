//! The `demo-score` binary end to end: output contract and exit codes.

use std::path::{Path, PathBuf};
use std::process::Command;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../data/tests/fixtures")
        .join(name)
}

fn demo_score(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_demo-score"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn inspect_json_describes_each_format() {
    for (name, format, version) in [
        ("lerobot_v3", "lerobot", Some("v3.0")),
        ("lerobot_v21", "lerobot", Some("v2.1")),
        ("robomimic.hdf5", "robomimic", None),
        ("aloha", "aloha", None),
    ] {
        let out = demo_score(&["inspect", fixture(name).to_str().unwrap(), "--json"]);
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["format"], format);
        assert_eq!(v["version"].as_str(), version);
        assert_eq!(v["episodes"], 3);
        assert_eq!(v["frames"], 18);
        assert_eq!(v["length"]["min"], 5);
        assert_eq!(v["length"]["median"], 6.0);
        assert_eq!(v["length"]["max"], 7);
        assert!(v["features"].as_array().unwrap().len() >= 3);
    }
    let out = demo_score(&["inspect", fixture("lerobot_v3").to_str().unwrap(), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["labels"]["success"], 2);
    assert_eq!(v["labels"]["failure"], 1);
}

#[test]
fn inspect_table_lists_features_with_shapes() {
    let out = demo_score(&["inspect", fixture("aloha").to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("observations/qpos") && text.contains("[14]"),
        "{text}"
    );
    assert!(
        text.contains("observations/images/top") && text.contains("[4, 6, 3]"),
        "{text}"
    );
}

#[test]
fn bad_input_exits_2_and_names_the_problem() {
    let out = demo_score(&["inspect", fixture("lerobot_v3_nan").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("episode 2") && err.contains("observation.state"),
        "{err}"
    );
    let out = demo_score(&["inspect", "/no/such/path"]);
    assert_eq!(out.status.code(), Some(2));
    let out = demo_score(&["inspect"]);
    assert_eq!(out.status.code(), Some(2), "usage errors exit 2");
}
