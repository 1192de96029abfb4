//! `meta/info.json`: the LeRobot dataset header, and the path templates in it.

use std::path::Path;

use serde_json::{Map, Value};

use crate::error::{bad_file, DataError, Location, Result};

/// The five bookkeeping columns every LeRobot dataset has. They are not
/// "features" in the data-model sense; writers regenerate them.
pub const DEFAULT_COLUMNS: [&str; 5] = [
    "timestamp",
    "frame_index",
    "episode_index",
    "index",
    "task_index",
];

/// What one `features` entry declares.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureDecl {
    /// The feature's key.
    pub name: String,
    /// Its dtype (`float32`, `video`, ...).
    pub dtype: String,
    /// Its per-frame shape.
    pub shape: Vec<usize>,
    /// Names of its dimensions, as given.
    pub names: Option<Value>,
}

impl FeatureDecl {
    /// Whether it is a numeric array demo-score loads.
    pub fn is_numeric(&self) -> bool {
        is_numeric_dtype(&self.dtype)
    }
    /// Whether it is an image or a video.
    pub fn is_visual(&self) -> bool {
        self.dtype == "video" || self.dtype == "image"
    }
    /// Width of a per-frame vector feature, or `None` for 2-D+ shapes.
    pub fn vector_dims(&self) -> Option<usize> {
        match self.shape.as_slice() {
            [] => Some(1),
            [n] => Some(*n),
            _ => None,
        }
    }
}

/// Whether `dtype` is one demo-score loads as numbers.
pub fn is_numeric_dtype(dtype: &str) -> bool {
    matches!(
        dtype,
        "float32"
            | "float64"
            | "float16"
            | "int8"
            | "int16"
            | "int32"
            | "int64"
            | "uint8"
            | "uint16"
            | "uint32"
            | "uint64"
            | "bool"
    )
}

const KNOWN_DTYPES: [&str; 4] = ["video", "image", "string", "language"];

/// Parsed `meta/info.json`, keeping the raw JSON so writers change only what they must.
#[derive(Debug, Clone)]
pub struct Info {
    /// The whole JSON, as read.
    pub raw: Map<String, Value>,
    /// `codebase_version`.
    pub version: String,
    /// Frames per second.
    pub fps: f64,
    /// Declared features.
    pub features: Vec<FeatureDecl>,
    /// The data file path template.
    pub data_path: String,
    /// The video file path template, if any.
    pub video_path: Option<String>,
    /// Declared episode count.
    pub total_episodes: usize,
    /// Declared frame count.
    pub total_frames: usize,
    /// Episodes (v2.1) or files (v3.0) per chunk folder.
    pub chunks_size: usize,
}

impl Info {
    /// Read and check `root/meta/info.json`.
    pub fn read(root: &Path) -> Result<Info> {
        let path = root.join("meta").join("info.json");
        let text = std::fs::read_to_string(&path).map_err(|e| {
            DataError::bad(
                Location::file(&path),
                format!("cannot read LeRobot header ({e})"),
            )
        })?;
        let raw: Value = serde_json::from_str(&text)
            .map_err(|e| DataError::bad(Location::file(&path), format!("invalid JSON: {e}")))?;
        let Value::Object(raw) = raw else {
            return bad_file(&path, "expected a JSON object");
        };
        Info::from_json(raw, &path)
    }

    /// Check parsed info JSON (`path` names it in errors).
    pub fn from_json(raw: Map<String, Value>, path: &Path) -> Result<Info> {
        let at = |field: &str| Location::file(path).field(field);
        let version = raw
            .get("codebase_version")
            .and_then(Value::as_str)
            .ok_or_else(|| DataError::bad(at("codebase_version"), "missing or not a string"))?
            .to_string();
        if version.starts_with("v1") {
            return Err(DataError::bad(
                at("codebase_version"),
                format!(
                    "LeRobot dataset version {version} is not supported; convert it to v3.0 \
                     (lerobot's convert_dataset_v21_to_v30 after upgrading to v2.1)"
                ),
            ));
        }
        if !(version.starts_with("v2") || version.starts_with("v3")) {
            return Err(DataError::bad(
                at("codebase_version"),
                format!(
                    "unknown LeRobot version {version:?} (supported: v2.1 read, v3.0 read/write)"
                ),
            ));
        }
        let fps = raw
            .get("fps")
            .and_then(Value::as_f64)
            .ok_or_else(|| DataError::bad(at("fps"), "missing or not a number"))?;
        if !(fps > 0.0 && fps.is_finite()) {
            return Err(DataError::bad(
                at("fps"),
                format!("{fps}: frames per second must be positive"),
            ));
        }
        let get_usize = |key: &str| -> Result<usize> {
            raw.get(key)
                .and_then(Value::as_u64)
                .map(|v| v as usize)
                .ok_or_else(|| DataError::bad(at(key), "missing or not a non-negative integer"))
        };
        let total_episodes = get_usize("total_episodes")?;
        let total_frames = get_usize("total_frames")?;
        let chunks_size = raw
            .get("chunks_size")
            .and_then(Value::as_u64)
            .unwrap_or(1000) as usize;
        let data_path = raw
            .get("data_path")
            .and_then(Value::as_str)
            .ok_or_else(|| DataError::bad(at("data_path"), "missing or not a string"))?
            .to_string();
        let video_path = raw
            .get("video_path")
            .and_then(Value::as_str)
            .map(str::to_string);
        let Some(Value::Object(feats)) = raw.get("features") else {
            return Err(DataError::bad(at("features"), "missing or not an object"));
        };
        let mut features = Vec::new();
        for (name, decl) in feats {
            let fat = || Location::file(path).field(format!("features.{name}"));
            let dtype = decl
                .get("dtype")
                .and_then(Value::as_str)
                .ok_or_else(|| DataError::bad(fat(), "missing 'dtype'"))?
                .to_string();
            if !is_numeric_dtype(&dtype) && !KNOWN_DTYPES.contains(&dtype.as_str()) {
                return Err(DataError::bad(fat(), format!("unknown dtype {dtype:?}")));
            }
            let shape = decl
                .get("shape")
                .and_then(Value::as_array)
                .ok_or_else(|| DataError::bad(fat(), "missing 'shape'"))?
                .iter()
                .map(|v| v.as_u64().map(|n| n as usize))
                .collect::<Option<Vec<_>>>()
                .ok_or_else(|| DataError::bad(fat(), "'shape' must be a list of integers"))?;
            features.push(FeatureDecl {
                name: name.clone(),
                dtype,
                shape,
                names: decl.get("names").cloned().filter(|v| !v.is_null()),
            });
        }
        Ok(Info {
            raw,
            version,
            fps,
            features,
            data_path,
            video_path,
            total_episodes,
            total_frames,
            chunks_size,
        })
    }

    /// Whether this is a v2.x layout.
    pub fn is_v2(&self) -> bool {
        self.version.starts_with("v2")
    }

    /// The declared feature `name`.
    pub fn feature(&self, name: &str) -> Option<&FeatureDecl> {
        self.features.iter().find(|f| f.name == name)
    }
}

/// A template variable's value.
pub enum TemplateVar<'a> {
    /// An integer (`{episode_index:06d}`).
    Int(i64),
    /// A string (`{video_key}`).
    Str(&'a str),
}

/// Expand a Python `str.format` template such as
/// `data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet`.
/// Supports `{name}` and `{name:0Nd}`, which is all LeRobot uses.
pub fn expand_template(template: &str, vars: &[(&str, TemplateVar)]) -> Option<String> {
    let mut out = String::new();
    let mut rest = template;
    while let Some(open) = rest.find('{') {
        out.push_str(&rest[..open]);
        let close = rest[open..].find('}')? + open;
        let field = &rest[open + 1..close];
        let (name, spec) = match field.split_once(':') {
            Some((n, s)) => (n, Some(s)),
            None => (field, None),
        };
        let (_, value) = vars.iter().find(|(n, _)| *n == name)?;
        match (value, spec) {
            (TemplateVar::Int(v), Some(spec)) => {
                let width: usize = spec
                    .trim_end_matches('d')
                    .trim_start_matches('0')
                    .parse()
                    .ok()?;
                out.push_str(&format!("{v:0width$}"));
            }
            (TemplateVar::Int(v), None) => out.push_str(&v.to_string()),
            (TemplateVar::Str(s), _) => out.push_str(s),
        }
        rest = &rest[close + 1..];
    }
    out.push_str(rest);
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expands_lerobot_templates() {
        let t = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
        let got = expand_template(
            t,
            &[
                ("chunk_index", TemplateVar::Int(1)),
                ("file_index", TemplateVar::Int(12)),
            ],
        );
        assert_eq!(got.as_deref(), Some("data/chunk-001/file-012.parquet"));
        let v2 = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4";
        let got = expand_template(
            v2,
            &[
                ("episode_chunk", TemplateVar::Int(0)),
                ("video_key", TemplateVar::Str("observation.images.top")),
                ("episode_index", TemplateVar::Int(7)),
            ],
        );
        assert_eq!(
            got.as_deref(),
            Some("videos/chunk-000/observation.images.top/episode_000007.mp4")
        );
        assert_eq!(expand_template("{missing}", &[]), None);
    }
}
