//! The README's main command and the pipeline end to end: every method gives a
//! result, a killed run resumes, the strategies are separated.

mod common;

use common::renders_in_headless_chromium;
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
    // Its early checkpoints have few successes; it measures the keep set's
    // stability and says what that shows instead of advising more rollouts.
    let log = String::from_utf8_lossy(&o.stderr);
    let summary = &read(&out.join("curate/demo-score/scores.json"))["summary"];
    let agreement = summary["stability"]["agreement"].as_f64().unwrap();
    if agreement >= 0.9 {
        assert!(log.contains("these rollouts sufficed"), "{log}");
        assert!(!log.contains("advice:"), "{log}");
    } else {
        assert!(
            log.contains("the keep set moves between rollout subsamples"),
            "{log}"
        );
    }
    let per = &summary["demos_per_strategy"];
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
        err.contains("demos: done, skipped")
            && err.contains("base: done, skipped")
            && err.contains("curate/demo-score: done, skipped")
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
        "task = \"gap-reach\"\nmixture = \"wide=12,narrow=6\"\nsteps = 3000\ncheckpoints = 2\nrollouts = 32\neval_episodes = 16\nbatch = 64\nwarmup_steps = 50\nthreads = 1\n[curate]\nepochs = 200\nselect = \"auc\"\n",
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
    // Kill the first run while the base policy trains, past its first
    // checkpoint (step 1500 of 3000).
    let mut first = bin();
    args(&mut first);
    let mut child = first
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    for line in BufReader::new(stderr).lines() {
        if line.unwrap().contains("base step 2000/3000") {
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
    assert!(err.contains("resuming at step 1500"), "{err}");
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
            "demo-score-no-cv",
            "random",
            "length"
        ]
    );
    // The controls train on as many demos as Demo-SCORE kept.
    let kept = |m: &str| -> u64 {
        r["results"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["method"] == m)
            .unwrap()["demos_kept_per_strategy"]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v[0].as_u64().unwrap())
            .sum()
    };
    assert_eq!(kept("random"), kept("demo-score-demos"));
    assert_eq!(kept("length"), kept("demo-score-demos"));
    let record = read(&out.join("run.json"));
    // The binary's commit, so a figure rendered from this run can name it.
    let commit = record["versions"]["commit"].as_str().unwrap_or_default();
    assert!(commit.len() >= 7, "{}", record["versions"]);
    let rho = &record["score_length_correlation"]["demo-score"];
    assert!(
        rho.as_f64().is_some_and(|r| (-1.0..=1.0).contains(&r)),
        "{rho}"
    );
    for x in r["results"].as_array().unwrap() {
        assert_eq!(x["success"]["episodes"], 16, "{x}");
        assert!(x["train_seconds"].as_f64().is_some_and(|s| s > 0.0), "{x}");
    }
    // The config's [curate] table reaches every Demo-SCORE variant's curation.
    let scores = read(&out.join("curate/demo-score/scores.json"));
    assert_eq!(scores["summary"]["options"]["select"], "auc");
    assert!(scores["summary"]["chosen"]["held_out_auc"]
        .as_f64()
        .is_some());
    // The resumed invocation times what it ran, retraining and evaluation included.
    let t = &read(&out.join("run.json"))["timings_seconds_this_invocation"];
    let cpu = &read(&out.join("run.json"))["cpu_seconds_this_invocation"];
    for k in ["train/auto-il", "eval/base", "eval/demo-score-no-cv"] {
        assert!(t[k].as_f64().is_some_and(|s| s > 0.0), "{k}: {t}");
        // CPU seconds beside wall seconds: a training keeps a core busy.
        assert!(cpu[k].as_f64().is_some_and(|s| s > 0.0), "{k}: {cpu}");
    }
    let (wall, busy) = (
        t["train/auto-il"].as_f64().unwrap(),
        cpu["train/auto-il"].as_f64().unwrap(),
    );
    // (A bound loose enough for a machine shared with another training: it
    // measured 0.30 beside one, above 0.9 alone.)
    assert!(
        busy > 0.15 * wall,
        "train/auto-il: {busy} CPU s in {wall} s"
    );
    // Base's training time counts the killed invocation's first half too.
    let base_seconds = read(&out.join("base/pipeline_train.json"))["seconds"]
        .as_f64()
        .unwrap();
    let resumed_part = t["base"].as_f64().unwrap();
    assert!(
        base_seconds > 1.3 * resumed_part,
        "base trained {base_seconds} s in all, {resumed_part} s after the resume"
    );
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
    renders_in_headless_chromium(&out.join("report.html"), dir.path());
    let methods_in = |path: &std::path::Path| -> Vec<String> {
        read(path)["results"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x["method"].as_str().unwrap().to_string())
            .collect()
    };
    // The rollout studies, on the same base run: each trains on the kept demos
    // plus a different share of the rollouts (the 10-rollout ablation curates anew).
    let mut study = bin();
    args(&mut study);
    let o = study
        .args([
            "--methods",
            "demo-score-10,demo-score-last-rollouts,demo-score-light-rollouts,demo-score-strict-rollouts",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r2 = read(&out.join("results.json"));
    let used = |m: &str| -> u64 {
        r2["results"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["method"] == m)
            .unwrap_or_else(|| panic!("{m} missing"))["rollouts_used"]
            .as_u64()
            .unwrap()
    };
    let all = used("demo-score");
    assert_eq!(used("demo-score-light-rollouts"), all);
    assert!(used("demo-score-last-rollouts") <= all && used("demo-score-strict-rollouts") <= all);
    assert!(out.join("curate/demo-score-10/scores.json").exists());
    // Rerunning one method keeps the earlier methods' rows.
    let mut again = bin();
    args(&mut again);
    let o = again.args(["--methods", "rcp"]).output().unwrap();
    assert!(o.status.success());
    let mut with_studies: Vec<&str> = methods.clone();
    with_studies.extend([
        "demo-score-10",
        "demo-score-last-rollouts",
        "demo-score-light-rollouts",
        "demo-score-strict-rollouts",
    ]);
    assert_eq!(methods_in(&out.join("results.json")), with_studies);
    // `--force eval` redoes the evaluations only, and drops the rows it did
    // not redo (they may be stale).
    let mut third = bin();
    args(&mut third);
    let o = third
        .args(["--force", "eval", "--methods", "base"])
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(!String::from_utf8_lossy(&o.stderr).contains("training"));
    assert_eq!(methods_in(&out.join("results.json")), ["base"]);
}

/// `--plan` prints the stage graph and runs nothing.
#[test]
fn plan_prints_the_stage_graph_without_running() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = bin()
        .args(["pipeline", "--plan", "--out", out.to_str().unwrap()])
        .args([
            "--methods",
            "base,demo-score,demo-score-demos",
            "--steps",
            "100",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let g: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let ids: Vec<&str> = g["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["id"].as_str().unwrap())
        .collect();
    assert_eq!(
        ids,
        [
            "demos",
            "base",
            "rollouts/step_0000025",
            "rollouts/step_0000050",
            "rollouts/step_0000075",
            "rollouts/step_0000100",
            "curate/demo-score",
            "eval/base",
            "train/demo-score",
            "eval/demo-score",
            "train/demo-score-demos",
            "eval/demo-score-demos",
            "report"
        ]
    );
    let curate = &g["nodes"][6];
    assert_eq!(curate["stage"], "curate");
    assert_eq!(curate["job"]["kind"], "curate");
    assert_eq!(curate["after"].as_array().unwrap().len(), 5);
    assert_eq!(g["nodes"][1]["resources"]["gpu"], true);
    assert!(!out.exists(), "--plan wrote nothing");
}

/// `--node ID` runs one node of the graph, as a cluster executor's task:
/// only after its upstream nodes, and only a node the graph has.
#[test]
fn node_runs_one_stage_after_its_upstream_nodes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let node = |id: &str| {
        bin()
            .args([
                "pipeline",
                "--task",
                "gap-reach",
                "--mixture",
                "wide=4,narrow=4",
            ])
            .args(["--steps", "20", "--checkpoints", "2", "--rollouts", "4"])
            .args(["--eval-episodes", "4", "--methods", "base,demo-score-demos"])
            .args(["--out", out.to_str().unwrap(), "--node", id])
            .output()
            .unwrap()
    };
    let o = node("base");
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--node base: it runs after demos, which is not done yet"),
        "{err}"
    );
    let o = node("train/nope");
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("no such node") && err.contains("eval/demo-score-demos"),
        "{err}"
    );
    let o = node("demos");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join("demos/meta/info.json").is_file());
    // Only that node ran; run again, it is skipped.
    assert!(!out.join("base").exists() && !out.join("results.json").exists());
    let o = node("demos");
    assert!(String::from_utf8_lossy(&o.stderr).contains("demos: done, skipped"));
    assert!(
        !out.join(".demos.stage.lock").exists(),
        "the stage lock is released"
    );
}

/// A curation that keeps no demos does not stop the run: the method is
/// recorded untrained, its evaluation all failures, and the other methods
/// finish (a benchmark over seeds must not lose every other result to it).
#[test]
fn a_curation_that_keeps_nothing_is_recorded_not_fatal() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let config = dir.path().join("run.toml");
    std::fs::write(
        &config,
        "task = \"gap-reach\"\nmixture = \"wide=12,narrow=6\"\nsteps = 3000\ncheckpoints = 2\nrollouts = 32\neval_episodes = 6\nbatch = 64\nwarmup_steps = 50\nthreads = 1\nmethods = [\"base\", \"demo-score-demos\", \"demo-score\", \"random\", \"length\"]\n[curate]\nepochs = 5\nthreshold = 1.0\n",
    )
    .unwrap();
    let o = bin()
        .args([
            "pipeline",
            "--config",
            config.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("nothing to train"), "{err}");
    let r = read(&out.join("results.json"));
    let rows = r["results"].as_array().unwrap();
    // The controls sized by the curation (random, length) draw no demos either.
    assert_eq!(rows.len(), 5);
    for row in &rows[1..] {
        assert_eq!(row["train_episodes"], 0, "{row}");
        assert_eq!(row["success"]["successes"], 0, "{row}");
        assert_eq!(row["success"]["episodes"], 6, "{row}");
    }
    // A rerun finds every stage done.
    let again = bin()
        .args([
            "pipeline",
            "--config",
            config.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(again.status.success());
    assert!(!String::from_utf8_lossy(&again.stderr).contains("nothing to train"));
}

/// A run completes from its committed records alone (`run.json`,
/// `results.json`, the curation's `scores.json`: what the evidence runs keep
/// in git), as on a new machine: the methods it lacks are trained, the
/// recorded ones are kept, not retrained; the curation the new method needs
/// is redone, not mistaken for one that kept nothing; and the base policy,
/// retrained from the same seed, reproduces the recorded rollouts.
#[test]
fn a_run_completes_from_its_records_alone() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("run.toml");
    std::fs::write(
        &config,
        "task = \"gap-reach\"\nmixture = \"wide=12,narrow=6\"\nsteps = 3000\ncheckpoints = 2\nrollouts = 32\neval_episodes = 6\nbatch = 64\nwarmup_steps = 50\nthreads = 1\nmethods = [\"base\", \"demo-score-demos\"]\n[curate]\nepochs = 200\nselect = \"auc\"\n",
    )
    .unwrap();
    let pipeline = |out: &std::path::Path, extra: &[&str]| {
        let o = bin()
            .args(["pipeline", "--config", config.to_str().unwrap()])
            .args(["--out", out.to_str().unwrap()])
            .args(extra)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(o.status.success(), "{err}");
        err
    };
    let first = dir.path().join("first");
    pipeline(&first, &[]);
    // The records alone, in a new folder.
    let second = dir.path().join("second");
    for f in ["run.json", "results.json", "curate/demo-score/scores.json"] {
        let to = second.join(f);
        std::fs::create_dir_all(to.parent().unwrap()).unwrap();
        std::fs::copy(first.join(f), to).unwrap();
    }
    let err = pipeline(&second, &["--methods", "demo-score-last-rollouts,oracle"]);
    assert!(
        !err.contains("kept no demos") && !err.contains("curate/demo-score: done, skipped"),
        "{err}"
    );
    assert!(!err.contains("demo-score-demos: training"), "{err}");
    assert!(!err.contains("did not reproduce"), "{err}");
    let rows = |out: &std::path::Path| -> Vec<serde_json::Value> {
        read(&out.join("results.json"))["results"]
            .as_array()
            .unwrap()
            .clone()
    };
    let (before, after) = (rows(&first), rows(&second));
    let methods: Vec<&str> = after
        .iter()
        .map(|r| r["method"].as_str().unwrap())
        .collect();
    assert_eq!(
        methods,
        [
            "base",
            "demo-score-demos",
            "oracle",
            "demo-score-last-rollouts"
        ]
    );
    assert_eq!(
        &after[..2],
        &before[..],
        "the recorded rows are kept as they were"
    );
    assert!(
        after[3]["train_episodes"].as_u64().unwrap() > 0,
        "{}",
        after[3]
    );
    let record = read(&second.join("run.json"));
    let earlier = read(&first.join("run.json"))["versions"]["commit"].clone();
    assert_eq!(record["versions"]["earlier_commits"][0], earlier);
    // The machine is recorded, so a base that does not reproduce elsewhere
    // can be traced to the CPU.
    assert!(
        record["machine"]["logical_cpus"].as_u64().unwrap_or(0) >= 1
            && record["machine"]["isa"].is_array(),
        "{}",
        record["machine"]
    );
    assert_eq!(
        record["rollouts_per_checkpoint"],
        read(&first.join("run.json"))["rollouts_per_checkpoint"]
    );
    // The redone curation scores the demos as the recorded one did.
    let scores =
        |out: &std::path::Path| read(&out.join("curate/demo-score/scores.json"))["demos"].clone();
    assert_eq!(scores(&second), scores(&first));
}

/// The pipeline curates through `curate::job` as the CLI does: `[curate]
/// stability` gives the run's scores.json its stability section, and a
/// method per scorer trains on that scorer's keep set.
#[test]
fn the_pipeline_curates_as_curate_does_stability_and_scorers_included() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("run.toml");
    std::fs::write(
        &config,
        "task = \"gap-reach\"\nmixture = \"wide=12,narrow=6\"\nsteps = 3000\ncheckpoints = 2\nrollouts = 32\neval_episodes = 6\nbatch = 64\nwarmup_steps = 50\nthreads = 1\nmethods = [\"base\", \"demo-score-demos\", \"rollout-similarity-demos\", \"gradient-similarity-demos\", \"policy-loss-chunk\"]\n[curate]\nepochs = 200\nstability = 2\n",
    )
    .unwrap();
    let out = dir.path().join("run");
    let o = bin()
        .args(["pipeline", "--config", config.to_str().unwrap()])
        .args(["--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = read(&out.join("curate/demo-score/scores.json"));
    assert_eq!(s["summary"]["stability"]["draws"], 2, "{}", s["summary"]);
    let r = read(&out.join("curate/scorer-rollout-similarity/scores.json"));
    assert_eq!(r["summary"]["scorers"]["chosen"], "rollout-similarity");
    let kept = |v: &serde_json::Value| v["summary"]["demos_kept"].as_u64().unwrap();
    if s["summary"]["signal"]["verdict"] == "informative" {
        assert_eq!(kept(&r), kept(&s), "size-matched to demo-score's keep set");
    } else {
        // demo-score's count is noise without signal: every demo is kept.
        assert_eq!(kept(&r), s["summary"]["demos_total"].as_u64().unwrap());
    }
    // The policy scorers read the run's own base policy.
    let g = read(&out.join("curate/scorer-gradient-similarity/scores.json"));
    assert_eq!(g["summary"]["scorers"]["chosen"], "gradient-similarity");
    assert!(
        g["summary"]["scorers"]["skipped"].is_null(),
        "{}",
        g["summary"]["scorers"]
    );
    // At chunk level the policy's per-frame loss picks the windows.
    let c = read(&out.join("curate/scorer-policy-loss-chunk/scores.json"));
    assert_eq!(c["summary"]["scorers"]["chosen"], "policy-loss");
    assert!(
        c["kept_windows"].as_array().is_some_and(|w| !w.is_empty()),
        "{}",
        c["summary"]
    );
    let results = read(&out.join("results.json"));
    for method in [
        "rollout-similarity-demos",
        "gradient-similarity-demos",
        "policy-loss-chunk",
    ] {
        assert!(
            results["results"]
                .as_array()
                .unwrap()
                .iter()
                .any(|x| x["method"] == method),
            "{method}"
        );
    }
}

/// `bench` fine-tunes by default (the ALOHA evidence's decision), with every
/// demo fine-tuned the same way as the reference; `--retrain scratch` is the
/// paper's loop without it.
#[test]
fn bench_fine_tunes_beside_all_demos_by_default() {
    let dir = tempfile::tempdir().unwrap();
    let nodes = |extra: &[&str]| -> Vec<String> {
        let out = dir.path().join("bench");
        let mut args = vec![
            "bench",
            "--task",
            "gap-reach",
            "--mixture",
            "even",
            "--scale",
            "smoke",
            "--out",
            out.to_str().unwrap(),
            "--plan",
        ];
        args.extend(extra);
        let o = bin().args(&args).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let plan: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        plan["runs"][0]["graph"]["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|n| n["id"].as_str().unwrap().to_string())
            .collect()
    };
    assert!(nodes(&[]).contains(&"train/all-demos".to_string()));
    assert!(!nodes(&["--retrain", "scratch"]).contains(&"train/all-demos".to_string()));
}
