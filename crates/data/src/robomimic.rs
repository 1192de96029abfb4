//! robomimic HDF5: one file, `data/demo_N` groups with `actions`, `obs/*`,
//! `rewards`, `dones`, `states`, and `mask/<key>` filter keys.
//!
//! Feature keys are the dataset paths inside a demo group (`actions`,
//! `obs/robot0_eef_pos`), so `--features` uses the names robomimic configs use.
//! Image observations (3-D and up) are not features but are carried by writes.

use std::collections::BTreeMap;
use std::path::Path;

use hdf5::Group;

use crate::error::{bad_file, DataError, Location, Result};
use crate::h5::{self, h5err};
use crate::model::{Dataset, Episode, FeatureSpec, Format};

/// The filter key demo-score adds under `mask/`.
pub const MASK_KEY: &str = "demo_score";

fn demo_number(name: &str) -> Option<i64> {
    name.strip_prefix("demo_")?.parse().ok()
}

/// Sorted (N, "demo_N") pairs of the demo groups in `data`.
fn demo_names(data: &Group, path: &Path) -> Result<Vec<(i64, String)>> {
    let names = data
        .member_names()
        .map_err(|e| DataError::bad(Location::file(path).field("data"), e.to_string()))?;
    let mut demos: Vec<(i64, String)> = names
        .into_iter()
        .filter_map(|n| demo_number(&n).map(|k| (k, n)))
        .collect();
    demos.sort();
    Ok(demos)
}

/// Numeric per-frame datasets of a demo: top level and `obs/`.
fn feature_datasets(demo: &Group) -> Vec<(String, hdf5::Dataset)> {
    let mut out = Vec::new();
    for (prefix, group) in [("", Some(demo.clone())), ("obs/", demo.group("obs").ok())] {
        let Some(group) = group else { continue };
        let Ok(names) = group.member_names() else {
            continue;
        };
        for name in names {
            if let Ok(ds) = group.dataset(&name) {
                if h5::dtype_name(&ds).is_some() && h5::frame_shape(&ds).is_some() {
                    out.push((format!("{prefix}{name}"), ds));
                }
            }
        }
    }
    out
}

/// Whether `path` is an HDF5 file with a `data` group.
pub fn is_robomimic(path: &Path) -> bool {
    path.is_file()
        && h5::open_ro(path)
            .map(|f| f.group("data").is_ok())
            .unwrap_or(false)
}

/// Read a robomimic HDF5 file.
pub fn read(path: &Path) -> Result<Dataset> {
    let file = h5::open_read(path)?;
    let data = file.group("data").map_err(|_| {
        DataError::bad(
            Location::file(path).field("data"),
            "not a robomimic file: no 'data' group",
        )
    })?;
    let demos = demo_names(&data, path)?;
    if demos.is_empty() {
        return bad_file(path, "the dataset has no episodes (no data/demo_N groups)");
    }
    let mut specs: Vec<FeatureSpec> = Vec::new();
    let mut ds = Dataset::new(Format::Robomimic, Vec::new());
    ds.source = Some(path.to_path_buf());
    if let Some(env_args) = h5::string_attr(&data, "env_args") {
        ds.attrs.insert("env_args".into(), env_args);
    }
    for (i, (n, name)) in demos.iter().enumerate() {
        let demo = data.group(name).map_err(|e| {
            DataError::bad(
                Location::file(path)
                    .episode(*n)
                    .field(format!("data/{name}")),
                format!("cannot open the demo group (truncated or corrupt file?): {e}"),
            )
        })?;
        let at = |field: &str| Location::file(path).episode(*n).field(field);
        let actions = demo.dataset("actions").map_err(|_| {
            DataError::bad(
                at("actions"),
                format!("demo group data/{name} has no 'actions' dataset"),
            )
        })?;
        let (len, _) = h5::frame_shape(&actions).ok_or_else(|| {
            DataError::bad(
                at("actions"),
                format!("expected shape (T, A), found {:?}", actions.shape()),
            )
        })?;
        if let Some(ns) = h5::number_attr(&demo, "num_samples") {
            if ns as usize != len {
                return Err(DataError::bad(
                    at("num_samples"),
                    format!("attribute says {ns} samples but 'actions' has {len} rows"),
                ));
            }
        }
        let found = feature_datasets(&demo);
        if i == 0 {
            for (key, d) in &found {
                let (_, dims) = h5::frame_shape(d).unwrap_or((0, 1));
                let mut spec = FeatureSpec::new(key.clone(), dims);
                spec.dtype = h5::dtype_name(d).unwrap_or_else(|| "float32".into());
                if d.ndim() == 1 {
                    spec.names = Some(serde_json::json!("scalar"));
                }
                specs.push(spec);
            }
            h5::other_datasets(&demo, "", &mut ds.other_features);
        }
        let mut ep = Episode {
            source_index: *n,
            len,
            ..Default::default()
        };
        for spec in &specs {
            let Some((_, d)) = found.iter().find(|(k, _)| *k == spec.key) else {
                return Err(DataError::bad(
                    at(&spec.key),
                    format!("dataset present in data/{} is missing here", demos[0].1),
                ));
            };
            let (t, dims) = h5::frame_shape(d).unwrap_or((0, 0));
            if t != len {
                return Err(DataError::bad(
                    at(&spec.key),
                    format!("has {t} frames but 'actions' has {len}"),
                ));
            }
            if dims != spec.dims {
                return Err(DataError::bad(
                    at(&spec.key),
                    format!(
                        "has {dims} dims per frame but data/{} has {}",
                        demos[0].1, spec.dims
                    ),
                ));
            }
            ep.features
                .insert(spec.key.clone(), h5::read_f32(d, &at(&spec.key))?);
        }
        ep.success = h5::number_attr(&demo, "success").map(|v| v as f32);
        ep.strategy = h5::string_attr(&demo, "strategy");
        ep.checkpoint = h5::string_attr(&demo, "checkpoint");
        ds.episodes.push(ep);
    }
    ds.features = specs;
    ds.validate()?;
    Ok(ds)
}

/// Per-step scalars robomimic stores as 1-D datasets.
const SCALARS: [&str; 2] = ["rewards", "dones"];

/// Write a new robomimic file from in-memory episodes (demos renumbered
/// 0..K−1), with what robomimic's loaders expect beside the features:
/// 1-D `rewards` and `dones` (made when the episodes carry none), and
/// `next_obs/*`.
pub fn write_new(out: &Path, ds: &Dataset) -> Result<()> {
    write_new_with_frames(out, ds, None)
}

/// [`write_new`], and with `frames`, each camera's images as robomimic's
/// image datasets keep them: `obs/<camera>_image`, uint8 (T, H, W, 3), and
/// `next_obs/<camera>_image` (the next frame's, the last repeated), rendered
/// one episode at a time. The file is built in memory like every HDF5 file
/// here (a full disk is an error, not a crash): its images are held until
/// the one write (robomimic's own image datasets are 84×84).
pub fn write_new_with_frames(
    out: &Path,
    ds: &Dataset,
    mut frames: Option<&mut dyn crate::FrameSource>,
) -> Result<()> {
    let cameras = frames.as_ref().map(|f| f.cameras()).unwrap_or_default();
    let mut rendered: Vec<Vec<u8>> = vec![Vec::new(); cameras.len()];
    let image = h5::MemoryFile::create(out)?;
    let file = image.file();
    let data = file
        .create_group("data")
        .map_err(h5err("creating data group"))?;
    for (i, ep) in ds.episodes.iter().enumerate() {
        let demo = data
            .create_group(&format!("demo_{i}"))
            .map_err(h5err("creating demo group"))?;
        for spec in &ds.features {
            let values = ep.feature(&spec.key).ok_or_else(|| {
                DataError::bad(
                    Location::file(out)
                        .episode(ep.source_index)
                        .field(spec.key.clone()),
                    "feature missing in this episode",
                )
            })?;
            let (group, name) = match spec.key.rsplit_once('/') {
                Some((g, n)) => (ensure_group(&demo, g)?, n.to_string()),
                None => (demo.clone(), spec.key.clone()),
            };
            // robomimic keeps per-step scalars 1-D: rewards and dones are (N,).
            let one_d = spec.names.as_ref().and_then(|v| v.as_str()) == Some("scalar")
                || (spec.dims == 1 && SCALARS.contains(&spec.key.as_str()));
            h5::write_numeric(&group, &name, values, ep.len, spec.dims, &spec.dtype, one_d)?;
            // `next_obs/<key>`: the observation after each step (robomimic's
            // IQL, BCQ and CQL read it). The last step's repeats its own: the
            // state after the final action was not recorded.
            if let Some(obs) = spec.key.strip_prefix("obs/") {
                let next_key = format!("next_obs/{obs}");
                if ds.feature_spec(&next_key).is_none() && ep.len > 0 {
                    let d = spec.dims;
                    let mut next = values[d.min(values.len())..].to_vec();
                    next.extend_from_slice(&values[values.len() - d..]);
                    let g = ensure_group(&demo, "next_obs")?;
                    h5::write_numeric(&g, obs, &next, ep.len, d, &spec.dtype, false)?;
                }
            }
        }
        // `dones`: 1 at the episode's last step (robomimic needs it unless it caches).
        if ds.feature_spec("dones").is_none() {
            let mut dones = vec![0f32; ep.len];
            if let Some(last) = dones.last_mut() {
                *last = 1.0;
            }
            h5::write_numeric(&demo, "dones", &dones, ep.len, 1, "int64", true)?;
        }
        // `rewards`: robomimic's sparse task reward, 1 at the last step of a
        // successful episode (its SequenceDataset reads it for every
        // algorithm); 0 throughout when the outcome is unknown or a failure.
        if ds.feature_spec("rewards").is_none() {
            let mut rewards = vec![0f32; ep.len];
            if let (Some(last), Some(s)) = (rewards.last_mut(), ep.success) {
                *last = if s >= 0.5 { 1.0 } else { 0.0 };
            }
            h5::write_numeric(&demo, "rewards", &rewards, ep.len, 1, "float64", true)?;
        }
        if let Some(src) = frames.as_deref_mut() {
            let at = Location::file(ds.source.clone().unwrap_or_else(|| out.to_path_buf()))
                .episode(ep.source_index);
            src.render(ep, &mut rendered)
                .map_err(|e| DataError::bad(at.clone(), e))?;
            let (h, w) = src.frame_shape();
            let frame = h * w * 3;
            for (camera, bytes) in cameras.iter().zip(&rendered) {
                let name = format!("{camera}_image");
                let field = |g: &str| at.clone().field(format!("{g}/{name}"));
                let obs = ensure_group(&demo, "obs")?;
                h5::write_images(&obs, &name, bytes, ep.len, h, w)
                    .map_err(|e| DataError::bad(field("obs"), e.to_string()))?;
                let mut next = bytes[frame.min(bytes.len())..].to_vec();
                next.extend_from_slice(&bytes[bytes.len().saturating_sub(frame)..]);
                let next_obs = ensure_group(&demo, "next_obs")?;
                h5::write_images(&next_obs, &name, &next, ep.len, h, w)
                    .map_err(|e| DataError::bad(field("next_obs"), e.to_string()))?;
            }
        }
        h5::write_number_attr(&demo, "num_samples", ep.len as i64)?;
        h5::write_episode_labels(&demo, ep)?;
    }
    h5::write_number_attr(&data, "total", ds.num_frames() as i64)?;
    h5::write_string_attr(
        &data,
        "env_args",
        ds.attrs.get("env_args").map(String::as_str).unwrap_or("{}"),
    )?;
    drop(data);
    image.finish()
}

fn ensure_group(parent: &Group, path: &str) -> Result<Group> {
    let mut g = parent.clone();
    for part in path.split('/') {
        g = match g.group(part) {
            Ok(x) => x,
            Err(_) => g
                .create_group(part)
                .map_err(h5err(format!("creating group {part}")))?,
        };
    }
    Ok(g)
}

/// Write a filtered copy: kept demos of every part, renumbered `demo_0..K−1` in
/// order, every dataset and attribute copied with HDF5's object copy (so images,
/// `next_obs`, compression all survive), `data@total` updated, and the filter
/// keys of the first part restricted to kept demos and renamed.
pub fn write_subset(out: &Path, parts: &[(&Dataset, &[usize])]) -> Result<()> {
    let image = h5::MemoryFile::create(out)?;
    let dst = image.file();
    let dst_data = dst
        .create_group("data")
        .map_err(h5err("creating data group"))?;
    let mut total = 0i64;
    let mut next = 0usize;
    let mut renamed: BTreeMap<String, String> = BTreeMap::new();
    for (p, (ds, selection)) in parts.iter().enumerate() {
        let src_path = ds.source.as_ref().ok_or_else(|| {
            DataError::runtime(
                "writing a robomimic subset",
                "the dataset was not read from disk",
            )
        })?;
        if ds.format != Format::Robomimic {
            return Err(DataError::bad(
                Location::file(src_path),
                format!(
                    "cannot combine a {} dataset into a robomimic file",
                    ds.format
                ),
            ));
        }
        let src = h5::open_read(src_path)?;
        let src_data = src.group("data").map_err(|_| {
            DataError::bad(Location::file(src_path).field("data"), "no 'data' group")
        })?;
        if p == 0 {
            for name in src_data.attr_names().unwrap_or_default() {
                if name == "total" {
                    continue;
                }
                if let Some(s) = h5::string_attr(&src_data, &name) {
                    h5::write_string_attr(&dst_data, &name, &s)?;
                } else if let Some(v) = h5::number_attr(&src_data, &name) {
                    h5::write_number_attr(&dst_data, &name, v)?;
                }
            }
        }
        for &pos in selection.iter() {
            let ep = &ds.episodes[pos];
            let name = format!("demo_{}", ep.source_index);
            let new_name = format!("demo_{next}");
            let src_demo = src_data.group(&name).map_err(|_| {
                DataError::bad(
                    Location::file(src_path).episode(ep.source_index),
                    "demo group not found in the source (was it modified?)",
                )
            })?;
            src_demo
                .copy_to(&dst_data, &new_name)
                .map_err(h5err(format!("copying data/{name}")))?;
            let dst_demo = dst_data
                .group(&new_name)
                .map_err(h5err("opening copied demo"))?;
            h5::write_episode_labels(&dst_demo, ep)?;
            if p == 0 {
                renamed.insert(name, new_name);
            }
            total += ep.len as i64;
            next += 1;
        }
        if p == 0 {
            if let Ok(mask) = src.group("mask") {
                let dst_mask = dst
                    .create_group("mask")
                    .map_err(h5err("creating mask group"))?;
                for key in mask.member_names().unwrap_or_default() {
                    let Ok(d) = mask.dataset(&key) else { continue };
                    let Some(names) = h5::read_string_list(&d) else {
                        continue;
                    };
                    let kept: Vec<String> = names
                        .iter()
                        .filter_map(|n| renamed.get(n).cloned())
                        .collect();
                    h5::write_string_list(&dst_mask, &key, &kept)?;
                }
            }
        }
    }
    if next == 0 {
        return Err(DataError::bad(
            Location::file(out),
            "no episodes selected: refusing to write an empty dataset",
        ));
    }
    h5::write_number_attr(&dst_data, "total", total)?;
    drop(dst_data);
    image.finish()
}

/// Write a copy of the source file with a `mask/<key>` filter key listing the
/// kept demos under their original names (robomimic's own convention: nothing
/// else in the file changes).
pub fn write_with_mask(out: &Path, ds: &Dataset, keep: &[usize], key: &str) -> Result<()> {
    let src = ds.source.as_ref().ok_or_else(|| {
        DataError::runtime("writing a filter key", "the dataset was not read from disk")
    })?;
    std::fs::copy(src, out).map_err(|e| DataError::io(format!("copying {}", src.display()), e))?;
    // The filter key's names are small: 1 MiB reserved covers them.
    h5::reserve_tail(out, 1 << 20)?;
    let file = h5::open_rw(out).map_err(h5err(format!("opening {}", out.display())))?;
    let mask = match file.group("mask") {
        Ok(m) => m,
        Err(_) => file
            .create_group("mask")
            .map_err(h5err("creating mask group"))?,
    };
    let names: Vec<String> = keep
        .iter()
        .map(|&i| format!("demo_{}", ds.episodes[i].source_index))
        .collect();
    h5::write_string_list(&mask, key, &names)
}
