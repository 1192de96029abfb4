//! Mutation fuzzing of every reader: LeRobot `meta/info.json`, data and
//! episode parquet files, robomimic and ALOHA HDF5, and the labels CSV.
//!
//! Each target starts from a valid fixture, applies a few seeded mutations
//! (bit flips, interesting bytes, deleted, duplicated or truncated ranges,
//! and for text targets inserted JSON/CSV tokens) and reads the result. A
//! reader must never panic, and when it refuses the input its message must
//! name the file or folder. HDF5 targets run in a child process, since a
//! crash inside the C library would take the test harness with it; the child
//! prints each case before running it, so a crash names the case and seed.
//!
//! Budget: `DEMO_SCORE_FUZZ_ITERS` executions per target (default 150, so
//! the suite stays fast); `DEMO_SCORE_FUZZ_SEED` picks the stream. Each
//! target prints its executions and outcomes.

mod common;

use std::io::Write;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use common::scratch_copy;
use demo_score_data::rng::SplitMix64;
use demo_score_data::{self as data, ReadOptions};

const FUZZ_STREAM: u64 = 0xF0CC_ACC1_A55E_55ED;

fn iterations() -> usize {
    std::env::var("DEMO_SCORE_FUZZ_ITERS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(150)
}

fn seed() -> u64 {
    std::env::var("DEMO_SCORE_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0)
}

const TOKENS: [&str; 18] = [
    "\"",
    "{",
    "}",
    "[",
    "]",
    ",",
    ":",
    "-1",
    "1e309",
    "null",
    "NaN",
    "\"shape\"",
    "\"float32\"",
    "0",
    "99999999999999999999",
    "\n",
    "true",
    "\"video\"",
];

/// A few random mutations of `bytes`.
fn mutate(bytes: &[u8], rng: &mut SplitMix64, text: bool) -> Vec<u8> {
    let mut v = bytes.to_vec();
    let n = 1 + rng.below(4);
    for _ in 0..n {
        let len = v.len().max(1);
        match rng.below(if text { 7 } else { 6 }) {
            0 => {
                if !v.is_empty() {
                    let i = rng.below(v.len());
                    v[i] ^= 1 << rng.below(8);
                }
            }
            1 => {
                if !v.is_empty() {
                    let i = rng.below(v.len());
                    v[i] = [0u8, 0xFF, 0x7F, 0x80, b'9', b'-'][rng.below(6)];
                }
            }
            2 => {
                let a = rng.below(len);
                let b = (a + 1 + rng.below(64)).min(v.len());
                if a < b {
                    v.drain(a..b);
                }
            }
            3 => {
                let a = rng.below(len);
                let b = (a + 1 + rng.below(64)).min(v.len());
                if a < b {
                    let chunk = v[a..b].to_vec();
                    let at = rng.below(v.len() + 1);
                    v.splice(at..at, chunk);
                }
            }
            4 => v.truncate(rng.below(len)),
            5 => {
                // Overwrite 8 bytes with an extreme integer (lengths, offsets).
                if v.len() >= 8 {
                    let i = rng.below(v.len() - 7);
                    let x = [u64::MAX, 0, 1 << 40, i64::MAX as u64][rng.below(4)];
                    v[i..i + 8].copy_from_slice(&x.to_le_bytes());
                }
            }
            _ => {
                let at = rng.below(v.len() + 1);
                let t = TOKENS[rng.below(TOKENS.len())].as_bytes();
                v.splice(at..at, t.iter().copied());
            }
        }
    }
    v
}

#[derive(Default, Debug)]
struct Outcomes {
    executions: usize,
    accepted: usize,
    refused: usize,
}

/// Fuzz one file of a dataset: mutate `target` (inside the dataset at
/// `dataset`), read the dataset with `opts`, restore the file.
fn fuzz_file(name: &str, dataset: &Path, target: &Path, text: bool, opts: &ReadOptions, salt: u64) {
    let original = std::fs::read(target).unwrap();
    if let Err(e) = data::open(dataset, opts) {
        panic!("{name}: the unmutated input is refused: {e}");
    }
    let mut rng = SplitMix64::salted(seed() ^ salt, FUZZ_STREAM);
    let mut o = Outcomes::default();
    for case in 0..iterations() {
        let bytes = mutate(&original, &mut rng, text);
        std::fs::write(target, &bytes).unwrap();
        let r = catch_unwind(AssertUnwindSafe(|| data::open(dataset, opts)));
        o.executions += 1;
        match r {
            Err(_) => {
                let keep = std::env::temp_dir().join(format!("fuzz-crash-{name}-{case}"));
                std::fs::write(&keep, &bytes).unwrap();
                panic!(
                    "{name}: the reader panicked on case {case} (seed {}); input kept at {}",
                    seed(),
                    keep.display()
                );
            }
            Ok(Ok(_)) => o.accepted += 1,
            Ok(Err(e)) => {
                o.refused += 1;
                let msg = e.to_string();
                let named = msg.contains(&*dataset.to_string_lossy())
                    || msg.contains(&*target.to_string_lossy());
                assert!(
                    named,
                    "{name}: case {case}: the message names no file: {msg}"
                );
            }
        }
    }
    std::fs::write(target, &original).unwrap();
    eprintln!(
        "fuzz {name}: {} executions, {} accepted, {} refused with a message naming the file, 0 panics",
        o.executions, o.accepted, o.refused
    );
}

#[test]
fn fuzz_lerobot_info_json() {
    let (_d, ds) = scratch_copy("lerobot_v3");
    let info = ds.join("meta/info.json");
    fuzz_file(
        "lerobot info.json",
        &ds,
        &info,
        true,
        &ReadOptions::default(),
        1,
    );
}

#[test]
fn fuzz_lerobot_data_parquet() {
    let (_d, ds) = scratch_copy("lerobot_v3");
    let f = ds.join("data/chunk-000/file-000.parquet");
    fuzz_file(
        "lerobot data parquet",
        &ds,
        &f,
        false,
        &ReadOptions::default(),
        2,
    );
}

#[test]
fn fuzz_lerobot_episodes_parquet() {
    let (_d, ds) = scratch_copy("lerobot_v3");
    let f = ds.join("meta/episodes/chunk-000/file-000.parquet");
    fuzz_file(
        "lerobot episodes parquet",
        &ds,
        &f,
        false,
        &ReadOptions::default(),
        3,
    );
}

#[test]
fn fuzz_labels_csv() {
    let (d, ds) = scratch_copy("aloha");
    let csv = d.path().join("labels.csv");
    std::fs::write(&csv, "episode_index,success\n0,1\n1,0\n2,0.5\n").unwrap();
    let opts = ReadOptions {
        labels_csv: Some(csv.clone()),
        ..Default::default()
    };
    fuzz_file("labels csv", &ds, &csv, true, &opts, 4);
}

/// What one child process of the HDF5 fuzzer did.
struct ChildRun {
    status: std::process::ExitStatus,
    /// The last `case N` line it printed.
    last_case: Option<usize>,
    stderr: String,
    /// No output for 20 s: killed.
    hung: bool,
}

/// Run the HDF5 fuzz child on `target` for cases `from..iters`, with the
/// HDF5 watchdog at 5 s (below the 20 s this harness calls a hang).
fn run_child(target: &str, from: usize, iters: usize) -> ChildRun {
    use std::io::BufRead;
    use std::sync::mpsc;
    let exe = std::env::current_exe().unwrap();
    let mut child = std::process::Command::new(exe)
        .args([
            "--exact",
            "fuzz_hdf5_child",
            "--include-ignored",
            "--nocapture",
            "--test-threads",
            "1",
        ])
        .env("DEMO_SCORE_FUZZ_HDF5", target)
        .env("DEMO_SCORE_FUZZ_FROM", from.to_string())
        .env("DEMO_SCORE_FUZZ_ITERS", iters.to_string())
        .env("DEMO_SCORE_HDF5_TIMEOUT_S", "5")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = mpsc::channel::<String>();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(|l| l.ok())
        {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let err_reader = std::thread::spawn(move || {
        let mut text = String::new();
        std::io::Read::read_to_string(&mut std::io::BufReader::new(stderr), &mut text).ok();
        text
    });
    let mut last_case = None;
    let hung = loop {
        match rx.recv_timeout(std::time::Duration::from_secs(20)) {
            Ok(line) => {
                // libtest's "test NAME ... " shares the first case's line.
                if let Some(n) = line
                    .rsplit_once("case ")
                    .and_then(|(_, n)| n.trim().parse().ok())
                {
                    last_case = Some(n);
                }
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => break false,
            Err(mpsc::RecvTimeoutError::Timeout) => {
                let _ = child.kill();
                break true;
            }
        }
    };
    let status = child.wait().unwrap();
    ChildRun {
        status,
        last_case,
        stderr: err_reader.join().unwrap_or_default(),
        hung,
    }
}

/// Whether a child ended on the HDF5 watchdog: exit 2, naming the file.
fn watchdog_stop(run: &ChildRun) -> bool {
    run.status.code() == Some(2)
        && run.stderr.contains("HDF5 made no progress")
        && run.stderr.contains(".hdf5")
}

/// The HDF5 targets, each in a child process (see the module docs). A case
/// on which HDF5 loops (a corrupt global heap) must end in the watchdog's
/// exit 2 naming the file; the harness then goes on from the next case in a
/// new child. A case that makes no progress for 20 s is a hang: the child is
/// killed and the case named.
#[test]
fn fuzz_hdf5_readers() {
    for target in ["robomimic", "aloha"] {
        let mut from = 0;
        let mut stops = Vec::new();
        let summary = loop {
            let run = run_child(target, from, iterations());
            let at = run.last_case.map_or("none".into(), |c| format!("case {c}"));
            assert!(
                !run.hung,
                "fuzz {target}: the reader hung at {at} (seed {}): no progress for 20 s",
                seed()
            );
            if watchdog_stop(&run) {
                let case = run.last_case.expect("a case was running");
                stops.push(case);
                from = case + 1;
                continue;
            }
            assert!(
                run.status.success(),
                "fuzz {target}: the child died ({:?}) at {at} (seed {}):\n{}",
                run.status,
                seed(),
                run.stderr
            );
            break run
                .stderr
                .lines()
                .find(|l| l.starts_with("fuzz "))
                .unwrap_or("(no summary)")
                .to_string();
        };
        eprintln!(
            "{summary} (the last child's cases); {} of {} cases ended by the HDF5 watchdog with exit 2 naming the file: {stops:?}",
            stops.len(),
            iterations()
        );
    }
}

/// Fuzz case 5425 of the robomimic target (seed 0), on which HDF5 looped
/// forever in `H5HG__cache_heap_deserialize` reading a variable-length string
/// attribute: now the watchdog's exit 2 naming the file.
#[test]
fn fuzz_case_5425_is_an_error_not_a_hang() {
    if seed() != 0 {
        return;
    }
    let run = run_child("robomimic", 5425, 5426);
    assert!(!run.hung, "case 5425 hung");
    assert_eq!(
        run.last_case,
        Some(5425),
        "{:?}: {}",
        run.status,
        run.stderr
    );
    assert!(watchdog_stop(&run), "{:?}: {}", run.status, run.stderr);
}

/// Run by `fuzz_hdf5_readers` in a child process; does nothing on its own.
#[test]
#[ignore = "run by fuzz_hdf5_readers in a child process"]
fn fuzz_hdf5_child() {
    let Ok(target) = std::env::var("DEMO_SCORE_FUZZ_HDF5") else {
        return;
    };
    let (d, ds, file): (tempfile::TempDir, PathBuf, PathBuf) = match target.as_str() {
        "robomimic" => {
            let (d, p) = scratch_copy("robomimic.hdf5");
            (d, p.clone(), p)
        }
        _ => {
            let (d, p) = scratch_copy("aloha");
            let f = p.join("episode_1.hdf5");
            (d, p, f)
        }
    };
    let original = std::fs::read(&file).unwrap();
    let mut rng = SplitMix64::salted(seed() ^ 5, FUZZ_STREAM);
    let mut o = Outcomes::default();
    let from: usize = std::env::var("DEMO_SCORE_FUZZ_FROM")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    for case in 0..iterations() {
        // Every case's mutation is drawn, so that case N is the same input
        // whichever case a child starts from.
        let bytes = mutate(&original, &mut rng, false);
        if case < from {
            continue;
        }
        std::fs::write(&file, &bytes).unwrap();
        println!("case {case}");
        std::io::stdout().flush().unwrap();
        let r = catch_unwind(AssertUnwindSafe(|| {
            data::open(&ds, &ReadOptions::default())
        }));
        o.executions += 1;
        match r {
            Err(_) => panic!("{target}: the reader panicked on case {case}"),
            Ok(Ok(_)) => o.accepted += 1,
            Ok(Err(e)) => {
                o.refused += 1;
                let msg = e.to_string();
                assert!(
                    msg.contains(&*ds.to_string_lossy()) || msg.contains(&*file.to_string_lossy()),
                    "{target}: case {case}: the message names no file: {msg}"
                );
            }
        }
    }
    drop(d);
    eprintln!(
        "fuzz {target} hdf5: {} executions, {} accepted, {} refused with a message naming the file, 0 crashes",
        o.executions, o.accepted, o.refused
    );
}
