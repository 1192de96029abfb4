//! Nothing lost: every command that writes refuses an output that equals,
//! contains or lies inside one of its inputs (after resolving symlinks), with
//! exit 2 naming both paths, no partial output and inputs byte-identical; and
//! bad option values are refused where they are parsed.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use demo_score_curate::synthetic::{generate, SyntheticConfig};
use demo_score_data::{self as data, Format};

fn demo_score(args: &[String]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_demo-score"))
        .args(args)
        .output()
        .unwrap()
}

fn s(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

fn p(path: &Path) -> String {
    path.display().to_string()
}

/// Every file under `root` (symlinks not followed) with its bytes.
fn snapshot(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let e = e.unwrap();
            let path = e.path();
            let ft = e.file_type().unwrap();
            if ft.is_dir() {
                stack.push(path.clone());
                out.insert(path, b"<dir>".to_vec());
            } else if ft.is_symlink() {
                out.insert(
                    path.clone(),
                    std::fs::read_link(&path)
                        .unwrap()
                        .display()
                        .to_string()
                        .into_bytes(),
                );
            } else {
                out.insert(path.clone(), std::fs::read(&path).unwrap());
            }
        }
    }
    out
}

struct Fixture {
    dir: tempfile::TempDir,
    demos: PathBuf,
    rollouts: Vec<PathBuf>,
}

fn fixture() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let (demos, sets) = generate(&SyntheticConfig::two_strategies(3));
    let root = dir.path().join("p");
    let demos_path = root.join("demos");
    data::write_new(&demos, Format::LeRobot, &demos_path).unwrap();
    let rollouts = sets
        .iter()
        .take(2)
        .enumerate()
        .map(|(c, set)| {
            let r = root.join(format!("r{c}"));
            data::write_new(set, Format::LeRobot, &r).unwrap();
            r
        })
        .collect();
    std::os::unix::fs::symlink(&demos_path, dir.path().join("link")).unwrap();
    Fixture {
        dir,
        demos: demos_path,
        rollouts,
    }
}

/// Run `args`; it must exit 2 with a message naming `words`, leaving the
/// fixture folder exactly as it was (no output, no temporary, no lock).
fn refused(f: &Fixture, args: &[String], words: &[&str]) {
    let before = snapshot(f.dir.path());
    let o = demo_score(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}\n{err}");
    for w in words {
        assert!(err.contains(w), "{args:?}: {w:?} not in\n{err}");
    }
    assert_eq!(before, snapshot(f.dir.path()), "{args:?} changed the tree");
}

fn curate(f: &Fixture, out: &Path, extra: &[&str]) -> Vec<String> {
    let mut v = s(&["curate", "--demos", &p(&f.demos)]);
    for r in &f.rollouts {
        v.extend(s(&["--rollouts", &p(r)]));
    }
    v.extend(s(&["--out", &p(out), "--epochs", "20"]));
    v.extend(s(extra));
    v
}

#[test]
fn curate_refuses_an_output_at_above_or_inside_any_input() {
    let f = fixture();
    let root = f.dir.path().join("p");
    let link = f.dir.path().join("link");
    let cases: Vec<(PathBuf, &str)> = vec![
        (f.demos.clone(), "--demos"),
        (f.rollouts[0].clone(), "--rollouts"),
        (f.rollouts[1].clone(), "--rollouts"),
        (root.clone(), "--demos"),
        (f.dir.path().to_path_buf(), "--demos"),
        (f.demos.join("curated"), "--demos"),
        (f.rollouts[1].join("a/b"), "--rollouts"),
        (link.clone(), "--demos"),
        (link.join("curated"), "--demos"),
        (root.join("x/../demos"), "--demos"),
    ];
    for (out, flag) in cases {
        refused(&f, &curate(&f, &out, &[]), &["--out", flag, &p(&out)]);
    }
    // A labels CSV is an input too.
    let labels = root.join("labels.csv");
    std::fs::write(&labels, "episode_index,success\n").unwrap();
    let mut args = curate(&f, &labels, &[]);
    args.extend(s(&["--labels", &p(&labels), "--labels", &p(&labels)]));
    refused(&f, &args, &["--labels"]);
}

#[test]
fn curate_refuses_a_validation_set_that_is_a_training_set() {
    let f = fixture();
    let out = f.dir.path().join("out");
    let args = curate(&f, &out, &["--val", &p(&f.rollouts[0])]);
    refused(&f, &args, &["same rollout set"]);
}

#[test]
fn curate_refuses_out_of_range_values_and_negatives_parse_after_a_space() {
    let f = fixture();
    let out = f.dir.path().join("out");
    for (extra, word) in [
        (vec!["--lr", "-1"], "--lr"),
        (vec!["--weight-decay", "-0.1"], "--weight-decay"),
        (vec!["--success-weight", "0"], "--success-weight"),
        (vec!["--success-weight", "-2"], "--success-weight"),
        (vec!["--success-reward", "nan"], "--success-reward"),
        (vec!["--threshold", "1.5"], "--threshold"),
        (vec!["--threshold", "nonsense"], "--threshold"),
        (vec!["--dropout", "1"], "--dropout"),
        (
            vec!["--keep-fraction", "0.5", "--threshold", "0.3"],
            "--threshold",
        ),
        (vec!["--hidden", "8,0"], "--hidden"),
    ] {
        refused(&f, &curate(&f, &out, &extra), &[word]);
    }
}

#[test]
fn threads_beyond_the_cores_are_capped_with_a_warning() {
    let f = fixture();
    let out = f.dir.path().join("out");
    // The bad --lr stops the run right after parsing: the warning is parse-time.
    let o = demo_score(&curate(&f, &out, &["--threads", "100000", "--lr", "-1"]));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--threads 100000 is more than"), "{err}");
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn train_rollout_losses_pipeline_and_bench_refuse_overlapping_outputs() {
    let f = fixture();
    let root = f.dir.path().join("p");
    let d = p(&f.demos);
    for out in [f.demos.clone(), root.clone(), f.demos.join("run")] {
        refused(
            &f,
            &s(&["train", "--data", &d, "--out", &p(&out), "--steps", "1"]),
            &["--out", "--data"],
        );
        refused(
            &f,
            &s(&[
                "pipeline",
                "--demos",
                &d,
                "--out",
                &p(&out),
                "--steps",
                "10",
            ]),
            &["--out", "--demos"],
        );
    }
    // A run folder is an input of rollout and losses.
    let run = f.rollouts[0].clone();
    for out in [run.clone(), run.join("rollouts"), root.clone()] {
        refused(
            &f,
            &s(&[
                "rollout",
                "--run",
                &p(&run),
                "--task",
                "gap-reach",
                "--out",
                &p(&out),
            ]),
            &["--out", "--run"],
        );
        refused(
            &f,
            &s(&["losses", "--run", &p(&run), "--data", &d, "--out", &p(&out)]),
            &["--out", "--run"],
        );
    }
    refused(
        &f,
        &s(&[
            "losses",
            "--run",
            &p(&run),
            "--data",
            &d,
            "--out",
            &p(&f.demos.join("l.csv")),
        ]),
        &["--out", "--data"],
    );
    let pc = root.join("policy.json");
    std::fs::write(&pc, "{}").unwrap();
    refused(
        &f,
        &s(&["bench", "--policy-config", &p(&pc), "--out", &p(&root)]),
        &["--out", "--policy-config"],
    );
    let toml = root.join("run.toml");
    std::fs::write(&toml, "task = \"gap-reach\"\n").unwrap();
    refused(
        &f,
        &s(&["pipeline", "--config", &p(&toml), "--out", &p(&root)]),
        &["--out", "--config"],
    );
}

#[test]
fn a_second_writer_of_the_same_output_is_refused_naming_the_first() {
    let f = fixture();
    let out = f.dir.path().join("out");
    // A lock held by a running process (this test's own): the CLI must refuse.
    let lock = f.dir.path().join(".out.lock");
    std::fs::write(&lock, format!("{}\n", std::process::id())).unwrap();
    let o = demo_score(&curate(&f, &out, &[]));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("process {}", std::process::id())),
        "{err}"
    );
    assert!(!out.exists());
    // A killed writer's lock is taken over, and its temporaries are removed.
    let dead = 4_194_304 + 99;
    std::fs::write(&lock, format!("{dead}\n")).unwrap();
    let stale = f.dir.path().join(format!(".out.tmp-{dead}-1"));
    std::fs::create_dir(&stale).unwrap();
    let o = demo_score(&curate(&f, &out, &["--dry-run"]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join("scores.json").exists());
    assert!(!stale.exists() && !lock.exists());
}

/// A tiny tmpfs, unmounted on drop; `None` where mounting is not allowed
/// (not root, or no mount permission in the sandbox).
struct TinyDisk(PathBuf);

impl TinyDisk {
    fn mount(at: &Path, size: &str) -> Option<TinyDisk> {
        std::fs::create_dir_all(at).ok()?;
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(at)
            .output()
            .map(|o| o.status.success())
            .unwrap_or(false);
        ok.then(|| TinyDisk(at.to_path_buf()))
    }
}

impl Drop for TinyDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).output();
    }
}

/// On a full disk every writer fails with exit 1, names the file it was
/// writing, and leaves nothing behind (no partial output, no temporary, no lock).
#[test]
fn a_full_disk_fails_whole_and_names_the_file() {
    let f = fixture();
    let disk_dir = f.dir.path().join("disk");
    let Some(disk) = TinyDisk::mount(&disk_dir, "96k") else {
        eprintln!("cannot mount a tmpfs here: the full-disk case is skipped");
        return;
    };
    let demos = f.dir.path().join("gap-demos");
    let o = demo_score(&s(&[
        "collect",
        "--task",
        "gap-reach",
        "--strategy",
        "wide=4",
        "--out",
        &p(&demos),
    ]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cases = [
        curate(&f, &disk.0.join("curated"), &[]),
        s(&[
            "train",
            "--data",
            &p(&demos),
            "--steps",
            "20",
            "--checkpoints",
            "1",
            "--out",
            &p(&disk.0.join("run")),
        ]),
        s(&[
            "collect",
            "--task",
            "gap-reach",
            "--strategy",
            "wide=40",
            "--out",
            &p(&disk.0.join("demos")),
        ]),
        s(&[
            "collect",
            "--task",
            "gap-reach",
            "--strategy",
            "wide=40",
            "--format",
            "robomimic",
            "--out",
            &p(&disk.0.join("demos.hdf5")),
        ]),
        s(&[
            "collect",
            "--task",
            "gap-reach",
            "--strategy",
            "wide=40",
            "--format",
            "aloha",
            "--out",
            &p(&disk.0.join("aloha")),
        ]),
    ];
    for args in cases {
        let o = demo_score(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}\n{err}");
        assert!(
            err.contains(&p(&disk.0)),
            "{args:?}: the message names no file under the full disk:\n{err}"
        );
        // The OS's ENOSPC, or the free-space check HDF5 writers make first
        // (the HDF5 library crashes when the disk fills mid-write).
        assert!(
            err.contains("No space left") || err.contains("MB are free"),
            "{args:?}: {err}"
        );
        let left: Vec<_> = std::fs::read_dir(&disk.0)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        // `train` keeps its run folder (run.json, for resuming) but no partial checkpoint.
        let allowed = |n: &std::ffi::OsStr| n == "run";
        assert!(left.iter().all(|n| allowed(n)), "{args:?} left {left:?}");
        if disk.0.join("run").exists() {
            let ckpts = disk.0.join("run/checkpoints");
            let n = std::fs::read_dir(&ckpts).map(|r| r.count()).unwrap_or(0);
            assert_eq!(n, 0, "a partial checkpoint was left in {}", ckpts.display());
            std::fs::remove_dir_all(disk.0.join("run")).unwrap();
        }
    }
}
