//! Locating the Python interpreter used for reference implementations.

use std::path::PathBuf;

/// `$DEMO_SCORE_PYTHON`, else the project venv's python (set by
/// `.cargo/config.toml` for cargo-run binaries), else `python3`.
pub fn interpreter() -> PathBuf {
    if let Some(p) = std::env::var_os("DEMO_SCORE_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = PathBuf::from(".venv/bin/python");
    if venv.exists() {
        return venv;
    }
    PathBuf::from("python3")
}

/// The repository's `tools/` directory (reference scripts live there).
pub fn tools_dir() -> PathBuf {
    if let Some(p) = std::env::var_os("DEMO_SCORE_TOOLS") {
        return PathBuf::from(p);
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tools")
}
