//! The success-flag input (return-conditioned baseline) and per-episode
//! training losses (loss-weighting baseline).

mod common;

use common::bimodal;
use demo_score_policy::config::{DiffusionConfig, OptimConfig, PolicyConfig};
use demo_score_policy::probe::Probe;
use demo_score_policy::train::{checkpoint_path, episode_losses, train, TrainRequest};
use demo_score_policy::Loaded;
use tch::Device;

fn request(steps: usize, success_flag: bool) -> TrainRequest {
    TrainRequest {
        config: PolicyConfig::Diffusion(DiffusionConfig {
            optim: OptimConfig {
                warmup_steps: 50,
                ..DiffusionConfig::cpu().optim
            },
            ..DiffusionConfig::cpu()
        }),
        steps,
        checkpoints: vec![steps],
        obs_keys: vec!["observation.state".into()],
        action_key: "action".into(),
        seed: 2,
        success_flag,
        init_from: None,
    }
}

#[test]
fn success_flag_selects_the_successful_mode() {
    tch::set_num_threads(1);
    // Successes (even episodes) act +0.8, failures −0.8, from the same states.
    let ds = bimodal(40, 20, |e| if e % 2 == 0 { 0.8 } else { -0.8 });
    let run = tempfile::tempdir().unwrap();
    train(
        &ds,
        &request(1500, true),
        run.path(),
        None,
        Device::Cpu,
        &mut |_| {},
    )
    .unwrap();
    let policy = Loaded::load(&checkpoint_path(run.path(), None).unwrap()).unwrap();
    assert!(policy.meta.success_flag);
    let mut obs = vec![0.25, 0.75];
    policy.meta.obs_norm.normalize(&mut obs);
    let with_flag = |flag: f32| -> f32 {
        let frame = [obs[0], obs[1], flag];
        let history: Vec<f32> = frame.iter().chain(frame.iter()).copied().collect();
        let n = 50;
        (0..n)
            .filter(|&s| policy.sample(&history, &mut demo_score_policy::rng::seeded(s))[0] > 0.4)
            .count() as f32
            / n as f32
    };
    let (up_success, up_failure) = (with_flag(1.0), with_flag(0.0));
    eprintln!("upper mode with flag 1: {up_success}, with flag 0: {up_failure}");
    assert!(up_success >= 0.9, "{up_success}");
    assert!(up_failure <= 0.1, "{up_failure}");
    // Without a success label the flag cannot be fed.
    let mut unlabelled = ds.clone();
    unlabelled.episodes[3].success = None;
    let err = train(
        &unlabelled,
        &request(10, true),
        tempfile::tempdir().unwrap().path(),
        None,
        Device::Cpu,
        &mut |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("episode 3") && err.contains("success"),
        "{err}"
    );
}

/// The probe the policy scorers read: its frame losses single out the
/// inconsistent episode as `episode_losses` does, its sketched gradients
/// point that episode away from the others, and both repeat exactly.
#[test]
fn the_probe_singles_out_an_inconsistent_demo_by_loss_and_by_gradient() {
    tch::set_num_threads(1);
    let ds = bimodal(12, 20, |e| if e == 5 { -0.8 } else { 0.8 });
    let run = tempfile::tempdir().unwrap();
    train(
        &ds,
        &request(600, false),
        run.path(),
        None,
        Device::Cpu,
        &mut |_| {},
    )
    .unwrap();
    let dir = checkpoint_path(run.path(), None).unwrap();
    let probe = Probe::load(&dir, Device::Cpu, 256, 0).unwrap();
    assert!(probe.parameters() > 1000);
    let all: Vec<usize> = (0..12).collect();
    let frames = probe.frame_losses(&ds, &all, 4).unwrap();
    assert_eq!(frames.len(), 12);
    assert!(frames.iter().all(|f| f.len() == 20));
    let means: Vec<f32> = frames
        .iter()
        .map(|f| f.iter().sum::<f32>() / 20.0)
        .collect();
    let worst = means
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map(|m| m.0);
    assert_eq!(worst, Some(5), "{means:?}");
    // Only the listed episodes, in the order listed.
    let two = probe.frame_losses(&ds, &[5, 0], 4).unwrap();
    assert_eq!(two.len(), 2);
    assert!(two[0].iter().sum::<f32>() > two[1].iter().sum::<f32>());
    let g = probe.gradients(&ds, &all, None, 20, 16).unwrap();
    assert!(g.iter().all(|v| v.len() == 256));
    // What gradient similarity reads: each demo's gradient against the mean
    // gradient of episodes that act as the majority (the successes) minus
    // that of episodes that act as episode 5 (the failures).
    let mean_of = |act: f32| {
        let other = bimodal(6, 20, move |_| act);
        let gs = probe
            .gradients(&other, &[0, 1, 2, 3, 4, 5], None, 20, 16)
            .unwrap();
        let mut m = vec![0f32; 256];
        for v in &gs {
            for (a, x) in m.iter_mut().zip(v) {
                *a += x / 6.0;
            }
        }
        m
    };
    let (succ, fail) = (mean_of(0.8), mean_of(-0.8));
    let score: Vec<f32> = g
        .iter()
        .map(|v| {
            v.iter()
                .zip(succ.iter().zip(&fail))
                .map(|(x, (s, f))| x * (s - f))
                .sum()
        })
        .collect();
    eprintln!("gradient similarity: {score:.4?}");
    let lowest = score
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map(|m| m.0);
    assert_eq!(lowest, Some(5), "{score:?}");
    assert_eq!(g, probe.gradients(&ds, &all, None, 20, 16).unwrap());
    // A prefix reads fewer frames and gives another gradient.
    assert_ne!(g[0], probe.gradients(&ds, &[0], Some(3), 20, 8).unwrap()[0]);
}

#[test]
fn episode_losses_single_out_an_inconsistent_demo() {
    tch::set_num_threads(1);
    // Every episode acts +0.8 except episode 5, which acts −0.8.
    let ds = bimodal(12, 20, |e| if e == 5 { -0.8 } else { 0.8 });
    let run = tempfile::tempdir().unwrap();
    train(
        &ds,
        &request(600, false),
        run.path(),
        None,
        Device::Cpu,
        &mut |_| {},
    )
    .unwrap();
    let dir = checkpoint_path(run.path(), None).unwrap();
    let losses = episode_losses(&ds, &dir, 8, 0, Device::Cpu).unwrap();
    assert_eq!(losses.len(), 12);
    assert!(losses.iter().all(|l| l.is_finite() && *l > 0.0));
    let max = losses
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map(|m| m.0);
    eprintln!("per-episode losses: {losses:.4?}");
    assert_eq!(max, Some(5), "{losses:?}");
    assert_eq!(
        losses,
        episode_losses(&ds, &dir, 8, 0, Device::Cpu).unwrap()
    );
}
