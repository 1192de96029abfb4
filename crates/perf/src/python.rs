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

/// Python with the full PyTorch (CPU and CUDA) for reference implementations:
/// `$DEMO_SCORE_TORCH_PYTHON`, else `.venv-ref/bin/python` (`make bench-setup`).
pub fn torch_interpreter() -> PathBuf {
    if let Some(p) = std::env::var_os("DEMO_SCORE_TORCH_PYTHON") {
        return PathBuf::from(p);
    }
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.venv-ref/bin/python");
    if root.exists() {
        return root;
    }
    PathBuf::from("python3")
}
