//! ACT/ALOHA episode folders: `episode_{i}.hdf5`, each with
//! `observations/qpos`, `observations/qvel`, `action` (float32 on disk, as
//! h5py's default makes them) and optional `observations/images/<cam>`.
//!
//! ACT builds file names from contiguous integer ids, so a filtered copy is
//! renumbered `episode_0..K−1`; `episode_ids.json` records where each came from.

use std::path::{Path, PathBuf};

use hdf5::Group;
use serde_json::json;

use crate::error::{bad_file, DataError, Location, Result};
use crate::h5::{self, h5err};
use crate::model::{Dataset, Episode, FeatureSpec, Format};

fn episode_number(name: &str) -> Option<i64> {
    name.strip_prefix("episode_")?
        .strip_suffix(".hdf5")?
        .parse()
        .ok()
}

/// (i, path) of every `episode_{i}.hdf5` in `dir`, sorted by i.
pub fn episode_files(dir: &Path) -> Result<Vec<(i64, PathBuf)>> {
    let entries = std::fs::read_dir(dir)
        .map_err(|e| DataError::bad(Location::file(dir), format!("cannot list: {e}")))?;
    let mut out = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| DataError::io(format!("listing {}", dir.display()), e))?;
        if let Some(i) = episode_number(&entry.file_name().to_string_lossy()) {
            out.push((i, entry.path()));
        }
    }
    out.sort();
    Ok(out)
}

/// Whether `path` is a folder of `episode_{i}.hdf5` files.
pub fn is_aloha(path: &Path) -> bool {
    path.is_dir() && episode_files(path).map(|f| !f.is_empty()).unwrap_or(false)
}

/// Numeric per-frame datasets: `action`, and `observations/*` except images.
fn feature_datasets(file: &hdf5::File) -> Vec<(String, hdf5::Dataset)> {
    let mut out = Vec::new();
    if let Ok(d) = file.dataset("action") {
        out.push(("action".to_string(), d));
    }
    if let Ok(obs) = file.group("observations") {
        for name in obs.member_names().unwrap_or_default() {
            if let Ok(d) = obs.dataset(&name) {
                if h5::dtype_name(&d).is_some() && h5::frame_shape(&d).is_some() {
                    out.push((format!("observations/{name}"), d));
                }
            }
        }
    }
    for name in file.member_names().unwrap_or_default() {
        if name == "action" || name == "observations" {
            continue;
        }
        if let Ok(d) = file.dataset(&name) {
            if h5::dtype_name(&d).is_some() && h5::frame_shape(&d).is_some() {
                out.push((name, d));
            }
        }
    }
    out
}

/// Read an ALOHA episode folder.
pub fn read(dir: &Path) -> Result<Dataset> {
    let files = episode_files(dir)?;
    if files.is_empty() {
        return bad_file(
            dir,
            "the dataset has no episodes (no episode_{i}.hdf5 files)",
        );
    }
    let mut ds = Dataset::new(Format::Aloha, Vec::new());
    ds.source = Some(dir.to_path_buf());
    // ACT's sim data is 50 Hz and carries no rate; ours records it as `fps`.
    ds.fps = Some(50.0);
    for (k, (i, path)) in files.iter().enumerate() {
        let file = h5::open_read(path)?;
        let at = |field: &str| Location::file(path).episode(*i).field(field);
        let action = file
            .dataset("action")
            .map_err(|_| DataError::bad(at("action"), "episode file has no 'action' dataset"))?;
        let (len, _) = h5::frame_shape(&action).ok_or_else(|| {
            DataError::bad(
                at("action"),
                format!("expected shape (T, 14), found {:?}", action.shape()),
            )
        })?;
        let found = feature_datasets(&file);
        if k == 0 {
            if !found.iter().any(|(k, _)| k == "observations/qpos") {
                return Err(DataError::bad(
                    at("observations/qpos"),
                    "episode file has no 'observations/qpos' dataset",
                ));
            }
            for (key, d) in &found {
                let (_, dims) = h5::frame_shape(d).unwrap_or((0, 1));
                let mut spec = FeatureSpec::new(key.clone(), dims);
                spec.dtype = h5::dtype_name(d).unwrap_or_else(|| "float32".into());
                ds.features.push(spec);
            }
            if let Ok(root) = file.as_group() {
                h5::other_datasets(&root, "", &mut ds.other_features);
            }
            if let Some(fps) = h5::number_attr(&file, "fps").filter(|f| *f > 0.0) {
                ds.fps = Some(fps);
            }
        }
        let mut ep = Episode {
            source_index: *i,
            len,
            ..Default::default()
        };
        for spec in &ds.features {
            let Some((_, d)) = found.iter().find(|(k, _)| *k == spec.key) else {
                return Err(DataError::bad(
                    at(&spec.key),
                    format!(
                        "dataset present in {} is missing here",
                        files[0].1.display()
                    ),
                ));
            };
            let (t, dims) = h5::frame_shape(d).unwrap_or((0, 0));
            if t != len || dims != spec.dims {
                return Err(DataError::bad(at(&spec.key), format!("shape ({t}, {dims}) disagrees with 'action' ({len} frames) or the first episode ({} dims)", spec.dims)));
            }
            ep.features
                .insert(spec.key.clone(), h5::read_f32(d, &at(&spec.key))?);
        }
        ep.success = h5::number_attr(&file, "success").map(|v| v as f32);
        ep.strategy = h5::string_attr(&file, "strategy");
        ep.checkpoint = h5::string_attr(&file, "checkpoint");
        ds.episodes.push(ep);
    }
    ds.validate()?;
    Ok(ds)
}

/// Write in-memory episodes as `episode_{k}.hdf5` files into `dir`.
pub fn write_new(dir: &Path, ds: &Dataset) -> Result<()> {
    write_new_with_frames(dir, ds, None)
}

/// [`write_new`], and with `frames`, each episode's camera images as
/// `observations/images/<camera>` (uint8, T × H × W × 3), rendered one
/// episode at a time.
pub fn write_new_with_frames(
    dir: &Path,
    ds: &Dataset,
    mut frames: Option<&mut dyn crate::FrameSource>,
) -> Result<()> {
    let cameras = frames.as_ref().map(|f| f.cameras()).unwrap_or_default();
    let mut images: Vec<Vec<u8>> = vec![Vec::new(); cameras.len()];
    for (k, ep) in ds.episodes.iter().enumerate() {
        let path = dir.join(format!("episode_{k}.hdf5"));
        let image = h5::MemoryFile::create(&path)?;
        let file = image.file();
        h5::write_number_attr(file, "sim", true)?;
        if let Some(fps) = ds.fps {
            h5::write_number_attr(file, "fps", fps)?;
        }
        for spec in &ds.features {
            let values = ep.feature(&spec.key).ok_or_else(|| {
                DataError::bad(
                    Location::file(&path)
                        .episode(ep.source_index)
                        .field(spec.key.clone()),
                    "feature missing in this episode",
                )
            })?;
            let (group, name): (Group, String) = match spec.key.rsplit_once('/') {
                Some((g, n)) => {
                    let group = match file.group(g) {
                        Ok(x) => x,
                        Err(_) => file
                            .create_group(g)
                            .map_err(h5err(format!("creating group {g}")))?,
                    };
                    (group, n.to_string())
                }
                None => (
                    file.as_group().map_err(h5err("root group"))?,
                    spec.key.clone(),
                ),
            };
            h5::write_numeric(&group, &name, values, ep.len, spec.dims, &spec.dtype, false)?;
        }
        if let Some(src) = frames.as_deref_mut() {
            // A frame source reads the episode's observations: name their dataset.
            let at = Location::file(ds.source.clone().unwrap_or_else(|| path.clone()))
                .episode(ep.source_index);
            src.render(ep, &mut images)
                .map_err(|e| DataError::bad(at.clone(), e))?;
            let (h, w) = src.frame_shape();
            let group = match file.group("observations/images") {
                Ok(g) => g,
                Err(_) => file
                    .create_group("observations/images")
                    .map_err(h5err("creating group observations/images"))?,
            };
            for (camera, bytes) in cameras.iter().zip(&images) {
                h5::write_images(&group, camera, bytes, ep.len, h, w).map_err(|e| {
                    DataError::bad(
                        at.clone().field(format!("observations/images/{camera}")),
                        e.to_string(),
                    )
                })?;
            }
        }
        h5::write_episode_labels(file, ep)?;
        image.finish()?;
    }
    Ok(())
}

/// Disk reserved past a copied file's end before its labels are written.
const EDIT_RESERVE: u64 = 1 << 20;

/// Copy the kept episode files (whole, images included) of every part into
/// `dir` as `episode_0..K−1.hdf5`, with `episode_ids.json` mapping new ids to
/// their sources. Labels from the in-memory episodes are written as attributes.
pub fn write_subset(dir: &Path, parts: &[(&Dataset, &[usize])]) -> Result<()> {
    let mut mapping = Vec::new();
    let mut k = 0usize;
    for (ds, selection) in parts {
        let src = ds.source.as_ref().ok_or_else(|| {
            DataError::runtime(
                "writing an ALOHA subset",
                "the dataset was not read from disk",
            )
        })?;
        if ds.format != Format::Aloha {
            return Err(DataError::bad(
                Location::file(src),
                format!(
                    "cannot combine a {} dataset into an ALOHA folder",
                    ds.format
                ),
            ));
        }
        for &pos in selection.iter() {
            let ep = &ds.episodes[pos];
            let from = src.join(format!("episode_{}.hdf5", ep.source_index));
            let to = dir.join(format!("episode_{k}.hdf5"));
            std::fs::copy(&from, &to)
                .map_err(|e| DataError::io(format!("copying {}", from.display()), e))?;
            h5::reserve_tail(&to, EDIT_RESERVE)?;
            let file = h5::open_rw(&to).map_err(h5err(format!("opening {}", to.display())))?;
            h5::write_episode_labels(&file, ep)?;
            mapping.push(json!({"episode": k, "source": from.display().to_string(), "source_episode": ep.source_index}));
            k += 1;
        }
    }
    if k == 0 {
        return Err(DataError::bad(
            Location::file(dir),
            "no episodes selected: refusing to write an empty dataset",
        ));
    }
    let text = serde_json::to_string_pretty(&mapping)
        .map_err(|e| DataError::runtime("serialising episode_ids.json", e))?;
    std::fs::write(dir.join("episode_ids.json"), text + "\n").map_err(|e| {
        DataError::io(
            format!("writing {}", dir.join("episode_ids.json").display()),
            e,
        )
    })
}
