//! Batched acting: a [`BatchActor`] with several episodes acts as separate
//! [`Actor`]s with the same seeds would (up to LibTorch's rounding for a
//! different batch size), for a diffusion policy with coherent sampling and
//! for ACT with temporal ensembling.

mod common;

use common::bimodal;
use demo_score_policy::config::{ActConfig, DiffusionConfig, PolicyConfig};
use demo_score_policy::train::{checkpoint_path, train, TrainRequest};
use demo_score_policy::{Actor, BatchActor, Loaded};

fn trained(config: PolicyConfig) -> (tempfile::TempDir, std::path::PathBuf) {
    tch::set_num_threads(1);
    let ds = bimodal(10, 20, |e| if e % 2 == 0 { 0.8 } else { -0.8 });
    let run = tempfile::tempdir().unwrap();
    let req = TrainRequest {
        config,
        steps: 5,
        checkpoints: vec![5],
        obs_keys: vec!["observation.state".into()],
        action_key: "action".into(),
        seed: 1,
        success_flag: false,
        init_from: None,
    };
    train(&ds, &req, run.path(), None, tch::Device::Cpu, &mut |_| {}).unwrap();
    let dir = checkpoint_path(run.path(), None).unwrap();
    (run, dir)
}

/// Slots 0..3 with seeds 10, 11, 12; slot 1 stops after 7 steps (its episode
/// ended), the others run 20.
#[allow(clippy::needless_range_loop)] // t indexes steps of several slots
fn compare(config: PolicyConfig) {
    let (_run, dir) = trained(config);
    let seeds = [10u64, 11, 12];
    let obs = |slot: usize, t: usize| vec![0.1 * t as f32, 0.5 - 0.2 * slot as f32];
    let mut alone: Vec<Vec<Vec<f32>>> = Vec::new();
    for (slot, &seed) in seeds.iter().enumerate() {
        let mut a = Actor::new(Loaded::load(&dir).unwrap(), seed);
        a.reset(seed);
        let steps = if slot == 1 { 7 } else { 20 };
        alone.push(
            (0..steps)
                .map(|t| {
                    let mut act = vec![0f32; 2];
                    a.act(&obs(slot, t), &mut act);
                    act
                })
                .collect(),
        );
    }
    let mut batch = BatchActor::new(Loaded::load(&dir).unwrap(), &seeds);
    for (slot, &seed) in seeds.iter().enumerate() {
        batch.reset(slot, seed);
    }
    for t in 0..20 {
        let active: Vec<usize> = (0..3).filter(|&s| s != 1 || t < 7).collect();
        let o: Vec<Vec<f32>> = active.iter().map(|&s| obs(s, t)).collect();
        let mut acts = vec![vec![0f32; 2]; active.len()];
        batch.act(&active, &o, &mut acts);
        for (j, &s) in active.iter().enumerate() {
            for (x, y) in acts[j].iter().zip(&alone[s][t]) {
                assert!(
                    (x - y).abs() < 1e-4,
                    "slot {s} step {t}: {:?} vs {:?}",
                    acts[j],
                    alone[s][t]
                );
            }
        }
    }
}

#[test]
fn batched_diffusion_acts_as_alone() {
    let mut c = DiffusionConfig::cpu();
    c.inference_steps = 4;
    c.coherent_samples = 3;
    compare(PolicyConfig::Diffusion(c));
}

#[test]
fn batched_act_with_ensembling_acts_as_alone() {
    let mut c = ActConfig::cpu();
    c.temporal_ensemble_coeff = Some(0.01);
    compare(PolicyConfig::Act(c));
}
