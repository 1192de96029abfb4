//! The base policy as a probe of the episodes it was trained on and the
//! ones it produced: each frame's training loss, and each episode's loss
//! gradient, sketched to a few hundred dimensions.
//!
//! Two curation signals read a trained policy rather than the states alone:
//! the per-demo loss (a demo the policy cannot fit is often one it cannot
//! imitate) and gradient similarity in the style of QoQ and CUPID (a demo is
//! good if a step on its loss lowers the loss of the successful rollouts
//! more than that of the failed ones). `demo-score-curate` turns what this
//! module measures into scores; it needs no LibTorch itself.
//!
//! **The sketch.** A full gradient has the policy's millions of parameters.
//! Each one is sent to one of `dims` buckets with a random sign (a
//! CountSketch, the sparse form of a random projection), which preserves
//! inner products in expectation at O(parameters) per gradient. Demos and
//! rollouts share one sketch, fixed by the seed.

use std::path::Path;

use demo_score_data::{DataError, Dataset};
use tch::{Device, Kind, Tensor};

use crate::model::Loaded;
use crate::rng::{seeded, Rng};
use crate::train::{batch, windows};

/// Salt of the sketch's stream (buckets and signs), apart from the noise's.
const SKETCH_SALT: u64 = 0x5ce7_c4e5_0a11_d1e5;

/// A loaded checkpoint that measures losses and sketched gradients.
pub struct Probe {
    policy: Loaded,
    /// Per trainable tensor: its elements' buckets and signs.
    sketch: Vec<(Tensor, Tensor)>,
    dims: usize,
    seed: u64,
}

impl Probe {
    /// The checkpoint in `dir` on `device`, with a gradient sketch of `dims`
    /// dimensions drawn from `seed`.
    pub fn load(dir: &Path, device: Device, dims: usize, seed: u64) -> Result<Probe, DataError> {
        let policy = Loaded::load_on(dir, device)?;
        let dims = dims.max(1);
        let mut rng = Rng::salted(seed, SKETCH_SALT);
        let sketch = policy
            .vs
            .trainable_variables()
            .iter()
            .map(|v| {
                let n = v.numel();
                let mut bucket = Vec::with_capacity(n);
                let mut sign = Vec::with_capacity(n);
                for _ in 0..n {
                    let x = rng.next_u64();
                    bucket.push(((x >> 1) % dims as u64) as i64);
                    sign.push(if x & 1 == 0 { 1f32 } else { -1f32 });
                }
                (
                    Tensor::from_slice(&bucket).to_device(device),
                    Tensor::from_slice(&sign).to_device(device),
                )
            })
            .collect();
        Ok(Probe {
            policy,
            sketch,
            dims,
            seed,
        })
    }

    /// The checkpoint's parameters in all (what the sketch compresses).
    pub fn parameters(&self) -> usize {
        self.sketch.iter().map(|(b, _)| b.numel()).sum()
    }

    /// Per listed episode of `ds`, per frame: the training loss of the
    /// window at that frame (dropout off), averaged over `draws` draws of
    /// the training noise (diffusion timesteps and noise; ACT's posterior).
    pub fn frame_losses(
        &self,
        ds: &Dataset,
        episodes: &[usize],
        draws: usize,
    ) -> Result<Vec<Vec<f32>>, DataError> {
        let meta = &self.policy.meta;
        let w = windows(ds, meta, None, None)?;
        let mut slot = vec![usize::MAX; ds.episodes.len()];
        for (i, &e) in episodes.iter().enumerate() {
            if let Some(s) = slot.get_mut(e) {
                *s = i;
            }
        }
        let mut sums: Vec<Vec<f64>> = episodes
            .iter()
            .map(|&e| vec![0.0; ds.episodes.get(e).map_or(0, |ep| ep.len)])
            .collect();
        let picks: Vec<usize> = (0..w.index.len())
            .filter(|&p| slot[w.index[p].0] != usize::MAX)
            .collect();
        let mut rng = seeded(self.seed);
        let draws = draws.max(1);
        tch::no_grad(|| {
            for _ in 0..draws {
                for chunk in picks.chunks(1024) {
                    let (b, _) = batch(&w, chunk, meta, self.policy.device, None);
                    let l = Vec::<f32>::try_from(
                        self.policy
                            .model
                            .per_sample_loss(&b, &mut rng, false)
                            .to_device(Device::Cpu),
                    )
                    .unwrap_or_default();
                    for (&p, v) in chunk.iter().zip(l) {
                        let (e, t) = w.index[p];
                        sums[slot[e]][t] += v as f64;
                    }
                }
            }
        });
        Ok(sums
            .into_iter()
            .map(|s| s.into_iter().map(|x| (x / draws as f64) as f32).collect())
            .collect())
    }

    /// Per listed episode of `ds`: the sketched gradient of its mean training
    /// loss over its first `prefix` frames (every frame when `None`), read
    /// from at most `max_windows` windows spread evenly over them, each
    /// `draws` times with its own draw of the training noise (a diffusion
    /// loss's gradient is mostly that noise for one draw). Each
    /// episode draws its noise from its own index, so a gradient does not
    /// depend on which other episodes are listed.
    pub fn gradients(
        &self,
        ds: &Dataset,
        episodes: &[usize],
        prefix: Option<usize>,
        max_windows: usize,
        draws: usize,
    ) -> Result<Vec<Vec<f32>>, DataError> {
        let meta = &self.policy.meta;
        let w = windows(ds, meta, None, None)?;
        // The windows are listed episode by episode, frame by frame.
        let mut first = vec![usize::MAX; ds.episodes.len()];
        let mut count = vec![0usize; ds.episodes.len()];
        for (p, &(e, _)) in w.index.iter().enumerate() {
            if first[e] == usize::MAX {
                first[e] = p;
            }
            count[e] += 1;
        }
        let vars = self.policy.vs.trainable_variables();
        let device = self.policy.device;
        let mut out = Vec::with_capacity(episodes.len());
        for &e in episodes {
            let (start, n) = match (first.get(e), count.get(e)) {
                (Some(&s), Some(&n)) if s != usize::MAX => (s, n),
                _ => {
                    out.push(vec![0.0; self.dims]);
                    continue;
                }
            };
            let n = prefix.map_or(n, |p| p.clamp(1, n));
            let take = max_windows.clamp(1, n);
            let picks: Vec<usize> = (0..draws.max(1))
                .flat_map(|_| (0..take).map(move |i| start + i * n / take))
                .collect();
            let (b, _) = batch(&w, &picks, meta, device, None);
            let mut rng = seeded(self.seed ^ (e as u64 + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15));
            for v in &vars {
                let mut g = v.grad();
                if g.defined() {
                    let _ = g.zero_();
                }
            }
            let loss = self
                .policy
                .model
                .per_sample_loss(&b, &mut rng, false)
                .mean(Kind::Float);
            loss.backward();
            let mut sketched = Tensor::zeros([self.dims as i64], (Kind::Float, device));
            tch::no_grad(|| {
                for (v, (bucket, sign)) in vars.iter().zip(&self.sketch) {
                    let g = v.grad();
                    if g.defined() {
                        sketched = sketched.index_add(0, bucket, &(g.view([-1]) * sign));
                    }
                }
            });
            out.push(
                Vec::<f32>::try_from(sketched.to_device(Device::Cpu))
                    .unwrap_or_else(|_| vec![0.0; self.dims]),
            );
        }
        Ok(out)
    }
}
