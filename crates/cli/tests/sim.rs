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
fn output_into_a_closed_pipe_ends_quietly() {
    // `demo-score tasks | head -1`: the reader is gone before the first
    // write (closed here before the spawn, so no race).
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let o = Command::new(env!("CARGO_BIN_EXE_demo-score"))
        .arg("tasks")
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(o.status.code(), Some(141), "{stderr}");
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

/// `collect --format aloha`: episodes ACT's own loader reads (one length,
/// 400 frames on ALOHA insertion by default, `observations/qvel`, the `sim`
/// attribute), checked by replaying utils.py's reads with h5py
/// (tools/check_output.py act); `--ragged` keeps each episode's length.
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
    // A gap-reach dataset in ALOHA layout keeps its own rate (not ACT's 50
    // Hz), held to its longest episode; --ragged keeps the lengths.
    let collect_gap = |name: &str, extra: &[&str]| {
        let path = dir.path().join(name);
        let mut args = vec![
            "collect",
            "--task",
            "gap-reach",
            "--strategy",
            "wide=3,narrow=3",
            "--format",
            "aloha",
            "--out",
            path.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let o = demo_score(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        data::open(&path, &ReadOptions::default()).unwrap()
    };
    let held = collect_gap("gap", &[]);
    assert_eq!(held.fps, Some(20.0));
    let ragged = collect_gap("gap-ragged", &["--ragged"]);
    let lens: Vec<usize> = ragged.episodes.iter().map(|e| e.len).collect();
    let longest = *lens.iter().max().unwrap();
    assert!(lens.iter().any(|&l| l != longest), "{lens:?}");
    assert!(held.episodes.iter().all(|e| e.len == longest));
}

/// Whether this machine renders offscreen; without EGL a camera test is
/// skipped, unless DEMO_SCORE_REQUIRE_EGL is set (CI installs Mesa's EGL).
fn egl_missing(stderr: &str) -> bool {
    let missing = stderr.contains("offscreen rendering needs EGL");
    if missing {
        assert!(
            std::env::var_os("DEMO_SCORE_REQUIRE_EGL").is_none(),
            "DEMO_SCORE_REQUIRE_EGL is set but rendering failed: {stderr}"
        );
        eprintln!("skipped: no EGL on this machine ({stderr})");
    }
    missing
}

/// `collect --cameras`: ALOHA episodes with camera images that ACT's
/// loader reads (tools/check_output.py act with a camera) and that equal
/// MuJoCo's own Python renderer pixel for pixel (tools/render_parity.py);
/// bad camera requests are refused up front.
#[test]
fn aloha_camera_images_as_act_and_mujoco_render_them() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("aloha");
    let o = demo_score(&[
        "collect",
        "--task",
        "aloha-insertion",
        "--strategy",
        "peg-center=1",
        "--format",
        "aloha",
        "--cameras",
        "top",
        "--image-size",
        "48x64",
        "--out",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    if egl_missing(&stderr) {
        return;
    }
    assert!(o.status.success(), "{stderr}");
    assert!(String::from_utf8_lossy(&o.stdout).contains("images/s"));
    let ds = data::open(&out, &ReadOptions::default()).unwrap();
    let len = ds.episodes[0].len;
    let image = ds
        .other_features
        .iter()
        .find(|f| f.key == "observations/images/top")
        .expect("inspect lists the camera");
    assert_eq!(image.dtype, "uint8");
    assert_eq!(image.shape, [48, 64, 3]);
    let py =
        std::env::var("DEMO_SCORE_PYTHON").expect("DEMO_SCORE_PYTHON (set by .cargo/config.toml)");
    let tools = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tools");
    let run = |args: &[&str]| {
        let o = Command::new(&py)
            .args(args)
            .env("HDF5_USE_FILE_LOCKING", "FALSE")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()
    };
    let act = run(&[
        tools.join("check_output.py").to_str().unwrap(),
        "act",
        out.to_str().unwrap(),
        "1",
        "top",
    ]);
    assert_eq!(act["image_dtype"], "uint8");
    assert_eq!(act["image_shape"], serde_json::json!([1, 3, 48, 64]));
    assert!(act["image_max"].as_f64().unwrap() > act["image_min"].as_f64().unwrap());
    let episode = out.join("episode_0.hdf5");
    let last = (len - 1).to_string();
    let parity = run(&[
        tools.join("render_parity.py").to_str().unwrap(),
        episode.to_str().unwrap(),
        "top",
        "0",
        &last,
    ]);
    for frame in parity.as_array().unwrap() {
        assert_eq!(frame["max_abs_diff"], 0, "{frame}");
        assert!(
            frame["flipped_mean_abs_diff"].as_f64().unwrap() > 1.0,
            "{frame}"
        );
    }
    // `cameras` renders a dataset already on disk (here: LeRobot demos) into
    // an ALOHA folder with the same images; a dataset that is not ALOHA
    // insertion is refused naming its file, episode and field.
    let lerobot = dir.path().join("lerobot");
    assert!(demo_score(&[
        "collect",
        "--task",
        "aloha-insertion",
        "--strategy",
        "peg-center=1",
        "--out",
        lerobot.to_str().unwrap(),
    ])
    .status
    .success());
    let rendered = dir.path().join("rendered");
    let o = demo_score(&[
        "cameras",
        "--data",
        lerobot.to_str().unwrap(),
        "--cameras",
        "top",
        "--image-size",
        "48x64",
        "--out",
        rendered.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The same scripted episode (seed 0), so the very same images.
    let same = run(&[
        "-c",
        "import h5py, json, sys, numpy as np; a, b = (h5py.File(p, 'r')['observations/images/top'][()] for p in sys.argv[1:]); print(json.dumps(bool(np.array_equal(a, b))))",
        rendered.join("episode_0.hdf5").to_str().unwrap(),
        episode.to_str().unwrap(),
    ]);
    assert_eq!(
        same, true,
        "cameras renders what collect --cameras rendered"
    );
    let gap = dir.path().join("gap");
    assert!(demo_score(&[
        "collect",
        "--task",
        "gap-reach",
        "--strategy",
        "wide=1",
        "--out",
        gap.to_str().unwrap(),
    ])
    .status
    .success());
    let o = demo_score(&[
        "cameras",
        "--data",
        gap.to_str().unwrap(),
        "--cameras",
        "top",
        "--image-size",
        "48x64",
        "--out",
        dir.path().join("gap-rendered").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(gap.to_str().unwrap())
            && err.contains("episode 0")
            && err.contains("observation.state"),
        "{err}"
    );
    assert!(!dir.path().join("gap-rendered").exists());
    // Unknown cameras, tasks without cameras and sizes LeRobot's encoder
    // refuses are refused before anything is collected, naming what exists.
    for (args, needle) in [
        (["aloha-insertion", "aloha", "roof"], "it has: "),
        (["gap-reach", "aloha", "top"], "has none"),
        (["aloha-insertion", "lerobot", "top"], "at least 64x64"),
    ] {
        let o = demo_score(&[
            "collect",
            "--task",
            args[0],
            "--strategy",
            if args[0] == "gap-reach" {
                "wide=1"
            } else {
                "peg-center=1"
            },
            "--format",
            args[1],
            "--cameras",
            args[2],
            "--image-size",
            "48x64",
            "--out",
            dir.path().join("refused").to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(
            String::from_utf8_lossy(&o.stderr).contains(needle),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(!dir.path().join("refused").exists());
    }
}

/// `rollout --format aloha`: labelled ALOHA episode files (the format that
/// carries camera images); formats rollouts cannot be written in are refused.
#[test]
fn rollouts_as_aloha_folders() {
    let dir = tempfile::tempdir().unwrap();
    let at = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let ok = |o: std::process::Output| {
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    ok(demo_score(&[
        "collect",
        "--task",
        "gap-reach",
        "--strategy",
        "wide=4",
        "--out",
        &at("demos"),
    ]));
    ok(demo_score(&[
        "train",
        "--data",
        &at("demos"),
        "--steps",
        "10",
        "--checkpoints",
        "1",
        "--out",
        &at("run"),
    ]));
    let rollout = |format: &str, out: &str| {
        demo_score(&[
            "rollout",
            "--run",
            &at("run"),
            "--task",
            "gap-reach",
            "--episodes",
            "3",
            "--format",
            format,
            "--out",
            out,
        ])
    };
    ok(rollout("aloha", &at("rolled")));
    let ds = data::open(dir.path().join("rolled").as_path(), &ReadOptions::default()).unwrap();
    assert_eq!(ds.format, data::Format::Aloha);
    assert_eq!(ds.episodes.len(), 3);
    assert!(ds.episodes.iter().all(|e| e.success.is_some()));
    assert_eq!(ds.fps, Some(20.0));
    let o = rollout("robomimic", &at("refused"));
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("lerobot or aloha"));
}

/// `cameras --stored`: a camera dataset is rewritten in another format with
/// the images it stores, no renderer involved: robomimic → ALOHA exactly,
/// held to one length for ACT by repeating each episode's last frame, and a
/// camera the dataset lacks is refused naming it.
#[test]
fn cameras_stored_converts_a_camera_dataset_between_formats() {
    struct Ramp;
    impl data::FrameSource for Ramp {
        fn cameras(&self) -> Vec<String> {
            vec!["top".into()]
        }
        fn frame_shape(&self) -> (usize, usize) {
            (64, 64)
        }
        fn render(&mut self, ep: &data::Episode, out: &mut [Vec<u8>]) -> Result<(), String> {
            out[0] = (0..ep.len * 64 * 64 * 3)
                .map(|i| ((i / (64 * 64 * 3)) * 20 + ep.source_index as usize * 7) as u8)
                .collect();
            Ok(())
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("cams.hdf5");
    let mut ds = data::Dataset::new(
        data::Format::Robomimic,
        vec![
            data::FeatureSpec::new("obs/state", 2),
            data::FeatureSpec::new("actions", 2),
        ],
    );
    for (i, len) in [3usize, 5].into_iter().enumerate() {
        let mut ep = data::Episode {
            source_index: i as i64,
            len,
            ..Default::default()
        };
        ep.features.insert("obs/state".into(), vec![0.1; len * 2]);
        ep.features.insert("actions".into(), vec![0.2; len * 2]);
        ds.episodes.push(ep);
    }
    data::write_new_with_frames(&ds, data::Format::Robomimic, &src, &mut Ramp).unwrap();
    let out = dir.path().join("aloha");
    let o = demo_score(&[
        "cameras",
        "--data",
        src.to_str().unwrap(),
        "--stored",
        "--cameras",
        "top",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let back = data::open(&out, &ReadOptions::default()).unwrap();
    assert!(
        back.episodes.iter().all(|e| e.len == 5),
        "held to the longest"
    );
    let mut stored = data::stored_frames::StoredFrames::open(&out, &["top".to_string()]).unwrap();
    let frame = 64 * 64 * 3;
    for (i, ep) in back.episodes.iter().enumerate() {
        let mut px = vec![Vec::new()];
        data::FrameSource::render(&mut stored, ep, &mut px).unwrap();
        let stored_len = [3usize, 5][i];
        for t in 0..5 {
            let want = (t.min(stored_len - 1) * 20 + i * 7) as u8;
            assert_eq!(px[0][t * frame], want, "episode {i} frame {t}");
        }
    }
    let o = demo_score(&[
        "cameras",
        "--data",
        src.to_str().unwrap(),
        "--stored",
        "--cameras",
        "wrist",
        "--out",
        dir.path().join("x").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("wrist_image"));
}

/// A tiny Diffusion Policy that sees the `top` camera (24×32 frames).
fn vision_config() -> serde_json::Value {
    serde_json::json!({
        "policy": "diffusion", "obs_horizon": 2, "pred_horizon": 8, "action_horizon": 4,
        "train_timesteps": 50, "inference_steps": 3, "prediction": "sample",
        "denoiser": {"kind": "res_mlp", "width": 32, "blocks": 1, "expansion": 2, "timestep_embedding": 16},
        "optim": {"lr": 1e-3, "weight_decay": 1e-6, "beta1": 0.95, "beta2": 0.999,
                  "warmup_steps": 5, "cosine": true, "batch": 8},
        "ema_power": 0.75, "ema_max": 0.9999,
        "vision": {"camera": "top", "image_size": [24, 32], "crop_size": [22, 30],
                   "backbone": {"kind": "small_cnn", "channels": [8, 8]}, "groups": 4, "keypoints": 4}
    })
}

/// `train` and `eval` of a policy that sees the camera: it trains on the
/// frames a dataset stores or, storing none, on ALOHA insertion's scene
/// rendered from each frame's observation; evaluation renders what it sees
/// each step; a task with no scene is refused by name.
#[test]
fn a_policy_that_sees_the_camera_trains_and_evaluates_on_aloha() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).display().to_string();
    std::fs::write(p("vision.json"), vision_config().to_string()).unwrap();
    let o = demo_score(&[
        "collect",
        "--task",
        "aloha-insertion",
        "--strategy",
        "peg-center=2",
        "--out",
        &p("demos"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let train = |data: &str, out: &str| {
        demo_score(&[
            "train",
            "--data",
            data,
            "--policy-config",
            &p("vision.json"),
            "--steps",
            "6",
            "--checkpoints",
            "1",
            "--threads",
            "1",
            "--out",
            out,
        ])
    };
    let o = train(&p("demos"), &p("run"));
    let stderr = String::from_utf8_lossy(&o.stderr);
    if egl_missing(&stderr) {
        return;
    }
    assert!(o.status.success(), "{stderr}");
    assert!(
        stderr.contains("rendering ALOHA insertion's scene"),
        "{stderr}"
    );
    let saved: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("run/checkpoints/step_0000006/config.json"))
            .unwrap(),
    )
    .unwrap();
    assert_eq!(saved["config"]["vision"]["camera"], "top");
    assert!(saved["image_norm"]["std"][0].as_f64().unwrap() > 0.0);
    let o = demo_score(&[
        "eval",
        "--run",
        &p("run"),
        "--task",
        "aloha-insertion",
        "--episodes",
        "2",
        "--json",
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("images/s per worker"), "{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["result"]["episodes"], 2, "{report}");
    let o = demo_score(&[
        "eval",
        "--run",
        &p("run"),
        "--task",
        "gap-reach",
        "--episodes",
        "1",
    ]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );

    // A dataset that stores the camera trains on its own frames.
    let o = demo_score(&[
        "collect",
        "--task",
        "aloha-insertion",
        "--strategy",
        "peg-center=1",
        "--format",
        "aloha",
        "--cameras",
        "top",
        "--image-size",
        "48x64",
        "--out",
        &p("camera-demos"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = train(&p("camera-demos"), &p("run-stored"));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("stores"), "{stderr}");
}

/// The pipeline with a policy that sees the camera: on ALOHA it reads the
/// joints alone, trains on the scene rendered from the demos, rolls out and
/// evaluates rendering each step, and records every method.
#[test]
fn the_pipeline_runs_a_policy_that_sees_the_camera() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).display().to_string();
    std::fs::write(p("vision.json"), vision_config().to_string()).unwrap();
    let o = demo_score(&[
        "pipeline",
        "--task",
        "aloha-insertion",
        "--mixture",
        "peg-center=2,steep-wrist=1",
        "--policy-config",
        &p("vision.json"),
        "--steps",
        "4",
        "--checkpoints",
        "2",
        "--rollouts",
        "1",
        "--eval-episodes",
        "1",
        "--methods",
        "base,oracle",
        "--threads",
        "1",
        "--out",
        &p("run"),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    if egl_missing(&stderr) {
        return;
    }
    assert!(o.status.success(), "{stderr}");
    let results: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("run/results.json")).unwrap(),
    )
    .unwrap();
    let methods: Vec<&str> = results["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["method"].as_str().unwrap())
        .collect();
    assert_eq!(methods, ["base", "oracle"], "{results}");
    let saved: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(
            dir.path()
                .join("run/base/checkpoints/step_0000004/config.json"),
        )
        .unwrap(),
    )
    .unwrap();
    assert_eq!(saved["obs_keys"], serde_json::json!(["observation.state"]));
    assert_eq!(saved["config"]["vision"]["camera"], "top");
}
