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

/// A robomimic file whose global heap is corrupt (its first object a zero-size
/// free-space entry, on which HDF5's heap decoder never advances: the loop
/// fuzz case 5425 found) ends `inspect` and `curate` with exit 2 naming the
/// file, within the watchdog's bound, instead of hanging; the input is untouched.
#[test]
fn a_corrupt_global_heap_is_an_error_not_a_hang() {
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = std::fs::read(fixture("robomimic.hdf5")).unwrap();
    let at = bytes
        .windows(4)
        .position(|w| w == b"GCOL")
        .expect("the fixture has a global heap (its env_args string)");
    // Collection header: signature, version, 3 reserved, 8-byte size; then
    // the first object: 2-byte index, 2-byte refcount, 4 reserved, 8-byte size.
    bytes[at + 16..at + 18].fill(0);
    bytes[at + 24..at + 32].fill(0);
    let file = dir.path().join("corrupt.hdf5");
    std::fs::write(&file, &bytes).unwrap();
    let out = dir.path().join("curated");
    for args in [
        vec!["inspect", file.to_str().unwrap()],
        vec![
            "curate",
            "--demos",
            file.to_str().unwrap(),
            "--rollouts",
            fixture("lerobot_v3").to_str().unwrap(),
            "--rollouts",
            fixture("lerobot_v21").to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    ] {
        let started = std::time::Instant::now();
        let mut child = Command::new(env!("CARGO_BIN_EXE_demo-score"))
            .args(&args)
            .env("DEMO_SCORE_HDF5_TIMEOUT_S", "2")
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break s;
            }
            if started.elapsed() > std::time::Duration::from_secs(60) {
                child.kill().ok();
                panic!("{}: still running after 60 s: a hang", args[0]);
            }
            std::thread::sleep(std::time::Duration::from_millis(100));
        };
        let mut err = String::new();
        std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
        assert_eq!(status.code(), Some(2), "{}: {err}", args[0]);
        assert!(
            err.contains("corrupt.hdf5") && err.contains("no progress"),
            "{}: {err}",
            args[0]
        );
        assert!(!out.exists(), "nothing written");
    }
    assert_eq!(
        std::fs::read(&file).unwrap(),
        bytes,
        "the input is untouched"
    );
}
