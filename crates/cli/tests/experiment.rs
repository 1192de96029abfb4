//! `demo-score experiment status | render | run` on a copy of committed
//! records (the strict-bagging experiment: 6 runs, one page): status reads
//! them as done, a page re-renders byte for byte, an edited page or a
//! changed option is caught, and `run` retrains nothing that is recorded.

use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn demo_score(dir: &Path, args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_demo-score"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
}

fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let p = e.path();
        let q = to.join(e.file_name());
        if p.is_dir() {
            copy_tree(&p, &q);
        } else {
            std::fs::copy(&p, &q).unwrap();
        }
    }
}

/// A scratch tree holding the spec, its committed records and its page.
fn scratch() -> tempfile::TempDir {
    let tmp = tempfile::tempdir().unwrap();
    let root = repo();
    copy_tree(
        &root.join("evidence/scorers-strict"),
        &tmp.path().join("evidence/scorers-strict"),
    );
    std::fs::create_dir_all(tmp.path().join("experiments")).unwrap();
    std::fs::create_dir_all(tmp.path().join("docs/results")).unwrap();
    std::fs::copy(
        root.join("experiments/scorers-strict-gap-reach.toml"),
        tmp.path().join("experiments/scorers-strict-gap-reach.toml"),
    )
    .unwrap();
    std::fs::copy(
        root.join("docs/results/scorers-strict-gap-reach.md"),
        tmp.path().join("docs/results/scorers-strict-gap-reach.md"),
    )
    .unwrap();
    tmp
}

const SPEC: &str = "experiments/scorers-strict-gap-reach.toml";
const PAGE: &str = "docs/results/scorers-strict-gap-reach.md";

#[test]
fn status_reads_committed_records_as_done_and_names_their_commit() {
    let tmp = scratch();
    let out = demo_score(tmp.path(), &["experiment", "status", SPEC]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("6 units: 6 done; made by d22356a-dirty ×6"),
        "{text}"
    );
    assert!(
        text.contains("gap-reach/quick/few-unreliable/seed2")
            && text.contains("done (d22356a-dirty)"),
        "{text}"
    );

    // A changed option is not the recorded experiment: named, not done.
    let spec = tmp.path().join(SPEC);
    let text = std::fs::read_to_string(&spec).unwrap();
    std::fs::write(
        &spec,
        text.replace("bag_keep_frequency = 0.9", "bag_keep_frequency = 0.8"),
    )
    .unwrap();
    let out = demo_score(tmp.path(), &["experiment", "status", SPEC]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("6 other-config") && text.contains("curate.bag_keep_frequency: 0.9 → 0.8"),
        "{text}"
    );

    // A seed without records is missing.
    std::fs::write(
        &spec,
        std::fs::read_to_string(&spec)
            .unwrap()
            .replace("bag_keep_frequency = 0.8", "bag_keep_frequency = 0.9")
            .replace("seeds = [0, 1, 2]", "seeds = [0, 1, 2, 3]"),
    )
    .unwrap();
    let out = demo_score(tmp.path(), &["experiment", "status", "--short", SPEC]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("8 units: 6 done, 2 missing"), "{text}");
}

#[test]
fn render_check_passes_on_the_committed_page_and_fails_on_an_edited_one() {
    let tmp = scratch();
    let out = demo_score(tmp.path(), &["experiment", "render", "--check", SPEC]);
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let page = tmp.path().join(PAGE);
    let committed = std::fs::read_to_string(&page).unwrap();
    std::fs::write(&page, committed.replacen("# ", "# edited ", 1)).unwrap();
    let out = demo_score(tmp.path(), &["experiment", "render", "--check", SPEC]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains(PAGE));
    // --check wrote nothing; a render puts the page back.
    assert_ne!(std::fs::read_to_string(&page).unwrap(), committed);
    let out = demo_score(tmp.path(), &["experiment", "render", SPEC]);
    assert!(out.status.success());
    assert_eq!(std::fs::read_to_string(&page).unwrap(), committed);
}

#[test]
fn run_skips_every_recorded_run_and_retrains_nothing() {
    let tmp = scratch();
    let out = demo_score(tmp.path(), &["experiment", "run", SPEC]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert_eq!(err.matches("finished earlier").count(), 6, "{err}");
    assert!(String::from_utf8_lossy(&out.stdout).contains("6 of 6 units done"));
    // No stage was trained: no policy folder appeared.
    assert!(!tmp
        .path()
        .join("evidence/scorers-strict/gap-reach/quick/even/seed0/base")
        .exists());
}

#[test]
fn a_spec_with_a_typo_or_an_unknown_mixture_is_refused_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let spec = tmp.path().join("bad.toml");
    std::fs::write(
        &spec,
        "question = \"q\"\nout = \"evidence/x\"\n[[bench]]\ntask = \"gap-reach\"\nscale = \"quick\"\nmixtures = [\"even\"]\nseeds = [0]\nmethods = [\"base\"]\nmethodz = []\n",
    )
    .unwrap();
    let out = demo_score(tmp.path(), &["experiment", "status", "bad.toml"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("bad.toml") && err.contains("methodz"), "{err}");
    std::fs::write(
        &spec,
        "question = \"q\"\nout = \"evidence/x\"\n[[bench]]\ntask = \"gap-reach\"\nscale = \"quick\"\nmixtures = [\"evne\"]\nseeds = [0]\nmethods = [\"base\"]\n",
    )
    .unwrap();
    let out = demo_score(tmp.path(), &["experiment", "status", "bad.toml"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("bad.toml") && err.contains("evne"), "{err}");
}
