//! The shared LibTorch/MuJoCo rpaths, and the git commit this crate is built
//! from (`DEMO_SCORE_COMMIT`), which every run records in `run.json` so a
//! figure rendered from it can name the code that produced it.

mod rpath {
    include!("../../build/libtorch_rpath.rs");
}

fn git(args: &[&str]) -> Option<String> {
    let out = std::process::Command::new("git")
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
        .filter(|s| !s.is_empty())
}

/// Rerun when this git file changes; a missing one (a packed ref) is
/// skipped, since cargo would take it as changed on every build.
fn watch(git_path: &str) {
    if let Some(path) = git(&["rev-parse", "--git-path", git_path]) {
        let abs = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
        if abs.exists() {
            println!("cargo:rerun-if-changed={}", abs.display());
        }
    }
}

fn main() {
    rpath::main();
    // Rebuilt when HEAD moves (a commit, a checkout) or the index changes;
    // `-dirty` says the tracked files differed from HEAD when this ran.
    watch("HEAD");
    watch("index");
    if let Some(head) = git(&["symbolic-ref", "-q", "HEAD"]) {
        watch(&head);
    }
    let commit = git(&[
        "describe",
        "--always",
        "--dirty",
        "--abbrev=7",
        "--exclude=*",
    ])
    .unwrap_or_else(|| "unknown (built outside git)".into());
    println!("cargo:rustc-env=DEMO_SCORE_COMMIT={commit}");
}
