//! Diffusion Policy on the fast task: imitation, checkpoint reload, resume.

use demo_score_policy::config::{ActConfig, Denoiser, DiffusionConfig, OptimConfig, PolicyConfig};
use demo_score_policy::train::{
    checkpoint_path, even_checkpoints, saved_checkpoints, train, TrainRequest,
};
use demo_score_policy::{Actor, Loaded};
use demo_score_sim::collect::collect;
use demo_score_sim::runner::rollout;

/// The fast task's observation is one feature, so the actor sees it as is.
struct Sim(Actor);

impl demo_score_sim::Policy for Sim {
    fn reset(&mut self, seed: u64) {
        self.0.reset(seed);
    }
    fn act(&mut self, obs: &demo_score_sim::Observation, action: &mut [f32]) {
        self.0.act(&obs.0[0], action);
    }
}

fn small() -> PolicyConfig {
    PolicyConfig::Diffusion(DiffusionConfig {
        denoiser: Denoiser::Mlp {
            hidden: vec![128, 128],
            timestep_embedding: 64,
        },
        optim: OptimConfig {
            batch: 64,
            lr: 1e-3,
            warmup_steps: 50,
            ..DiffusionConfig::cpu().optim
        },
        ..DiffusionConfig::cpu()
    })
}

fn request(steps: usize) -> TrainRequest {
    request_for(small(), steps)
}

fn request_for(config: PolicyConfig, steps: usize) -> TrainRequest {
    TrainRequest {
        config,
        steps,
        checkpoints: even_checkpoints(steps, 2),
        obs_keys: vec!["observation.state".into()],
        action_key: "action".into(),
        seed: 3,
        success_flag: false,
        init_from: None,
    }
}

/// A checkpoint's trained weights, by name.
fn raw_weights(dir: &std::path::Path) -> Vec<(String, tch::Tensor)> {
    let mut w = tch::Tensor::read_safetensors(dir.join("raw.safetensors")).unwrap();
    w.sort_by(|a, b| a.0.cmp(&b.0));
    w
}

fn success_rate(dir: &std::path::Path, episodes: u64) -> f32 {
    let mut ok = 0;
    for seed in 0..episodes {
        let mut env = demo_score_sim::make_env("gap-reach").unwrap();
        let mut actor = Sim(Actor::new(Loaded::load(dir).unwrap(), 1));
        ok += (rollout(env.as_mut(), &mut actor, 10_000 + seed).success == Some(1.0)) as usize;
    }
    ok as f32 / episodes as f32
}

#[test]
fn imitates_one_strategy_on_the_fast_task() {
    // One intra-op thread: deterministic reductions, and no oversubscription when tests run in parallel.
    tch::set_num_threads(1);
    let demos = collect("gap-reach", &[("wide".into(), 30)], 0, &|_, _| {}).unwrap();
    let run = tempfile::tempdir().unwrap();
    let steps: usize = std::env::var("DP_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3000);
    let saved = train(
        &demos,
        &request(steps),
        run.path(),
        None,
        tch::Device::Cpu,
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(saved, vec![steps / 2, steps]);
    let rate = success_rate(&checkpoint_path(run.path(), None).unwrap(), 20);
    eprintln!("gap-reach, 30 `wide` demos, {steps} steps: success {rate}");
    assert!(rate >= 0.9, "success {rate}");
}

#[test]
fn reload_is_deterministic_and_training_resumes() {
    tch::set_num_threads(1);
    let demos = collect(
        "gap-reach",
        &[("wide".into(), 5), ("narrow".into(), 5)],
        0,
        &|_, _| {},
    )
    .unwrap();
    let run = tempfile::tempdir().unwrap();
    train(
        &demos,
        &request(100),
        run.path(),
        None,
        tch::Device::Cpu,
        &mut |_| {},
    )
    .unwrap();
    let dir = checkpoint_path(run.path(), Some(100)).unwrap();
    let act = |seed| {
        let mut env = demo_score_sim::make_env("gap-reach").unwrap();
        let mut actor = Sim(Actor::new(Loaded::load(&dir).unwrap(), 1));
        rollout(env.as_mut(), &mut actor, seed)
            .feature("action")
            .unwrap()
            .to_vec()
    };
    assert_eq!(act(4), act(4), "same checkpoint, same seed, same actions");
    assert_ne!(act(4), act(5));

    // Kill after the first checkpoint: the rerun resumes from step 50 and,
    // with AdamW's moments and the sampler restored, ends on the same weights.
    let uninterrupted = raw_weights(&dir);
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(saved_checkpoints(run.path()), vec![50]);
    let mut first_step = None;
    train(
        &demos,
        &request(100),
        run.path(),
        None,
        tch::Device::Cpu,
        &mut |p| {
            first_step.get_or_insert(p.step);
        },
    )
    .unwrap();
    assert_eq!(saved_checkpoints(run.path()), vec![50, 100]);
    let resumed = raw_weights(&dir);
    assert_eq!(resumed.len(), uninterrupted.len());
    for ((name, a), (_, b)) in resumed.iter().zip(&uninterrupted) {
        assert!(a.equal(b), "{name} differs after resuming");
    }
    assert_eq!(
        first_step,
        Some(100),
        "progress reported from the resumed step on"
    );
    // A different request in the same folder is refused.
    let mut other = request(100);
    other.seed = 9;
    assert!(train(
        &demos,
        &other,
        run.path(),
        None,
        tch::Device::Cpu,
        &mut |_| {}
    )
    .unwrap_err()
    .to_string()
    .contains("different settings"));
}

#[test]
fn act_imitates_one_strategy_on_the_fast_task() {
    tch::set_num_threads(1);
    let demos = collect("gap-reach", &[("wide".into(), 30)], 0, &|_, _| {}).unwrap();
    let run = tempfile::tempdir().unwrap();
    let steps = 800;
    let config = PolicyConfig::Act(ActConfig {
        optim: OptimConfig {
            lr: 1e-3,
            ..ActConfig::cpu().optim
        },
        ..ActConfig::cpu()
    });
    let train_into_run = || {
        train(
            &demos,
            &request_for(config.clone(), steps),
            run.path(),
            None,
            tch::Device::Cpu,
            &mut |_| {},
        )
        .unwrap()
    };
    train_into_run();
    let dir = checkpoint_path(run.path(), None).unwrap();
    // Resuming from step 400 ends on the same weights (dropout included).
    let final_weights = raw_weights(&dir);
    std::fs::remove_dir_all(&dir).unwrap();
    train_into_run();
    for ((name, a), (_, b)) in raw_weights(&dir).iter().zip(&final_weights) {
        assert!(a.equal(b), "{name} differs after resuming");
    }
    let rate = success_rate(&dir, 20);
    eprintln!("gap-reach, 30 `wide` demos, ACT cpu, {steps} steps: success {rate}");
    assert!(rate >= 0.9, "success {rate}");
    // ACT acts with the prior's mean: reloads act identically whatever the seed.
    let act = |seed| {
        let mut env = demo_score_sim::make_env("gap-reach").unwrap();
        let mut actor = Sim(Actor::new(Loaded::load(&dir).unwrap(), 1));
        rollout(env.as_mut(), &mut actor, seed)
            .feature("action")
            .unwrap()
            .to_vec()
    };
    assert_eq!(act(4), act(4));
}
