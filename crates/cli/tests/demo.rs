//! The README's main command and the pipeline end to end: every method gives a
//! result, a killed run resumes, the strategies are separated.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_demo-score"))
}

fn read(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn demo_runs_the_loop_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let demo = || {
        // The demo's own training budget; fewer evaluation episodes.
        bin()
            .args([
                "demo",
                "--out",
                out.to_str().unwrap(),
                "--eval-episodes",
                "60",
            ])
            .args(["--methods", "base,demo-score"])
            .output()
            .unwrap()
    };
    let o = demo();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("base") && text.contains("demo-score") && text.contains("report.html"),
        "{text}"
    );
    let per = &read(&out.join("curate/demo-score/scores.json"))["summary"]["demos_per_strategy"];
    assert!(per["narrow"]["keep_rate"].as_f64().unwrap() <= 0.2, "{per}");
    assert!(per["wide"]["keep_rate"].as_f64().unwrap() >= 0.8, "{per}");
    let r = read(&out.join("results.json"));
    let rate = |m: &str| {
        r["results"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["method"] == m)
            .unwrap()["success"]["rate"]
            .as_f64()
            .unwrap()
    };
    assert!(rate("demo-score") > rate("base"), "{r}");
    // Rerun: every stage is found and skipped.
    let o = demo();
    assert!(o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("demos: exist, skipped")
            && err.contains("base: trained already, skipped")
            && err.contains("curation exists, skipped")
            && !err.contains("training"),
        "{err}"
    );
}

/// A tiny pipeline: every method produces a result; a run killed mid-way resumes.
#[test]
fn pipeline_runs_every_method_and_resumes_after_a_kill() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let config = dir.path().join("run.toml");
    std::fs::write(
        &config,
        "task = \"gap-reach\"\nmixture = \"wide=12,narrow=6\"\nsteps = 3000\ncheckpoints = 2\nrollouts = 32\neval_episodes = 16\nbatch = 64\nwarmup_steps = 50\nthreads = 1\ncurate = [\"--epochs\", \"200\"]\n",
    )
    .unwrap();
    let args = |cmd: &mut Command| {
        cmd.args([
            "pipeline",
            "--config",
            config.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
    };
    // Kill the first run once the base policy is trained.
    let mut first = bin();
    args(&mut first);
    let mut child = first
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    for line in BufReader::new(stderr).lines() {
        if line.unwrap().contains("rollouts of step") {
            break;
        }
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!out.join("results.json").exists());

    let mut second = bin();
    args(&mut second);
    let o = second.output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("base: trained already, skipped"), "{err}");
    let r = read(&out.join("results.json"));
    let methods: Vec<&str> = r["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["method"].as_str().unwrap())
        .collect();
    assert_eq!(
        methods,
        [
            "base",
            "auto-il",
            "rcp",
            "loss-weight",
            "demo-score",
            "demo-score-demos",
            "demo-score-chunk",
            "demo-score-traj",
            "demo-score-no-cv"
        ]
    );
    for x in r["results"].as_array().unwrap() {
        assert_eq!(x["success"]["episodes"], 16, "{x}");
    }
    for f in [
        "results.md",
        "results.csv",
        "run.json",
        "report.html",
        "plots/success.svg",
        "plots/fig5_early.png",
        "plots/fig5_demos.svg",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("<svg")
            && html.contains("demo-score-no-cv")
            && !html.contains("(missing chart")
    );
    // `--force eval` redoes the evaluations only.
    let mut third = bin();
    args(&mut third);
    let o = third
        .args(["--force", "eval", "--methods", "base"])
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(!String::from_utf8_lossy(&o.stderr).contains("training"));
}
