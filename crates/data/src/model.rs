//! The one in-memory currency of demo-score: a [`Dataset`] of [`Episode`]s.
//!
//! Readers produce it, writers consume it, and everything between (curation,
//! policies, simulation) speaks only this type. Features are f32 matrices
//! (frames × dims, row-major) keyed by the name the source format uses
//! (`observation.state` in LeRobot, `actions` or `obs/<key>` in robomimic,
//! `observations/qpos` in ALOHA), so a user's `--features` flag uses the names
//! they already know.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::error::{DataError, Location, Result};

/// The on-disk formats demo-score reads and writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// LeRobot (v3.0 read/write, v2.1 read).
    LeRobot,
    /// robomimic single-file HDF5 (`data/demo_N`).
    Robomimic,
    /// ACT/ALOHA folder of `episode_{i}.hdf5` files.
    Aloha,
}

impl Format {
    /// Its name in flags and messages.
    pub fn name(self) -> &'static str {
        match self {
            Format::LeRobot => "lerobot",
            Format::Robomimic => "robomimic",
            Format::Aloha => "aloha",
        }
    }

    /// The feature a state classifier uses by default in this format.
    pub fn default_state_key(self) -> &'static str {
        match self {
            Format::LeRobot => crate::keys::STATE,
            Format::Robomimic => "actions",
            Format::Aloha => "observations/qpos",
        }
    }

    /// Parse a name (`lerobot`, `robomimic`, `aloha`).
    pub fn parse(s: &str) -> Option<Format> {
        match s.to_ascii_lowercase().as_str() {
            "lerobot" => Some(Format::LeRobot),
            "robomimic" => Some(Format::Robomimic),
            "aloha" | "act" => Some(Format::Aloha),
            _ => None,
        }
    }
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A numeric per-frame feature: its key, its width and the dtype it had on disk
/// (so writers can store it back the same way).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeatureSpec {
    /// The key.
    pub key: String,
    /// Values per frame.
    pub dims: usize,
    /// On-disk element type: `float32`, `float64`, `int64`, `bool`, ...
    pub dtype: String,
    /// LeRobot `names` (list, dict or null), carried through unchanged.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub names: Option<serde_json::Value>,
}

impl FeatureSpec {
    /// A float32 feature of `dims` values per frame.
    pub fn new(key: impl Into<String>, dims: usize) -> Self {
        FeatureSpec {
            key: key.into(),
            dims,
            dtype: "float32".into(),
            names: None,
        }
    }
}

/// A per-frame feature that is not a numeric vector (images, videos, strings,
/// 2-D+ arrays): not loaded, but listed by `inspect` and carried by writes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OtherFeature {
    /// The key.
    pub key: String,
    /// Its dtype.
    pub dtype: String,
    /// Its per-frame shape.
    pub shape: Vec<usize>,
}

/// One demonstration or rollout.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Episode {
    /// The episode's id in its source (`episode_index`, the N of `demo_N`, the i of
    /// `episode_{i}.hdf5`).
    pub source_index: i64,
    /// Number of frames.
    pub len: usize,
    /// Feature key → frames × dims values, row-major.
    pub features: BTreeMap<String, Vec<f32>>,
    /// Task description (LeRobot task string), if any.
    pub task: Option<String>,
    /// Success label (0 or 1) or a soft score in [0, 1], if known.
    pub success: Option<f32>,
    /// Which policy checkpoint produced this rollout, if it is one.
    pub checkpoint: Option<String>,
    /// Scripted strategy that produced the episode. Never used by the method;
    /// only to measure it.
    pub strategy: Option<String>,
}

impl Episode {
    /// The values of one feature.
    pub fn feature(&self, key: &str) -> Option<&[f32]> {
        self.features.get(key).map(|v| v.as_slice())
    }
}

/// A whole dataset, plus what is needed to write the same format back.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// The format it was read from (and is written back in).
    pub format: Format,
    /// Format version (`v3.0`, `v2.1`) where the format has one.
    pub version: Option<String>,
    /// Where it was read from; `None` for datasets built in memory.
    pub source: Option<PathBuf>,
    /// Frames per second, where known.
    pub fps: Option<f64>,
    /// Numeric per-frame features present in every episode, in source order.
    pub features: Vec<FeatureSpec>,
    /// Features present in the source but not loaded (see [`OtherFeature`]).
    pub other_features: Vec<OtherFeature>,
    /// The episodes, in source order.
    pub episodes: Vec<Episode>,
    /// Format-specific dataset attributes carried through writes
    /// (robomimic `env_args`, LeRobot `robot_type`, ...).
    pub attrs: BTreeMap<String, String>,
    /// What errors call a dataset that has no `source` file (e.g. `rollouts[2]`
    /// for arrays handed over from Python).
    pub label: Option<String>,
}

impl Dataset {
    /// An empty dataset of `format` with `features`.
    pub fn new(format: Format, features: Vec<FeatureSpec>) -> Self {
        Dataset {
            format,
            version: None,
            source: None,
            fps: None,
            features,
            other_features: Vec::new(),
            episodes: Vec::new(),
            attrs: BTreeMap::new(),
            label: None,
        }
    }

    /// Frames in all episodes.
    pub fn num_frames(&self) -> usize {
        self.episodes.iter().map(|e| e.len).sum()
    }

    /// The spec of feature `key`.
    pub fn feature_spec(&self, key: &str) -> Option<&FeatureSpec> {
        self.features.iter().find(|f| f.key == key)
    }

    /// Where the dataset came from, for messages: its file, else its label.
    pub fn origin(&self) -> PathBuf {
        self.source.clone().unwrap_or_else(|| {
            PathBuf::from(self.label.as_deref().unwrap_or("<in-memory dataset>"))
        })
    }

    /// Resolve feature keys to their total width, with an error naming the
    /// dataset and listing what it does have when a key is missing.
    pub fn feature_dims(&self, keys: &[String]) -> Result<usize> {
        let mut dims = 0;
        for key in keys {
            match self.feature_spec(key) {
                Some(spec) => dims += spec.dims,
                None => {
                    let have: Vec<&str> = self.features.iter().map(|f| f.key.as_str()).collect();
                    return Err(DataError::bad(
                        Location::file(self.origin()).field(key.clone()),
                        format!(
                            "no such numeric feature; this dataset has: {}",
                            have.join(", ")
                        ),
                    ));
                }
            }
        }
        Ok(dims)
    }

    /// The concatenation of `keys` for one episode, as frames × dims (row-major).
    pub fn episode_matrix(&self, episode: usize, keys: &[String]) -> Result<(Vec<f32>, usize)> {
        let dims = self.feature_dims(keys)?;
        let ep = &self.episodes[episode];
        let mut out = vec![0f32; ep.len * dims];
        let mut offset = 0;
        for key in keys {
            let d = self.feature_spec(key).map(|s| s.dims).unwrap_or(0);
            let values = ep.feature(key).ok_or_else(|| {
                DataError::bad(
                    Location::file(self.origin())
                        .episode(ep.source_index)
                        .field(key.clone()),
                    "feature missing in this episode",
                )
            })?;
            for t in 0..ep.len {
                out[t * dims + offset..t * dims + offset + d]
                    .copy_from_slice(&values[t * d..(t + 1) * d]);
            }
            offset += d;
        }
        Ok((out, dims))
    }

    /// Check internal consistency: every episode has every feature with
    /// `len × dims` finite values. Readers call this so downstream code can trust it.
    pub fn validate(&self) -> Result<()> {
        let origin = self.origin();
        if self.episodes.is_empty() {
            return Err(DataError::bad(
                Location::file(&origin),
                "the dataset has no episodes",
            ));
        }
        for ep in &self.episodes {
            for spec in &self.features {
                let at = || {
                    Location::file(&origin)
                        .episode(ep.source_index)
                        .field(spec.key.clone())
                };
                let values = ep
                    .feature(&spec.key)
                    .ok_or_else(|| DataError::bad(at(), "feature missing in this episode"))?;
                if values.len() != ep.len * spec.dims {
                    return Err(DataError::bad(
                        at(),
                        format!(
                            "expected {} frames × {} dims = {} values, found {}",
                            ep.len,
                            spec.dims,
                            ep.len * spec.dims,
                            values.len()
                        ),
                    ));
                }
                if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                    return Err(DataError::bad(
                        at(),
                        format!(
                            "non-finite value {} at frame {}, dim {}",
                            values[i],
                            i / spec.dims.max(1),
                            i % spec.dims.max(1)
                        ),
                    ));
                }
            }
            if let Some(s) = ep.success {
                if !(0.0..=1.0).contains(&s) || !s.is_finite() {
                    return Err(DataError::bad(
                        Location::file(&origin)
                            .episode(ep.source_index)
                            .field("success"),
                        format!("success label {s} is outside [0, 1]"),
                    ));
                }
            }
        }
        Ok(())
    }
}
