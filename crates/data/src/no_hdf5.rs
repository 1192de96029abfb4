//! The robomimic and ALOHA formats in a build without the `hdf5` feature.
//!
//! Why such a build exists: HDF5's C library, built from source by CMake, is
//! about a quarter of a fresh build's CPU time, and the quick demo reads and
//! writes LeRobot only (`make demo` builds `demo-score` without it). Such a
//! binary still recognises both formats, so that a user who gives it one
//! learns which build reads it instead of "not a recognised dataset".

use std::path::Path;

use crate::error::{bad_file, Result};

fn unavailable<T>(path: &Path, format: &str) -> Result<T> {
    bad_file(
        path,
        format!(
            "{format}: this demo-score was built without HDF5 (the `make demo` build); \
             `cargo build --workspace --bins` (what `make test` builds) reads and writes it"
        ),
    )
}

/// ACT/ALOHA episode folders, recognised only.
pub mod aloha {
    use super::*;

    /// Whether `path` is a folder of `episode_{i}.hdf5` files.
    pub fn is_aloha(path: &Path) -> bool {
        let named = |n: &str| {
            n.strip_prefix("episode_")
                .and_then(|r| r.strip_suffix(".hdf5"))
                .is_some_and(|i| i.parse::<i64>().is_ok())
        };
        path.is_dir()
            && std::fs::read_dir(path)
                .map(|r| r.flatten().any(|e| named(&e.file_name().to_string_lossy())))
                .unwrap_or(false)
    }

    /// Fails: this build has no HDF5.
    pub fn read(dir: &Path) -> Result<crate::Dataset> {
        unavailable(dir, "ALOHA episode folder")
    }

    /// Fails: this build has no HDF5.
    pub fn write_new(dir: &Path, _ds: &crate::Dataset) -> Result<()> {
        unavailable(dir, "ALOHA episode folder")
    }

    /// Fails: this build has no HDF5.
    pub fn write_new_with_frames(
        dir: &Path,
        _ds: &crate::Dataset,
        _frames: Option<&mut dyn crate::FrameSource>,
    ) -> Result<()> {
        unavailable(dir, "ALOHA episode folder")
    }

    /// Fails: this build has no HDF5.
    pub fn write_subset(dir: &Path, _parts: &[(&crate::Dataset, &[usize])]) -> Result<()> {
        unavailable(dir, "ALOHA episode folder")
    }
}

/// robomimic HDF5 files, recognised only.
pub mod robomimic {
    use super::*;

    /// The mask (`mask/<key>`) naming the kept demos, as the full build writes it.
    pub const MASK_KEY: &str = "demo_score";

    /// Whether `path` is an HDF5 file (by its signature: without the library
    /// its `data` group cannot be checked).
    pub fn is_robomimic(path: &Path) -> bool {
        let mut head = [0u8; 8];
        path.is_file()
            && std::fs::File::open(path)
                .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut head))
                .is_ok()
            && &head == crate::io::HDF5_SIGNATURE
    }

    /// Fails: this build has no HDF5.
    pub fn read(path: &Path) -> Result<crate::Dataset> {
        unavailable(path, "robomimic HDF5")
    }

    /// Fails: this build has no HDF5.
    pub fn write_new(out: &Path, _ds: &crate::Dataset) -> Result<()> {
        unavailable(out, "robomimic HDF5")
    }

    /// Fails: this build has no HDF5.
    pub fn write_new_with_frames(
        out: &Path,
        _ds: &crate::Dataset,
        _frames: Option<&mut dyn crate::FrameSource>,
    ) -> Result<()> {
        unavailable(out, "robomimic HDF5")
    }

    /// Fails: this build has no HDF5.
    pub fn write_subset(out: &Path, _parts: &[(&crate::Dataset, &[usize])]) -> Result<()> {
        unavailable(out, "robomimic HDF5")
    }

    /// Fails: this build has no HDF5.
    pub fn write_with_mask(
        out: &Path,
        _ds: &crate::Dataset,
        _keep: &[usize],
        _key: &str,
    ) -> Result<()> {
        unavailable(out, "robomimic HDF5")
    }
}

#[cfg(test)]
mod tests {
    use crate::{detect, open, Format, ReadOptions};

    // `cargo test -p demo-score-data --no-default-features` (CI runs it).
    #[test]
    fn hdf5_formats_are_recognised_and_refused_naming_the_build_that_reads_them() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("demos.hdf5");
        std::fs::write(&file, b"\x89HDF\r\n\x1a\n and the rest").unwrap();
        assert_eq!(detect(&file).unwrap(), Format::Robomimic);
        let folder = dir.path().join("aloha");
        std::fs::create_dir(&folder).unwrap();
        std::fs::write(folder.join("episode_0.hdf5"), b"").unwrap();
        assert_eq!(detect(&folder).unwrap(), Format::Aloha);
        for path in [&file, &folder] {
            let e = open(path, &ReadOptions::default()).unwrap_err().to_string();
            assert!(e.contains("without HDF5") && e.contains("make test"), "{e}");
            assert!(e.contains(&path.display().to_string()), "{e}");
        }
        let plain = dir.path().join("notes.txt");
        std::fs::write(&plain, b"hello").unwrap();
        assert!(detect(&plain).is_err());
    }
}
