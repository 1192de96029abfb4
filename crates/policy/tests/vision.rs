//! Policies that see a camera: where only the image tells two kinds of
//! episode apart (the same observation features, opposite actions), a
//! policy that sees it acts as each demo did and one that does not cannot.

mod common;

use common::bimodal;
use demo_score_data::{Episode, FrameSource};
use demo_score_policy::config::{
    ActConfig, Backbone, Denoiser, DiffusionConfig, OptimConfig, PolicyConfig, VisionConfig,
};
use demo_score_policy::train::{checkpoint_path, train, train_seeing, TrainRequest};
use demo_score_policy::{Actor, BatchActor, Frame, Loaded};
use tch::Device;

const SIDE: usize = 20;

/// A bright 5×5 square on the left of the frame (odd episodes) or on its
/// right (even), at a height that moves with the frame index.
fn frame(right: bool, t: usize) -> Vec<u8> {
    let mut f = vec![20u8; SIDE * SIDE * 3];
    let (x0, y0) = (if right { 13 } else { 2 }, 3 + t % 10);
    for y in y0..y0 + 5 {
        for x in x0..x0 + 5 {
            f[(y * SIDE + x) * 3..(y * SIDE + x) * 3 + 3].copy_from_slice(&[230, 200, 90]);
        }
    }
    f
}

struct Squares;

impl FrameSource for Squares {
    fn cameras(&self) -> Vec<String> {
        vec!["wrist".into(), "top".into()]
    }
    fn frame_shape(&self) -> (usize, usize) {
        (SIDE, SIDE)
    }
    fn render(&mut self, ep: &Episode, out: &mut [Vec<u8>]) -> Result<(), String> {
        let right = ep.source_index % 2 == 0;
        for o in out.iter_mut() {
            o.clear();
        }
        for t in 0..ep.len {
            out[0].extend(vec![0u8; SIDE * SIDE * 3]);
            out[1].extend(frame(right, t));
        }
        Ok(())
    }
}

fn vision() -> VisionConfig {
    VisionConfig {
        camera: "top".into(),
        image_size: [SIDE, SIDE],
        crop_size: [18, 18],
        backbone: Backbone::SmallCnn {
            channels: vec![8, 16],
        },
        groups: 4,
        keypoints: 8,
        token_pool: 1,
    }
}

fn optim(batch: usize) -> OptimConfig {
    OptimConfig {
        warmup_steps: 50,
        batch,
        ..DiffusionConfig::cpu().optim
    }
}

fn diffusion(vision: Option<VisionConfig>) -> PolicyConfig {
    PolicyConfig::Diffusion(DiffusionConfig {
        prediction: demo_score_policy::Prediction::Sample,
        denoiser: Denoiser::ResMlp {
            width: 64,
            blocks: 1,
            expansion: 2,
            timestep_embedding: 16,
        },
        optim: optim(32),
        vision,
        ..DiffusionConfig::cpu()
    })
}

fn request(config: PolicyConfig, steps: usize) -> TrainRequest {
    TrainRequest {
        config,
        steps,
        checkpoints: vec![steps],
        obs_keys: vec!["observation.state".into()],
        action_key: "action".into(),
        seed: 5,
        success_flag: false,
        init_from: None,
    }
}

/// The share of episodes (each seen by a fresh actor, 6 steps) whose first
/// action has the demos' sign for that image.
fn acts_as_the_image_says(policy_dir: &std::path::Path) -> f64 {
    let mut right = 0;
    let n = 20;
    for e in 0..n {
        let mut actor = Actor::new(Loaded::load(policy_dir).unwrap(), e as u64);
        actor.reset(e as u64);
        let wants_right = e % 2 == 0;
        let mut a = [0f32; 2];
        let f = frame(wants_right, e);
        let obs = [0.0, 1.0];
        actor.act_seeing(
            &obs,
            Some(Frame {
                pixels: &f,
                height: SIDE,
                width: SIDE,
            }),
            &mut a,
        );
        if (a[0] > 0.0) == wants_right {
            right += 1;
        }
    }
    right as f64 / n as f64
}

#[test]
fn a_diffusion_policy_that_sees_the_camera_acts_as_the_image_says() {
    tch::set_num_threads(1);
    let ds = bimodal(24, 16, |e| if e % 2 == 0 { 0.8 } else { -0.8 });
    let run = tempfile::tempdir().unwrap();
    let req = request(diffusion(Some(vision())), 400);
    train_seeing(
        &ds,
        &req,
        run.path(),
        None,
        Some(&mut Squares),
        Device::Cpu,
        &mut |_| {},
    )
    .unwrap();
    let dir = checkpoint_path(run.path(), None).unwrap();
    let seeing = acts_as_the_image_says(&dir);
    let meta = Loaded::load(&dir).unwrap().meta;
    let norm = meta.image_norm.clone().expect("image statistics saved");
    assert!(
        norm.mean[0] > 20.0 / 255.0 && norm.std[0] > 0.05,
        "{norm:?}"
    );
    // A vision checkpoint without them is refused by field, not a crash.
    let broken = tempfile::tempdir().unwrap();
    for f in std::fs::read_dir(&dir).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, broken.path().join(f.file_name().unwrap())).unwrap();
    }
    let mut cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("config.json")).unwrap()).unwrap();
    cfg.as_object_mut().unwrap().remove("image_norm");
    std::fs::write(broken.path().join("config.json"), cfg.to_string()).unwrap();
    let err = Loaded::load(broken.path()).err().unwrap().to_string();
    assert!(err.contains("image_norm"), "{err}");

    // The same policy blind: it cannot tell the episodes apart.
    let blind_run = tempfile::tempdir().unwrap();
    train(
        &ds,
        &request(diffusion(None), 400),
        blind_run.path(),
        None,
        Device::Cpu,
        &mut |_| {},
    )
    .unwrap();
    let blind = acts_as_the_image_says(&checkpoint_path(blind_run.path(), None).unwrap());
    eprintln!("diffusion: seeing {seeing}, blind {blind}");
    assert!(seeing >= 0.9, "seeing {seeing}");
    assert!(blind <= 0.75, "blind {blind}");

    // Batched acting sees the same frames: every slot acts its image's way.
    let mut batch = BatchActor::new(Loaded::load(&dir).unwrap(), &[1, 2, 3, 4]);
    for i in 0..4 {
        batch.reset(i, i as u64);
    }
    let frames: Vec<Vec<u8>> = (0..4).map(|i| frame(i % 2 == 0, 3)).collect();
    let views: Vec<Frame> = frames
        .iter()
        .map(|f| Frame {
            pixels: f,
            height: SIDE,
            width: SIDE,
        })
        .collect();
    let obs = vec![vec![0.0, 1.0]; 4];
    let mut actions = vec![vec![0f32; 2]; 4];
    batch.act_seeing(&[0, 1, 2, 3], &obs, &views, &mut actions);
    let signs: Vec<bool> = actions.iter().map(|a| a[0] > 0.0).collect();
    assert_eq!(signs, [true, false, true, false], "{actions:?}");
}

#[test]
fn an_act_policy_that_sees_the_camera_acts_as_the_image_says() {
    tch::set_num_threads(1);
    let ds = bimodal(24, 16, |e| if e % 2 == 0 { 0.8 } else { -0.8 });
    let run = tempfile::tempdir().unwrap();
    let config = PolicyConfig::Act(ActConfig {
        chunk_size: 8,
        n_action_steps: 8,
        dim_model: 32,
        n_heads: 4,
        dim_feedforward: 64,
        latent_dim: 8,
        temporal_ensemble_coeff: None,
        optim: OptimConfig {
            lr: 1e-3,
            ..optim(32)
        },
        // Pooled tokens: the 9×9 feature map becomes 5×5 = 25 tokens.
        vision: Some(VisionConfig {
            token_pool: 2,
            ..vision()
        }),
        ..ActConfig::cpu()
    });
    train_seeing(
        &ds,
        &request(config, 400),
        run.path(),
        None,
        Some(&mut Squares),
        Device::Cpu,
        &mut |_| {},
    )
    .unwrap();
    let seeing = acts_as_the_image_says(&checkpoint_path(run.path(), None).unwrap());
    eprintln!("act: seeing {seeing}");
    assert!(seeing >= 0.9, "seeing {seeing}");
}

#[test]
fn a_policy_that_sees_a_camera_names_the_frames_it_lacks() {
    let ds = bimodal(4, 8, |_| 0.5);
    let err = train(
        &ds,
        &request(diffusion(Some(vision())), 5),
        tempfile::tempdir().unwrap().path(),
        None,
        Device::Cpu,
        &mut |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("observation.images.top"), "{err}");
    let wrong = VisionConfig {
        camera: "angle".into(),
        ..vision()
    };
    let err = train_seeing(
        &ds,
        &request(diffusion(Some(wrong)), 5),
        tempfile::tempdir().unwrap().path(),
        None,
        Some(&mut Squares),
        Device::Cpu,
        &mut |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("\"angle\"") && err.contains("top"), "{err}");
}
