//! Min-max normalisation of observations and actions to [−1, 1]
//! (Diffusion Policy's convention), stored in every checkpoint.

use serde::{Deserialize, Serialize};

/// Min–max normalisation of each dimension to [−1, 1].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MinMax {
    /// Per-dimension minimum.
    pub min: Vec<f32>,
    /// Per-dimension maximum.
    pub max: Vec<f32>,
}

impl MinMax {
    /// Fit on rows of `dims` values.
    pub fn fit(values: &[f32], dims: usize) -> MinMax {
        let mut min = vec![f32::INFINITY; dims];
        let mut max = vec![f32::NEG_INFINITY; dims];
        for row in values.chunks_exact(dims) {
            for ((lo, hi), &v) in min.iter_mut().zip(max.iter_mut()).zip(row) {
                *lo = lo.min(v);
                *hi = hi.max(v);
            }
        }
        MinMax { min, max }
    }

    fn range(&self, d: usize) -> f32 {
        let r = self.max[d] - self.min[d];
        // A constant dimension maps to 0 instead of dividing by zero.
        if r.abs() < 1e-6 {
            2.0
        } else {
            r
        }
    }

    /// Map `x` (rows of this width) into [−1, 1], in place.
    pub fn normalize(&self, x: &mut [f32]) {
        let dims = self.min.len();
        for row in x.chunks_exact_mut(dims) {
            for (d, v) in row.iter_mut().enumerate() {
                *v = 2.0 * (*v - self.min[d]) / self.range(d) - 1.0;
            }
        }
    }

    /// Map normalised `x` back, in place.
    pub fn unnormalize(&self, x: &mut [f32]) {
        let dims = self.min.len();
        for row in x.chunks_exact_mut(dims) {
            for (d, v) in row.iter_mut().enumerate() {
                *v = (*v + 1.0) / 2.0 * self.range(d) + self.min[d];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_to_unit_box_and_back() {
        let data = vec![0.0, 10.0, 2.0, 20.0, 1.0, 15.0];
        let n = MinMax::fit(&data, 2);
        let mut x = data.clone();
        n.normalize(&mut x);
        assert_eq!(x, vec![-1.0, -1.0, 1.0, 1.0, 0.0, 0.0]);
        n.unnormalize(&mut x);
        assert!(x.iter().zip(&data).all(|(a, b)| (a - b).abs() < 1e-5));
    }
}
