//! # demo-score-policy
//!
//! Behaviour-cloning policies trained on a `Dataset`, with self-contained
//! checkpoints (weights as safetensors named like LeRobot's modules,
//! normalisation, config), and an [`actor::Actor`] that runs a checkpoint
//! step by step. It knows nothing of simulators: `demo-score-experiment`'s
//! rollout module connects the two.
//!
//! - **Diffusion Policy** (low-dim, [`diffusion`]): observation horizon 2,
//!   prediction horizon 16, 8 executed actions, DDPM training (100 steps,
//!   squared-cosine schedule, ε- or x₀-prediction), DDIM sampling with
//!   clipping, EMA weights, AdamW with warm-up + cosine schedule. Denoisers:
//!   an MLP (`cpu` preset), a residual MLP (`resmlp`) or the conditional
//!   temporal U-Net with FiLM ([`unet`], `paper` preset, widths [256, 512, 1024]).
//! - **ACT** ([`act`]): CVAE with a transformer encoder and a decoder of
//!   action queries, L1 + KL (weight 10), optional temporal ensembling;
//!   LeRobot's sizes as `paper`, a small `cpu` preset.
//!
//! Both share the training loop ([`train`]: min-max normalisation to [−1, 1],
//! per-sample loss weights, an optional success-flag input, checkpoints that
//! resume bit for bit, per-episode training losses) and run on CPU or CUDA.
//! Configs are data ([`PolicyConfig`], serde) and name their presets:
//!
//! ```
//! use demo_score_policy::PolicyConfig;
//!
//! let c = PolicyConfig::preset("diffusion", "resmlp").unwrap();
//! assert_eq!(c.name(), "diffusion");
//! assert_eq!(c.pred_horizon(), 16);
//! assert!(PolicyConfig::preset("diffusion", "huge").is_err());
//! ```

#![warn(missing_docs)]

pub mod act;
pub mod actor;
pub mod adamw;
pub mod config;
pub mod diffusion;
pub mod embedding;
pub mod model;
pub mod normalize;
pub mod probe;
pub mod rng;
pub mod schedule;
pub mod train;
pub mod unet;
pub mod vision;

pub use actor::{Actor, BatchActor, Frame};
pub use config::{
    ActConfig, Backbone, Denoiser, DiffusionConfig, OptimConfig, PolicyConfig, Prediction,
    UnetConfig, VisionConfig,
};
pub use model::{parse_device, CheckpointMeta, Loaded};
