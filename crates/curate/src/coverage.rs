//! Are the demos inside what the classifier saw? A Demo-SCORE score is only
//! evidence where the demo's states resemble the rollouts the classifier was
//! trained on; elsewhere it is extrapolation, and a small MLP extrapolates
//! with confidence. (On ALOHA, an ACT that blends two strategies never visits
//! the unreliable strategy's states, and the classifier scores those demos
//! *high*.) This module measures, per demo, how much of it lies outside the
//! rollouts, so that the CLI can say so instead of failing silently.
//!
//! The yardstick comes from the rollouts themselves: for a sample of rollout
//! frames, the distance to the nearest frame of *another* rollout, in
//! standardised units (per-dimension mean and standard deviation of the
//! rollouts). Its `quantile` (0.99) is the radius; a demo frame farther than
//! that from every rollout frame is outside. Sampling is by fixed strides, so
//! the result is deterministic without a seed.

use rayon::prelude::*;
use serde::Serialize;

use crate::features::{Normalizer, StateMatrix};
use crate::lanes;

/// At most this many rollout frames are searched (strided over all of them).
const MAX_REFERENCE: usize = 12_000;
/// At most this many frames of each demo are tested (strided).
const FRAMES_PER_DEMO: usize = 48;
/// A demo is extrapolated when more than this fraction of its tested frames
/// lie outside the rollouts.
pub const EXTRAPOLATED_FRACTION: f32 = 0.5;
/// Quantile of the rollouts' own nearest-other-rollout distances used as the
/// radius.
pub const QUANTILE: f32 = 0.99;

/// How far each demo lies from the chosen classifier's training rollouts.
#[derive(Debug, Clone, Serialize)]
pub struct Coverage {
    /// Distance (standardised units) within which 99% of rollout frames have
    /// a frame of another rollout.
    pub radius: f32,
    /// Per demo: fraction of its tested frames farther than `radius` from
    /// every rollout frame.
    pub outside: Vec<f32>,
    /// Median distance of a rollout frame to another rollout: the scale of
    /// `distance`.
    pub typical: f32,
    /// Per demo: median nearest-rollout distance over its tested frames, in
    /// units of `typical` (about 1: as close as one rollout is to the others).
    pub distance: Vec<f32>,
}

impl Coverage {
    /// Per demo: whether over half its frames lie outside the rollouts (scored by extrapolation).
    pub fn extrapolated(&self) -> Vec<bool> {
        self.outside
            .iter()
            .map(|&f| f > EXTRAPOLATED_FRACTION)
            .collect()
    }
}

/// Strided rows of `m`: (values, episode of each row).
fn sample(m: &StateMatrix, per_episode: Option<usize>, total: usize) -> (Vec<f32>, Vec<usize>) {
    let d = m.dims;
    let frames = m.frames();
    let global_stride = frames.div_ceil(total.max(1)).max(1);
    let mut values = Vec::new();
    let mut episodes = Vec::new();
    for e in 0..m.episodes() {
        let len = m.episode_len(e);
        let stride = match per_episode {
            Some(k) => len.div_ceil(k.max(1)).max(1),
            None => global_stride,
        };
        let rows = m.episode(e);
        for t in (0..len).step_by(stride) {
            values.extend_from_slice(&rows[t * d..(t + 1) * d]);
            episodes.push(e);
        }
    }
    (values, episodes)
}

/// Distances (not squared) from each of `queries`' rows to the nearest
/// reference row, skipping each query's own episode where given; in parallel.
fn nearest(
    refs: &lanes::Neighbours,
    queries: &[f32],
    d: usize,
    skip: &[Option<usize>],
) -> Vec<f32> {
    const CHUNK: usize = 64;
    let mut out = vec![0f32; skip.len()];
    out.par_chunks_mut(CHUNK)
        .zip(queries.par_chunks(CHUNK * d))
        .zip(skip.par_chunks(CHUNK))
        .for_each(|((o, q), s)| lanes::nearest_sq(refs, q, s, o));
    out.iter_mut().for_each(|x| *x = x.sqrt());
    out
}

fn median(v: &mut [f32]) -> f32 {
    if v.is_empty() {
        return f32::NAN;
    }
    v.sort_by(f32::total_cmp);
    v[v.len() / 2]
}

/// Coverage of `demos` by `rollouts` (the classifier's training rollouts,
/// in the classifier's feature space). Needs rollouts from ≥ 2 episodes.
pub fn coverage(demos: &StateMatrix, rollouts: &StateMatrix) -> Coverage {
    let d = demos.dims;
    let norm = Normalizer::fit(d, [rollouts]);
    let (mut refs, ref_eps) = sample(rollouts, None, MAX_REFERENCE);
    norm.apply_rows(&mut refs);
    // The yardstick: each sampled rollout frame against the other rollouts.
    let packed = lanes::Neighbours::new(&refs, d, &ref_eps);
    let own_eps: Vec<Option<usize>> = ref_eps.iter().map(|&e| Some(e)).collect();
    let mut own = nearest(&packed, &refs, d, &own_eps);
    own.retain(|x| x.is_finite());
    own.sort_by(f32::total_cmp);
    let quantile = |q: f32| {
        if own.is_empty() {
            f32::INFINITY
        } else {
            let i = ((own.len() - 1) as f32 * q).round() as usize;
            own[i.min(own.len() - 1)].max(1e-6)
        }
    };
    let (radius, typical) = (quantile(QUANTILE), quantile(0.5));

    let (mut qs, q_eps) = sample(demos, Some(FRAMES_PER_DEMO), usize::MAX);
    norm.apply_rows(&mut qs);
    let dist = nearest(&packed, &qs, d, &vec![None; q_eps.len()]);
    let mut per_demo: Vec<Vec<f32>> = vec![Vec::new(); demos.episodes()];
    for (x, &e) in dist.iter().zip(&q_eps) {
        per_demo[e].push(*x);
    }
    let outside = per_demo
        .iter()
        .map(|v| v.iter().filter(|&&x| x > radius).count() as f32 / v.len().max(1) as f32)
        .collect();
    let distance = per_demo.iter_mut().map(|v| median(v) / typical).collect();
    Coverage {
        radius,
        typical,
        outside,
        distance,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Episodes of `len` frames along a line at height `y`, jittered.
    fn matrix(eps: &[(f32, f32)], len: usize) -> StateMatrix {
        let mut values = Vec::new();
        let mut offsets = vec![0];
        for (k, &(y, jitter)) in eps.iter().enumerate() {
            for t in 0..len {
                let wobble = ((t * 7 + k * 13) % 11) as f32 / 11.0 - 0.5;
                values.push(t as f32 / len as f32);
                values.push(y + jitter * wobble);
            }
            offsets.push(offsets[k] + len);
        }
        StateMatrix {
            dims: 2,
            values,
            offsets,
        }
    }

    #[test]
    fn demos_inside_the_rollouts_are_covered_and_far_ones_are_not() {
        // Rollouts spread over y ∈ [0, 1]; one demo among them, one at y = 5.
        let rollouts = matrix(
            &(0..20).map(|k| (k as f32 / 20.0, 0.05)).collect::<Vec<_>>(),
            50,
        );
        let demos = matrix(&[(0.52, 0.05), (5.0, 0.05)], 50);
        let c = coverage(&demos, &rollouts);
        assert!(c.radius.is_finite() && c.radius > 0.0);
        assert!(c.outside[0] < 0.1, "inside demo: {:?}", c.outside);
        assert!(c.outside[1] > 0.9, "far demo: {:?}", c.outside);
        assert!(c.typical > 0.0 && c.typical <= c.radius);
        assert!(c.distance[1] > 5.0 * c.distance[0].max(0.1));
        assert_eq!(c.extrapolated(), vec![false, true]);
    }
}
