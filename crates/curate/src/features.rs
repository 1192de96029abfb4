//! Classifier inputs: chosen features concatenated per frame, checked for
//! identical widths across demos and every rollout set, optionally standardised
//! with statistics of the training rollouts.

use demo_score_data::{DataError, Dataset, Location};
use serde::{Deserialize, Serialize};

/// All frames of a dataset as one matrix, with episode boundaries.
#[derive(Debug, Clone)]
pub struct StateMatrix {
    /// Width of one frame.
    pub dims: usize,
    /// frames × dims, episodes back to back
    pub values: Vec<f32>,
    /// `offsets[e]..offsets[e+1]` are episode e's frames
    pub offsets: Vec<usize>,
}

impl StateMatrix {
    /// The frames of `ds`, the features `keys` concatenated.
    pub fn from_dataset(ds: &Dataset, keys: &[String]) -> Result<StateMatrix, DataError> {
        let dims = ds.feature_dims(keys)?;
        let mut values = Vec::with_capacity(ds.num_frames() * dims);
        let mut offsets = vec![0];
        for e in 0..ds.episodes.len() {
            let (m, _) = ds.episode_matrix(e, keys)?;
            values.extend_from_slice(&m);
            offsets.push(offsets[e] + ds.episodes[e].len);
        }
        Ok(StateMatrix {
            dims,
            values,
            offsets,
        })
    }

    /// Number of episodes.
    pub fn episodes(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Number of frames.
    pub fn frames(&self) -> usize {
        *self.offsets.last().unwrap_or(&0)
    }

    /// Episode `e`'s frames, row-major.
    pub fn episode(&self, e: usize) -> &[f32] {
        &self.values[self.offsets[e] * self.dims..self.offsets[e + 1] * self.dims]
    }

    /// Episode `e`'s frame count.
    pub fn episode_len(&self, e: usize) -> usize {
        self.offsets[e + 1] - self.offsets[e]
    }
}

/// Check that `keys` have the same widths in `other` as in `reference`.
pub fn check_same_dims(
    reference: &Dataset,
    other: &Dataset,
    keys: &[String],
) -> Result<(), DataError> {
    for key in keys {
        let a = reference.feature_spec(key).map(|s| s.dims);
        let b = other.feature_spec(key).map(|s| s.dims);
        if let (Some(a), Some(b)) = (a, b) {
            if a != b {
                return Err(DataError::bad(
                    Location::file(other.origin()).field(key.clone()),
                    format!(
                        "has {b} dims here but {a} in {}",
                        reference
                            .source
                            .as_ref()
                            .map(|p| p.display().to_string())
                            .unwrap_or_default()
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// Per-dim standardisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    /// Per-dimension mean.
    pub mean: Vec<f32>,
    /// Per-dimension standard deviation (floored, never 0).
    pub std: Vec<f32>,
}

impl Normalizer {
    /// Fit on every frame of `sets`.
    pub fn fit<'a>(dims: usize, sets: impl IntoIterator<Item = &'a StateMatrix>) -> Normalizer {
        let mut sum = vec![0f64; dims];
        let mut sq = vec![0f64; dims];
        let mut n = 0usize;
        for s in sets {
            for row in s.values.chunks_exact(dims) {
                for d in 0..dims {
                    sum[d] += row[d] as f64;
                    sq[d] += (row[d] as f64).powi(2);
                }
                n += 1;
            }
        }
        let n = n.max(1) as f64;
        let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
        let std = sq
            .iter()
            .zip(&mean)
            .map(|(q, m)| {
                let s = (q / n - m * m).max(0.0).sqrt();
                if s < 1e-6 {
                    1.0
                } else {
                    s as f32
                }
            })
            .collect();
        Normalizer {
            mean: mean.iter().map(|&m| m as f32).collect(),
            std,
        }
    }

    /// Standardise `s` in place.
    pub fn apply(&self, s: &mut StateMatrix) {
        self.apply_rows(&mut s.values);
    }

    /// Standardise rows laid out back to back.
    pub fn apply_rows(&self, values: &mut [f32]) {
        let d = self.mean.len();
        for row in values.chunks_exact_mut(d) {
            for ((v, m), sd) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *v = (*v - m) / sd;
            }
        }
    }
}
