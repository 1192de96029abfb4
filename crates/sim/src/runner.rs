//! Run many episodes across cores, each with its own environment and policy
//! ([`run`]) or in batches that share one policy call per step ([`run_batched`]),
//! and record them as data-model episodes: `observation.*` before each action,
//! `action`, `next.reward`, `next.success`.

use demo_score_data::{Dataset, Episode, FeatureSpec, Format};
use rayon::prelude::*;

use crate::{Env, Policy};

/// Builds the environment and policy for one planned episode.
pub type MakeEpisode<'a> = dyn Fn(&EpisodePlan) -> (Box<dyn Env>, Box<dyn Policy>) + Sync + 'a;

/// What to run: seeds and a label per episode.
pub struct EpisodePlan {
    /// The episode's reset seed.
    pub seed: u64,
    /// The strategy label to record, if any.
    pub strategy: Option<String>,
}

/// One episode's columns as it is played.
struct Recorder {
    columns: Vec<Vec<f32>>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    successes: Vec<f32>,
    success: bool,
}

impl Recorder {
    fn new(spec: &crate::EnvSpec) -> Recorder {
        Recorder {
            columns: vec![Vec::new(); spec.observation.len()],
            actions: Vec::new(),
            rewards: Vec::new(),
            successes: Vec::new(),
            success: false,
        }
    }

    /// The observation `obs` was answered with `action`, and the env did `step`.
    fn record(&mut self, obs: &crate::Observation, action: &[f32], step: &crate::Step) {
        for (c, v) in self.columns.iter_mut().zip(&obs.0) {
            c.extend_from_slice(v);
        }
        self.actions.extend_from_slice(action);
        self.rewards.push(step.reward);
        self.successes.push(step.success as u8 as f32);
        self.success |= step.success;
    }

    fn finish(self, spec: &crate::EnvSpec) -> Episode {
        let mut ep = Episode {
            source_index: 0,
            ..Default::default()
        };
        ep.len = self.rewards.len();
        for ((key, _), c) in spec.observation.iter().zip(self.columns) {
            ep.features.insert(key.to_string(), c);
        }
        ep.features.insert("action".into(), self.actions);
        ep.features
            .insert(demo_score_data::keys::NEXT_REWARD.into(), self.rewards);
        ep.features
            .insert(demo_score_data::keys::NEXT_SUCCESS.into(), self.successes);
        ep.success = Some(self.success as u8 as f32);
        ep
    }
}

/// Roll out one episode.
pub fn rollout(env: &mut dyn Env, policy: &mut dyn Policy, seed: u64) -> Episode {
    let spec = env.spec();
    let mut obs = env.reset(seed);
    policy.reset(seed);
    let mut rec = Recorder::new(&spec);
    let mut action = vec![0f32; spec.action_dims];
    for _ in 0..spec.max_steps {
        policy.act(&obs, &mut action);
        let step = env.step(&action);
        rec.record(&obs, &action, &step);
        obs = step.observation;
        if step.done {
            break;
        }
    }
    rec.finish(&spec)
}

/// A policy that acts in several episodes at once (one network call per step
/// for all of them: [`run_batched`]).
pub trait BatchPolicy {
    /// Start the episode in slot `slot` with reset seed `seed`.
    fn reset(&mut self, slot: usize, seed: u64);
    /// Actions for the slots in `active` (ascending), given their observations
    /// in the same order.
    fn act(
        &mut self,
        active: &[usize],
        observations: &[&crate::Observation],
        actions: &mut [Vec<f32>],
    );
}

/// Episodes [`run`] and [`run_batched`] play at once (the worker threads).
pub fn workers() -> usize {
    rayon::current_num_threads()
}

/// Builds the environment for one planned episode.
pub type MakeEnv<'a> = dyn Fn(&EpisodePlan) -> Box<dyn Env> + Sync + 'a;
/// Builds a batch policy for `slots` episodes (the plans of one batch).
pub type MakeBatchPolicy<'a> = dyn Fn(&[EpisodePlan]) -> Box<dyn BatchPolicy> + Sync + 'a;

/// Run `plans` in batches of `batch` episodes stepped in lockstep, the
/// batches in parallel across cores: each step of a batch is one
/// [`BatchPolicy::act`] for its unfinished episodes. Records the same
/// columns as [`run`]; `progress(done, total)` is called as batches finish.
pub fn run_batched(
    task_features: Vec<FeatureSpec>,
    fps: f64,
    plans: &[EpisodePlan],
    batch: usize,
    make_env: &MakeEnv,
    make_policy: &MakeBatchPolicy,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Dataset, String> {
    let done = std::sync::atomic::AtomicUsize::new(0);
    let batches: Vec<(Vec<Episode>, Vec<String>)> = plans
        .par_chunks(batch.max(1))
        .enumerate()
        .map(|(k, group)| {
            let mut envs: Vec<Box<dyn Env>> = group.iter().map(make_env).collect();
            let mut policy = make_policy(group);
            let spec = envs.first().map(|e| e.spec());
            let Some(spec) = spec else {
                return (Vec::new(), Vec::new());
            };
            let start = k * batch.max(1);
            let mut failures = Vec::new();
            let mut obs: Vec<crate::Observation> = Vec::with_capacity(group.len());
            for (i, (env, plan)) in envs.iter_mut().zip(group).enumerate() {
                obs.push(env.reset(plan.seed));
                policy.reset(i, plan.seed);
            }
            let mut recs: Vec<Recorder> = group.iter().map(|_| Recorder::new(&spec)).collect();
            let mut active: Vec<usize> = Vec::with_capacity(group.len());
            for (i, env) in envs.iter().enumerate() {
                match env.failure() {
                    Some(f) => failures.push(failed_episode(&spec, start + i, group[i].seed, &f)),
                    None => active.push(i),
                }
            }
            let mut actions = vec![vec![0f32; spec.action_dims]; group.len()];
            for _ in 0..spec.max_steps {
                if active.is_empty() {
                    break;
                }
                let views: Vec<&crate::Observation> = active.iter().map(|&i| &obs[i]).collect();
                policy.act(&active, &views, &mut actions[..active.len()]);
                let mut still = Vec::with_capacity(active.len());
                for (j, &i) in active.iter().enumerate() {
                    let step = envs[i].step(&actions[j]);
                    if let Some(f) = envs[i].failure() {
                        failures.push(failed_episode(&spec, start + i, group[i].seed, &f));
                        continue;
                    }
                    recs[i].record(&obs[i], &actions[j], &step);
                    if !step.done {
                        still.push(i);
                    }
                    obs[i] = step.observation;
                }
                active = still;
            }
            let episodes: Vec<Episode> = recs
                .into_iter()
                .zip(group)
                .map(|(r, plan)| {
                    let mut ep = r.finish(&spec);
                    ep.strategy = plan.strategy.clone();
                    ep
                })
                .collect();
            progress(
                done.fetch_add(episodes.len(), std::sync::atomic::Ordering::Relaxed)
                    + episodes.len(),
                plans.len(),
            );
            (episodes, failures)
        })
        .collect();
    let failures: Vec<String> = batches.iter().flat_map(|b| b.1.clone()).collect();
    if !failures.is_empty() {
        return Err(failures_message(plans.len(), &failures));
    }
    let mut ds = Dataset::new(Format::LeRobot, task_features);
    ds.fps = Some(fps);
    ds.episodes = batches.into_iter().flat_map(|b| b.0).collect();
    for (i, ep) in ds.episodes.iter_mut().enumerate() {
        ep.source_index = i as i64;
    }
    Ok(ds)
}

/// Run `plans` in parallel; `make` builds an environment and a policy for each
/// plan. `progress(done, total)` is called as episodes finish.
pub fn run(
    task_features: Vec<FeatureSpec>,
    fps: f64,
    plans: &[EpisodePlan],
    make: &MakeEpisode,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Dataset, String> {
    let done = std::sync::atomic::AtomicUsize::new(0);
    let played: Vec<(Episode, Option<String>)> = plans
        .par_iter()
        .enumerate()
        .map(|(i, plan)| {
            let (mut env, mut policy) = make(plan);
            let mut ep = rollout(env.as_mut(), policy.as_mut(), plan.seed);
            ep.source_index = i as i64;
            ep.strategy = plan.strategy.clone();
            progress(
                done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1,
                plans.len(),
            );
            let failure = env
                .failure()
                .map(|f| failed_episode(&env.spec(), i, plan.seed, &f));
            (ep, failure)
        })
        .collect();
    let failures: Vec<String> = played.iter().filter_map(|p| p.1.clone()).collect();
    if !failures.is_empty() {
        return Err(failures_message(plans.len(), &failures));
    }
    let mut ds = Dataset::new(Format::LeRobot, task_features);
    ds.fps = Some(fps);
    ds.episodes = played.into_iter().map(|p| p.0).collect();
    Ok(ds)
}

fn failed_episode(spec: &crate::EnvSpec, episode: usize, seed: u64, why: &str) -> String {
    format!("env {}, episode {episode} (seed {seed}): {why}", spec.name)
}

fn failures_message(total: usize, failures: &[String]) -> String {
    format!(
        "{} of {total} episodes failed (the others ran to the end):\n{}",
        failures.len(),
        failures.join("\n")
    )
}

/// The features a rollout of an environment with this spec records.
pub fn features(spec: &crate::EnvSpec) -> Vec<FeatureSpec> {
    let mut f: Vec<FeatureSpec> = spec
        .observation
        .iter()
        .map(|(k, d)| FeatureSpec::new(*k, *d))
        .collect();
    f.push(FeatureSpec::new("action", spec.action_dims));
    f.push(FeatureSpec::new(demo_score_data::keys::NEXT_REWARD, 1));
    f.push(FeatureSpec {
        key: demo_score_data::keys::NEXT_SUCCESS.into(),
        dims: 1,
        dtype: "bool".into(),
        names: None,
    });
    f
}
