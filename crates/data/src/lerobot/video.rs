//! Where each episode's camera frames are: the video file and the timestamp
//! of the episode's first frame in it (v3.0 packs many episodes per file;
//! v2.1 has one file per episode). Readers of pixels (the curate report's
//! still frames) seek to `from_timestamp + t`, as LeRobot does.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, Int64Type};
use arrow_array::{ArrowPrimitiveType, RecordBatch};

use super::info::{expand_template, Info, TemplateVar};
use super::read::{list_parquet, read_parquet};
use crate::error::{DataError, Location, Result};

/// One episode's stretch of one video feature.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoClip {
    /// The video feature, e.g. `observation.images.top`.
    pub key: String,
    /// The video file.
    pub file: PathBuf,
    /// Seconds into `file` where the episode starts.
    pub from_timestamp: f64,
}

/// Every episode's clips (one per video feature), by `episode_index`, for
/// the LeRobot dataset at `root`; empty when it has no video features.
pub fn video_clips(root: &Path) -> Result<BTreeMap<i64, Vec<VideoClip>>> {
    let info = Info::read(root)?;
    let keys: Vec<String> = info
        .features
        .iter()
        .filter(|f| f.dtype == "video")
        .map(|f| f.name.clone())
        .collect();
    let mut out: BTreeMap<i64, Vec<VideoClip>> = BTreeMap::new();
    if keys.is_empty() {
        return Ok(out);
    }
    let template = info.video_path.clone().ok_or_else(|| {
        DataError::bad(
            Location::file(root.join("meta/info.json")).field("video_path"),
            "video features are declared but there is no video_path template",
        )
    })?;
    let path_of = |vars: &[(&str, TemplateVar)]| -> Result<PathBuf> {
        expand_template(&template, vars)
            .map(|rel| root.join(rel))
            .ok_or_else(|| {
                DataError::bad(
                    Location::file(root.join("meta/info.json")).field("video_path"),
                    format!("cannot expand the template {template:?}"),
                )
            })
    };
    if info.is_v2() {
        let chunk = info.chunks_size.max(1) as i64;
        for e in 0..info.total_episodes as i64 {
            let mut clips = Vec::new();
            for k in &keys {
                clips.push(VideoClip {
                    key: k.clone(),
                    file: path_of(&[
                        ("episode_chunk", TemplateVar::Int(e / chunk)),
                        ("video_key", TemplateVar::Str(k)),
                        ("episode_index", TemplateVar::Int(e)),
                    ])?,
                    from_timestamp: 0.0,
                });
            }
            out.insert(e, clips);
        }
        return Ok(out);
    }
    let meta_dir = root.join("meta").join("episodes");
    for file in list_parquet(&meta_dir)? {
        let batch = read_parquet(&file)?;
        let int = |name: &str| column::<Int64Type>(&batch, name, &file);
        let float = |name: &str| column::<Float64Type>(&batch, name, &file);
        let episodes = int("episode_index")?;
        let mut per_key = Vec::new();
        for k in &keys {
            per_key.push((
                k,
                int(&format!("videos/{k}/chunk_index"))?,
                int(&format!("videos/{k}/file_index"))?,
                float(&format!("videos/{k}/from_timestamp"))?,
            ));
        }
        for (row, &e) in episodes.iter().enumerate() {
            let mut clips = Vec::new();
            for (k, chunks, files, from) in &per_key {
                clips.push(VideoClip {
                    key: (*k).clone(),
                    file: path_of(&[
                        ("video_key", TemplateVar::Str(k)),
                        ("chunk_index", TemplateVar::Int(chunks[row])),
                        ("file_index", TemplateVar::Int(files[row])),
                    ])?,
                    from_timestamp: from[row],
                });
            }
            out.insert(e, clips);
        }
    }
    Ok(out)
}

/// Column `name` of `batch`, cast to `T`, with an error naming the file and field.
fn column<T: ArrowPrimitiveType>(
    batch: &RecordBatch,
    name: &str,
    file: &Path,
) -> Result<Vec<T::Native>> {
    let at = || Location::file(file).field(name);
    let col = batch
        .column_by_name(name)
        .ok_or_else(|| DataError::bad(at(), "column missing"))?;
    let col =
        arrow_cast::cast(col, &T::DATA_TYPE).map_err(|e| DataError::bad(at(), e.to_string()))?;
    Ok(col.as_primitive::<T>().values().to_vec())
}
