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
    /// Temporal ensembling: (step the chunk was predicted at, chunk).
    chunks: VecDeque<(usize, Vec<f32>)>,
    step: usize,
    rng: Rng,
    seed_salt: u64,
}

impl Actor {
    pub fn new(policy: Loaded, seed_salt: u64) -> Actor {
        Actor {
            policy,
            history: VecDeque::new(),
            queue: VecDeque::new(),
            chunks: VecDeque::new(),
            step: 0,
            rng: Rng::new(seed_salt),
            seed_salt,
        }
    }

    /// Start an episode; the sampling noise of the episode follows from `seed`.
    pub fn reset(&mut self, seed: u64) {
        self.history.clear();
        self.queue.clear();
        self.chunks.clear();
        self.step = 0;
        self.rng = Rng::new(seed ^ self.seed_salt.rotate_left(17));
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
                let chunk = self.policy.sample(&hist, &mut self.rng);
                let end = (start + meta.config.action_horizon()).min(horizon);
                for k in start..end {
                    self.queue.push_back(chunk[k * a..(k + 1) * a].to_vec());
                }
            }
            if let Some(next) = self.queue.pop_front() {
                for (dst, v) in action.iter_mut().zip(next) {
                    *dst = v;
                }
            }
        }
        self.step += 1;
    }

    pub fn meta(&self) -> &CheckpointMeta {
        &self.policy.meta
    }
}
