//! Outputs appear whole or not at all: everything is written under a temporary
//! sibling path and renamed into place only once complete.

use std::path::{Path, PathBuf};

use crate::error::{DataError, Result};

fn sibling(out: &Path, tag: &str) -> PathBuf {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".into());
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    let parent = out.parent().filter(|p| !p.as_os_str().is_empty());
    let file = format!(".{name}.{tag}-{}-{nanos}", std::process::id());
    match parent {
        Some(p) => p.join(file),
        None => PathBuf::from(file),
    }
}

fn ensure_parent(out: &Path) -> Result<()> {
    if let Some(p) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(p)
            .map_err(|e| DataError::io(format!("creating {}", p.display()), e))?;
    }
    Ok(())
}

fn replace(tmp: &Path, out: &Path) -> Result<()> {
    if out.exists() {
        let old = sibling(out, "old");
        std::fs::rename(out, &old)
            .map_err(|e| DataError::io(format!("moving aside {}", out.display()), e))?;
        std::fs::rename(tmp, out)
            .map_err(|e| DataError::io(format!("moving {} into place", out.display()), e))?;
        let _ = if old.is_dir() {
            std::fs::remove_dir_all(&old)
        } else {
            std::fs::remove_file(&old)
        };
    } else {
        std::fs::rename(tmp, out)
            .map_err(|e| DataError::io(format!("moving {} into place", out.display()), e))?;
    }
    Ok(())
}

/// Build a directory at `out` by letting `build` fill a temporary directory,
/// then renaming it into place (replacing any previous `out`).
pub fn write_dir<T>(out: &Path, build: impl FnOnce(&Path) -> Result<T>) -> Result<T> {
    ensure_parent(out)?;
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
    let tmp = sibling(out, "tmp");
    match build(&tmp) {
        Ok(v) => {
            replace(&tmp, out)?;
            Ok(v)
        }
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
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
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
