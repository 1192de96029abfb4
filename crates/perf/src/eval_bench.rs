//! `demo-score perf eval`: evaluation throughput of a policy in simulation,
//! with the network called once per step for a batch of episodes (what
//! `rollout`, `eval` and the pipeline do) beside once per episode and step
//! (the reference). Both play the same seeds with the same checkpoint.

use std::path::Path;
use std::time::Instant;

use demo_score_experiment::rollout::{rollouts_with, Inference};
use demo_score_policy::config::PolicyConfig;
use demo_score_policy::train::{checkpoint_path, train, TrainRequest};
use serde::Serialize;

/// What to evaluate.
#[derive(Debug, Clone)]
pub struct EvalBenchConfig {
    /// Simulated task.
    pub task: String,
    /// Policy class (`diffusion` or `act`).
    pub policy: String,
    /// Its preset (`cpu`, `resmlp`, `paper`).
    pub preset: String,
    /// Episodes per mode.
    pub episodes: usize,
    /// Training steps for the checkpoint (throughput barely depends on them;
    /// episode lengths do: an untrained policy runs every episode to the end).
    pub train_steps: usize,
    /// Scripted demos it is trained on.
    pub demos: usize,
}

impl Default for EvalBenchConfig {
    fn default() -> Self {
        EvalBenchConfig {
            task: "aloha-insertion".into(),
            policy: "diffusion".into(),
            preset: "resmlp".into(),
            episodes: 40,
            train_steps: 200,
            demos: 10,
        }
    }
}

/// One inference mode's figures.
#[derive(Debug, Clone, Serialize)]
pub struct EvalBenchRow {
    /// `batched` or `one-at-a-time`.
    pub mode: String,
    /// Episodes played.
    pub episodes: usize,
    /// Environment steps in all.
    pub env_steps: usize,
    /// Wall time.
    pub seconds: f64,
    /// Episodes per second.
    pub episodes_per_s: f64,
    /// Environment steps per second.
    pub env_steps_per_s: f64,
    /// Successful episodes.
    pub successes: usize,
}

/// Train a checkpoint under `work`, then time both modes on the same seeds.
pub fn run(
    cfg: &EvalBenchConfig,
    work: &Path,
    log: &mut dyn FnMut(&str),
) -> Result<Vec<EvalBenchRow>, String> {
    let info = demo_score_sim::tasks()
        .into_iter()
        .find(|t| t.name == cfg.task)
        .ok_or_else(|| format!("unknown task {:?}", cfg.task))?;
    let strategy = info
        .strategies
        .first()
        .ok_or_else(|| format!("task {} has no scripted strategy", cfg.task))?;
    let demos = demo_score_sim::collect::collect(
        &cfg.task,
        &[(strategy.name.to_string(), cfg.demos)],
        0,
        &|_, _| {},
    )?;
    let config = PolicyConfig::preset(&cfg.policy, &cfg.preset).map_err(|e| e.to_string())?;
    let spec = demo_score_sim::try_make_env(&cfg.task)?.spec();
    let req = TrainRequest {
        config,
        steps: cfg.train_steps,
        checkpoints: vec![cfg.train_steps],
        obs_keys: spec.observation.iter().map(|o| o.0.to_string()).collect(),
        action_key: "action".into(),
        seed: 0,
        success_flag: false,
        init_from: None,
    };
    log(&format!(
        "training {} {} for {} steps on {} {} demos",
        cfg.policy, cfg.preset, cfg.train_steps, cfg.demos, strategy.name
    ));
    train(&demos, &req, work, None, tch::Device::Cpu, &mut |_| {}).map_err(|e| e.to_string())?;
    let dir = checkpoint_path(work, None).map_err(|e| e.to_string())?;
    let mut rows = Vec::new();
    for (mode, inference) in [
        ("one-at-a-time", Inference::OneAtATime),
        ("batched", Inference::Batched),
    ] {
        let t = Instant::now();
        let ds = rollouts_with(
            &dir,
            &cfg.task,
            cfg.episodes,
            1000,
            "bench",
            inference,
            &|_, _| {},
        )?
        .dataset;
        let seconds = t.elapsed().as_secs_f64();
        let env_steps: usize = ds.episodes.iter().map(|e| e.len).sum();
        let successes = ds
            .episodes
            .iter()
            .filter(|e| e.success.unwrap_or(0.0) >= 0.5)
            .count();
        log(&format!("{mode}: {seconds:.1} s"));
        rows.push(EvalBenchRow {
            mode: mode.into(),
            episodes: cfg.episodes,
            env_steps,
            seconds,
            episodes_per_s: cfg.episodes as f64 / seconds,
            env_steps_per_s: env_steps as f64 / seconds,
            successes,
        });
    }
    Ok(rows)
}

/// The rows as a table, with batching's speed-up.
pub fn format_report(cfg: &EvalBenchConfig, rows: &[EvalBenchRow]) -> String {
    let mut s = format!(
        "Evaluation of a {} {} policy on {} ({} episodes, {} threads)\n| inference | episodes/s | env steps/s | successes |\n|---|---|---|---|\n",
        cfg.policy,
        cfg.preset,
        cfg.task,
        cfg.episodes,
        demo_score_sim::runner::workers()
    );
    for r in rows {
        s += &format!(
            "| {} | {:.2} | {:.0} | {} / {} |\n",
            r.mode, r.episodes_per_s, r.env_steps_per_s, r.successes, r.episodes
        );
    }
    if let [one, batched] = rows {
        s += &format!(
            "batched over one-at-a-time: {:.2}x\n",
            batched.episodes_per_s / one.episodes_per_s
        );
    }
    s
}
