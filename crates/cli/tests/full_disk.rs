//! A disk that fills in the middle of a write is an error, not a crash: every
//! writer, in every format, on a small tmpfs that the write itself fills
//! (the free-space check beforehand turned off with
//! `DEMO_SCORE_SPACE_CHECK=off`, so the write really starts). Exit 1 naming
//! the file and the full disk, nothing left on the tmpfs (no output, no
//! temporary, no lock), the inputs byte-identical. Needs root to mount the
//! tmpfs: skipped elsewhere, unless `DEMO_SCORE_REQUIRE_TMPFS=1` (CI).

use std::path::{Path, PathBuf};
use std::process::Command;

use demo_score_curate::synthetic::{generate, SyntheticConfig};
use demo_score_data::{self as data, Format};

/// A tmpfs of `size` mounted on a fresh folder, unmounted on drop.
struct Tmpfs {
    dir: tempfile::TempDir,
}

impl Tmpfs {
    fn mount(size: &str) -> Option<Tmpfs> {
        let dir = tempfile::tempdir().unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir.path())
            .output()
            .is_ok_and(|o| o.status.success());
        if ok {
            return Some(Tmpfs { dir });
        }
        assert!(
            std::env::var("DEMO_SCORE_REQUIRE_TMPFS").as_deref() != Ok("1"),
            "DEMO_SCORE_REQUIRE_TMPFS=1 but a tmpfs could not be mounted (needs root)"
        );
        eprintln!("skipped: mounting a tmpfs needs root");
        None
    }

    fn path(&self) -> &Path {
        self.dir.path()
    }

    fn is_empty(&self) -> bool {
        std::fs::read_dir(self.path()).unwrap().next().is_none()
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(self.dir.path()).output();
    }
}

/// Run the binary with the free-space precaution off; it must fail with
/// exit 1 naming the full disk and leave `fs` empty.
fn fills(fs: &Tmpfs, args: &[String]) {
    let o = Command::new(env!("CARGO_BIN_EXE_demo-score"))
        .args(args)
        .env("DEMO_SCORE_SPACE_CHECK", "off")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{args:?}: {:?}\n{err}", o.status);
    assert!(
        err.contains("No space left on device") && err.contains(&*fs.path().to_string_lossy()),
        "{args:?}: {err}"
    );
    eprintln!("{} {}", args[0], err.trim());
    assert!(
        fs.is_empty(),
        "{args:?} left {:?}",
        std::fs::read_dir(fs.path())
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect::<Vec<_>>()
    );
}

fn s(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

#[test]
fn collect_fills_the_disk_in_every_format() {
    let Some(fs) = Tmpfs::mount("256k") else {
        return;
    };
    for format in ["lerobot", "robomimic", "aloha"] {
        let out = fs.path().join(format!("demos-{format}"));
        let mut args = s(&["collect", "--task", "gap-reach", "--strategy", "wide=400"]);
        args.extend(s(&["--format", format, "--out"]));
        args.push(out.display().to_string());
        fills(&fs, &args);
    }
}

/// Demos large enough that curate's scores and plots fit on the tmpfs and
/// its filtered copies (`demos/`, `demos_plus_rollouts/`, `masked/`) do not.
fn big_inputs(root: &Path, format: Format) -> (PathBuf, Vec<PathBuf>) {
    let cfg = SyntheticConfig {
        state_dims: 64,
        episode_len: 200,
        ..SyntheticConfig::two_strategies(5)
    };
    let (mut demos, sets) = generate(&cfg);
    // Actions, which robomimic files must have (the state's copy will do).
    demos
        .features
        .push(data::FeatureSpec::new(data::keys::ACTION, 64));
    for ep in &mut demos.episodes {
        let a = ep.features[data::keys::STATE].clone();
        ep.features.insert(data::keys::ACTION.to_string(), a);
    }
    // The format's own feature names (robomimic `actions`, `obs/state`).
    demos.format = format;
    for spec in &mut demos.features {
        spec.key = data::keys::from_lerobot(&spec.key, format);
    }
    for ep in &mut demos.episodes {
        let features = std::mem::take(&mut ep.features);
        ep.features = features
            .into_iter()
            .map(|(k, v)| (data::keys::from_lerobot(&k, format), v))
            .collect();
    }
    let demos_path = root.join(match format {
        Format::Robomimic => "demos.hdf5",
        _ => "demos",
    });
    data::write_new(&demos, format, &demos_path).unwrap();
    let rollouts = sets
        .iter()
        .enumerate()
        .map(|(c, set)| {
            let r = root.join(format!("r{c}"));
            data::write_new(set, Format::LeRobot, &r).unwrap();
            r
        })
        .collect();
    (demos_path, rollouts)
}

#[test]
fn curate_fills_the_disk_in_every_format_and_leaves_the_inputs_alone() {
    let Some(fs) = Tmpfs::mount("1m") else {
        return;
    };
    for format in [Format::LeRobot, Format::Robomimic, Format::Aloha] {
        let inputs = tempfile::tempdir().unwrap();
        let (demos, rollouts) = big_inputs(inputs.path(), format);
        let before = std::fs::read_dir(inputs.path()).unwrap().count();
        let bytes = |p: &Path| -> Vec<u8> {
            if p.is_dir() {
                let mut v = Vec::new();
                for f in std::fs::read_dir(p).unwrap() {
                    let f = f.unwrap().path();
                    if f.is_file() {
                        v.extend(std::fs::read(f).unwrap());
                    }
                }
                v
            } else {
                std::fs::read(p).unwrap()
            }
        };
        let demos_before = bytes(&demos);
        let mut args = s(&["curate", "--demos"]);
        args.push(demos.display().to_string());
        for r in &rollouts {
            args.push("--rollouts".into());
            args.push(r.display().to_string());
        }
        let state = data::keys::from_lerobot(data::keys::STATE, format);
        args.extend(s(&["--features", &state]));
        args.extend(s(&["--rollout-features", data::keys::STATE]));
        args.extend(s(&[
            "--epochs",
            "5",
            "--on-no-signal",
            "threshold",
            "--out",
        ]));
        args.push(fs.path().join("curated").display().to_string());
        fills(&fs, &args);
        assert_eq!(bytes(&demos), demos_before, "{format:?}: the demos changed");
        assert_eq!(std::fs::read_dir(inputs.path()).unwrap().count(), before);
    }
}
