//! Format detection, label sources, and the format-dispatching read/write
//! entry points the rest of demo-score uses.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::error::{bad_file, DataError, Location, Result};
use crate::model::{Dataset, Format, OtherFeature};
use crate::{aloha, atomic, lerobot, robomimic};

/// How to label rollouts, beyond what the files themselves say.
#[derive(Debug, Clone, Default)]
pub struct ReadOptions {
    /// Label = 1 when the episode's final reward is at least this value
    /// (`next.reward` in LeRobot, `rewards` in robomimic; DESIGN.md §4.1).
    pub success_reward: Option<f32>,
    /// A CSV sidecar `episode_index,success` whose labels (0/1, true/false or a
    /// soft score in [0, 1]) override the files'.
    pub labels_csv: Option<PathBuf>,
}

/// The real reason a path cannot be read, when it is not "absent":
/// permission denied, a broken link, an I/O error.
fn unreadable(path: &Path) -> Option<DataError> {
    match std::fs::metadata(path) {
        Ok(m) if m.is_dir() => std::fs::read_dir(path).err(),
        Ok(_) => std::fs::File::open(path).err(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => Some(e),
    }
    .map(|e| DataError::bad(Location::file(path), format!("cannot read: {e}")))
}

/// The signature every HDF5 file starts with.
pub(crate) const HDF5_SIGNATURE: &[u8; 8] = b"\x89HDF\r\n\x1a\n";

/// Which format `path` holds.
pub fn detect(path: &Path) -> Result<Format> {
    if let Some(e) = unreadable(path) {
        return Err(e);
    }
    if !path.exists() {
        return bad_file(path, "no such file or directory");
    }
    if path.is_dir() {
        let info = path.join("meta").join("info.json");
        if let Some(e) = unreadable(&path.join("meta")).or_else(|| unreadable(&info)) {
            return Err(e);
        }
        if info.is_file() {
            return Ok(Format::LeRobot);
        }
        if path.join("meta_data").join("info.json").is_file() {
            return bad_file(
                path,
                "this looks like a LeRobot v1.x dataset (meta_data/); v1.x is not supported: convert it to v3.0 with lerobot",
            );
        }
        if aloha::is_aloha(path) {
            return Ok(Format::Aloha);
        }
        return bad_file(
            path,
            "not a LeRobot dataset (no meta/info.json) nor an ALOHA folder (no episode_{i}.hdf5)",
        );
    }
    if robomimic::is_robomimic(path) {
        return Ok(Format::Robomimic);
    }
    // An HDF5 file the library cannot open is truncated or corrupt, not "unrecognised".
    #[cfg(feature = "hdf5")]
    {
        let mut head = [0u8; 8];
        let is_hdf5 = std::fs::File::open(path)
            .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut head))
            .is_ok()
            && &head == HDF5_SIGNATURE;
        if is_hdf5 {
            if let Err(e) = crate::h5::open_ro(path) {
                let size = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
                return bad_file(
                path,
                format!("an HDF5 file that cannot be opened ({size} bytes): truncated or corrupt? ({e})"),
            );
            }
        }
    }
    bad_file(path, "not a recognised dataset: expected a LeRobot folder, an ALOHA folder of episode_{i}.hdf5, or a robomimic .hdf5 with a 'data' group")
}

/// Read any supported dataset and apply the label options.
pub fn open(path: &Path, options: &ReadOptions) -> Result<Dataset> {
    let mut ds = match detect(path)? {
        Format::LeRobot => lerobot::read(path)?,
        Format::Robomimic => robomimic::read(path)?,
        Format::Aloha => aloha::read(path)?,
    };
    if let Some(r) = options.success_reward {
        apply_reward_threshold(&mut ds, r)?;
    }
    if let Some(csv) = &options.labels_csv {
        apply_labels_csv(&mut ds, csv)?;
    }
    Ok(ds)
}

fn reward_key(ds: &Dataset) -> Option<&'static str> {
    [crate::keys::NEXT_REWARD, "rewards", "reward"]
        .into_iter()
        .find(|k| ds.feature_spec(k).is_some())
}

fn apply_reward_threshold(ds: &mut Dataset, threshold: f32) -> Result<()> {
    let origin = ds.source.clone().unwrap_or_default();
    let key = reward_key(ds).ok_or_else(|| {
        DataError::bad(Location::file(&origin).field(crate::keys::NEXT_REWARD), "--success-reward needs a reward feature (next.reward or rewards), and this dataset has none")
    })?;
    for ep in &mut ds.episodes {
        let max = ep
            .feature(key)
            .unwrap_or(&[])
            .iter()
            .copied()
            .fold(f32::NEG_INFINITY, f32::max);
        ep.success = Some(if max >= threshold { 1.0 } else { 0.0 });
    }
    Ok(())
}

/// Apply `episode_index,success` labels from a CSV (any column order, other
/// columns ignored). Every episode needs exactly one label: a missing episode
/// would silently keep whatever label the dataset had, and two different
/// labels for one episode would silently keep the last.
fn apply_labels_csv(ds: &mut Dataset, csv_path: &Path) -> Result<()> {
    let file = std::fs::File::open(csv_path).map_err(|e| {
        DataError::bad(Location::file(csv_path), format!("cannot read labels: {e}"))
    })?;
    let mut rd = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .flexible(true)
        .from_reader(file);
    let header: Vec<String> = match rd.headers() {
        Ok(h) if !(h.is_empty() || h.len() == 1 && h[0].is_empty()) => {
            h.iter().map(|c| c.to_ascii_lowercase()).collect()
        }
        Ok(_) => {
            return bad_file(
                csv_path,
                "empty labels file (expected a header `episode_index,success`)",
            )
        }
        Err(e) => return bad_file(csv_path, format!("not a CSV file: {e}")),
    };
    let (Some(ei), Some(si)) = (
        header.iter().position(|c| c == "episode_index"),
        header.iter().position(|c| c == "success"),
    ) else {
        return bad_file(
            csv_path,
            format!(
                "header must name `episode_index` and `success`, found `{}`",
                header.join(",")
            ),
        );
    };
    let by_id: BTreeMap<i64, usize> = ds
        .episodes
        .iter()
        .enumerate()
        .map(|(i, e)| (e.source_index, i))
        .collect();
    let mut labels: BTreeMap<i64, (f32, u64)> = BTreeMap::new();
    for rec in rd.records() {
        let rec = rec.map_err(|e| {
            let line = e.position().map(|p| p.line()).unwrap_or(0);
            DataError::bad(
                Location::file(csv_path).field(format!("line {line}")),
                format!("not valid CSV: {e}"),
            )
        })?;
        let line = rec.position().map(|p| p.line()).unwrap_or(0);
        if rec.iter().all(|f| f.is_empty()) {
            continue;
        }
        let at = |field: &str| Location::file(csv_path).field(format!("{field} (line {line})"));
        let id: i64 = rec
            .get(ei)
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| DataError::bad(at("episode_index"), "not an integer"))?;
        let raw = rec.get(si).unwrap_or("");
        let value = match raw.to_ascii_lowercase().as_str() {
            "true" => 1.0,
            "false" => 0.0,
            s => s
                .parse::<f32>()
                .ok()
                .filter(|v| (0.0..=1.0).contains(v))
                .ok_or_else(|| {
                    DataError::bad(
                        at("success").episode(id),
                        format!("{raw:?} is not true/false or a number in [0, 1]"),
                    )
                })?,
        };
        if !by_id.contains_key(&id) {
            return Err(DataError::bad(
                at("episode_index").episode(id),
                "no such episode in the dataset",
            ));
        }
        if let Some(&(earlier, first_line)) = labels.get(&id) {
            if earlier != value {
                return Err(DataError::bad(
                    at("success").episode(id),
                    format!("{value} conflicts with {earlier} on line {first_line}: give each episode one label"),
                ));
            }
            continue;
        }
        labels.insert(id, (value, line));
    }
    let missing: Vec<i64> = by_id
        .keys()
        .filter(|id| !labels.contains_key(id))
        .copied()
        .collect();
    if !missing.is_empty() {
        let shown: Vec<String> = missing.iter().take(10).map(|m| m.to_string()).collect();
        return bad_file(
            csv_path,
            format!(
                "no label for {} of the dataset's {} episodes (episode_index {}{}): give every episode a row",
                missing.len(),
                by_id.len(),
                shown.join(", "),
                if missing.len() > 10 { ", …" } else { "" }
            ),
        );
    }
    for (id, (value, _)) in labels {
        ds.episodes[by_id[&id]].success = Some(value);
    }
    Ok(())
}

/// Write an in-memory dataset as a new dataset in `format` at `out`
/// (a folder, or for robomimic a `.hdf5` file), atomically.
pub fn write_new(ds: &Dataset, format: Format, out: &Path) -> Result<()> {
    if ds.episodes.is_empty() {
        return bad_file(out, "refusing to write a dataset with no episodes");
    }
    ds.validate()?;
    if format != Format::LeRobot {
        atomic::ensure_space(out, hdf5_estimate(&[ds]))?;
    }
    match format {
        Format::LeRobot => atomic::write_dir(out, |tmp| lerobot::write_new(tmp, ds)),
        Format::Robomimic => atomic::write_file(out, |tmp| robomimic::write_new(tmp, ds)),
        Format::Aloha => atomic::write_dir(out, |tmp| aloha::write_new(tmp, ds)),
    }
}

/// [`write_new`] with camera images: each episode's frames are rendered by
/// `frames` as it is written (one episode's images in memory at a time) and
/// stored as each trainer keeps them: ALOHA `observations/images/<camera>`,
/// uint8 (T, H, W, 3), the layout ACT records; LeRobot a `video` feature
/// `observation.images.<camera>` in AV1 mp4s, encoded as LeRobot encodes
/// them, with its image statistics; robomimic `obs/<camera>_image` and
/// `next_obs/<camera>_image`, uint8 (T, H, W, 3).
pub fn write_new_with_frames(
    ds: &Dataset,
    format: Format,
    out: &Path,
    frames: &mut dyn crate::FrameSource,
) -> Result<()> {
    if ds.episodes.is_empty() {
        return bad_file(out, "refusing to write a dataset with no episodes");
    }
    ds.validate()?;
    let (h, w) = frames.frame_shape();
    let image_bytes = (ds.num_frames() * h * w * 3 * frames.cameras().len()) as u64;
    match format {
        Format::LeRobot => {
            // Encoded video is a few percent of the raw frames.
            atomic::ensure_space(out, hdf5_estimate(&[ds]) + image_bytes / 10)?;
            atomic::write_dir(out, |tmp| {
                lerobot::write_new_with_frames(tmp, ds, Some(frames))
            })
        }
        Format::Robomimic => {
            // Each frame twice: obs/ and next_obs/.
            atomic::ensure_space(out, hdf5_estimate(&[ds]) + 2 * image_bytes)?;
            atomic::write_file(out, |tmp| {
                robomimic::write_new_with_frames(tmp, ds, Some(frames))
            })
        }
        Format::Aloha => {
            atomic::ensure_space(out, hdf5_estimate(&[ds]) + image_bytes)?;
            atomic::write_dir(out, |tmp| {
                aloha::write_new_with_frames(tmp, ds, Some(frames))
            })
        }
    }
}

/// Write the selected episodes of one or more datasets read from disk, in the
/// first one's format, carrying every column/dataset of the source (images,
/// videos, attributes), renumbered, atomically. For robomimic, `out` is a file.
pub fn write_subset(parts: &[(&Dataset, &[usize])], out: &Path) -> Result<()> {
    let Some((first, _)) = parts.first() else {
        return bad_file(out, "nothing to write");
    };
    if let Some((other, _)) = parts.iter().find(|(d, _)| d.format != first.format) {
        return Err(DataError::bad(
            Location::file(other.source.clone().unwrap_or_default()),
            format!(
                "cannot combine a {} dataset with a {} one",
                other.format, first.format
            ),
        ));
    }
    if first.format != Format::LeRobot {
        // The selected episodes' loaded values, or the sources' share of their
        // files (which also hold what is not loaded, e.g. images), whichever is more.
        let loaded = hdf5_estimate(&parts.iter().map(|(d, _)| *d).collect::<Vec<_>>());
        let on_disk: u64 = parts
            .iter()
            .map(|(d, sel)| {
                let size = d.source.as_deref().map(tree_bytes).unwrap_or(0);
                size * sel.len() as u64 / d.episodes.len().max(1) as u64
            })
            .sum();
        atomic::ensure_space(out, loaded.max(on_disk))?;
    }
    match first.format {
        Format::LeRobot => atomic::write_dir(out, |tmp| lerobot::write_subset(tmp, parts)),
        Format::Robomimic => atomic::write_file(out, |tmp| robomimic::write_subset(tmp, parts)),
        Format::Aloha => atomic::write_dir(out, |tmp| aloha::write_subset(tmp, parts)),
    }
}

/// Bytes an HDF5 copy of `datasets` needs, generously: 8 bytes a value
/// (float64 at most), a quarter more, and 64 KiB per episode of metadata.
fn hdf5_estimate(datasets: &[&Dataset]) -> u64 {
    let values: u64 = datasets
        .iter()
        .flat_map(|d| &d.episodes)
        .map(|e| e.features.values().map(|v| v.len() as u64).sum::<u64>())
        .sum();
    let episodes: u64 = datasets.iter().map(|d| d.episodes.len() as u64).sum();
    values * 10 + episodes * 65_536
}

/// Bytes of a file, or of every file under a folder.
fn tree_bytes(p: &Path) -> u64 {
    match std::fs::metadata(p) {
        Ok(m) if m.is_dir() => std::fs::read_dir(p)
            .map(|r| r.flatten().map(|e| tree_bytes(&e.path())).sum())
            .unwrap_or(0),
        Ok(m) => m.len(),
        Err(_) => 0,
    }
}

/// For robomimic: a copy of the source with `mask/<key>` naming the kept demos.
pub fn write_robomimic_mask(ds: &Dataset, keep: &[usize], key: &str, out: &Path) -> Result<()> {
    let size = ds.source.as_deref().map(tree_bytes).unwrap_or(0);
    atomic::ensure_space(out, size + size / 4 + 65_536)?;
    atomic::write_file(out, |tmp| robomimic::write_with_mask(tmp, ds, keep, key))
}

/// What `demo-score inspect` prints.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Where it was read from.
    pub path: String,
    /// Its format.
    pub format: Format,
    /// The format's version, where it has one.
    pub version: Option<String>,
    /// Episodes.
    pub episodes: usize,
    /// Frames in all.
    pub frames: usize,
    /// Frames per second, where known.
    pub fps: Option<f64>,
    /// Every feature, numeric or not.
    pub features: Vec<FeatureSummary>,
    /// Episode lengths.
    pub length: LengthSummary,
    /// Success labels.
    pub labels: LabelSummary,
    /// Episodes per scripted strategy.
    pub strategies: BTreeMap<String, usize>,
}

/// One feature of `inspect`'s listing.
#[derive(Debug, Clone, Serialize)]
pub struct FeatureSummary {
    /// The key.
    pub key: String,
    /// Its dtype.
    pub dtype: String,
    /// Its per-frame shape.
    pub shape: Vec<usize>,
    /// false for features that are carried but not loaded (images, videos, ...)
    pub numeric: bool,
}

/// Episode lengths in frames.
#[derive(Debug, Clone, Serialize)]
pub struct LengthSummary {
    /// Shortest.
    pub min: usize,
    /// Median.
    pub median: f64,
    /// Longest.
    pub max: usize,
}

/// Counts of success labels.
#[derive(Debug, Clone, Default, Serialize)]
pub struct LabelSummary {
    /// Episodes labelled successful.
    pub success: usize,
    /// Episodes labelled failed.
    pub failure: usize,
    /// labels strictly between 0 and 1
    pub soft: usize,
    /// Episodes without a label.
    pub unlabelled: usize,
}

/// What `inspect` prints about `ds`.
pub fn summarize(ds: &Dataset) -> Summary {
    let mut lens: Vec<usize> = ds.episodes.iter().map(|e| e.len).collect();
    lens.sort_unstable();
    let median = match lens.len() {
        0 => 0.0,
        n if n % 2 == 1 => lens[n / 2] as f64,
        n => (lens[n / 2 - 1] + lens[n / 2]) as f64 / 2.0,
    };
    let mut labels = LabelSummary::default();
    let mut strategies = BTreeMap::new();
    for e in &ds.episodes {
        match e.success {
            None => labels.unlabelled += 1,
            Some(s) if s >= 1.0 => labels.success += 1,
            Some(s) if s <= 0.0 => labels.failure += 1,
            Some(_) => labels.soft += 1,
        }
        if let Some(s) = &e.strategy {
            *strategies.entry(s.clone()).or_insert(0) += 1;
        }
    }
    let mut features: Vec<FeatureSummary> = ds
        .features
        .iter()
        .map(|f| FeatureSummary {
            key: f.key.clone(),
            dtype: f.dtype.clone(),
            shape: vec![f.dims],
            numeric: true,
        })
        .collect();
    features.extend(
        ds.other_features
            .iter()
            .map(|f: &OtherFeature| FeatureSummary {
                key: f.key.clone(),
                dtype: f.dtype.clone(),
                shape: f.shape.clone(),
                numeric: false,
            }),
    );
    Summary {
        path: ds
            .source
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_default(),
        format: ds.format,
        version: ds.version.clone(),
        episodes: ds.episodes.len(),
        frames: ds.num_frames(),
        fps: ds.fps,
        features,
        length: LengthSummary {
            min: lens.first().copied().unwrap_or(0),
            median,
            max: lens.last().copied().unwrap_or(0),
        },
        labels,
        strategies,
    }
}
