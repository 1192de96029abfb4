//! Outputs appear whole or not at all, and never at an input's expense.
//!
//! - Everything is written under a temporary sibling path (`.NAME.tmp-PID-N`)
//!   and renamed into place only once complete; a previous output is moved
//!   aside (`.NAME.old-PID-N`) and removed after the swap, or moved back when
//!   the swap fails.
//! - Temporaries left by a killed process (its PID no longer runs) are removed
//!   by the next write of the same output ([`clean_stale`] for a whole folder).
//! - [`OutputLock`] refuses a second writer of the same output while the first
//!   runs, naming its PID.
//! - [`refuse_overlap`] refuses an output path that equals, contains or lies
//!   inside one of the command's inputs, after resolving symlinks: replacing
//!   the output must never delete what it was computed from.

use std::path::{Component, Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::{DataError, Location, Result};

/// Distinguishes the temporaries one process makes in the same nanosecond.
static COUNTER: AtomicU64 = AtomicU64::new(0);

fn file_name(out: &Path) -> String {
    out.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".into())
}

fn parent_dir(out: &Path) -> PathBuf {
    match out.parent().filter(|p| !p.as_os_str().is_empty()) {
        Some(p) => p.to_path_buf(),
        None => PathBuf::from("."),
    }
}

fn sibling(out: &Path, tag: &str) -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let file = format!(
        ".{}.{tag}-{}-{nanos}{n}",
        file_name(out),
        std::process::id()
    );
    parent_dir(out).join(file)
}

/// Whether a process with this PID runs on this machine. Where that cannot be
/// told (no `/proc`), every PID counts as running, so nothing is removed.
fn pid_alive(pid: u32) -> bool {
    if pid == std::process::id() {
        return true;
    }
    let proc_root = Path::new("/proc");
    if !proc_root.join("self").exists() {
        return true;
    }
    proc_root.join(pid.to_string()).exists()
}

/// The PID in a temporary's name `.NAME.{tmp,old}-PID-N`, for `name` (or any
/// name when `name` is `None`).
fn temporary_pid(entry: &str, name: Option<&str>) -> Option<u32> {
    let rest = entry.strip_prefix('.')?;
    let (stem, tail) = ["tmp-", "old-"].iter().find_map(|tag| {
        let at = rest.rfind(&format!(".{tag}"))?;
        Some((&rest[..at], &rest[at + 1 + tag.len()..]))
    })?;
    if name.is_some_and(|n| n != stem) {
        return None;
    }
    let (pid, n) = tail.split_once('-')?;
    if n.is_empty() || !n.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    pid.parse().ok()
}

fn remove_path(p: &Path) -> std::io::Result<()> {
    if p.is_dir() && !p.is_symlink() {
        std::fs::remove_dir_all(p)
    } else {
        std::fs::remove_file(p)
    }
}

fn clean_stale_named(dir: &Path, name: Option<&str>) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut removed = Vec::new();
    for e in entries.flatten() {
        let entry = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = temporary_pid(&entry, name) else {
            continue;
        };
        if pid_alive(pid) {
            continue;
        }
        let p = e.path();
        if remove_path(&p).is_ok() {
            removed.push(p);
        }
    }
    removed
}

/// Remove the temporaries (`.NAME.tmp-PID-N`, `.NAME.old-PID-N`) that killed
/// processes left in `dir`; returns what was removed. Temporaries of running
/// processes, this one included, are left alone.
pub fn clean_stale(dir: &Path) -> Vec<PathBuf> {
    clean_stale_named(dir, None)
}

fn ensure_parent(out: &Path) -> Result<()> {
    if let Some(p) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(p)
            .map_err(|e| DataError::io(format!("creating {}", p.display()), e))?;
    }
    Ok(())
}

/// Rename `tmp` to `out`, replacing any previous `out`. On failure `tmp` is
/// removed and a moved-aside previous output is put back.
fn replace(tmp: &Path, out: &Path) -> Result<()> {
    let result = if out.symlink_metadata().is_ok() {
        let old = sibling(out, "old");
        match std::fs::rename(out, &old) {
            Err(e) => Err(DataError::io(
                format!("moving aside the previous {}", out.display()),
                e,
            )),
            Ok(()) => match std::fs::rename(tmp, out) {
                Ok(()) => {
                    let _ = remove_path(&old);
                    Ok(())
                }
                Err(e) => {
                    let _ = std::fs::rename(&old, out);
                    Err(DataError::io(
                        format!("moving the new {} into place", out.display()),
                        e,
                    ))
                }
            },
        }
    } else {
        std::fs::rename(tmp, out)
            .map_err(|e| DataError::io(format!("moving {} into place", out.display()), e))
    };
    if result.is_err() {
        let _ = remove_path(tmp);
    }
    result
}

/// Build a directory at `out` by letting `build` fill a temporary directory,
/// then renaming it into place (replacing any previous `out`). Nothing of the
/// temporary is left on any failure.
pub fn write_dir<T>(out: &Path, build: impl FnOnce(&Path) -> Result<T>) -> Result<T> {
    ensure_parent(out)?;
    let _lock = OutputLock::acquire(out)?;
    clean_stale_named(&parent_dir(out), Some(&file_name(out)));
    let tmp = sibling(out, "tmp");
    std::fs::create_dir_all(&tmp)
        .map_err(|e| DataError::io(format!("creating {}", tmp.display()), e))?;
    match build(&tmp) {
        Ok(v) => {
            replace(&tmp, out)?;
            Ok(v)
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            Err(e)
        }
    }
}

/// Build a single file at `out` via a temporary sibling path.
pub fn write_file<T>(out: &Path, build: impl FnOnce(&Path) -> Result<T>) -> Result<T> {
    ensure_parent(out)?;
    let _lock = OutputLock::acquire(out)?;
    clean_stale_named(&parent_dir(out), Some(&file_name(out)));
    let tmp = sibling(out, "tmp");
    match build(&tmp) {
        Ok(v) => {
            replace(&tmp, out)?;
            Ok(v)
        }
        Err(e) => {
            let _ = remove_path(&tmp);
            Err(e)
        }
    }
}

/// Exclusive ownership of an output path while it is written: the file
/// `.NAME.lock` beside it holds the writer's PID. A lock whose PID no longer
/// runs (a killed writer) is taken over. Released on drop.
#[derive(Debug)]
pub struct OutputLock {
    path: PathBuf,
}

impl OutputLock {
    /// The PID of a running process that holds the lock of `out`, if any
    /// (what `experiment status` calls "running").
    pub fn holder(out: &Path) -> Option<u32> {
        let path = parent_dir(out).join(format!(".{}.lock", file_name(out)));
        let pid = std::fs::read_to_string(path)
            .ok()?
            .trim()
            .parse::<u32>()
            .ok()?;
        pid_alive(pid).then_some(pid)
    }

    /// Take the lock of `out`, or fail (bad input) naming the PID that holds it.
    pub fn acquire(out: &Path) -> Result<OutputLock> {
        ensure_parent(out)?;
        let path = parent_dir(out).join(format!(".{}.lock", file_name(out)));
        let me = std::process::id();
        for _ in 0..3 {
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)
            {
                Ok(mut f) => {
                    use std::io::Write;
                    writeln!(f, "{me}")
                        .map_err(|e| DataError::io(format!("writing {}", path.display()), e))?;
                    return Ok(OutputLock { path });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let holder = std::fs::read_to_string(&path)
                        .ok()
                        .and_then(|s| s.trim().parse::<u32>().ok());
                    match holder {
                        Some(pid) if pid_alive(pid) => {
                            let who = if pid == me {
                                "this process".to_string()
                            } else {
                                format!("process {pid}")
                            };
                            return Err(DataError::bad(
                                Location::file(out),
                                format!(
                                    "{who} is writing this output (lock {}); wait for it to finish \
                                     or choose another output",
                                    path.display()
                                ),
                            ));
                        }
                        // A killed writer's lock, or one caught half-written: take it over.
                        _ => {
                            let _ = std::fs::remove_file(&path);
                        }
                    }
                }
                Err(e) => {
                    return Err(DataError::io(format!("creating {}", path.display()), e));
                }
            }
        }
        Err(DataError::runtime(
            format!("locking {}", out.display()),
            "another writer keeps taking the lock",
        ))
    }
}

impl OutputLock {
    /// [`acquire`](OutputLock::acquire), waiting up to `patience` for a live
    /// holder to finish (a cluster retry that starts while the killed
    /// attempt's process is still exiting).
    pub fn acquire_within(out: &Path, patience: std::time::Duration) -> Result<OutputLock> {
        let until = std::time::Instant::now() + patience;
        loop {
            match OutputLock::acquire(out) {
                Err(DataError::BadInput { .. }) if std::time::Instant::now() < until => {
                    std::thread::sleep(std::time::Duration::from_millis(250));
                }
                other => return other,
            }
        }
    }
}

impl Drop for OutputLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Free bytes for an unprivileged writer on the filesystem that holds `path`
/// (or its nearest existing ancestor); `None` where that cannot be told.
pub fn free_bytes(path: &Path) -> Option<u64> {
    let mut p = resolve(path).ok()?;
    while !p.exists() {
        if !p.pop() {
            return None;
        }
    }
    let c = std::ffi::CString::new(p.as_os_str().as_encoded_bytes()).ok()?;
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a NUL-terminated path and `st` a valid out-parameter.
    let rc = unsafe { libc::statvfs(c.as_ptr(), &mut st) };
    (rc == 0).then(|| st.f_bavail as u64 * st.f_frsize as u64)
}

/// Refuse (a runtime error naming `out`) to start writing about `needed`
/// bytes where less is free. The HDF5 library crashes instead of failing
/// when the disk fills in the middle of a write, so HDF5 writers check first.
pub fn ensure_space(out: &Path, needed: u64) -> Result<()> {
    // The tests of a disk that fills mid-write turn the precaution off.
    if std::env::var_os("DEMO_SCORE_SPACE_CHECK").is_some_and(|v| v == "off") {
        return Ok(());
    }
    match free_bytes(out) {
        Some(free) if free < needed => Err(DataError::io(
            format!(
                "writing {}: it needs about {:.1} MB and {:.1} MB are free",
                out.display(),
                needed as f64 / 1e6,
                free as f64 / 1e6
            ),
            std::io::Error::from(std::io::ErrorKind::StorageFull),
        )),
        _ => Ok(()),
    }
}

/// `p` absolute, with symlinks resolved as far as the path exists and `.`/`..`
/// folded lexically in the part that does not exist yet.
pub fn resolve(p: &Path) -> std::io::Result<PathBuf> {
    let abs = if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir()?.join(p)
    };
    let mut existing = abs.as_path();
    let mut rest: Vec<Component> = Vec::new();
    loop {
        if let Ok(c) = existing.canonicalize() {
            let mut out = c;
            for comp in rest.into_iter().rev() {
                match comp {
                    Component::CurDir => {}
                    Component::ParentDir => {
                        out.pop();
                    }
                    other => out.push(other.as_os_str()),
                }
            }
            return Ok(out);
        }
        match (existing.parent(), existing.components().next_back()) {
            (Some(parent), Some(last)) => {
                rest.push(last);
                existing = parent;
            }
            _ => return Ok(abs),
        }
    }
}

/// Refuse (bad input, naming both paths) an output that equals, contains or
/// lies inside any input. `out_flag` and each input's flag name the options
/// the user gave, e.g. `("--out", path)` and `("--demos", path)`.
pub fn refuse_overlap(out_flag: &str, out: &Path, inputs: &[(&str, &Path)]) -> Result<()> {
    let out_r =
        resolve(out).map_err(|e| DataError::io(format!("resolving {}", out.display()), e))?;
    for (flag, input) in inputs {
        let in_r = resolve(input)
            .map_err(|e| DataError::io(format!("resolving {}", input.display()), e))?;
        let relation = if out_r == in_r {
            "is the input"
        } else if in_r.starts_with(&out_r) {
            "contains the input"
        } else if out_r.starts_with(&in_r) {
            "lies inside the input"
        } else {
            continue;
        };
        return Err(DataError::bad(
            Location::file(out),
            format!(
                "{out_flag} {} {relation} {flag} {}; writing it would replace or change that \
                 input: choose an output outside every input",
                out.display(),
                input.display()
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn failed_build_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("result");
        let r: Result<()> = write_dir(&out, |tmp| {
            std::fs::write(tmp.join("half.txt"), "x").unwrap();
            Err(DataError::runtime("test", "boom"))
        });
        assert!(r.is_err());
        assert!(!out.exists());
        assert!(names(dir.path()).is_empty());
    }

    #[test]
    fn success_replaces_previous_output() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("result");
        write_dir(&out, |tmp| {
            std::fs::write(tmp.join("a"), "1").unwrap();
            Ok(())
        })
        .unwrap();
        write_dir(&out, |tmp| {
            std::fs::write(tmp.join("b"), "2").unwrap();
            Ok(())
        })
        .unwrap();
        assert!(!out.join("a").exists());
        assert_eq!(std::fs::read_to_string(out.join("b")).unwrap(), "2");
        assert_eq!(names(dir.path()), ["result"]);
    }

    #[test]
    fn failed_rename_removes_the_temporary_and_keeps_the_previous_output() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("result");
        std::fs::create_dir(&out).unwrap();
        std::fs::write(out.join("previous"), "1").unwrap();
        // `result/.` names the folder but cannot be renamed (EINVAL/EBUSY),
        // as `--out .` cannot.
        let r = write_dir(&out.join("."), |tmp| {
            std::fs::write(tmp.join("new"), "2").unwrap();
            Ok(())
        });
        assert!(r.is_err());
        assert_eq!(names(dir.path()), ["result"]);
        assert_eq!(names(&out), ["previous"]);
    }

    #[test]
    fn stale_temporaries_of_dead_processes_are_removed() {
        let dir = tempfile::tempdir().unwrap();
        // PIDs above the kernel's pid_max never run.
        let dead = 4_194_304 + 17;
        std::fs::create_dir(dir.path().join(format!(".result.tmp-{dead}-123"))).unwrap();
        std::fs::create_dir(dir.path().join(format!(".result.old-{dead}-9"))).unwrap();
        std::fs::write(dir.path().join(format!(".other.tmp-{dead}-5")), "x").unwrap();
        let mine = format!(".result.tmp-{}-7", std::process::id());
        std::fs::create_dir(dir.path().join(&mine)).unwrap();
        std::fs::write(dir.path().join(".result.lock"), format!("{dead}\n")).unwrap();
        write_dir(&dir.path().join("result"), |_| Ok(())).unwrap();
        assert_eq!(
            names(dir.path()),
            [
                format!(".other.tmp-{dead}-5"),
                mine.clone(),
                "result".into()
            ]
        );
        let removed = clean_stale(dir.path());
        assert_eq!(removed.len(), 1);
        assert_eq!(names(dir.path()), [mine, "result".to_string()]);
    }

    #[test]
    fn a_second_writer_is_refused_naming_the_first() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("result");
        let lock = OutputLock::acquire(&out).unwrap();
        let e = write_dir(&out, |_| Ok(())).unwrap_err();
        assert!(e.is_bad_input());
        assert!(e.to_string().contains("is writing this output"), "{e}");
        drop(lock);
        write_dir(&out, |_| Ok(())).unwrap();
        assert_eq!(names(dir.path()), ["result"]);
    }

    #[test]
    fn overlap_is_refused_in_every_direction_and_through_symlinks() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("p");
        let demos = p.join("demos");
        std::fs::create_dir_all(&demos).unwrap();
        let link = dir.path().join("link");
        std::os::unix::fs::symlink(&demos, &link).unwrap();
        for out in [
            demos.clone(),
            p.clone(),
            demos.join("curated"),
            link.clone(),
            link.join("new/../x"),
            demos.join("."),
        ] {
            let e = refuse_overlap("--out", &out, &[("--demos", &demos)]).unwrap_err();
            assert!(e.is_bad_input());
            let msg = e.to_string();
            assert!(msg.contains("--out") && msg.contains("--demos"), "{msg}");
        }
        refuse_overlap("--out", &dir.path().join("q"), &[("--demos", &demos)]).unwrap();
        refuse_overlap("--out", &p.join("demos2"), &[("--demos", &demos)]).unwrap();
    }

    #[test]
    fn temporary_names_parse() {
        assert_eq!(temporary_pid(".a.b.tmp-12-34", Some("a.b")), Some(12));
        assert_eq!(temporary_pid(".a.old-12-34", None), Some(12));
        assert_eq!(temporary_pid(".a.tmp-12-34", Some("b")), None);
        assert_eq!(temporary_pid("a.tmp-12-34", None), None);
        assert_eq!(temporary_pid(".a.tmp-x-34", None), None);
        assert_eq!(temporary_pid(".a.lock", None), None);
    }
}
