//! The README's main command runs end to end and separates the strategies.

use std::process::Command;

#[test]
fn demo_runs_and_drops_the_unreliable_strategy() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let o = Command::new(env!("CARGO_BIN_EXE_demo-score"))
        .args(["demo", "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("curated/scores.json")).unwrap())
            .unwrap();
    let per = &v["summary"]["demos_per_strategy"];
    assert!(per["narrow"]["keep_rate"].as_f64().unwrap() <= 0.2, "{per}");
    assert!(per["wide"]["keep_rate"].as_f64().unwrap() >= 0.8, "{per}");
    assert!(
        per["wide-loop"]["keep_rate"].as_f64().unwrap() >= 0.8,
        "{per}"
    );
    assert!(out.join("curated/score_histogram.png").is_file());
}
