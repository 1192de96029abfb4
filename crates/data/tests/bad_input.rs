//! Every kind of bad input gets an error naming the file, episode and field,
//! classified as bad input (exit code 2), with nothing written.

mod common;

use common::*;
use demo_score_data::{self as data, DataError, ReadOptions};
use std::path::Path;

fn read_err(p: &Path) -> String {
    match data::open(p, &ReadOptions::default()) {
        Ok(_) => panic!("{} was accepted", p.display()),
        Err(e) => {
            assert!(e.is_bad_input(), "not classified as bad input: {e}");
            e.to_string()
        }
    }
}

fn assert_mentions(msg: &str, parts: &[&str]) {
    for p in parts {
        assert!(msg.contains(p), "message {msg:?} does not mention {p:?}");
    }
}

fn edit_json(path: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    edit(&mut v);
    std::fs::write(path, serde_json::to_string(&v).unwrap()).unwrap();
}

#[test]
fn missing_metadata_field() {
    let (_d, root) = scratch_copy("lerobot_v3");
    edit_json(&root.join("meta/info.json"), |v| {
        v.as_object_mut().unwrap().remove("fps");
    });
    assert_mentions(&read_err(&root), &["meta/info.json", "'fps'", "missing"]);
}

#[test]
fn inconsistent_totals() {
    let (_d, root) = scratch_copy("lerobot_v3");
    edit_json(&root.join("meta/info.json"), |v| {
        v["total_frames"] = 99.into()
    });
    assert_mentions(
        &read_err(&root),
        &["info.json", "'total_frames'", "99", "18"],
    );
    let (_d, root) = scratch_copy("lerobot_v3");
    edit_json(&root.join("meta/info.json"), |v| {
        v["total_episodes"] = 4.into()
    });
    assert_mentions(
        &read_err(&root),
        &["'total_episodes'", "4 episodes", "3 rows"],
    );
}

#[test]
fn parquet_rows_disagree_with_metadata() {
    let (_d, root) = scratch_copy("lerobot_v21");
    let p = root.join("meta/episodes.jsonl");
    let text = std::fs::read_to_string(&p)
        .unwrap()
        .replace("\"length\": 7", "\"length\": 8");
    std::fs::write(&p, text).unwrap();
    assert_mentions(
        &read_err(&root),
        &[
            "episode_000001.parquet",
            "episode 1",
            "'length'",
            "8 frames",
            "7 rows",
        ],
    );
}

#[test]
fn feature_declared_but_missing_from_parquet() {
    let (_d, root) = scratch_copy("lerobot_v3");
    edit_json(&root.join("meta/info.json"), |v| {
        v["features"]["observation.velocity"] =
            serde_json::json!({"dtype": "float32", "shape": [4], "names": null})
    });
    assert_mentions(
        &read_err(&root),
        &["file-000.parquet", "'observation.velocity'", "missing"],
    );
}

#[test]
fn wrong_width_in_info() {
    let (_d, root) = scratch_copy("lerobot_v3");
    edit_json(&root.join("meta/info.json"), |v| {
        v["features"]["action"]["shape"] = serde_json::json!([5])
    });
    assert_mentions(
        &read_err(&root),
        &["episode 0", "'action'", "3 values per frame", "declares 5"],
    );
}

#[test]
fn nan_in_a_feature() {
    assert_mentions(
        &read_err(&fixture("lerobot_v3_nan")),
        &[
            "file-000.parquet",
            "episode 2",
            "'observation.state'",
            "non-finite",
            "NaN",
        ],
    );
}

#[test]
fn ragged_shapes() {
    assert_mentions(
        &read_err(&fixture("lerobot_v3_ragged")),
        &[
            "episode 1",
            "'observation.state'",
            "ragged",
            "3 values, expected 4",
        ],
    );
}

#[test]
fn unknown_dtype() {
    let (_d, root) = scratch_copy("lerobot_v3");
    edit_json(&root.join("meta/info.json"), |v| {
        v["features"]["action"]["dtype"] = "complex128".into()
    });
    assert_mentions(
        &read_err(&root),
        &[
            "info.json",
            "features.action",
            "unknown dtype",
            "complex128",
        ],
    );
}

#[test]
fn lerobot_v1_is_refused_with_advice() {
    let (_d, root) = scratch_copy("lerobot_v3");
    edit_json(&root.join("meta/info.json"), |v| {
        v["codebase_version"] = "v1.6".into()
    });
    assert_mentions(
        &read_err(&root),
        &["'codebase_version'", "v1.6", "not supported", "convert"],
    );
}

#[test]
fn hdf5_demo_without_actions() {
    assert_mentions(
        &read_err(&fixture("robomimic_no_actions.hdf5")),
        &[
            "robomimic_no_actions.hdf5",
            "episode 1",
            "'actions'",
            "data/demo_1",
        ],
    );
}

#[test]
fn aloha_episode_without_action() {
    let (_d, root) = scratch_copy("robomimic.hdf5");
    // An ALOHA folder whose only file is not an ALOHA episode.
    let dir = root.parent().unwrap().join("aloha");
    std::fs::create_dir(&dir).unwrap();
    std::fs::copy(&root, dir.join("episode_0.hdf5")).unwrap();
    assert_mentions(
        &read_err(&dir),
        &["episode_0.hdf5", "episode 0", "'action'"],
    );
}

#[test]
fn empty_datasets() {
    assert_mentions(
        &read_err(&fixture("robomimic_empty.hdf5")),
        &["robomimic_empty.hdf5", "no episodes"],
    );
    let d = tempfile::tempdir().unwrap();
    assert_mentions(&read_err(d.path()), &["not a LeRobot dataset"]);
}

#[test]
fn label_csv_errors_name_the_line() {
    let d = tempfile::tempdir().unwrap();
    let csv = d.path().join("labels.csv");
    std::fs::write(&csv, "episode_index,success\n0,1\n7,1\n").unwrap();
    let e = data::open(
        &fixture("aloha"),
        &ReadOptions {
            labels_csv: Some(csv.clone()),
            ..Default::default()
        },
    )
    .unwrap_err();
    assert_mentions(
        &e.to_string(),
        &["labels.csv", "episode 7", "line 3", "no such episode"],
    );
    std::fs::write(&csv, "episode_index,success\n0,1.5\n").unwrap();
    let e = data::open(
        &fixture("aloha"),
        &ReadOptions {
            labels_csv: Some(csv),
            ..Default::default()
        },
    )
    .unwrap_err();
    assert_mentions(&e.to_string(), &["'success (line 2)'", "\"1.5\""]);
    let open_with = |text: &str| {
        std::fs::write(d.path().join("labels.csv"), text).unwrap();
        data::open(
            &fixture("aloha"),
            &ReadOptions {
                labels_csv: Some(d.path().join("labels.csv")),
                ..Default::default()
            },
        )
    };
    // An episode without a label is refused, naming it.
    let e = open_with("episode_index,success\n0,1\n2,0\n").unwrap_err();
    assert_mentions(
        &e.to_string(),
        &["labels.csv", "no label for 1 of", "episode_index 1"],
    );
    // Two different labels for one episode are refused; the same one twice is fine.
    let e = open_with("episode_index,success\n0,1\n1,0\n2,0\n0,0\n").unwrap_err();
    assert_mentions(
        &e.to_string(),
        &["episode 0", "line 5", "conflicts with 1 on line 2"],
    );
    assert!(open_with("episode_index,success\n0,1\n1,0\n2,0\n0,1\n").is_ok());
    let e = open_with("").unwrap_err();
    assert_mentions(&e.to_string(), &["empty labels file"]);
}

#[test]
fn failed_writes_leave_nothing_behind() {
    let ds = data::open(&fixture("lerobot_v3"), &ReadOptions::default()).unwrap();
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    let err: DataError = data::write_subset(&[(&ds, &[])], &out).unwrap_err();
    assert!(err.to_string().contains("no episodes selected"));
    assert!(!out.exists());
    assert_eq!(
        std::fs::read_dir(d.path()).unwrap().count(),
        0,
        "temporary files were left behind"
    );
}

/// The message gives the real cause: a truncated HDF5 file is called that,
/// not "not a recognised dataset"; an unreadable folder is "permission
/// denied", not "no meta/info.json".
#[test]
fn messages_give_the_real_cause() {
    let d = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(fixture("robomimic.hdf5")).unwrap();
    let cut = d.path().join("cut.hdf5");
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    assert_mentions(&read_err(&cut), &["cut.hdf5", "truncated or corrupt"]);

    use std::os::unix::fs::PermissionsExt;
    let locked = d.path().join("locked");
    std::fs::create_dir_all(locked.join("meta")).unwrap();
    std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o000)).unwrap();
    if std::fs::read_dir(&locked).is_ok() {
        // Root reads anything: nothing to test here.
        std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o755)).unwrap();
        eprintln!("running as root: the permission case is skipped");
        return;
    }
    let msg = read_err(&locked);
    std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o755)).unwrap();
    assert_mentions(&msg, &["locked", "ermission denied"]);
}

#[test]
fn non_positive_fps_is_refused() {
    for fps in [-30.0, 0.0] {
        let (_d, ds) = common::scratch_copy("lerobot_v3");
        edit_json(&ds.join("meta/info.json"), |v| {
            v["fps"] = serde_json::json!(fps)
        });
        assert_mentions(&read_err(&ds), &["info.json", "'fps'", "must be positive"]);
    }
}

/// A parquet file whose metadata makes the parquet crate assert (found by
/// the fuzzer: negative column offsets) is bad input naming the file.
#[test]
fn parquet_that_makes_the_reader_assert_is_bad_input() {
    let (_d, ds) = scratch_copy("lerobot_v3");
    let target = ds.join("data/chunk-000/file-000.parquet");
    std::fs::copy(fixture("fuzz/data_negative_offset.parquet"), &target).unwrap();
    assert_mentions(
        &read_err(&ds),
        &["file-000.parquet", "not a readable parquet file"],
    );
    assert!(
        !demo_score_data::panic_is_quiet(),
        "the quiet flag is reset after the read"
    );
}
