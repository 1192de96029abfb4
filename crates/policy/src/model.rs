//! One interface over both policy classes, and the checkpoints they live in.

use std::path::Path;

use serde::{Deserialize, Serialize};
use tch::{nn, Device, Tensor};

use crate::act::ActModel;
use crate::config::PolicyConfig;
use crate::diffusion::DiffusionModel;
use crate::normalize::MinMax;
use crate::rng::Rng;

/// Sizes fixed by the data: observation and action widths.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Shapes {
    pub obs_dims: usize,
    pub action_dims: usize,
}

/// A training batch, normalised. `obs`: (B, To·C) where C = obs_dims (+1 with
/// the success flag); `actions`: (B, H·A); `is_pad`: (B, H), true for actions
/// past the episode's end (repeated last action).
pub struct Batch {
    pub obs: Tensor,
    pub actions: Tensor,
    pub is_pad: Tensor,
}

#[derive(Debug)]
pub enum Model {
    Diffusion(Box<DiffusionModel>),
    Act(Box<ActModel>),
}

impl Model {
    /// `cond_dims`: per-frame observation width the network reads (with flag).
    pub fn new(
        p: &nn::Path,
        cfg: &PolicyConfig,
        cond_dims: usize,
        action_dims: usize,
    ) -> Result<Model, String> {
        Ok(match cfg {
            PolicyConfig::Diffusion(c) => Model::Diffusion(Box::new(DiffusionModel::new(
                p,
                c,
                c.obs_horizon * cond_dims,
                action_dims,
            )?)),
            PolicyConfig::Act(c) => {
                Model::Act(Box::new(ActModel::new(p, c, cond_dims, action_dims)?))
            }
        })
    }

    /// Loss per sample, (B). `train` enables dropout.
    pub fn per_sample_loss(&self, batch: &Batch, rng: &mut Rng, train: bool) -> Tensor {
        match self {
            Model::Diffusion(m) => m.per_sample_loss(&batch.actions, &batch.obs, rng),
            Model::Act(m) => {
                m.per_sample_loss(&batch.actions, &batch.obs, &batch.is_pad, rng, train)
            }
        }
    }

    /// Normalised action chunks (B, H·A) for observations (B, To·C).
    pub fn sample(&self, obs: &Tensor, rng: &mut Rng) -> Tensor {
        match self {
            Model::Diffusion(m) => m.sample(obs, rng),
            Model::Act(m) => m.sample(obs, rng),
        }
    }
}

/// What a checkpoint folder holds besides the weights (`config.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    pub config: PolicyConfig,
    pub shapes: Shapes,
    pub obs_keys: Vec<String>,
    pub action_key: String,
    pub obs_norm: MinMax,
    pub action_norm: MinMax,
    /// The network reads one more input, the episode's success flag (the
    /// return-conditioned baseline); acting sets it to 1.
    #[serde(default)]
    pub success_flag: bool,
    pub step: usize,
}

impl CheckpointMeta {
    pub fn cond_dims(&self) -> usize {
        self.shapes.obs_dims + self.success_flag as usize
    }
}

/// `auto` picks CUDA when LibTorch sees a GPU.
pub fn parse_device(s: &str) -> Result<Device, String> {
    match s {
        "cpu" => Ok(Device::Cpu),
        "cuda" => {
            if tch::Cuda::is_available() {
                Ok(Device::Cuda(0))
            } else {
                Err("--device cuda: LibTorch sees no CUDA device (no GPU visible, or this build links the CPU-only LibTorch: `make cuda` relinks against the CUDA wheel)".into())
            }
        }
        "auto" => Ok(Device::cuda_if_available()),
        other => Err(format!("unknown device {other:?} (cpu, cuda, auto)")),
    }
}

/// A checkpoint ready for inference.
pub struct Loaded {
    pub meta: CheckpointMeta,
    _vs: nn::VarStore,
    model: Model,
    device: Device,
}

impl Loaded {
    pub fn load(dir: &Path) -> Result<Loaded, String> {
        Loaded::load_on(dir, Device::Cpu)
    }

    pub fn load_on(dir: &Path, device: Device) -> Result<Loaded, String> {
        let cfg_path = dir.join("config.json");
        let text = std::fs::read_to_string(&cfg_path)
            .map_err(|e| format!("{}: {e}", cfg_path.display()))?;
        let meta: CheckpointMeta =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", cfg_path.display()))?;
        let mut vs = nn::VarStore::new(device);
        let model = Model::new(
            &vs.root(),
            &meta.config,
            meta.cond_dims(),
            meta.shapes.action_dims,
        )
        .map_err(|e| format!("{}: {e}", cfg_path.display()))?;
        let weights = dir.join("model.safetensors");
        vs.load(&weights)
            .map_err(|e| format!("{}: {e}", weights.display()))?;
        Ok(Loaded {
            meta,
            _vs: vs,
            model,
            device,
        })
    }

    /// Sample an action chunk (H × A, unnormalised) given the normalised
    /// observation history (To × C, flag included), with noise from `rng`.
    pub fn sample(&self, obs_history: &[f32], rng: &mut Rng) -> Vec<f32> {
        self.sample_many(obs_history, 1, rng).swap_remove(0)
    }

    /// `k` chunks for the same observation history, drawn in one batch.
    pub fn sample_many(&self, obs_history: &[f32], k: usize, rng: &mut Rng) -> Vec<Vec<f32>> {
        let k = k.max(1);
        let cond = Tensor::from_slice(obs_history)
            .view([1, -1])
            .repeat([k as i64, 1])
            .to_device(self.device);
        let x = self.model.sample(&cond, rng).to_device(Device::Cpu);
        let n = self.meta.config.pred_horizon() * self.meta.shapes.action_dims;
        let flat = Vec::<f32>::try_from(x.view([-1])).unwrap_or_else(|_| vec![0.0; n * k]);
        flat.chunks(n)
            .map(|c| {
                let mut out = c.to_vec();
                self.meta.action_norm.unnormalize(&mut out);
                out
            })
            .collect()
    }
}
