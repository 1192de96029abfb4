//! # demo-score-policy
//!
//! Behaviour-cloning policies trained on a `Dataset`, with self-contained
//! checkpoints (weights as safetensors, normalisation, config), and an
//! [`diffusion::Actor`] that runs a checkpoint step by step. It knows nothing
//! of simulators: `demo-score-bench` connects the two.
//!
//! Implemented so far: Diffusion Policy (low-dim) with an MLP denoiser (the
//! `cpu` preset): observation horizon 2, prediction horizon 16, 8 executed
//! actions, DDPM training (100 steps, squared-cosine schedule, ε-prediction),
//! DDIM sampling with clipping, EMA weights, AdamW with warm-up + cosine
//! schedule, min-max normalisation to [−1, 1], per-sample loss weights.
//! Planned: the temporal U-Net (`paper` preset) and ACT.

pub mod diffusion;
pub mod normalize;
pub mod rng;
pub mod schedule;
pub mod train;
