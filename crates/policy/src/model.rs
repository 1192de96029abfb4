//! One interface over both policy classes, and the checkpoints they live in.

use demo_score_data::{DataError, Location};
use std::path::Path;

use serde::{Deserialize, Serialize};
use tch::nn::{self, Module};
use tch::{Device, Tensor};

use crate::act::ActModel;
use crate::config::PolicyConfig;
use crate::diffusion::DiffusionModel;
use crate::normalize::MinMax;
use crate::rng::Rng;
use crate::vision::{sinusoidal_2d, to_input, ImageEncoder, ImageNorm, SpatialSoftmax};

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
/// past the episode's end (repeated last action); `images`: (B·To, 3, h, w),
/// the camera's cropped, normalised frames, for a policy that sees one.
pub struct Batch {
    /// Observation history, (B, To·C).
    pub obs: Tensor,
    /// Action chunk, (B, H·A).
    pub actions: Tensor,
    /// Padding mask of the chunk, (B, H).
    pub is_pad: Tensor,
    /// The camera's frames of the observation history, (B·To, 3, h, w).
    pub images: Option<Tensor>,
}

/// The policy class's network.
#[derive(Debug)]
pub enum Net {
    /// Diffusion Policy.
    Diffusion(Box<DiffusionModel>),
    /// ACT.
    Act(Box<ActModel>),
}

/// How the policy reads the image encoder's feature map.
#[derive(Debug)]
enum ImageHead {
    /// Diffusion Policy: keypoint coordinates, concatenated per frame with
    /// the observation features.
    Keypoints(SpatialSoftmax),
    /// ACT: each cell a token, projected to the transformer's width, with a
    /// fixed 2-D sinusoidal position (1, h·w, d).
    Tokens {
        proj: nn::Conv2D,
        pos: Tensor,
        pool: i64,
    },
}

#[derive(Debug)]
struct Eyes {
    encoder: ImageEncoder,
    head: ImageHead,
}

/// A policy network of either class, with its image encoder when it sees a camera.
#[derive(Debug)]
pub struct Model {
    /// The class's network.
    pub net: Net,
    eyes: Option<Eyes>,
    obs_horizon: i64,
}

impl Model {
    /// `cond_dims`: per-frame observation width the network reads (with flag).
    pub fn new(
        p: &nn::Path,
        cfg: &PolicyConfig,
        cond_dims: usize,
        action_dims: usize,
    ) -> Result<Model, String> {
        if let Some(v) = cfg.vision() {
            v.validate()?;
        }
        let to = cfg.obs_horizon();
        Ok(match cfg {
            PolicyConfig::Diffusion(c) => {
                let eyes = c.vision.as_ref().map(|v| {
                    let q = p / "diffusion" / "rgb_encoder";
                    let encoder = ImageEncoder::new(&q, v);
                    let pool = SpatialSoftmax::new(&q, encoder.map_shape, v.keypoints);
                    Eyes {
                        encoder,
                        head: ImageHead::Keypoints(pool),
                    }
                });
                let image_dims = eyes
                    .as_ref()
                    .map(|e| match &e.head {
                        ImageHead::Keypoints(k) => k.dims() as usize,
                        ImageHead::Tokens { .. } => 0,
                    })
                    .unwrap_or(0);
                Model {
                    net: Net::Diffusion(Box::new(DiffusionModel::new(
                        p,
                        c,
                        to * (cond_dims + image_dims),
                        action_dims,
                    )?)),
                    eyes,
                    obs_horizon: to as i64,
                }
            }
            PolicyConfig::Act(c) => {
                let eyes = c.vision.as_ref().map(|v| {
                    let q = p / "model";
                    let encoder = ImageEncoder::new(&q, v);
                    let (ch, h, w) = encoder.map_shape;
                    let pooled = |n: i64| (n + v.token_pool - 1) / v.token_pool;
                    let (h, w) = (pooled(h), pooled(w));
                    let d = c.dim_model;
                    let proj = nn::conv2d(
                        &q / "encoder_img_feat_input_proj",
                        ch,
                        d,
                        1,
                        Default::default(),
                    );
                    let pos = Tensor::from_slice(&sinusoidal_2d(h, w, d))
                        .view([1, h * w, d])
                        .to_device(p.device());
                    Eyes {
                        encoder,
                        head: ImageHead::Tokens {
                            proj,
                            pos,
                            pool: v.token_pool,
                        },
                    }
                });
                Model {
                    net: Net::Act(Box::new(ActModel::new(p, c, cond_dims, action_dims)?)),
                    eyes,
                    obs_horizon: 1,
                }
            }
        })
    }

    /// Is this ACT (whose dropout draws from LibTorch's generator)?
    pub fn is_act(&self) -> bool {
        matches!(self.net, Net::Act(_))
    }

    /// Diffusion Policy's conditioning: per frame of the history, the
    /// observation features and (seeing a camera) the image's keypoint
    /// features, flattened: (B, To·(C + F)).
    fn condition(&self, obs: &Tensor, images: Option<&Tensor>) -> Tensor {
        let (Some(eyes), Some(images)) = (&self.eyes, images) else {
            return obs.shallow_clone();
        };
        let ImageHead::Keypoints(pool) = &eyes.head else {
            return obs.shallow_clone();
        };
        let b = obs.size()[0];
        let feats = pool
            .forward(&eyes.encoder.forward(images))
            .view([b, self.obs_horizon, -1]);
        Tensor::cat(&[obs.view([b, self.obs_horizon, -1]), feats], 2).view([b, -1])
    }

    /// ACT's image tokens (B, h·w, d) and their positions (1, h·w, d).
    fn image_tokens(&self, images: Option<&Tensor>) -> Option<(Tensor, Tensor)> {
        let (eyes, images) = (self.eyes.as_ref()?, images?);
        let ImageHead::Tokens { proj, pos, pool } = &eyes.head else {
            return None;
        };
        let mut map = eyes.encoder.forward(images);
        if *pool > 1 {
            map = map.avg_pool2d([*pool, *pool], [*pool, *pool], [0, 0], true, false, None);
        }
        let map = proj.forward(&map); // (B, d, h, w)
        Some((map.flatten(2, 3).transpose(1, 2), pos.shallow_clone()))
    }

    /// Loss per sample, (B). `train` enables dropout.
    pub fn per_sample_loss(&self, batch: &Batch, rng: &mut Rng, train: bool) -> Tensor {
        match &self.net {
            Net::Diffusion(m) => m.per_sample_loss(
                &batch.actions,
                &self.condition(&batch.obs, batch.images.as_ref()),
                rng,
            ),
            Net::Act(m) => m.per_sample_loss(
                &batch.actions,
                &batch.obs,
                &batch.is_pad,
                self.image_tokens(batch.images.as_ref()).as_ref(),
                rng,
                train,
            ),
        }
    }

    /// Normalised action chunks (B, H·A) for observations (B, To·C) and,
    /// seeing a camera, their frames (B·To, 3, h, w).
    pub fn sample(
        &self,
        obs: &Tensor,
        images: Option<&Tensor>,
        noise: &mut dyn crate::rng::Noise,
    ) -> Tensor {
        match &self.net {
            Net::Diffusion(m) => {
                let cond = tch::no_grad(|| self.condition(obs, images));
                m.sample(&cond, noise)
            }
            Net::Act(m) => {
                let tokens = tch::no_grad(|| self.image_tokens(images));
                m.sample(obs, tokens.as_ref(), noise)
            }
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
    /// The camera frames' normalisation, for a policy that sees one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image_norm: Option<ImageNorm>,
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
        if meta.config.vision().is_some() && meta.image_norm.is_none() {
            return Err(DataError::bad(
                Location::file(&cfg_path).field("image_norm"),
                "the policy sees a camera, and its checkpoint records no image normalisation",
            ));
        }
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
        let seeing: Vec<(&[f32], &[u8], usize)> =
            requests.iter().map(|&(h, k)| (h, &[][..], k)).collect();
        self.sample_rows_seeing(&seeing, noise)
    }

    /// [`Loaded::sample_rows`] for a policy that sees a camera: each request
    /// carries its history's To frames, cropped to the config's `crop_size`
    /// (HWC bytes, concatenated; empty for a low-dim policy).
    pub fn sample_rows_seeing(
        &self,
        requests: &[(&[f32], &[u8], usize)],
        noise: &mut dyn crate::rng::Noise,
    ) -> Vec<Vec<Vec<f32>>> {
        let rows: usize = requests.iter().map(|r| r.2).sum();
        if rows == 0 {
            return requests.iter().map(|_| Vec::new()).collect();
        }
        let mut flat_cond = Vec::new();
        let mut frames = Vec::new();
        for (hist, seen, k) in requests {
            for _ in 0..*k {
                flat_cond.extend_from_slice(hist);
                frames.extend_from_slice(seen);
            }
        }
        let cond = Tensor::from_slice(&flat_cond)
            .view([rows as i64, -1])
            .to_device(self.device);
        let images = match (self.meta.config.vision(), &self.meta.image_norm) {
            (Some(v), Some(norm)) => {
                let n = rows * self.meta.config.obs_horizon();
                let want = n * v.crop_size[0] * v.crop_size[1] * 3;
                if frames.len() != want {
                    // A caller that gave no frames (or the wrong size) gets
                    // black ones rather than a crash mid-rollout.
                    frames = vec![0; want];
                }
                Some(to_input(&frames, n, v, norm, self.device))
            }
            _ => None,
        };
        let x = self
            .model
            .sample(&cond, images.as_ref(), noise)
            .to_device(Device::Cpu);
        let n = self.meta.config.pred_horizon() * self.meta.shapes.action_dims;
        let flat = Vec::<f32>::try_from(x.view([-1])).unwrap_or_else(|_| vec![0.0; n * rows]);
        let mut chunks = flat.chunks(n).map(|c| {
            let mut out = c.to_vec();
            self.meta.action_norm.unnormalize(&mut out);
            out
        });
        requests
            .iter()
            .map(|(_, _, k)| chunks.by_ref().take(*k).collect())
            .collect()
    }
}
