//! The trainers' own loaders on what demo-score writes. LeRobot 0.4.4 opens
//! every LeRobot dataset — collected demos, rollouts, curate's `demos/` and
//! `demos_plus_rollouts/` — and sees our episodes, frames, values and task
//! strings, and its linters (lerobot-lint, lerobot-doctor) find no format
//! errors (`tools/lerobot_check.py`); robomimic 0.3.0's `SequenceDataset`
//! reads our HDF5 files as BC-RNN and IQL do, its filter key selects exactly
//! the kept demos (`tools/robomimic_check.py`), and its trainer runs BC and
//! IQL on them (`tools/robomimic_train_check.py`).
//!
//! Both need PyTorch with its CUDA libraries (8 GB), so they live in their
//! own venv, `.venv-lerobot` (`make lerobot-setup`; or set
//! DEMO_SCORE_LEROBOT_PYTHON). Without it those tests are skipped, unless
//! DEMO_SCORE_REQUIRE_LEROBOT=1 makes that a failure. The LeRobot-recorded
//! fixture test needs neither.

use std::path::{Path, PathBuf};
use std::process::Command;

use demo_score_data::{self as data, Dataset, Format, ReadOptions};

mod synthetic;

fn lerobot_python() -> Option<PathBuf> {
    let p = std::env::var_os("DEMO_SCORE_LEROBOT_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv-lerobot/bin/python")
        });
    if p.exists() {
        return Some(p);
    }
    assert!(
        std::env::var_os("DEMO_SCORE_REQUIRE_LEROBOT").is_none(),
        "DEMO_SCORE_REQUIRE_LEROBOT is set but {} does not exist (make lerobot-setup)",
        p.display()
    );
    eprintln!("no LeRobot venv: skipping (make lerobot-setup)");
    None
}

fn demo_score(args: &[&str]) {
    let o = Command::new(env!("CARGO_BIN_EXE_demo-score"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "demo-score {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn path_str(p: &Path) -> String {
    p.display().to_string()
}

fn action_dims(ds: &Dataset) -> usize {
    ds.feature_spec("action").expect("an action feature").dims
}

/// One of `tools/`'s trainer scripts, run by the trainers' Python.
fn tool(python: &Path, script: &str) -> Command {
    let mut c = Command::new(python);
    c.arg(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../tools")
            .join(script),
    );
    c
}

/// `collect` 6 gap-reach demos to `collected{ext}`, and `curate` the
/// synthetic demos and rollout sets (in `format`, LeRobot ones with actions)
/// into `curated/`.
fn collect_and_curate(dir: &Path, format: Format) {
    let robomimic = format == Format::Robomimic;
    let (ext, name) = if robomimic {
        (".hdf5", "robomimic")
    } else {
        ("", "lerobot")
    };
    let collected = path_str(&dir.join(format!("collected{ext}")));
    demo_score(&[
        "collect",
        "--task",
        "gap-reach",
        "--strategy",
        "wide=3,narrow=3",
        "--format",
        name,
        "--out",
        &collected,
    ]);
    let (demos, sets) = synthetic::write_synthetic(dir, format, 3, true);
    let mut args: Vec<String> = vec!["curate".into(), "--demos".into(), path_str(&demos)];
    for p in &sets {
        args.extend(["--rollouts".into(), path_str(p)]);
    }
    args.extend(["--out".into(), path_str(&dir.join("curated"))]);
    if robomimic {
        args.extend(["--features".into(), "obs/state".into()]);
    }
    args.extend(
        [
            "--epochs", "60", "--lr", "3e-3", "--batch", "256", "--seed", "1",
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    demo_score(&refs);
}

fn trainer_check(python: &Path, script: &str, args: &[String]) -> Vec<serde_json::Value> {
    let o = tool(python, script).args(args).output().unwrap();
    assert!(
        o.status.success(),
        "{script} refused a dataset: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let seen: Vec<serde_json::Value> = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(seen.len(), args.iter().filter(|a| *a != "--lint").count());
    seen
}

#[test]
fn robomimic_reads_our_files_and_its_filter_key_selects_the_kept_demos() {
    let Some(python) = lerobot_python() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let at = |name: &str| dir.path().join(name);
    collect_and_curate(dir.path(), Format::Robomimic);
    let out = at("curated");

    let kept_copy = out.join("demos/demos.hdf5");
    let masked = format!("{}:demo_score", path_str(&out.join("masked/demos.hdf5")));
    let both = out.join("demos_plus_rollouts/demos.hdf5");
    let files = [
        path_str(&at("collected.hdf5")),
        path_str(&kept_copy),
        masked,
        path_str(&both),
    ];
    let seen = trainer_check(&python, "robomimic_check.py", &files);
    let collected = data::open(&at("collected.hdf5"), &ReadOptions::default()).unwrap();
    let kept = data::open(&kept_copy, &ReadOptions::default()).unwrap();
    let both = data::open(&both, &ReadOptions::default()).unwrap();
    assert_eq!(seen[0]["env_name"], "gap-reach", "collect names its env");
    for (s, ours) in [
        (&seen[0], &collected),
        (&seen[1], &kept),
        (&seen[2], &kept),
        (&seen[3], &both),
    ] {
        for cache in ["None", "low_dim"] {
            let r = &s[cache];
            // One padded sequence per frame, as robomimic samples them.
            assert_eq!(r["samples"], ours.num_frames(), "{s}");
            assert_eq!(
                r["demos"].as_array().unwrap().len(),
                ours.episodes.len(),
                "{s}"
            );
            let dims = ours.feature_spec("actions").unwrap().dims;
            let shape = &r["shapes"][0];
            assert_eq!(r["shapes"].as_array().unwrap().len(), 1, "{s}");
            assert_eq!(shape["actions"], serde_json::json!([10, dims]), "{s}");
            assert_eq!(
                shape["rewards"],
                serde_json::json!([10]),
                "1-D rewards: {s}"
            );
            assert_eq!(shape["dones"], serde_json::json!([10]), "{s}");
            assert_eq!(
                shape["next_obs"], shape["obs"],
                "next_obs/ as IQL reads it: {s}"
            );
        }
    }
    // The filter key selects the same demos as the kept copy holds.
    assert!(kept.episodes.len() < 60, "curation dropped some demos");
    let sum = |s: &serde_json::Value| s["None"]["first_action_sum"].as_f64().unwrap();
    assert!(
        (sum(&seen[1]) - sum(&seen[2])).abs() < 1e-6,
        "{} vs {}",
        seen[1],
        seen[2]
    );
    // robomimic's own trainer: BC and IQL (which reads next_obs, rewards and
    // dones) train on the kept demos through the filter key.
    let masked = path_str(&out.join("masked/demos.hdf5"));
    for algo in ["bc", "iql"] {
        let o = tool(&python, "robomimic_train_check.py")
            .args([masked.as_str(), algo, "demo_score"])
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "robomimic {algo}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
}

#[test]
fn lerobot_opens_every_lerobot_dataset_we_write() {
    let Some(python) = lerobot_python() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let at = |name: &str| dir.path().join(name);

    // Collected demos and curate's inputs and outputs.
    collect_and_curate(dir.path(), Format::LeRobot);
    let out = at("curated");
    // A policy's own rollouts, as `demo-score rollout` writes them.
    demo_score(&[
        "train",
        "--data",
        at("collected").to_str().unwrap(),
        "--steps",
        "20",
        "--checkpoints",
        "1",
        "--out",
        at("run").to_str().unwrap(),
    ]);
    demo_score(&[
        "rollout",
        "--run",
        at("run").to_str().unwrap(),
        "--task",
        "gap-reach",
        "--episodes",
        "3",
        "--out",
        at("rolled").to_str().unwrap(),
    ]);

    let paths = [
        at("demos"),
        at("rollouts_0"),
        out.join("demos"),
        at("collected"),
        at("rolled"),
        out.join("demos_plus_rollouts"),
    ];
    // Lint the three writers' outputs: collect's, rollout's and curate's copy.
    let mut args: Vec<String> = paths[..3].iter().map(|p| path_str(p)).collect();
    args.push("--lint".into());
    args.extend(paths[3..].iter().map(|p| path_str(p)));
    let seen = trainer_check(&python, "lerobot_check.py", &args);
    for (path, s) in paths.iter().zip(&seen) {
        let ours = data::open(path, &ReadOptions::default()).unwrap();
        let at = path.display();
        let lengths: Vec<usize> = ours.episodes.iter().map(|e| e.len).collect();
        let frames: usize = lengths.iter().sum();
        assert_eq!(s["codebase_version"], "v3.0", "{at}");
        assert_eq!(s["num_episodes"], ours.episodes.len(), "{at}");
        assert_eq!(s["total_episodes"], ours.episodes.len(), "{at}");
        assert_eq!(s["num_frames"], frames, "{at}");
        assert_eq!(s["frames_iterated"], frames, "{at}");
        assert_eq!(s["episode_lengths"], serde_json::json!(lengths), "{at}");
        assert_eq!(s["fps"].as_f64(), ours.fps, "{at}");
        // The task strings are LeRobot's keys: every frame carries its
        // task's string and get_task_index finds each.
        let tasks: Vec<&str> = s["tasks"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t.as_str().unwrap())
            .collect();
        assert!(!tasks.is_empty(), "{at}");
        for (i, t) in tasks.iter().enumerate() {
            assert_eq!(s["task_indices"][t], i, "{at}: task {t:?}");
        }
        assert_eq!(s["frame_tasks"], serde_json::json!(tasks), "{at}");
        // Values: the first frame's action and the sum of every frame's.
        let dims = action_dims(&ours);
        let action: Vec<f64> = ours.episodes[0].features["action"]
            .iter()
            .take(dims)
            .map(|&v| v as f64)
            .collect();
        let first: Vec<f64> = s["first_action"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(first.len(), action.len(), "{at}");
        for (a, b) in first.iter().zip(&action) {
            assert!(
                (a - b).abs() < 1e-6,
                "{at}: first action {first:?} vs {action:?}"
            );
        }
        let sum: f64 = ours
            .episodes
            .iter()
            .flat_map(|e| e.features["action"].iter())
            .map(|&v| v as f64)
            .sum();
        let theirs = s["action_sum"].as_f64().unwrap();
        assert!(
            (theirs - sum).abs() <= 1e-4 * sum.abs().max(1.0),
            "{at}: action sum {theirs} vs {sum}"
        );
        // Diffusion Policy's chunks: 16 actions, 2 observation frames.
        assert_eq!(
            s["chunk_shapes"]["action"],
            serde_json::json!([16, dims]),
            "{at}"
        );
        // Quantile normalisation reads q01..q99 of every numeric feature.
        assert_eq!(
            s["quantiles"]["action"],
            serde_json::json!(["q01", "q10", "q50", "q90", "q99"]),
            "{at}"
        );
        // The linters find nothing wrong with how it is written (their
        // kinematic findings are about the motion: scripted joints that
        // never move, synthetic jitter). lelint's two action-vs-state checks
        // assume one action per state dimension and crash on gap-reach's 2-d
        // actions and 4-d states.
        if s.get("lint_format_findings").is_none() {
            continue;
        }
        assert_eq!(s["lint_format_findings"], serde_json::json!([]), "{at}");
        for c in s["lint_crashed_checks"].as_array().unwrap() {
            assert!(
                [
                    "ACTION_RANGE_MISMATCH_CRASHED",
                    "ACTION_STATE_DIVERGENCE_CRASHED"
                ]
                .contains(&c.as_str().unwrap()),
                "{at}: lelint crashed in {c}"
            );
        }
        for check in [
            "Metadata & Format Compliance",
            "Temporal Consistency",
            "Feature Consistency",
            "Portability",
        ] {
            assert_eq!(s["doctor"][check], "PASS", "{at}: lerobot-doctor {check}");
        }
    }
}

/// Datasets written by LeRobot 0.4.4's own writer (`LeRobotDataset.create`,
/// `add_frame`, `save_episode`, `finalize`; `tools/make_lerobot_recorded.py`),
/// rollouts in `lerobot-eval`'s layout (`next.reward`, `next.done`,
/// `next.success` per frame): `inspect` and `curate` read them as they are.
/// Committed, so this runs without LeRobot.
#[test]
fn inspect_and_curate_read_what_lerobot_itself_recorded() {
    let fixture =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/tests/fixtures/lerobot_recorded");
    let set = |name: &str| path_str(&fixture.join(name));
    let o = Command::new(env!("CARGO_BIN_EXE_demo-score"))
        .args(["inspect", "--json", &set("rollouts_0")])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(s["episodes"], 12, "{s}");
    assert_eq!(s["labels"]["success"], 4, "{s}");
    assert_eq!(s["labels"]["failure"], 8, "{s}");

    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("curated");
    let o = Command::new(env!("CARGO_BIN_EXE_demo-score"))
        .args(["curate", "--demos", &set("demos")])
        .args([
            "--rollouts",
            &set("rollouts_0"),
            "--rollouts",
            &set("rollouts_1"),
        ])
        .args(["--rollouts", &set("rollouts_2"), "--out", &path_str(&out)])
        .args([
            "--epochs", "200", "--lr", "1e-2", "--batch", "32", "--seed", "1", "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(s["signal"]["verdict"], "informative", "{s}");
    // The even demos are the strategy the successful rollouts share.
    let scores: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("scores.json")).unwrap()).unwrap();
    let kept: Vec<u64> = scores["demos"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|d| d["keep"] == true)
        .map(|d| d["episode_index"].as_u64().unwrap())
        .collect();
    assert_eq!(kept, vec![0, 2, 4, 6, 8, 10], "{s}");
    let kept = data::open(&out.join("demos"), &ReadOptions::default()).unwrap();
    assert_eq!(kept.episodes.len(), 6);
    assert!(kept
        .episodes
        .iter()
        .all(|e| e.task.as_deref() == Some("reach the goal")));
}

/// `collect --cameras top --format lerobot`: LeRobot 0.4.4 decodes our AV1
/// videos to the frames we rendered (the same episode collected raw as an
/// ALOHA folder is the reference) within codec tolerance, reads the camera's
/// per-channel statistics, and `lerobot-train` trains ACT and Diffusion
/// Policy on them with the camera as a visual input
/// (`tools/lerobot_camera_check.py`). `--format robomimic`: robomimic 0.3.0's
/// image path (`rgb` modality, `next_obs`) reads the rendered frames exactly
/// (`tools/robomimic_image_check.py`). Needs EGL and ffmpeg as well.
#[test]
fn lerobot_and_robomimic_read_our_camera_datasets() {
    let Some(python) = lerobot_python() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let (lerobot, aloha, robomimic, work) = (
        dir.path().join("cams-lerobot"),
        dir.path().join("cams-aloha"),
        dir.path().join("cams.hdf5"),
        dir.path().join("work"),
    );
    std::fs::create_dir_all(&work).unwrap();
    // Diffusion Policy's default random crop is 84×84.
    let common = [
        "collect",
        "--task",
        "aloha-insertion",
        "--strategy",
        "peg-center=1",
        "--cameras",
        "top",
        "--image-size",
        "96x128",
        "--no-shadows",
    ];
    for (format, out, extra) in [
        ("lerobot", &lerobot, None),
        ("aloha", &aloha, Some("--ragged")),
        ("robomimic", &robomimic, None),
    ] {
        let mut args: Vec<String> = common.iter().map(|s| s.to_string()).collect();
        args.extend([
            "--format".into(),
            format.into(),
            "--out".into(),
            path_str(out),
        ]);
        args.extend(extra.map(String::from));
        let o = Command::new(env!("CARGO_BIN_EXE_demo-score"))
            .args(&args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        for (missing, required) in [
            ("offscreen rendering needs EGL", "DEMO_SCORE_REQUIRE_EGL"),
            (
                "camera videos are encoded by ffmpeg",
                "DEMO_SCORE_REQUIRE_FFMPEG",
            ),
        ] {
            if stderr.contains(missing) {
                assert!(
                    std::env::var_os(required).is_none(),
                    "{required} is set but collect failed: {stderr}"
                );
                eprintln!("skipped: {stderr}");
                return;
            }
        }
        assert!(o.status.success(), "collect {format}: {stderr}");
    }
    let o = tool(&python, "lerobot_camera_check.py")
        .args([&lerobot, &aloha])
        .arg("top")
        .arg(&work)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let d = &r["decode"];
    assert_eq!(d["frames_checked"], 3, "{r}");
    let mean = d["mean_abs_error_levels"].as_f64().unwrap();
    assert!(
        mean < 3.0,
        "LeRobot's decoded frames are {mean} levels from ours: {r}"
    );
    assert_eq!(d["stats_shape"], serde_json::json!([3, 1, 1]), "{r}");
    for policy in ["act", "diffusion"] {
        assert_eq!(
            r[policy]["visual_inputs"],
            serde_json::json!(["observation.images.top"]),
            "{policy}: {r}"
        );
        let losses = r[policy]["losses"].as_array().unwrap();
        assert_eq!(losses.len(), 2, "{policy}: {r}");
        assert!(
            losses.iter().all(|l| l.as_f64().unwrap().is_finite()),
            "{r}"
        );
    }

    let o = tool(&python, "robomimic_image_check.py")
        .args([&robomimic, &aloha])
        .arg("top")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["samples_checked"], 3, "{r}");
    assert_eq!(r["processed_shape"], serde_json::json!([3, 96, 128]), "{r}");
    assert_eq!(
        r["max_abs_error_levels"], 0.0,
        "robomimic reads the bytes we rendered: {r}"
    );
}
