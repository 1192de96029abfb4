//! One interface over both policy classes, and the checkpoints they live in.

use demo_score_data::{DataError, Location};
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
    /// Observation width (the concatenated `obs_keys`).
    pub obs_dims: usize,
    /// Action width.
    pub action_dims: usize,
}

/// A training batch, normalised. `obs`: (B, To·C) where C = obs_dims (+1 with
/// the success flag); `actions`: (B, H·A); `is_pad`: (B, H), true for actions
/// past the episode's end (repeated last action).
pub struct Batch {
    /// Observation history, (B, To·C).
    pub obs: Tensor,
    /// Action chunk, (B, H·A).
    pub actions: Tensor,
    /// Padding mask of the chunk, (B, H).
    pub is_pad: Tensor,
}

/// A policy network of either class.
#[derive(Debug)]
pub enum Model {
    /// Diffusion Policy.
    Diffusion(Box<DiffusionModel>),
    /// ACT.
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
    pub fn sample(&self, obs: &Tensor, noise: &mut dyn crate::rng::Noise) -> Tensor {
        match self {
            Model::Diffusion(m) => m.sample(obs, noise),
            Model::Act(m) => m.sample(obs, noise),
        }
    }
}

/// What a checkpoint folder holds besides the weights (`config.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// The policy's config.
    pub config: PolicyConfig,
    /// Observation and action widths.
    pub shapes: Shapes,
    /// Observation feature keys, in input order.
    pub obs_keys: Vec<String>,
    /// The action feature key.
    pub action_key: String,
    /// Observation normalisation.
    pub obs_norm: MinMax,
    /// Action normalisation.
    pub action_norm: MinMax,
    /// The network reads one more input, the episode's success flag (the
    /// return-conditioned baseline); acting sets it to 1.
    #[serde(default)]
    pub success_flag: bool,
    /// The training step this checkpoint was saved at.
    pub step: usize,
}

impl CheckpointMeta {
    /// Width of the network's conditioning input (observations + the success flag).
    pub fn cond_dims(&self) -> usize {
        self.shapes.obs_dims + self.success_flag as usize
    }
}

/// `auto` picks CUDA when LibTorch sees a GPU.
pub fn parse_device(s: &str) -> Result<Device, DataError> {
    match s {
        "cpu" => Ok(Device::Cpu),
        "cuda" => {
            if tch::Cuda::is_available() {
                Ok(Device::Cuda(0))
            } else {
                Err(DataError::bad(Location::file("--device"), "cuda: LibTorch sees no CUDA device (no GPU visible, or this build links the CPU-only LibTorch: `make cuda` relinks against the CUDA wheel)"))
            }
        }
        "auto" => Ok(Device::cuda_if_available()),
        other => Err(DataError::bad(
            Location::file("--device"),
            format!("unknown device {other:?} (cpu, cuda, auto)"),
        )),
    }
}

/// A checkpoint ready for inference.
pub struct Loaded {
    /// Its config.json.
    pub meta: CheckpointMeta,
    pub(crate) vs: nn::VarStore,
    pub(crate) model: Model,
    pub(crate) device: Device,
}

impl Loaded {
    /// Load the checkpoint in `dir` on the CPU.
    ///
    /// A folder that is not a checkpoint, or one whose files do not match
    /// its config, is bad input naming the file.
    pub fn load(dir: &Path) -> Result<Loaded, DataError> {
        Loaded::load_on(dir, Device::Cpu)
    }

    /// Load the checkpoint in `dir` on `device`.
    pub fn load_on(dir: &Path, device: Device) -> Result<Loaded, DataError> {
        let cfg_path = dir.join("config.json");
        let at = |path: &Path, e: &dyn std::fmt::Display| {
            DataError::bad(Location::file(path), e.to_string())
        };
        let text = std::fs::read_to_string(&cfg_path).map_err(|e| at(&cfg_path, &e))?;
        let meta: CheckpointMeta = serde_json::from_str(&text).map_err(|e| at(&cfg_path, &e))?;
        let mut vs = nn::VarStore::new(device);
        let model = Model::new(
            &vs.root(),
            &meta.config,
            meta.cond_dims(),
            meta.shapes.action_dims,
        )
        .map_err(|e| at(&cfg_path, &e))?;
        let weights = dir.join("model.safetensors");
        vs.load(&weights).map_err(|e| at(&weights, &e))?;
        Ok(Loaded {
            meta,
            vs,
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
        self.sample_rows(&[(obs_history, k)], rng).swap_remove(0)
    }

    /// For each `(history, k)`, `k` chunks for that observation history: one
    /// network call for all of them, the noise for each group of rows from
    /// `noise` in order (several episodes batched: [`crate::rng::PerEpisode`]).
    pub fn sample_rows(
        &self,
        requests: &[(&[f32], usize)],
        noise: &mut dyn crate::rng::Noise,
    ) -> Vec<Vec<Vec<f32>>> {
        let rows: usize = requests.iter().map(|r| r.1).sum();
        if rows == 0 {
            return requests.iter().map(|_| Vec::new()).collect();
        }
        let mut flat_cond = Vec::new();
        for (hist, k) in requests {
            for _ in 0..*k {
                flat_cond.extend_from_slice(hist);
            }
        }
        let cond = Tensor::from_slice(&flat_cond)
            .view([rows as i64, -1])
            .to_device(self.device);
        let x = self.model.sample(&cond, noise).to_device(Device::Cpu);
        let n = self.meta.config.pred_horizon() * self.meta.shapes.action_dims;
        let flat = Vec::<f32>::try_from(x.view([-1])).unwrap_or_else(|_| vec![0.0; n * rows]);
        let mut chunks = flat.chunks(n).map(|c| {
            let mut out = c.to_vec();
            self.meta.action_norm.unnormalize(&mut out);
            out
        });
        requests
            .iter()
            .map(|(_, k)| chunks.by_ref().take(*k).collect())
            .collect()
    }
}
