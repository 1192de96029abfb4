//! Round trips through every reader and writer, checked bit for bit, and
//! outputs checked with the formats' reference readers (pyarrow, h5py).

mod common;

use common::*;
use demo_score_data::{self as data, Dataset, Episode, FeatureSpec, Format, ReadOptions};

fn open(p: &std::path::Path) -> Dataset {
    data::open(p, &ReadOptions::default()).unwrap_or_else(|e| panic!("{e}"))
}

fn assert_same_features(a: &Episode, b: &Episode) {
    assert_eq!(a.len, b.len);
    for (k, v) in &a.features {
        let w = b.feature(k).unwrap_or_else(|| panic!("feature {k} lost"));
        let same = v.iter().zip(w).all(|(x, y)| x.to_bits() == y.to_bits());
        assert!(same && v.len() == w.len(), "feature {k} changed");
    }
}

fn assert_fixed_size_list(t: &serde_json::Value, n: usize) {
    let t = t.as_str().unwrap();
    assert!(
        t.starts_with("fixed_size_list<") && t.ends_with(&format!(": float>[{n}]")),
        "pyarrow sees {t}"
    );
}

fn memory_dataset() -> Dataset {
    let mut ds = Dataset::new(
        Format::LeRobot,
        vec![
            FeatureSpec::new("observation.state", 3),
            FeatureSpec::new("action", 2),
        ],
    );
    // Not ALOHA's 50 Hz default, so that a lost rate shows.
    ds.fps = Some(20.0);
    for e in 0..4 {
        let len = 3 + e;
        let mut ep = Episode {
            source_index: e as i64,
            len,
            task: Some(format!("task {}", e % 2)),
            ..Default::default()
        };
        ep.features.insert(
            "observation.state".into(),
            (0..len * 3)
                .map(|i| (i as f32 * 0.37 + e as f32).sin() * 1e-3)
                .collect(),
        );
        ep.features.insert(
            "action".into(),
            (0..len * 2).map(|i| -(i as f32) / 7.0).collect(),
        );
        ep.strategy = Some(
            if e % 2 == 0 {
                "peg-center"
            } else {
                "peg-offset-2cm"
            }
            .into(),
        );
        ep.success = Some([1.0, 0.0, 0.25, 1.0][e]);
        ep.checkpoint = Some("ckpt-1000".into());
        ds.episodes.push(ep);
    }
    ds
}

#[test]
fn new_datasets_round_trip_in_every_format() {
    let ds = memory_dataset();
    let dir = tempfile::tempdir().unwrap();
    for (format, out) in [
        (Format::LeRobot, dir.path().join("lr")),
        (Format::Robomimic, dir.path().join("rm.hdf5")),
        (Format::Aloha, dir.path().join("aloha")),
    ] {
        // Each format has its required keys: robomimic `actions`, ALOHA `observations/qpos` + `action`.
        let renames: &[(&str, &str)] = match format {
            Format::LeRobot => &[],
            Format::Robomimic => &[("observation.state", "obs/state"), ("action", "actions")],
            Format::Aloha => &[("observation.state", "observations/qpos")],
        };
        let mut input = ds.clone();
        for (from, to) in renames {
            for ep in &mut input.episodes {
                let v = ep.features.remove(*from).unwrap();
                ep.features.insert(to.to_string(), v);
            }
            input
                .features
                .iter_mut()
                .find(|f| f.key == *from)
                .unwrap()
                .key = to.to_string();
        }
        data::write_new(&input, format, &out).unwrap();
        let back = open(&out);
        assert_eq!(back.format, format);
        assert_eq!(back.episodes.len(), 4);
        for (a, b) in input.episodes.iter().zip(&back.episodes) {
            assert_same_features(a, b);
            assert_eq!(a.strategy, b.strategy, "{format}");
            assert_eq!(a.success, b.success, "{format}");
            assert_eq!(a.checkpoint, b.checkpoint, "{format}");
        }
        if format == Format::LeRobot {
            assert_eq!(back.episodes[1].task.as_deref(), Some("task 1"));
        }
        // LeRobot and ALOHA record the frame rate (ACT's own files carry
        // none; ours carry `fps`); robomimic has no such field.
        if format != Format::Robomimic {
            assert_eq!(back.fps, Some(20.0), "{format}");
        }
        if format == Format::Robomimic {
            robomimic_layout(&out, &input);
        }
    }
}

/// What robomimic's loaders expect beside the features: 1-D `dones` ending
/// in 1, and `next_obs/*` = the observation one step later (the last
/// repeated).
fn robomimic_layout(path: &std::path::Path, input: &Dataset) {
    let f = hdf5::File::open(path).unwrap();
    for (i, ep) in input.episodes.iter().enumerate() {
        let g = f.group(&format!("data/demo_{i}")).unwrap();
        let dones = g.dataset("dones").unwrap();
        assert_eq!(dones.shape(), vec![ep.len]);
        let d: Vec<i64> = dones.read_raw().unwrap();
        assert_eq!(d.iter().sum::<i64>(), 1);
        assert_eq!(d[ep.len - 1], 1);
        let next: Vec<f32> = g.dataset("next_obs/state").unwrap().read_raw().unwrap();
        let obs = ep.feature("obs/state").unwrap();
        assert_eq!(&next[..(ep.len - 1) * 3], &obs[3..]);
        assert_eq!(&next[(ep.len - 1) * 3..], &obs[(ep.len - 1) * 3..]);
    }
}

#[test]
fn lerobot_v3_subset_renumbers_and_carries_videos() {
    let src = fixture("lerobot_v3");
    let before = snapshot(&src);
    let ds = open(&src);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("kept");
    data::write_subset(&[(&ds, &[0, 2])], &out).unwrap();
    assert_eq!(before, snapshot(&src), "the input was modified");

    let back = open(&out);
    assert_eq!(back.episodes.len(), 2);
    assert_eq!(back.version.as_deref(), Some("v3.0"));
    assert_same_features(&ds.episodes[0], &back.episodes[0]);
    assert_same_features(&ds.episodes[2], &back.episodes[1]);
    assert_eq!(back.episodes[1].task, ds.episodes[2].task);
    assert_eq!(back.episodes[0].success, Some(1.0));
    assert!(back
        .other_features
        .iter()
        .any(|f| f.key == "observation.images.top"));
    assert!(out
        .join("videos/observation.images.top/chunk-000/file-000.mp4")
        .is_file());

    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta/info.json")).unwrap())
            .unwrap();
    assert_eq!(info["total_episodes"], 2);
    assert_eq!(info["total_frames"], 5 + 6);
    assert_eq!(info["splits"]["train"], "0:2");
    assert_eq!(info["robot_type"], "aloha");
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta/stats.json")).unwrap())
            .unwrap();
    assert_eq!(stats["observation.state"]["count"][0], 11);
    assert!(
        stats["observation.images.top"].is_object(),
        "visual stats carried"
    );
    // Aggregated mean equals the mean over kept frames.
    let frames: Vec<f32> = [&back.episodes[0], &back.episodes[1]]
        .iter()
        .flat_map(|e| {
            e.feature("observation.state")
                .unwrap()
                .chunks(4)
                .map(|r| r[0])
        })
        .collect();
    let mean = frames.iter().map(|&v| v as f64).sum::<f64>() / frames.len() as f64;
    assert!((stats["observation.state"]["mean"][0].as_f64().unwrap() - mean).abs() < 1e-6);
    // LeRobot 0.4.4's quantiles: exact per episode (linear interpolation),
    // aggregated as LeRobot does, by count-weighted mean.
    let median = |e: &Episode| {
        let mut v: Vec<f64> = e
            .feature("observation.state")
            .unwrap()
            .chunks(4)
            .map(|r| r[0] as f64)
            .collect();
        v.sort_by(f64::total_cmp);
        let pos = 0.5 * (v.len() - 1) as f64;
        let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
        v[lo] + (v[hi] - v[lo]) * (pos - lo as f64)
    };
    let (e0, e1) = (&back.episodes[0], &back.episodes[1]);
    let want = (median(e0) * e0.len as f64 + median(e1) * e1.len as f64) / 11.0;
    let q = &stats["observation.state"];
    assert!((q["q50"][0].as_f64().unwrap() - want).abs() < 1e-6, "{q}");
    let qs: Vec<f64> = ["min", "q01", "q10", "q50", "q90", "q99", "max"]
        .iter()
        .map(|k| q[*k][0].as_f64().unwrap())
        .collect();
    assert!(qs.windows(2).all(|w| w[0] <= w[1]), "{qs:?}");

    let check = run_check(&["lerobot", out.to_str().unwrap()]);
    assert_eq!(check["rows"], 11);
    assert_eq!(check["index_is_arange"], true);
    assert_eq!(check["episode_indices"], serde_json::json!([0, 1]));
    assert_eq!(check["episode_meta_indices"], serde_json::json!([0, 1]));
    assert_eq!(check["from_index"], serde_json::json!([0, 5]));
    assert_eq!(check["to_index"], serde_json::json!([5, 11]));
    assert_eq!(
        check["num_tasks"], 1,
        "only the kept episodes' task remains"
    );
    // LeRobot looks tasks up by the pandas index of tasks.parquet.
    let task = open(&out).episodes[0].task.clone().unwrap();
    assert_eq!(check["task_lookup"], serde_json::json!({ task: 0 }));
    assert_eq!(check["task_index_max"], 0);
    assert_fixed_size_list(&check["types"]["observation.state"], 4);
    assert_eq!(check["types"]["index"], "int64");
    assert_eq!(check["row_groups"], 2, "one row group per episode");
}

#[test]
fn lerobot_without_embedded_schema_is_read_and_written_with_fixed_size_lists() {
    let ds = open(&fixture("lerobot_v3_noschema"));
    assert_eq!(ds.feature_spec("observation.state").unwrap().dims, 4);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("all");
    data::write_subset(&[(&ds, &[0, 1, 2])], &out).unwrap();
    let back = open(&out);
    for (a, b) in ds.episodes.iter().zip(&back.episodes) {
        assert_same_features(a, b);
    }
    let check = run_check(&["lerobot", out.to_str().unwrap()]);
    assert_fixed_size_list(&check["types"]["observation.state"], 4);
    assert_eq!(check["rows"], 18);
}

#[test]
fn lerobot_v21_is_read_and_written_as_v30() {
    let ds = open(&fixture("lerobot_v21"));
    assert_eq!(ds.version.as_deref(), Some("v2.1"));
    assert_eq!(
        ds.episodes.iter().map(|e| e.len).collect::<Vec<_>>(),
        vec![5, 7, 6]
    );
    let v3 = open(&fixture("lerobot_v3"));
    assert_eq!(ds.features, v3.features);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("v3");
    data::write_subset(&[(&ds, &[1])], &out).unwrap();
    let back = open(&out);
    assert_eq!(back.version.as_deref(), Some("v3.0"));
    assert_eq!(back.episodes[0].source_index, 0);
    assert_same_features(&ds.episodes[1], &back.episodes[0]);
    let check = run_check(&["lerobot", out.to_str().unwrap()]);
    assert_eq!(check["rows"], 7);
    assert_eq!(check["index_is_arange"], true);
}

#[test]
fn lerobot_demos_and_rollouts_combine_into_one_dataset() {
    let a = open(&fixture("lerobot_v3_noschema"));
    let mut b = open(&fixture("lerobot_v21"));
    b.episodes[0].strategy = Some("rollout".into());
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("both");
    data::write_subset(&[(&a, &[2]), (&b, &[0, 1])], &out).unwrap();
    let back = open(&out);
    assert_eq!(back.episodes.len(), 3);
    assert_same_features(&a.episodes[2], &back.episodes[0]);
    assert_same_features(&b.episodes[1], &back.episodes[2]);
    assert_eq!(back.episodes[1].strategy.as_deref(), Some("rollout"));
    let check = run_check(&["lerobot", out.to_str().unwrap()]);
    assert_eq!(check["index_is_arange"], true);
    assert_eq!(check["num_tasks"], 2);
    let lookup = check["task_lookup"].as_object().unwrap();
    for ep in &back.episodes {
        assert!(
            lookup.contains_key(ep.task.as_deref().unwrap()),
            "{lookup:?}"
        );
    }
}

#[test]
fn labels_from_rewards_and_csv() {
    let ds = data::open(
        &fixture("lerobot_v3"),
        &ReadOptions {
            success_reward: Some(2.5),
            labels_csv: None,
        },
    )
    .unwrap();
    // rewards ramp to episode+1, so final rewards are 1, 2, 3: only episode 2 reaches 2.5
    assert_eq!(
        ds.episodes.iter().map(|e| e.success).collect::<Vec<_>>(),
        vec![Some(0.0), Some(0.0), Some(1.0)]
    );
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("labels.csv");
    // Any column order, quoted fields, extra columns ignored.
    std::fs::write(
        &csv,
        "note,success,episode_index\n\"a, b\",0.5,0\nx,true,1\n,false,2\n",
    )
    .unwrap();
    let ds = data::open(
        &fixture("aloha"),
        &ReadOptions {
            success_reward: None,
            labels_csv: Some(csv),
        },
    )
    .unwrap();
    assert_eq!(
        ds.episodes.iter().map(|e| e.success).collect::<Vec<_>>(),
        vec![Some(0.5), Some(1.0), Some(0.0)]
    );
}

#[test]
fn robomimic_subset_and_filter_key() {
    let src = fixture("robomimic.hdf5");
    let before = snapshot(&src);
    let ds = open(&src);
    assert_eq!(
        ds.attrs.get("env_args").map(|s| s.contains("Square")),
        Some(true)
    );
    assert_eq!(ds.episodes[2].success, Some(1.0));
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("kept.hdf5");
    data::write_subset(&[(&ds, &[0, 2])], &out).unwrap();
    let back = open(&out);
    assert_eq!(
        back.episodes
            .iter()
            .map(|e| e.source_index)
            .collect::<Vec<_>>(),
        vec![0, 1]
    );
    assert_same_features(&ds.episodes[2], &back.episodes[1]);
    assert_eq!(back.attrs.get("env_args"), ds.attrs.get("env_args"));
    assert!(
        back.other_features
            .iter()
            .any(|f| f.key == "obs/agentview_image"),
        "images carried"
    );
    // mask/train listed demo_0, demo_1; only demo_0 is kept.
    let train = run_check(&["mask", out.to_str().unwrap(), "train"]);
    assert_eq!(train["names"], serde_json::json!(["demo_0"]));
    let valid = run_check(&["mask", out.to_str().unwrap(), "valid"]);
    assert_eq!(
        valid["names"],
        serde_json::json!(["demo_1"]),
        "demo_2 was renamed demo_1"
    );

    let masked = dir.path().join("masked.hdf5");
    data::write_robomimic_mask(&ds, &[0, 2], "demo_score", &masked).unwrap();
    let key = run_check(&["mask", masked.to_str().unwrap(), "demo_score"]);
    assert_eq!(
        key["dtype"], "|S6",
        "NUL-padded fixed-length strings, as numpy dtype='S' writes"
    );
    assert_eq!(key["names"], serde_json::json!(["demo_0", "demo_2"]));
    assert_eq!(
        open(&masked).episodes.len(),
        3,
        "the masked copy keeps every demo"
    );
    assert_eq!(before, snapshot(&src), "the input was modified");
}

#[test]
fn aloha_subset_is_renumbered_with_an_id_map() {
    let src = fixture("aloha");
    let before = snapshot(&src);
    let ds = open(&src);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("kept");
    data::write_subset(&[(&ds, &[1, 2])], &out).unwrap();
    let back = open(&out);
    assert_eq!(back.episodes.len(), 2);
    assert_same_features(&ds.episodes[1], &back.episodes[0]);
    assert_same_features(&ds.episodes[2], &back.episodes[1]);
    let ids: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("episode_ids.json")).unwrap())
            .unwrap();
    assert_eq!(ids[0]["source_episode"], 1);
    assert_eq!(ids[1]["source_episode"], 2);
    assert_eq!(before, snapshot(&src));
}
