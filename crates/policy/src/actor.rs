//! A checkpoint acting step by step, simulator-agnostic (`demo-score-bench`
//! adapts it to `demo_score_sim::Policy`).

use std::collections::VecDeque;

use crate::config::PolicyConfig;
use crate::model::{CheckpointMeta, Loaded};
use crate::rng::Rng;

/// Keeps the observation history and executes `action_horizon` actions of
/// each sampled chunk (those starting at the current step: index To − 1 of a
/// diffusion chunk, 0 of an ACT chunk), or, with ACT's temporal ensembling,
/// predicts every step and averages the chunks that cover it.
pub struct Actor {
    policy: Loaded,
    history: VecDeque<Vec<f32>>,
    queue: VecDeque<Vec<f32>>,
    /// The chunk being executed (coherent sampling compares the next with it).
    last_chunk: Option<Vec<f32>>,
    /// Temporal ensembling: (step the chunk was predicted at, chunk).
    chunks: VecDeque<(usize, Vec<f32>)>,
    step: usize,
    rng: Rng,
    seed_salt: u64,
}

impl Actor {
    /// Act with `policy`; `seed_salt` separates this actor's sampling noise from others'.
    pub fn new(policy: Loaded, seed_salt: u64) -> Actor {
        Actor {
            policy,
            history: VecDeque::new(),
            queue: VecDeque::new(),
            last_chunk: None,
            chunks: VecDeque::new(),
            step: 0,
            rng: crate::rng::seeded(seed_salt),
            seed_salt,
        }
    }

    /// Start an episode; the sampling noise of the episode follows from `seed`.
    pub fn reset(&mut self, seed: u64) {
        self.history.clear();
        self.queue.clear();
        self.last_chunk = None;
        self.chunks.clear();
        self.step = 0;
        self.rng = crate::rng::seeded(seed ^ self.seed_salt.rotate_left(17));
    }

    fn ensemble_coeff(&self) -> Option<f64> {
        match &self.policy.meta.config {
            PolicyConfig::Act(c) => c.temporal_ensemble_coeff,
            PolicyConfig::Diffusion(_) => None,
        }
    }

    /// `obs`: the observation features concatenated (unnormalised).
    pub fn act(&mut self, obs: &[f32], action: &mut [f32]) {
        let meta = &self.policy.meta;
        let mut o: Vec<f32> = obs.iter().take(meta.shapes.obs_dims).copied().collect();
        meta.obs_norm.normalize(&mut o);
        if meta.success_flag {
            o.push(1.0); // condition on success at evaluation
        }
        let to = meta.config.obs_horizon();
        if self.history.is_empty() {
            for _ in 0..to {
                self.history.push_back(o.clone());
            }
        } else {
            self.history.push_back(o);
            while self.history.len() > to {
                self.history.pop_front();
            }
        }
        let a = meta.shapes.action_dims;
        let horizon = meta.config.pred_horizon();
        let start = to - 1;
        if let Some(coeff) = self.ensemble_coeff() {
            let hist: Vec<f32> = self.history.iter().flatten().copied().collect();
            let chunk = self.policy.sample(&hist, &mut self.rng);
            self.chunks.push_back((self.step, chunk));
            while self
                .chunks
                .front()
                .is_some_and(|(t, _)| t + horizon <= self.step)
            {
                self.chunks.pop_front();
            }
            let mut acc = vec![0f64; a];
            let mut total = 0f64;
            for (i, (t, chunk)) in self.chunks.iter().enumerate() {
                let k = self.step - t;
                let w = (-coeff * i as f64).exp();
                for (s, v) in acc.iter_mut().zip(&chunk[k * a..(k + 1) * a]) {
                    *s += w * *v as f64;
                }
                total += w;
            }
            for (dst, s) in action.iter_mut().zip(acc) {
                *dst = (s / total) as f32;
            }
        } else {
            if self.queue.is_empty() {
                let hist: Vec<f32> = self.history.iter().flatten().copied().collect();
                let executed = meta.config.action_horizon();
                let k = meta.config.coherent_samples();
                let chunk = match self.last_chunk.take() {
                    Some(prev) if k > 1 => {
                        let candidates = self.policy.sample_many(&hist, k, &mut self.rng);
                        most_coherent(candidates, &prev, executed, a)
                    }
                    _ => self.policy.sample(&hist, &mut self.rng),
                };
                let end = (start + executed).min(horizon);
                for k in start..end {
                    self.queue.push_back(chunk[k * a..(k + 1) * a].to_vec());
                }
                self.last_chunk = Some(chunk);
            }
            if let Some(next) = self.queue.pop_front() {
                for (dst, v) in action.iter_mut().zip(next) {
                    *dst = v;
                }
            }
        }
        self.step += 1;
    }

    /// The checkpoint's metadata.
    pub fn meta(&self) -> &CheckpointMeta {
        &self.policy.meta
    }
}

/// The candidate whose actions agree best (least squared difference) with
/// what `prev`, sampled `shift` steps earlier, planned for the same steps:
/// candidate index j is prev's index j + shift. Each chunk is H × `a`.
fn most_coherent(candidates: Vec<Vec<f32>>, prev: &[f32], shift: usize, a: usize) -> Vec<f32> {
    let cost = |c: &[f32]| -> f64 {
        c.iter()
            .zip(prev.iter().skip(shift * a))
            .map(|(x, y)| ((x - y) as f64).powi(2))
            .sum()
    };
    candidates
        .into_iter()
        .map(|c| (cost(&c), c))
        .min_by(|x, y| x.0.total_cmp(&y.0))
        .map(|(_, c)| c)
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::most_coherent;

    #[test]
    fn the_most_coherent_chunk_continues_the_previous_plan() {
        // H = 4, a = 1, shift 2: prev planned 5, 6 for the candidates' steps 0, 1.
        let prev = vec![1.0, 2.0, 5.0, 6.0];
        let switch = vec![-5.0, -6.0, -7.0, -8.0];
        let keep = vec![5.1, 6.2, 7.0, 8.0];
        let near_miss = vec![4.0, 7.0, 7.0, 8.0];
        let got = most_coherent(vec![switch, keep.clone(), near_miss], &prev, 2, 1);
        assert_eq!(got, keep);
    }
}
