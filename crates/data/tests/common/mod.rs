#![allow(dead_code)]

use std::path::{Path, PathBuf};

pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// Copy a fixture into a fresh temporary directory, so a test may modify it.
pub fn scratch_copy(name: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let dst = dir.path().join(name);
    copy_all(&fixture(name), &dst);
    (dir, dst)
}

pub fn copy_all(src: &Path, dst: &Path) {
    if src.is_dir() {
        std::fs::create_dir_all(dst).unwrap();
        for e in std::fs::read_dir(src).unwrap() {
            let e = e.unwrap();
            copy_all(&e.path(), &dst.join(e.file_name()));
        }
    } else {
        std::fs::copy(src, dst).unwrap();
    }
}

/// Every file under `root` with its bytes, to prove inputs are untouched.
pub fn snapshot(root: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    if root.is_dir() {
        for e in std::fs::read_dir(root).unwrap() {
            out.extend(snapshot(&e.unwrap().path()));
        }
    } else {
        out.push((root.to_path_buf(), std::fs::read(root).unwrap()));
    }
    out.sort();
    out
}

/// The project venv's Python with pyarrow/h5py (installed by `make setup`).
pub fn python() -> PathBuf {
    let p = std::env::var_os("DEMO_SCORE_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python"));
    assert!(
        p.exists(),
        "{} not found: run `make setup` (the reference-reader checks need pyarrow and h5py)",
        p.display()
    );
    p
}

pub fn run_check(args: &[&str]) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tools/check_output.py");
    // h5py honours this; without it a lock inherited by another test's child process can refuse the open.
    let out = std::process::Command::new(python())
        .arg(script)
        .args(args)
        .env("HDF5_USE_FILE_LOCKING", "FALSE")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "check_output.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}
