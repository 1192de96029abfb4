//! The README's main command runs end to end, resumes, and separates the strategies.

use std::process::Command;

fn demo(out: &std::path::Path) -> std::process::Output {
    // The demo's own training budget (fewer steps leave the base policy too weak for
    // its rollouts to say which strategy is reliable); fewer evaluation episodes.
    Command::new(env!("CARGO_BIN_EXE_demo-score"))
        .args([
            "demo",
            "--out",
            out.to_str().unwrap(),
            "--eval-episodes",
            "60",
        ])
        .output()
        .unwrap()
}

#[test]
fn demo_runs_the_loop_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let o = demo(&out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("base policy") && text.contains("Demo-SCORE"),
        "{text}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("curated/scores.json")).unwrap())
            .unwrap();
    let per = &v["summary"]["demos_per_strategy"];
    assert!(per["narrow"]["keep_rate"].as_f64().unwrap() <= 0.2, "{per}");
    assert!(per["wide"]["keep_rate"].as_f64().unwrap() >= 0.8, "{per}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert!(
        r["demo_score"]["rate"].as_f64().unwrap() > r["base"]["rate"].as_f64().unwrap(),
        "{r}"
    );
    // Rerun: every stage is found and skipped.
    let o = demo(&out);
    assert!(o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("skipped collection")
            && err.contains("already trained")
            && err.contains("curation exists"),
        "{err}"
    );
}
