//! Policy configurations as plain data: which network, its sizes, its
//! optimiser. Presets: `cpu` (small, trains on two cores in seconds to
//! minutes), `resmlp` (diffusion only: a residual-MLP x₀ denoiser for harder
//! tasks on CPUs, such as ALOHA) and `paper` (the sizes the Demo-SCORE paper
//! and LeRobot use; for GPUs).

use demo_score_data::{DataError, Location};
use serde::{Deserialize, Serialize};

/// AdamW with linear warm-up, then cosine decay to 0 (or a constant rate).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OptimConfig {
    /// Peak learning rate.
    pub lr: f64,
    /// Decoupled weight decay.
    pub weight_decay: f64,
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Linear warm-up steps.
    pub warmup_steps: usize,
    /// Cosine decay after warm-up (Diffusion Policy); false keeps `lr` (ACT).
    pub cosine: bool,
    /// Samples per batch.
    pub batch: usize,
}

impl OptimConfig {
    /// The learning rate at `step` of `total`.
    pub fn lr_at(&self, step: usize, total: usize) -> f64 {
        if step < self.warmup_steps {
            return self.lr * (step + 1) as f64 / self.warmup_steps as f64;
        }
        if !self.cosine {
            return self.lr;
        }
        let span = total.saturating_sub(self.warmup_steps).max(1) as f64;
        let progress = (step - self.warmup_steps) as f64 / span;
        self.lr * 0.5 * (1.0 + (std::f64::consts::PI * progress.min(1.0)).cos())
    }
}

/// The ε-prediction network of Diffusion Policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Denoiser {
    /// An MLP over [noisy chunk, observation history, timestep embedding]
    /// with Mish activations (the `cpu` preset).
    Mlp {
        /// Hidden layer widths.
        hidden: Vec<i64>,
        /// Width of the sinusoidal timestep embedding.
        timestep_embedding: i64,
    },
    /// Diffusion Policy's conditional 1-D temporal U-Net with FiLM
    /// (the `paper` preset: widths [256, 512, 1024], kernel 5, 8 groups).
    Unet(UnetConfig),
    /// Residual MLP: an input projection, then `blocks` pre-LayerNorm
    /// residual blocks (Linear width→expansion·width, Mish, Linear back), as
    /// IDQL's diffusion actor uses for low-dim control; the residual paths
    /// and normalisation let it go deeper and wider than the plain MLP.
    ResMlp {
        /// Width of the residual stream.
        width: i64,
        /// Residual blocks.
        blocks: usize,
        /// Hidden width of each block, as a multiple of `width`.
        expansion: i64,
        /// Width of the sinusoidal timestep embedding.
        timestep_embedding: i64,
    },
}

/// The U-Net's sizes (Diffusion Policy's `ConditionalUnet1D`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnetConfig {
    /// Channel widths per level; the horizon halves after each but the last.
    pub down_dims: Vec<i64>,
    /// Temporal convolution kernel.
    pub kernel_size: i64,
    /// GroupNorm groups.
    pub n_groups: i64,
    /// Width of the diffusion-step embedding.
    pub diffusion_step_embed_dim: i64,
    /// FiLM with a per-channel scale as well as a bias (LeRobot's default).
    pub film_scale: bool,
}

/// What the denoiser is trained to output.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Prediction {
    /// The noise ε (Diffusion Policy's default).
    #[default]
    Epsilon,
    /// The clean chunk x₀ (diffusers' `sample`). At high noise an ε-model's
    /// loss barely depends on the observation (x₀ enters ε scaled by
    /// √ᾱ ≈ 0.14 at t = 90), so a small denoiser can ignore it; predicting
    /// x₀ makes the observation the whole task.
    Sample,
}

/// The convolutional trunk an image encoder starts with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Backbone {
    /// A few 3×3 convolutions, each halving the image but the last, with
    /// GroupNorm and ReLU (the `cpu-vision` preset: sized for two cores).
    SmallCnn {
        /// Output channels per convolution.
        channels: Vec<i64>,
    },
    /// ResNet-18 (He et al.) without its pooling and classifier, GroupNorm in
    /// place of BatchNorm as Diffusion Policy trains it from scratch (the
    /// `paper` scale: for GPUs).
    Resnet18,
}

/// What the policy sees of a camera, and how its images are encoded
/// (Diffusion Policy's `DiffusionRgbEncoder`, ACT's backbone). Images are
/// trained from scratch: ImageNet weights cannot be downloaded here, which is
/// what Diffusion Policy does and where ACT (a pretrained, frozen-BatchNorm
/// ResNet-18) differs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VisionConfig {
    /// The camera's name in the dataset and the scene (ALOHA insertion: `top`, as in the paper).
    pub camera: String,
    /// Frames are resized to (height, width) first.
    pub image_size: [usize; 2],
    /// Training crops a random (height, width) window of that, acting the
    /// centre one (Diffusion Policy's augmentation: 84 of 96, about 0.9).
    pub crop_size: [usize; 2],
    /// The convolutional trunk.
    pub backbone: Backbone,
    /// GroupNorm groups in the trunk.
    pub groups: i64,
    /// Diffusion Policy: spatial-softmax keypoints, each an expected (x, y)
    /// on the feature map (32 in Diffusion Policy); the image feature is a
    /// linear map of the 2·keypoints coordinates, of the same width.
    pub keypoints: i64,
    /// ACT: the feature map is average-pooled by this factor (rounding up)
    /// before its cells become tokens; 1 keeps every cell (ResNet-18 at
    /// 480×640: 15×20 = 300 tokens, as ACT has).
    #[serde(default = "one_i64")]
    pub token_pool: i64,
}

fn one_i64() -> i64 {
    1
}

impl VisionConfig {
    /// Checks that the sizes fit together.
    pub fn validate(&self) -> Result<(), String> {
        let [h, w] = self.image_size;
        let [ch, cw] = self.crop_size;
        if h == 0 || w == 0 || ch == 0 || cw == 0 || ch > h || cw > w {
            return Err(format!(
                "vision: crop_size {:?} must be non-empty and fit in image_size {:?}",
                self.crop_size, self.image_size
            ));
        }
        if self.groups < 1 || self.keypoints < 1 || self.token_pool < 1 {
            return Err("vision: groups, keypoints and token_pool must be at least 1".into());
        }
        let widths: Vec<i64> = match &self.backbone {
            Backbone::SmallCnn { channels } => channels.clone(),
            Backbone::Resnet18 => vec![64, 128, 256, 512],
        };
        if widths.is_empty() || widths.iter().any(|c| *c < 1 || c % self.groups != 0) {
            return Err(format!(
                "vision: backbone widths {widths:?} must be positive multiples of groups {}",
                self.groups
            ));
        }
        Ok(())
    }

    /// The `cpu-vision` encoder: 48×64 frames of `camera` (a tenth of ALOHA's
    /// 480×640), cropped to 44×58, three convolutions of 16, 32, 64 channels.
    pub fn cpu(camera: &str) -> VisionConfig {
        VisionConfig {
            camera: camera.to_string(),
            image_size: [48, 64],
            crop_size: [44, 58],
            backbone: Backbone::SmallCnn {
                channels: vec![16, 32, 64],
            },
            groups: 8,
            keypoints: 32,
            token_pool: 1,
        }
    }

    /// The paper scale: ResNet-18 on 240×320 frames (half ACT's 480×640)
    /// cropped to 216×288.
    pub fn paper(camera: &str) -> VisionConfig {
        VisionConfig {
            camera: camera.to_string(),
            image_size: [240, 320],
            crop_size: [216, 288],
            backbone: Backbone::Resnet18,
            groups: 16,
            keypoints: 32,
            token_pool: 1,
        }
    }
}

/// Diffusion Policy (Chi et al.), low-dim: its horizons, schedule, denoiser and optimiser.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DiffusionConfig {
    /// Observations it conditions on (the latest To).
    pub obs_horizon: usize,
    /// Actions each sample predicts (H).
    pub pred_horizon: usize,
    /// Actions executed from each chunk.
    pub action_horizon: usize,
    /// DDPM training timesteps.
    pub train_timesteps: usize,
    /// DDIM sampling steps.
    pub inference_steps: usize,
    /// What the denoiser outputs.
    #[serde(default)]
    pub prediction: Prediction,
    /// The denoiser network.
    pub denoiser: Denoiser,
    /// The optimiser.
    pub optim: OptimConfig,
    /// EMA warm-up power (decay = 1 − (1 + step)^−power).
    pub ema_power: f64,
    /// EMA decay ceiling.
    pub ema_max: f64,
    /// Coherent sampling (the backward-coherence half of Bidirectional
    /// Decoding, Liu et al. 2024): draw this many chunks at each replanning
    /// step and execute the one closest to what the previous chunk planned for
    /// the steps they share. A multimodal policy then keeps the mode it chose
    /// instead of switching between chunks. 1 = one chunk, as Diffusion
    /// Policy samples. Only acting reads it.
    #[serde(default = "one")]
    pub coherent_samples: usize,
    /// A camera it sees besides the observation features (none: low-dim).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vision: Option<VisionConfig>,
}

fn one() -> usize {
    1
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
            prediction: Prediction::Epsilon,
            denoiser: Denoiser::Mlp {
                hidden: vec![256, 256, 256],
                timestep_embedding: 64,
            },
            optim: OptimConfig {
                lr: 1e-3,
                weight_decay: 1e-6,
                beta1: 0.95,
                beta2: 0.999,
                warmup_steps: 500,
                cosine: true,
                batch: 256,
            },
            ema_power: 0.75,
            ema_max: 0.9999,
            coherent_samples: 1,
            vision: None,
        }
    }

    /// A residual-MLP denoiser (3 pre-LayerNorm blocks of width 256,
    /// expansion 4: 1.7 M parameters at ALOHA's sizes) that predicts x₀: for
    /// harder CPU tasks. On ALOHA insertion the `cpu` preset's sampled
    /// actions miss the demos' by 0.26 rad (its ε-model learns the
    /// observation's effect too weakly at high noise) and it never
    /// succeeds; this one misses by 0.007 rad, below ACT `cpu`'s 0.033.
    pub fn resmlp() -> Self {
        DiffusionConfig {
            prediction: Prediction::Sample,
            denoiser: Denoiser::ResMlp {
                width: 256,
                blocks: 3,
                expansion: 4,
                timestep_embedding: 64,
            },
            ..DiffusionConfig::cpu()
        }
    }

    /// `resmlp` seeing the `top` camera through [`VisionConfig::cpu`], with
    /// batches of 64 (a quarter of the low-dim batch: the encoder's
    /// convolutions dominate a step on two cores).
    pub fn cpu_vision() -> Self {
        let mut c = DiffusionConfig::resmlp();
        c.vision = Some(VisionConfig::cpu("top"));
        c.optim.batch = 64;
        c
    }

    /// The U-Net seeing the `top` camera through a ResNet-18 (Diffusion
    /// Policy's image setting; for GPUs).
    pub fn paper_vision() -> Self {
        DiffusionConfig {
            vision: Some(VisionConfig::paper("top")),
            optim: OptimConfig {
                batch: 64,
                ..DiffusionConfig::paper().optim
            },
            ..DiffusionConfig::paper()
        }
    }

    /// Diffusion Policy's low-dim U-Net (Chi et al.), as the paper trains it.
    pub fn paper() -> Self {
        DiffusionConfig {
            denoiser: Denoiser::Unet(UnetConfig {
                down_dims: vec![256, 512, 1024],
                kernel_size: 5,
                n_groups: 8,
                diffusion_step_embed_dim: 128,
                film_scale: true,
            }),
            optim: OptimConfig {
                lr: 1e-4,
                weight_decay: 1e-6,
                beta1: 0.95,
                beta2: 0.999,
                warmup_steps: 500,
                cosine: true,
                batch: 256,
            },
            inference_steps: 16,
            ..DiffusionConfig::cpu()
        }
    }
}

/// ACT (Zhao et al.): a CVAE whose decoder predicts a chunk of actions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActConfig {
    /// Actions each chunk predicts.
    pub chunk_size: usize,
    /// Actions executed from each chunk (ignored with temporal ensembling).
    pub n_action_steps: usize,
    /// Transformer width.
    pub dim_model: i64,
    /// Attention heads.
    pub n_heads: i64,
    /// Feed-forward width.
    pub dim_feedforward: i64,
    /// Layers of the CVAE's posterior encoder.
    pub n_vae_encoder_layers: usize,
    /// Encoder layers.
    pub n_encoder_layers: usize,
    /// Decoder layers.
    pub n_decoder_layers: usize,
    /// Width of the CVAE latent.
    pub latent_dim: i64,
    /// Dropout in the transformer.
    pub dropout: f64,
    /// Weight of the KL term (ACT's 10).
    pub kl_weight: f64,
    /// ACT's temporal ensembling: query every step, average the overlapping
    /// chunks' predictions with weights exp(−coeff·i), oldest first.
    pub temporal_ensemble_coeff: Option<f64>,
    /// Draw the latent from the prior at inference instead of using its
    /// mean (0, ACT's default): lets the policy pick among modes.
    pub sample_latent: bool,
    /// The optimiser.
    pub optim: OptimConfig,
    /// A camera it sees besides the observation features: its feature map's
    /// cells become encoder tokens, as ACT's backbone features do (none: low-dim).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vision: Option<VisionConfig>,
}

impl ActConfig {
    /// LeRobot's ACT defaults (one decoder layer, as LeRobot keeps from the
    /// original implementation).
    pub fn paper() -> Self {
        ActConfig {
            chunk_size: 100,
            n_action_steps: 100,
            dim_model: 512,
            n_heads: 8,
            dim_feedforward: 3200,
            n_vae_encoder_layers: 4,
            n_encoder_layers: 4,
            n_decoder_layers: 1,
            latent_dim: 32,
            dropout: 0.1,
            kl_weight: 10.0,
            temporal_ensemble_coeff: None,
            sample_latent: false,
            optim: OptimConfig {
                lr: 1e-5,
                weight_decay: 1e-4,
                beta1: 0.9,
                beta2: 0.999,
                warmup_steps: 0,
                cosine: false,
                batch: 8,
            },
            vision: None,
        }
    }

    /// LeRobot's ACT seeing the `top` camera through a ResNet-18 (trained
    /// from scratch with GroupNorm, where ACT loads ImageNet weights).
    pub fn paper_vision() -> Self {
        ActConfig {
            vision: Some(VisionConfig::paper("top")),
            ..ActConfig::paper()
        }
    }

    /// ACT `cpu` seeing the `top` camera through [`VisionConfig::cpu`],
    /// its 11×15 feature map pooled to 6×8 = 48 tokens (all 165 cost five
    /// times the step on two cores).
    pub fn cpu_vision() -> Self {
        ActConfig {
            vision: Some(VisionConfig {
                token_pool: 2,
                ..VisionConfig::cpu("top")
            }),
            ..ActConfig::cpu()
        }
    }

    /// A small ACT for CPUs: chunk 16, d 64, 2+2 encoder layers, acting with
    /// ACT's temporal ensembling (coefficient 0.01, as ACT's simulated tasks
    /// use). Why ensembling: on ALOHA insertion the same 12k-step policy
    /// succeeds 48% with it, 45% executing whole chunks, 17% executing 8 of
    /// 16 and 6% re-planning every step (100 episodes each).
    pub fn cpu() -> Self {
        ActConfig {
            chunk_size: 16,
            n_action_steps: 8,
            dim_model: 64,
            n_heads: 4,
            dim_feedforward: 256,
            n_vae_encoder_layers: 2,
            n_encoder_layers: 2,
            n_decoder_layers: 1,
            latent_dim: 16,
            dropout: 0.1,
            kl_weight: 10.0,
            temporal_ensemble_coeff: Some(0.01),
            sample_latent: false,
            optim: OptimConfig {
                lr: 5e-4,
                weight_decay: 1e-4,
                beta1: 0.9,
                beta2: 0.999,
                warmup_steps: 200,
                cosine: true,
                batch: 64,
            },
            vision: None,
        }
    }
}

/// One policy of either class; serialised with a `policy` tag.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "policy", rename_all = "snake_case")]
pub enum PolicyConfig {
    /// Diffusion Policy.
    Diffusion(DiffusionConfig),
    /// ACT.
    Act(ActConfig),
}

impl PolicyConfig {
    /// `policy`: diffusion | act; `preset`: cpu | paper, and resmlp for
    /// diffusion.
    pub fn preset(policy: &str, preset: &str) -> Result<PolicyConfig, DataError> {
        // The flag stands where a file would: "--preset: unknown preset …".
        let bad = |flag: &str, m: String| Err(DataError::bad(Location::file(flag), m));
        match (policy, preset) {
            ("diffusion", "cpu") => Ok(PolicyConfig::Diffusion(DiffusionConfig::cpu())),
            ("diffusion", "resmlp") => Ok(PolicyConfig::Diffusion(DiffusionConfig::resmlp())),
            ("diffusion", "paper") => Ok(PolicyConfig::Diffusion(DiffusionConfig::paper())),
            ("diffusion", "cpu-vision") => {
                Ok(PolicyConfig::Diffusion(DiffusionConfig::cpu_vision()))
            }
            ("diffusion", "paper-vision") => {
                Ok(PolicyConfig::Diffusion(DiffusionConfig::paper_vision()))
            }
            ("act", "cpu") => Ok(PolicyConfig::Act(ActConfig::cpu())),
            ("act", "paper") => Ok(PolicyConfig::Act(ActConfig::paper())),
            ("act", "cpu-vision") => Ok(PolicyConfig::Act(ActConfig::cpu_vision())),
            ("act", "paper-vision") => Ok(PolicyConfig::Act(ActConfig::paper_vision())),
            ("diffusion", p) => bad(
                "--preset",
                format!("unknown preset {p:?} (cpu, resmlp, paper, cpu-vision, paper-vision)"),
            ),
            ("act", p) => bad(
                "--preset",
                format!("unknown preset {p:?} (cpu, paper, cpu-vision, paper-vision)"),
            ),
            (p, _) => bad("--policy", format!("unknown policy {p:?} (diffusion, act)")),
        }
    }

    /// The policy class: `diffusion` or `act`.
    pub fn name(&self) -> &'static str {
        match self {
            PolicyConfig::Diffusion(_) => "diffusion",
            PolicyConfig::Act(_) => "act",
        }
    }

    /// The optimiser settings.
    pub fn optim(&self) -> &OptimConfig {
        match self {
            PolicyConfig::Diffusion(c) => &c.optim,
            PolicyConfig::Act(c) => &c.optim,
        }
    }

    /// The optimiser settings, to override.
    pub fn optim_mut(&mut self) -> &mut OptimConfig {
        match self {
            PolicyConfig::Diffusion(c) => &mut c.optim,
            PolicyConfig::Act(c) => &mut c.optim,
        }
    }

    /// Chunks drawn per re-planning step (coherent sampling; ACT: 1).
    pub fn coherent_samples(&self) -> usize {
        match self {
            PolicyConfig::Diffusion(c) => c.coherent_samples.max(1),
            PolicyConfig::Act(_) => 1,
        }
    }

    /// The camera the policy sees, if it sees one.
    pub fn vision(&self) -> Option<&VisionConfig> {
        match self {
            PolicyConfig::Diffusion(c) => c.vision.as_ref(),
            PolicyConfig::Act(c) => c.vision.as_ref(),
        }
    }

    /// Observation frames the policy sees (t−To+1 … t).
    pub fn obs_horizon(&self) -> usize {
        match self {
            PolicyConfig::Diffusion(c) => c.obs_horizon,
            PolicyConfig::Act(_) => 1,
        }
    }

    /// Actions in one predicted chunk.
    pub fn pred_horizon(&self) -> usize {
        match self {
            PolicyConfig::Diffusion(c) => c.pred_horizon,
            PolicyConfig::Act(c) => c.chunk_size,
        }
    }

    /// Actions executed from each chunk before predicting the next.
    pub fn action_horizon(&self) -> usize {
        match self {
            PolicyConfig::Diffusion(c) => c.action_horizon,
            PolicyConfig::Act(c) => {
                if c.temporal_ensemble_coeff.is_some() {
                    1
                } else {
                    c.n_action_steps.min(c.chunk_size)
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_round_trip_through_json() {
        for (p, s) in [
            ("diffusion", "cpu"),
            ("diffusion", "resmlp"),
            ("diffusion", "paper"),
            ("act", "cpu"),
            ("act", "paper"),
            ("diffusion", "cpu-vision"),
            ("diffusion", "paper-vision"),
            ("act", "cpu-vision"),
            ("act", "paper-vision"),
        ] {
            let c = PolicyConfig::preset(p, s).unwrap();
            let text = serde_json::to_string(&c).unwrap();
            assert!(text.contains(&format!("\"policy\":\"{p}\"")));
            assert_eq!(serde_json::from_str::<PolicyConfig>(&text).unwrap(), c);
        }
        assert!(PolicyConfig::preset("bc", "cpu").is_err());
        assert!(PolicyConfig::preset("act", "huge").is_err());
        assert!(PolicyConfig::preset("act", "resmlp").is_err());
    }

    #[test]
    fn low_dim_configs_serialise_as_before_vision_existed() {
        // Recorded run.json files compare configs as JSON: a low-dim config
        // must not grow a `vision` field.
        let c = PolicyConfig::preset("diffusion", "resmlp").unwrap();
        assert!(!serde_json::to_string(&c).unwrap().contains("vision"));
        let v = PolicyConfig::preset("diffusion", "cpu-vision").unwrap();
        let vision = v.vision().unwrap();
        assert_eq!(vision.camera, "top");
        assert!(vision.validate().is_ok());
        let bad = VisionConfig {
            crop_size: [50, 10],
            ..vision.clone()
        };
        assert!(bad.validate().unwrap_err().contains("crop_size"));
        let bad = VisionConfig {
            groups: 5,
            ..vision.clone()
        };
        assert!(bad.validate().unwrap_err().contains("groups"));
    }

    #[test]
    fn configs_written_before_coherent_sampling_load_with_one_sample() {
        let c = PolicyConfig::preset("diffusion", "resmlp").unwrap();
        let mut v = serde_json::to_value(&c).unwrap();
        let obj = v.as_object_mut().unwrap();
        assert!(obj.remove("coherent_samples").is_some());
        match serde_json::from_value::<PolicyConfig>(v).unwrap() {
            PolicyConfig::Diffusion(d) => assert_eq!(d.coherent_samples, 1),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn warmup_then_cosine() {
        let o = DiffusionConfig::cpu().optim;
        assert!((o.lr_at(0, 1000) - o.lr / 500.0).abs() < 1e-12);
        assert!((o.lr_at(500, 1000) - o.lr).abs() < 1e-12);
        assert!(o.lr_at(999, 1000) < o.lr * 1e-3);
        let a = ActConfig::paper().optim;
        assert_eq!(a.lr_at(10_000, 20), a.lr);
    }
}
