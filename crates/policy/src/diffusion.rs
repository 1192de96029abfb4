//! Diffusion Policy (low-dim): the denoiser network, DDIM sampling, and a
//! checkpoint acting step by step ([`Actor`]).

use std::collections::VecDeque;
use std::path::Path;

use serde::{Deserialize, Serialize};
use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use crate::normalize::MinMax;
use crate::rng::Rng;
use crate::schedule::{alphas_cumprod, ddim_timesteps};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DiffusionConfig {
    pub obs_horizon: usize,
    pub pred_horizon: usize,
    pub action_horizon: usize,
    pub train_timesteps: usize,
    pub inference_steps: usize,
    /// MLP denoiser hidden widths (the `cpu` preset).
    pub hidden: Vec<i64>,
    pub timestep_embedding: i64,
    pub lr: f64,
    pub weight_decay: f64,
    pub warmup_steps: usize,
    pub batch: usize,
    pub ema_power: f64,
    pub ema_max: f64,
}

impl DiffusionConfig {
    /// Small enough to train on two CPU cores in seconds. The learning rate is
    /// 10× Diffusion Policy's 1e-4 because this preset trains for thousands of
    /// steps, not hundreds of epochs.
    pub fn cpu() -> Self {
        DiffusionConfig {
            obs_horizon: 2,
            pred_horizon: 16,
            action_horizon: 8,
            train_timesteps: 100,
            inference_steps: 10,
            hidden: vec![256, 256, 256],
            timestep_embedding: 64,
            lr: 1e-3,
            weight_decay: 1e-6,
            warmup_steps: 500,
            batch: 256,
            ema_power: 0.75,
            ema_max: 0.9999,
        }
    }
}

/// Sizes fixed by the data: observation and action widths.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Shapes {
    pub obs_dims: usize,
    pub action_dims: usize,
}

/// The ε-prediction network: an MLP over [noisy action chunk, observation
/// history, sinusoidal timestep embedding], with Mish activations.
#[derive(Debug)]
pub struct MlpDenoiser {
    layers: Vec<nn::Linear>,
    temb: i64,
}

pub fn timestep_embedding(t: &Tensor, dims: i64) -> Tensor {
    let half = dims / 2;
    let freqs = (Tensor::arange(half, (Kind::Float, t.device()))
        * (-(10000f64.ln()) / (half - 1).max(1) as f64))
        .exp();
    let args = t.to_kind(Kind::Float).unsqueeze(-1) * freqs.unsqueeze(0);
    Tensor::cat(&[args.sin(), args.cos()], -1)
}

impl MlpDenoiser {
    pub fn new(p: &nn::Path, cfg: &DiffusionConfig, shapes: &Shapes) -> Self {
        let x = (cfg.pred_horizon * shapes.action_dims) as i64;
        let cond = (cfg.obs_horizon * shapes.obs_dims) as i64;
        let mut sizes = vec![x + cond + cfg.timestep_embedding];
        sizes.extend(&cfg.hidden);
        sizes.push(x);
        let layers = sizes
            .windows(2)
            .enumerate()
            .map(|(i, w)| nn::linear(p / "net" / i, w[0], w[1], Default::default()))
            .collect();
        MlpDenoiser {
            layers,
            temb: cfg.timestep_embedding,
        }
    }

    /// `x`: (B, H·A) noisy actions; `t`: (B) timesteps; `cond`: (B, To·O).
    pub fn forward(&self, x: &Tensor, t: &Tensor, cond: &Tensor) -> Tensor {
        let mut h = Tensor::cat(
            &[
                x.shallow_clone(),
                cond.shallow_clone(),
                timestep_embedding(t, self.temb),
            ],
            -1,
        );
        let last = self.layers.len() - 1;
        for (i, l) in self.layers.iter().enumerate() {
            h = l.forward(&h);
            if i != last {
                h = h.mish();
            }
        }
        h
    }
}

/// What a checkpoint folder holds besides the weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    pub policy: String,
    pub config: DiffusionConfig,
    pub shapes: Shapes,
    pub obs_keys: Vec<String>,
    pub action_key: String,
    pub obs_norm: MinMax,
    pub action_norm: MinMax,
    pub step: usize,
}

/// A checkpoint ready for inference.
pub struct Loaded {
    pub meta: CheckpointMeta,
    _vs: nn::VarStore,
    net: MlpDenoiser,
    alphas: Vec<f64>,
}

impl Loaded {
    pub fn load(dir: &Path) -> Result<Loaded, String> {
        let text = std::fs::read_to_string(dir.join("config.json"))
            .map_err(|e| format!("{}: {e}", dir.join("config.json").display()))?;
        let meta: CheckpointMeta = serde_json::from_str(&text)
            .map_err(|e| format!("{}: {e}", dir.join("config.json").display()))?;
        let mut vs = nn::VarStore::new(Device::Cpu);
        let net = MlpDenoiser::new(&vs.root(), &meta.config, &meta.shapes);
        vs.load(dir.join("model.safetensors"))
            .map_err(|e| format!("{}: {e}", dir.join("model.safetensors").display()))?;
        let alphas = alphas_cumprod(meta.config.train_timesteps);
        Ok(Loaded {
            meta,
            _vs: vs,
            net,
            alphas,
        })
    }

    /// DDIM-sample an action chunk (pred_horizon × action_dims, unnormalised)
    /// given the normalised observation history, with noise from `rng`.
    pub fn sample(&self, obs_history: &[f32], rng: &mut Rng) -> Vec<f32> {
        let c = &self.meta.config;
        let n = c.pred_horizon * self.meta.shapes.action_dims;
        let cond = Tensor::from_slice(obs_history).view([1, -1]);
        let mut x = Tensor::from_slice(&rng.normals(n)).view([1, n as i64]);
        let steps = ddim_timesteps(c.train_timesteps, c.inference_steps);
        let ratio = (c.train_timesteps / steps.len().max(1)) as i64;
        tch::no_grad(|| {
            for &t in &steps {
                let eps = self
                    .net
                    .forward(&x, &Tensor::from_slice(&[t as i64]), &cond);
                let a_t = self.alphas[t];
                let prev = t as i64 - ratio;
                let a_prev = if prev >= 0 {
                    self.alphas[prev as usize]
                } else {
                    1.0
                };
                let x0 = ((&x - &eps * (1.0 - a_t).sqrt()) / a_t.sqrt()).clamp(-1.0, 1.0);
                let eps = (&x - &x0 * a_t.sqrt()) / (1.0 - a_t).sqrt();
                x = &x0 * a_prev.sqrt() + eps * (1.0 - a_prev).sqrt();
            }
        });
        let mut out = Vec::<f32>::try_from(x.view([-1])).unwrap_or_else(|_| vec![0.0; n]);
        self.meta.action_norm.unnormalize(&mut out);
        out
    }
}

/// A checkpoint acting step by step: keeps the observation history and
/// executes `action_horizon` actions of each sampled chunk (those starting at
/// the current step, index obs_horizon − 1 of the chunk). Simulator-agnostic;
/// `demo-score-bench` adapts it to `demo_score_sim::Policy`.
pub struct Actor {
    policy: Loaded,
    history: VecDeque<Vec<f32>>,
    queue: VecDeque<Vec<f32>>,
    rng: Rng,
    seed_salt: u64,
}

impl Actor {
    pub fn new(policy: Loaded, seed_salt: u64) -> Actor {
        Actor {
            policy,
            history: VecDeque::new(),
            queue: VecDeque::new(),
            rng: Rng::new(seed_salt),
            seed_salt,
        }
    }

    /// Start an episode; the sampling noise of the episode follows from `seed`.
    pub fn reset(&mut self, seed: u64) {
        self.history.clear();
        self.queue.clear();
        self.rng = Rng::new(seed ^ self.seed_salt.rotate_left(17));
    }

    /// `obs`: the observation features concatenated (unnormalised).
    pub fn act(&mut self, obs: &[f32], action: &mut [f32]) {
        let meta = &self.policy.meta;
        let mut o: Vec<f32> = obs.iter().take(meta.shapes.obs_dims).copied().collect();
        meta.obs_norm.normalize(&mut o);
        if self.history.is_empty() {
            for _ in 0..meta.config.obs_horizon {
                self.history.push_back(o.clone());
            }
        } else {
            self.history.push_back(o);
            while self.history.len() > meta.config.obs_horizon {
                self.history.pop_front();
            }
        }
        if self.queue.is_empty() {
            let hist: Vec<f32> = self.history.iter().flatten().copied().collect();
            let chunk = self.policy.sample(&hist, &mut self.rng);
            let a = meta.shapes.action_dims;
            let start = meta.config.obs_horizon - 1;
            for k in start..(start + meta.config.action_horizon).min(meta.config.pred_horizon) {
                self.queue.push_back(chunk[k * a..(k + 1) * a].to_vec());
            }
        }
        if let Some(a) = self.queue.pop_front() {
            for (dst, v) in action.iter_mut().zip(a) {
                *dst = v;
            }
        }
    }

    pub fn meta(&self) -> &CheckpointMeta {
        &self.policy.meta
    }
}
