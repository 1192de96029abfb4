//! Multi-modality: two equally likely action modes for the same observation.
//! A policy that averages them would act between the modes; a policy that
//! models the spread picks one of them per chunk, each about half the time.

mod common;

use common::bimodal;
use demo_score_policy::config::{
    ActConfig, Denoiser, DiffusionConfig, OptimConfig, PolicyConfig, Prediction, UnetConfig,
};
use demo_score_policy::train::{checkpoint_path, train, TrainRequest};
use demo_score_policy::Loaded;

/// Fractions of sampled first actions in the upper mode, the lower mode, and between.
fn modes(config: PolicyConfig, steps: usize) -> (f32, f32, f32) {
    tch::set_num_threads(1);
    let ds = bimodal(40, 20, |e| if e % 2 == 0 { 0.8 } else { -0.8 });
    let run = tempfile::tempdir().unwrap();
    let req = TrainRequest {
        config,
        steps,
        checkpoints: vec![steps],
        obs_keys: vec!["observation.state".into()],
        action_key: "action".into(),
        seed: 1,
        success_flag: false,
        init_from: None,
    };
    train(&ds, &req, run.path(), None, tch::Device::Cpu, &mut |_| {}).unwrap();
    let policy = Loaded::load(&checkpoint_path(run.path(), None).unwrap()).unwrap();
    let to = policy.meta.config.obs_horizon();
    let mut obs = vec![0.25, 0.75];
    policy.meta.obs_norm.normalize(&mut obs);
    let history: Vec<f32> = (0..to).flat_map(|_| obs.clone()).collect();
    let (mut up, mut down, mut between) = (0, 0, 0);
    let n = 200;
    for s in 0..n {
        let chunk = policy.sample(&history, &mut demo_score_policy::rng::seeded(1000 + s));
        let a = (chunk[0] + chunk[1]) / 2.0;
        match a {
            a if a > 0.5 => up += 1,
            a if a < -0.5 => down += 1,
            _ => between += 1,
        }
    }
    let f = |k: i32| k as f32 / n as f32;
    (f(up), f(down), f(between))
}

fn check(name: &str, (up, down, between): (f32, f32, f32)) {
    eprintln!("{name}: upper mode {up:.2}, lower mode {down:.2}, between {between:.2}");
    assert!(
        (0.3..=0.7).contains(&up) && (0.3..=0.7).contains(&down),
        "{name}: {up} / {down}"
    );
    assert!(
        between <= 0.1,
        "{name}: {between} of samples between the modes"
    );
}

fn fast_optim(batch: usize, lr: f64) -> OptimConfig {
    OptimConfig {
        lr,
        warmup_steps: 50,
        batch,
        ..DiffusionConfig::cpu().optim
    }
}

#[test]
fn diffusion_mlp_samples_both_modes() {
    // The `cpu` preset; the MLP needs more steps than the U-Net to sharpen the modes.
    let cfg = DiffusionConfig {
        optim: fast_optim(256, 1e-3),
        ..DiffusionConfig::cpu()
    };
    check("diffusion (MLP)", modes(PolicyConfig::Diffusion(cfg), 5000));
}

#[test]
fn diffusion_residual_mlp_samples_both_modes() {
    // The `resmlp` preset's denoiser and x0-prediction, smaller.
    let cfg = DiffusionConfig {
        prediction: Prediction::Sample,
        denoiser: Denoiser::ResMlp {
            width: 64,
            blocks: 2,
            expansion: 2,
            timestep_embedding: 32,
        },
        optim: fast_optim(64, 1e-3),
        ..DiffusionConfig::cpu()
    };
    check(
        "diffusion (residual MLP)",
        modes(PolicyConfig::Diffusion(cfg), 1500),
    );
}

#[test]
fn diffusion_unet_samples_both_modes() {
    let cfg = DiffusionConfig {
        denoiser: Denoiser::Unet(UnetConfig {
            down_dims: vec![16, 32],
            kernel_size: 5,
            n_groups: 8,
            diffusion_step_embed_dim: 32,
            film_scale: true,
        }),
        optim: fast_optim(64, 3e-3),
        ..DiffusionConfig::cpu()
    };
    check(
        "diffusion (U-Net)",
        modes(PolicyConfig::Diffusion(cfg), 1500),
    );
}

#[test]
fn act_with_sampled_latent_picks_both_modes() {
    // With ACT's KL weight of 10 (and 3) the posterior collapses on this toy
    // and every draw acts between the modes (measured: 100% between): one bit
    // of mode information costs more KL than it saves L1. At weight 1 the
    // latent carries the mode.
    let cfg = ActConfig {
        sample_latent: true,
        kl_weight: 1.0,
        // Each chunk draws its own latent; ensembling would average the draws.
        temporal_ensemble_coeff: None,
        optim: fast_optim(64, 1e-3),
        ..ActConfig::cpu()
    };
    check(
        "ACT (KL weight 1, latent drawn from the prior)",
        modes(PolicyConfig::Act(cfg), 1500),
    );
}
