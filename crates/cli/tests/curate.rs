//! `demo-score curate` end to end on LeRobot and robomimic files.

mod common;
mod synthetic;

use std::path::{Path, PathBuf};
use std::process::Command;

use demo_score_curate::synthetic::{generate, SyntheticConfig};
use demo_score_data::{self as data, FeatureSpec, Format, ReadOptions};

fn demo_score(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_demo-score"))
        .args(args)
        .output()
        .unwrap()
}

fn write_synthetic(dir: &Path, format: Format, seed: u64) -> (PathBuf, Vec<PathBuf>) {
    synthetic::write_synthetic(dir, format, seed, false)
}

fn curate_args<'a>(
    demos: &'a Path,
    rollouts: &'a [PathBuf],
    out: &'a Path,
    extra: &[&'a str],
) -> Vec<String> {
    let mut v: Vec<String> = vec![
        "curate".into(),
        "--demos".into(),
        demos.display().to_string(),
    ];
    for r in rollouts {
        v.push("--rollouts".into());
        v.push(r.display().to_string());
    }
    v.extend(["--out".into(), out.display().to_string()]);
    v.extend(
        [
            "--epochs", "120", "--lr", "3e-3", "--batch", "256", "--seed", "1",
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    v.extend(extra.iter().map(|s| s.to_string()));
    v
}

fn run(args: &[String]) -> std::process::Output {
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    demo_score(&refs)
}

#[test]
fn lerobot_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let (demos, rollouts) = write_synthetic(dir.path(), Format::LeRobot, 11);
    let out = dir.path().join("curated");
    let o = run(&curate_args(&demos, &rollouts, &out, &["--json"]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(s["candidates"].as_array().unwrap().len(), 3);
    assert_eq!(s["train_on"], "demos", "the recommended training set");
    assert!(
        s["demos_per_strategy"]["unreliable"]["keep_rate"]
            .as_f64()
            .unwrap()
            <= 0.1,
        "{s}"
    );
    assert!(
        s["demos_per_strategy"]["reliable"]["keep_rate"]
            .as_f64()
            .unwrap()
            >= 0.8,
        "{s}"
    );
    assert_eq!(s["options"]["hidden"], serde_json::json!([8, 8]));
    // The rollouts' outcome counts and the classifier's verdict are recorded.
    assert_eq!(s["readiness"]["sets"].as_array().unwrap().len(), 4, "{s}");
    assert_eq!(s["signal"]["verdict"], "informative", "{s}");
    assert!(
        s["candidates"][0]["best_held_out_skill"].as_f64().is_some(),
        "{s}"
    );
    // Coverage reversed: how far the kept successful rollouts lie from the demos.
    let d = s["kept_rollouts_distance_to_demos"].as_f64().unwrap();
    assert!(d > 0.0 && d < 10.0, "{d}");
    assert_eq!(s["seed"], 1);
    for f in [
        "scores.json",
        "scores.csv",
        "step_scores.parquet",
        "weights.parquet",
        "loss_curves.csv",
        "score_histogram.png",
        "score_histogram.svg",
        "loss_curves.png",
        "loss_curves.svg",
        "skill_curves.csv",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // Skill per candidate and epoch; at each candidate's best epoch it is the recorded skill.
    let skill = std::fs::read_to_string(out.join("skill_curves.csv")).unwrap();
    let rows: Vec<Vec<&str>> = skill.lines().map(|l| l.split(',').collect()).collect();
    assert_eq!(rows[0].len(), 1 + s["candidates"].as_array().unwrap().len());
    for (k, c) in s["candidates"].as_array().unwrap().iter().enumerate() {
        let best = c["best_epoch"].as_u64().unwrap() as usize;
        let v: f64 = rows[best][k + 1].parse().unwrap();
        assert!(
            (v - c["best_held_out_skill"].as_f64().unwrap()).abs() < 1e-9,
            "{v} vs {c}"
        );
    }
    let kept = data::open(&out.join("demos"), &ReadOptions::default()).unwrap();
    assert_eq!(
        kept.episodes.len() as u64,
        s["demos_kept"].as_u64().unwrap()
    );
    assert!(kept
        .episodes
        .iter()
        .all(|e| e.strategy.as_deref() == Some("reliable") || kept.episodes.len() > 30));
    let both = data::open(&out.join("demos_plus_rollouts"), &ReadOptions::default()).unwrap();
    assert_eq!(
        both.episodes.len() as u64,
        s["demos_kept"].as_u64().unwrap() + s["successful_rollouts_kept"].as_u64().unwrap()
    );
    // Demos lack next.success, so the combination keeps their common features.
    assert_eq!(s["demos_plus_rollouts_written_as"], "common-features");
    // The curated copy carries its per-frame scores where LeRobot users look.
    let py =
        std::env::var("DEMO_SCORE_PYTHON").expect("DEMO_SCORE_PYTHON (set by .cargo/config.toml)");
    let script = r#"
import json, sys, pyarrow.parquet as pq
t = pq.read_table(sys.argv[1] + "/demos/scores/demo_score.parquet")
meta = json.loads(t.schema.metadata[b"demo_score"])
d = t.to_pydict()
print(json.dumps({"columns": t.column_names, "rows": t.num_rows, "meta": meta,
                  "index_is_arange": d["index"] == list(range(t.num_rows)),
                  "episodes": sorted(set(d["episode_index"])), "all_kept": all(d["keep"]),
                  "sources": sorted(set(d["source_episode_index"]))}))
"#;
    let o = Command::new(py)
        .args(["-c", script, out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        sc["columns"],
        serde_json::json!([
            "index",
            "episode_index",
            "frame_index",
            "source_episode_index",
            "step_score",
            "episode_score",
            "keep"
        ])
    );
    assert_eq!(sc["rows"].as_u64().unwrap() as usize, kept.num_frames());
    assert_eq!(sc["index_is_arange"], true);
    assert_eq!(
        sc["episodes"].as_array().unwrap().len(),
        kept.episodes.len()
    );
    assert_eq!(sc["all_kept"], true);
    assert_eq!(sc["meta"]["total_episodes"], s["demos_kept"]);
    assert_eq!(
        sc["meta"]["gamma"].as_f64().unwrap() as f32,
        s["gamma"].as_f64().unwrap() as f32
    );
    assert_eq!(sc["meta"]["options"]["hidden"], serde_json::json!([8, 8]));
    let kept_sources: Vec<i64> = serde_json::from_str::<serde_json::Value>(
        &std::fs::read_to_string(out.join("scores.json")).unwrap(),
    )
    .unwrap()["demos"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|d| d["keep"] == true)
        .map(|d| d["episode_index"].as_i64().unwrap())
        .collect();
    assert_eq!(sc["sources"], serde_json::json!(kept_sources));
    let csv = std::fs::read_to_string(out.join("scores.csv")).unwrap();
    assert!(csv.starts_with(
        "episode_index,length,score,keep,strategy,outside_rollouts,rollout_distance,extrapolated\n"
    ));
    assert!(s["coverage"]["radius"].as_f64().unwrap() > 0.0);
    assert_eq!(csv.lines().count(), 61);

    // Same seed: byte-identical scores.json.
    let out2 = dir.path().join("again");
    assert!(run(&curate_args(&demos, &rollouts, &out2, &[]))
        .status
        .success());
    assert_eq!(
        std::fs::read(out.join("scores.json")).unwrap().len(),
        std::fs::read(out2.join("scores.json")).unwrap().len()
    );
    let strip = |p: &Path| {
        std::fs::read_to_string(p)
            .unwrap()
            .replace(out2.to_str().unwrap(), "")
            .replace(out.to_str().unwrap(), "")
    };
    assert_eq!(
        strip(&out.join("scores.json")),
        strip(&out2.join("scores.json"))
    );
}

#[test]
fn robomimic_end_to_end_with_mask_and_chunks() {
    let dir = tempfile::tempdir().unwrap();
    let (demos, rollouts) = write_synthetic(dir.path(), Format::Robomimic, 3);
    let out = dir.path().join("curated");
    let o = run(&curate_args(
        &demos,
        &rollouts,
        &out,
        &[
            "--features",
            "obs/state",
            "--level",
            "chunk",
            "--chunk-len",
            "8",
            "--normalize",
        ],
    ));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let scores: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("scores.json")).unwrap()).unwrap();
    assert!(scores["summary"]["windows_total"].as_u64().unwrap() == 60 * 40);
    assert!(
        scores["kept_windows"].as_array().unwrap().len() as u64
            == scores["summary"]["windows_kept"].as_u64().unwrap()
    );
    assert!(
        scores["summary"]["normalizer"]["mean"]
            .as_array()
            .unwrap()
            .len()
            == 4
    );
    assert!(out.join("demos/demos.hdf5").is_file());
    let masked = data::open(&out.join("masked/demos.hdf5"), &ReadOptions::default()).unwrap();
    assert_eq!(masked.episodes.len(), 60, "the masked copy keeps all demos");
    assert_eq!(scores["summary"]["demos_plus_rollouts_written_as"], "copy");
}

/// `--report`: one self-contained page with every section drawn, for a
/// user's own data (no simulator), in headless Chromium too.
#[test]
fn report_draws_every_section() {
    let dir = tempfile::tempdir().unwrap();
    let (demos, rollouts) = write_synthetic(dir.path(), Format::LeRobot, 11);
    let out = dir.path().join("curated");
    let o = run(&curate_args(&demos, &rollouts, &out, &["--report"]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    let train_on = format!("train on {} (", out.join("demos").display());
    assert!(text.contains(&train_on), "{text}");
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("Train on <code>demos/</code>"));
    for section in [
        "Can this keep set be trusted?",
        "What was kept",
        "Spearman correlation of demo score and length",
        "Demo scores with γ",
        "Rollouts per checkpoint",
        "Held-out loss per candidate",
        "the paper's Figure 5 view",
        "Demos ranked by score",
        "Options",
    ] {
        assert!(html.contains(section), "no section {section:?}");
    }
    assert!(html.contains("class=\"verdict informative\""), "{html}");
    assert!(!html.contains("(missing chart"), "a chart is missing");
    // Six charts inlined (histogram, rollout success, loss curves, three
    // Figure 5 views), each with something drawn in it.
    let svgs: Vec<&str> = html.split("<svg").skip(1).collect();
    assert_eq!(svgs.len(), 6, "charts inlined");
    for (i, svg) in svgs.iter().enumerate() {
        let svg = &svg[..svg.find("</svg>").unwrap()];
        assert!(
            svg.matches("<path").count()
                + svg.matches("<rect").count()
                + svg.matches("<polyline").count()
                > 5,
            "chart {i} is empty"
        );
    }
    // Ranked: one row per demo, best score first, and the keep flags agree
    // with scores.csv.
    let csv = std::fs::read_to_string(out.join("scores.csv")).unwrap();
    let rows: Vec<Vec<String>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    let ranked = html.split("Demos ranked by score").nth(1).unwrap();
    assert_eq!(ranked.matches("<tr class=").count(), rows.len());
    let best = rows
        .iter()
        .max_by(|a, b| {
            a[2].parse::<f32>()
                .unwrap()
                .total_cmp(&b[2].parse().unwrap())
        })
        .unwrap();
    let first_row = &ranked[ranked.find("<tr class=").unwrap()..];
    assert!(
        first_row.starts_with(&format!(
            "<tr class=\"{}\"><td>1</td><td>{}</td>",
            if best[3] == "true" { "kept" } else { "dropped" },
            best[0]
        )),
        "{}",
        &first_row[..120]
    );
    let kept_rows = ranked.matches("<tr class=\"kept\">").count();
    assert_eq!(kept_rows, rows.iter().filter(|r| r[3] == "true").count());
    common::renders_in_headless_chromium(&out.join("report.html"), dir.path());

    // --dry-run --report: the scores and the report, no datasets; with
    // --stability, the printout, scores.json and the report carry it.
    let dry = dir.path().join("dry");
    let o = run(&curate_args(
        &demos,
        &rollouts,
        &dry,
        &["--dry-run", "--report", "--stability", "2"],
    ));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("stability: over 2 curations"), "{text}");
    assert!(
        !text.contains("train on"),
        "a dry run writes no training set: {text}"
    );
    assert!(dry.join("report.html").is_file() && !dry.join("demos").exists());
    let page = std::fs::read_to_string(dry.join("report.html")).unwrap();
    assert!(
        page.contains("stability: over 2 curations"),
        "report lacks stability"
    );
    let scores = demo_score_curate::ScoresFile::read(&dry.join("scores.json")).unwrap();
    let st = scores
        .summary
        .stability
        .expect("scores.json records stability");
    assert_eq!((st.draws, st.keep_frequency.len()), (2, scores.demos.len()));
    // Without --report, no report.
    let plain = dir.path().join("plain");
    assert!(run(&curate_args(&demos, &rollouts, &plain, &[]))
        .status
        .success());
    assert!(!plain.join("report.html").exists() && !plain.join("report").exists());
}

#[test]
fn dry_run_writes_only_scores() {
    let dir = tempfile::tempdir().unwrap();
    let (demos, rollouts) = write_synthetic(dir.path(), Format::LeRobot, 5);
    let out = dir.path().join("dry");
    assert!(run(&curate_args(&demos, &rollouts, &out, &["--dry-run"]))
        .status
        .success());
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        vec!["scores.csv", "scores.json", "step_scores.parquet"]
    );
}

#[test]
fn bad_inputs_exit_2_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let (demos, rollouts) = write_synthetic(dir.path(), Format::LeRobot, 6);
    let out = dir.path().join("never");
    // One checkpoint without --no-cross-val.
    let o = run(&curate_args(&demos, &rollouts[..1], &out, &[]));
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("held-out checkpoint"));
    // A rollout set with only failures: relabel one set through a CSV.
    let csv = dir.path().join("all_fail.csv");
    std::fs::write(
        &csv,
        (0..40).fold(String::from("episode_index,success\n"), |s, i| {
            s + &format!("{i},0\n")
        }),
    )
    .unwrap();
    // The other sets keep their own labels: a labels CSV must label every episode.
    let own = |set: &Path, name: &str| {
        let ds = data::open(set, &ReadOptions::default()).unwrap();
        let p = dir.path().join(name);
        let text = ds
            .episodes
            .iter()
            .fold(String::from("episode_index,success\n"), |s, e| {
                s + &format!("{},{}\n", e.source_index, e.success.unwrap())
            });
        std::fs::write(&p, text).unwrap();
        p
    };
    let labels = [
        own(&rollouts[0], "own0.csv"),
        csv.clone(),
        own(&rollouts[2], "own2.csv"),
        own(&rollouts[3], "own3.csv"),
    ];
    let mut args = curate_args(&demos, &rollouts, &out, &[]);
    for c in &labels {
        args.extend(["--labels".to_string(), c.display().to_string()]);
    }
    let o = run(&args);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("rollouts_1") && err.contains("only failures"),
        "{err}"
    );
    // Missing feature key.
    let o = run(&curate_args(
        &demos,
        &rollouts,
        &out,
        &["--features", "observation.velocity"],
    ));
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("observation.velocity"));
    assert!(!out.exists());
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), target).unwrap();
        }
    }
}

/// The LeRobot v3 fixture (3 episodes, 18 frames at 10 fps, one camera)
/// with its placeholder video replaced by a real one ffmpeg draws, as demos
/// and as two rollout sets.
fn lerobot_with_video(dir: &Path, ffmpeg: &Path) -> (PathBuf, Vec<PathBuf>) {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/tests/fixtures/lerobot_v3");
    let demos = dir.join("demos");
    copy_dir(&fixture, &demos);
    let video = demos.join("videos/observation.images.top/chunk-000/file-000.mp4");
    let o = Command::new(ffmpeg)
        .args([
            "-v",
            "error",
            "-y",
            "-f",
            "lavfi",
            "-i",
            "testsrc=size=64x48:rate=10:duration=1.8",
        ])
        .args(["-pix_fmt", "yuv420p"])
        .arg(&video)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rollouts: Vec<PathBuf> = (0..2)
        .map(|k| {
            let r = dir.join(format!("rollouts{k}"));
            copy_dir(&demos, &r);
            r
        })
        .collect();
    (demos, rollouts)
}

/// A LeRobot dataset with camera video: the ranked demos carry still frames
/// decoded by ffmpeg; without ffmpeg the report says so. CI installs ffmpeg
/// and sets DEMO_SCORE_REQUIRE_FFMPEG=1; elsewhere the check is skipped
/// when no ffmpeg is found.
#[test]
fn report_shows_still_frames_of_lerobot_videos() {
    let ffmpeg = std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default())
        .map(|d| d.join("ffmpeg"))
        .find(|p| p.is_file());
    let Some(ffmpeg) = ffmpeg else {
        assert!(
            std::env::var_os("DEMO_SCORE_REQUIRE_FFMPEG").is_none(),
            "DEMO_SCORE_REQUIRE_FFMPEG is set but no ffmpeg was found"
        );
        eprintln!("no ffmpeg found: skipping the still-frame check");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let (demos, rollouts) = lerobot_with_video(dir.path(), &ffmpeg);
    let out = dir.path().join("curated");
    let o = run(&curate_args(&demos, &rollouts, &out, &["--report"]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("Still frames of <code>observation.images.top</code>"),
        "{html}"
    );
    assert!(!html.contains("could not be decoded"), "{html}");
    // Three frames for each of the three demos, and they differ (first,
    // middle, last of a moving test pattern).
    let imgs: Vec<&str> = html
        .split("<img alt=\"frame ")
        .skip(1)
        .map(|s| &s[..s.find("\">").unwrap()])
        .collect();
    assert_eq!(imgs.len(), 9);
    assert!(imgs
        .iter()
        .all(|s| s.contains("src=\"data:image/jpeg;base64,/9j/")));
    let distinct: std::collections::BTreeSet<&str> =
        imgs.iter().map(|s| &s[s.find("src").unwrap()..]).collect();
    assert!(distinct.len() >= 6, "{} distinct frames", distinct.len());
    common::renders_in_headless_chromium(&out.join("report.html"), dir.path());

    // No ffmpeg: the report says so, and still renders.
    let plain = dir.path().join("plain");
    let o = Command::new(env!("CARGO_BIN_EXE_demo-score"))
        .args(curate_args(&demos, &rollouts, &plain, &["--report"]))
        .env("PATH", "")
        .env_remove("DEMO_SCORE_FFMPEG")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let html = std::fs::read_to_string(plain.join("report.html")).unwrap();
    assert!(
        html.contains("ffmpeg was not found") && !html.contains("<img"),
        "{html}"
    );
}

/// robomimic demos and LeRobot rollouts (as `lerobot-eval` records them):
/// the features are named per source, and `demos_plus_rollouts/` is a new
/// robomimic file with the rollouts' features renamed to the demos' keys.
#[test]
fn mixed_formats_name_features_per_source() {
    let dir = tempfile::tempdir().unwrap();
    let (demos_ds, sets) = generate(&SyntheticConfig::two_strategies(3));
    let mut demos_rm = demos_ds.clone();
    for ep in &mut demos_rm.episodes {
        let s = ep.features.remove("observation.state").unwrap();
        ep.features
            .insert("actions".into(), s.iter().map(|v| v * 0.5).collect());
        ep.features.insert("obs/state".into(), s);
    }
    demos_rm.features = vec![
        FeatureSpec::new("actions", 4),
        FeatureSpec::new("obs/state", 4),
    ];
    let demos = dir.path().join("demos.hdf5");
    data::write_new(&demos_rm, Format::Robomimic, &demos).unwrap();
    let mut rollouts = Vec::new();
    for (c, mut s) in sets.into_iter().enumerate() {
        for ep in &mut s.episodes {
            let a: Vec<f32> = ep.features["observation.state"]
                .iter()
                .map(|v| v * 0.5)
                .collect();
            ep.features.insert("action".into(), a);
        }
        s.features.push(FeatureSpec::new("action", 4));
        let p = dir.path().join(format!("rollouts_{c}"));
        data::write_new(&synthetic::with_next_success(s), Format::LeRobot, &p).unwrap();
        rollouts.push(p);
    }
    // Without names: the formats' defaults differ, and the error says how to name them.
    let out = dir.path().join("curated");
    let o = run(&curate_args(&demos, &rollouts, &out, &[]));
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--rollout-features") && err.contains("lerobot"),
        "{err}"
    );
    assert!(!out.exists());
    let o = run(&curate_args(
        &demos,
        &rollouts,
        &out,
        &[
            "--features",
            "obs/state",
            "--rollout-features",
            "observation.state",
            "--json",
        ],
    ));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(
        s["demos_per_strategy"]["unreliable"]["keep_rate"]
            .as_f64()
            .unwrap()
            <= 0.1,
        "{s}"
    );
    assert_eq!(s["demos_plus_rollouts_written_as"], "common-features");
    let both = data::open(
        &out.join("demos_plus_rollouts/demos.hdf5"),
        &ReadOptions::default(),
    )
    .unwrap();
    assert_eq!(both.format, Format::Robomimic);
    assert_eq!(
        both.episodes.len() as u64,
        s["demos_kept"].as_u64().unwrap() + s["successful_rollouts_kept"].as_u64().unwrap()
    );
    let keys: Vec<&str> = both.features.iter().map(|f| f.key.as_str()).collect();
    assert!(
        keys.contains(&"obs/state") && keys.contains(&"actions"),
        "{keys:?}"
    );
    // Unequal lists are refused before anything is read.
    let o = run(&curate_args(
        &demos,
        &rollouts,
        &dir.path().join("x"),
        &[
            "--features",
            "obs/state,actions",
            "--rollout-features",
            "observation.state",
        ],
    ));
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("pair up key by key"));
}

/// `curate --check`: readiness and features before anything trains; nothing written.
#[test]
fn check_reports_readiness_without_training() {
    let dir = tempfile::tempdir().unwrap();
    let (demos, rollouts) = write_synthetic(dir.path(), Format::LeRobot, 11);
    let mut args = vec![
        "curate".to_string(),
        "--check".into(),
        "--demos".into(),
        demos.display().to_string(),
    ];
    for r in &rollouts {
        args.extend(["--rollouts".into(), r.display().to_string()]);
    }
    let before: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    let o = run(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("observation.state (4 dims)"), "{text}");
    assert_eq!(
        text.matches(" rollouts, ").count(),
        rollouts.len(),
        "{text}"
    );
    assert!(
        text.contains("ready") && text.contains("nothing was trained"),
        "{text}"
    );
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        before.len(),
        "nothing written"
    );
    let mut json = args.clone();
    json.push("--json".into());
    let o = run(&json);
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["sets"].as_array().unwrap().len(), rollouts.len());
    // A feature the data lacks is named before anything trains.
    let mut bad = args.clone();
    bad.extend(["--features".into(), "observation.nope".into()]);
    let o = run(&bad);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("observation.nope"));
    // Without --check, --out is required.
    let o = run(&args[..1]
        .iter()
        .chain(&args[2..])
        .cloned()
        .collect::<Vec<_>>());
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn scorers_side_by_side_and_auto_decides() {
    let dir = tempfile::tempdir().unwrap();
    let (demos, rollouts) = write_synthetic(dir.path(), Format::LeRobot, 11);
    let out = dir.path().join("curated");
    let o = run(&curate_args(
        &demos,
        &rollouts,
        &out,
        &["--scorer", "auto", "--bags", "3", "--report"],
    ));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    for name in [
        "demo-score",
        "bagged",
        "rollout-similarity",
        "ensemble",
        "length",
        "random",
    ] {
        assert!(
            stdout.contains(name),
            "{name} missing from the printout:\n{stdout}"
        );
    }
    assert!(stdout.contains("choice: auto:"), "{stdout}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("scores.json")).unwrap()).unwrap();
    let c = &s["summary"]["scorers"];
    assert_eq!(c["asked"], "auto", "{c}");
    assert_eq!(c["kept_all"], false, "{c}");
    // Six of nine: the synthetic demos carry no actions for mutual-info, and
    // without --policy the two policy scorers say what they need.
    assert_eq!(c["scorers"].as_array().unwrap().len(), 6, "{c}");
    assert_eq!(c["skipped"][0][0], "mutual-info", "{c}");
    assert_eq!(c["skipped"][1][0], "policy-loss", "{c}");
    assert_eq!(c["skipped"][2][0], "gradient-similarity", "{c}");
    assert!(
        c["skipped"][2][1].as_str().unwrap().contains("--policy"),
        "{c}"
    );
    assert!(
        s["scorers"]["scorers"][1]["keep_frequency"].is_array(),
        "bagged's frequencies"
    );
    let csv = std::fs::read_to_string(out.join("scores.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(
        header.contains("bagged_score") && header.contains("rollout_similarity_keep"),
        "{header}"
    );
    // The report shows them side by side, with the choice and the disputed demos.
    let page = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        page.contains("Curation signals side by side"),
        "no scorer section"
    );
    assert!(
        page.contains("rollout-similarity") && page.contains("auto: "),
        "no choice"
    );
    // An unknown scorer is a usage error naming the choices.
    let bad = run(&curate_args(
        &demos,
        &rollouts,
        &dir.path().join("x"),
        &["--scorer", "best"],
    ));
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("rollout-similarity"));
}
