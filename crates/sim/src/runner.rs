//! Run many episodes across cores, each with its own environment and policy
//! ([`run`]) or in batches that share one policy call per step ([`run_batched`]),
//! and record them as data-model episodes: `observation.*` before each action,
//! `action`, `next.reward`, `next.success`.

use crate::SimError;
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
/// Builds a batch policy for `slots` episodes (the plans of one batch), or
/// says why it could not (every episode of the batch then fails with it).
pub type MakeBatchPolicy<'a> =
    dyn Fn(&[EpisodePlan]) -> Result<Box<dyn BatchPolicy>, String> + Sync + 'a;

/// An episode a transient failure interrupted (its env's worker crashed,
/// hung or passed its memory cap): played again with the same seed on a
/// fresh worker, or, once the env's retries ran out, lost.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Incident {
    /// The episode (its index in the plans).
    pub episode: usize,
    /// Its reset seed.
    pub seed: u64,
    /// Which try failed (1: the first).
    pub attempt: usize,
    /// What happened.
    pub cause: String,
    /// Played again after it (false: the episode is lost).
    pub retried: bool,
}

/// The episodes played, and what interrupted some of them.
#[derive(Debug, Clone)]
pub struct Played {
    /// The finished episodes, in plan order; `source_index` is each one's
    /// plan index (a lost episode leaves a gap).
    pub dataset: Dataset,
    /// Every transient failure, retried or not, in plan order.
    pub incidents: Vec<Incident>,
}

impl Played {
    /// Plan indices of the episodes lost after their retries.
    pub fn lost(&self) -> Vec<usize> {
        self.incidents
            .iter()
            .filter(|i| !i.retried)
            .map(|i| i.episode)
            .collect()
    }

    /// The dataset, refusing lost episodes (collecting demos: every planned
    /// episode or nothing).
    pub fn complete(self) -> Result<Dataset, SimError> {
        let lost: Vec<String> = self
            .incidents
            .iter()
            .filter(|i| !i.retried)
            .map(|i| format!("episode {} (seed {}): {}", i.episode, i.seed, i.cause))
            .collect();
        if lost.is_empty() {
            Ok(self.dataset)
        } else {
            Err(SimError::Runtime(format!(
                "{} episode(s) lost after their retries:\n{}",
                lost.len(),
                lost.join("\n")
            )))
        }
    }
}

/// What one batch (or one episode's tries) left.
struct Part {
    /// (plan index, episode) of those played through.
    finished: Vec<(usize, Episode)>,
    incidents: Vec<Incident>,
    /// The env's own failures (exceptions), each naming its episode.
    failures: Vec<String>,
}

/// How one try of an episode ended.
enum Try {
    Finished(Box<Episode>),
    /// A transient failure; the env's retries.
    Transient(String, usize),
    /// The env's own failure (an exception): the run fails, naming it.
    Failed(String),
}

/// Run `plans` in batches of `batch` episodes stepped in lockstep, the
/// batches in parallel across cores: each step of a batch is one
/// [`BatchPolicy::act`] for its unfinished episodes. Records the same
/// columns as [`run`]; `progress(done, total)` is called as batches finish.
/// Episodes a transient failure interrupted are played again, as a batch of
/// their own, up to their env's retries.
pub fn run_batched(
    task_features: Vec<FeatureSpec>,
    fps: f64,
    plans: &[EpisodePlan],
    batch: usize,
    make_env: &MakeEnv,
    make_policy: &MakeBatchPolicy,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Played, SimError> {
    let done = std::sync::atomic::AtomicUsize::new(0);
    let indices: Vec<usize> = (0..plans.len()).collect();
    let batches: Vec<Part> = indices
        .par_chunks(batch.max(1))
        .map(|group| {
            let mut finished = Vec::new();
            let mut incidents = Vec::new();
            let mut failures = Vec::new();
            let mut pending: Vec<usize> = group.to_vec();
            let mut attempt = 1;
            while !pending.is_empty() {
                let tries = play_batch(plans, &pending, make_env, make_policy);
                let mut again = Vec::new();
                for (i, t) in pending.iter().copied().zip(tries) {
                    match t {
                        Try::Finished(ep) => finished.push((i, *ep)),
                        Try::Failed(why) => failures.push(why),
                        Try::Transient(cause, retries) => {
                            let retried = attempt <= retries;
                            incidents.push(Incident {
                                episode: i,
                                seed: plans[i].seed,
                                attempt,
                                cause,
                                retried,
                            });
                            if retried {
                                again.push(i);
                            }
                        }
                    }
                }
                pending = again;
                attempt += 1;
            }
            progress(
                done.fetch_add(group.len(), std::sync::atomic::Ordering::Relaxed) + group.len(),
                plans.len(),
            );
            Part {
                finished,
                incidents,
                failures,
            }
        })
        .collect();
    collect_played(task_features, fps, plans.len(), batches)
}

/// One try of the episodes `which` (plan indices) as one lockstep batch.
fn play_batch(
    plans: &[EpisodePlan],
    which: &[usize],
    make_env: &MakeEnv,
    make_policy: &MakeBatchPolicy,
) -> Vec<Try> {
    let group: Vec<EpisodePlan> = which
        .iter()
        .map(|&i| EpisodePlan {
            seed: plans[i].seed,
            strategy: plans[i].strategy.clone(),
        })
        .collect();
    let mut envs: Vec<Box<dyn Env>> = group.iter().map(make_env).collect();
    let Some(spec) = envs.first().map(|e| e.spec()) else {
        return Vec::new();
    };
    let mut policy = match make_policy(&group) {
        Ok(p) => p,
        Err(why) => {
            return which
                .iter()
                .zip(&group)
                .map(|(&i, plan)| Try::Failed(failed_episode(&spec, i, plan.seed, &why)))
                .collect()
        }
    };
    let mut obs: Vec<crate::Observation> = Vec::with_capacity(group.len());
    for (i, (env, plan)) in envs.iter_mut().zip(&group).enumerate() {
        obs.push(env.reset(plan.seed));
        policy.reset(i, plan.seed);
    }
    let mut recs: Vec<Recorder> = group.iter().map(|_| Recorder::new(&spec)).collect();
    let mut ended: Vec<Option<Try>> = (0..group.len()).map(|_| None).collect();
    let failed = |env: &dyn Env, i: usize| -> Option<Try> {
        let f = env.failure()?;
        Some(if env.failure_is_transient() {
            Try::Transient(f, env.retries())
        } else {
            Try::Failed(failed_episode(&spec, which[i], group[i].seed, &f))
        })
    };
    let mut active: Vec<usize> = Vec::with_capacity(group.len());
    for (i, env) in envs.iter().enumerate() {
        match failed(env.as_ref(), i) {
            Some(t) => ended[i] = Some(t),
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
            if let Some(t) = failed(envs[i].as_ref(), i) {
                ended[i] = Some(t);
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
    recs.into_iter()
        .zip(ended)
        .zip(&group)
        .map(|((r, end), plan)| match end {
            Some(t) => t,
            None => {
                let mut ep = r.finish(&spec);
                ep.strategy = plan.strategy.clone();
                Try::Finished(Box::new(ep))
            }
        })
        .collect()
}

/// The batches' (or episodes') results as one [`Played`]; an env's own
/// failure anywhere fails the run, naming every one.
fn collect_played(
    task_features: Vec<FeatureSpec>,
    fps: f64,
    total: usize,
    parts: Vec<Part>,
) -> Result<Played, SimError> {
    let failures: Vec<String> = parts.iter().flat_map(|p| p.failures.clone()).collect();
    if !failures.is_empty() {
        return Err(SimError::Runtime(failures_message(total, &failures)));
    }
    let mut finished: Vec<(usize, Episode)> = Vec::new();
    let mut incidents: Vec<Incident> = Vec::new();
    for p in parts {
        finished.extend(p.finished);
        incidents.extend(p.incidents);
    }
    finished.sort_by_key(|(i, _)| *i);
    incidents.sort_by_key(|i| (i.episode, i.attempt));
    let mut ds = Dataset::new(Format::LeRobot, task_features);
    ds.fps = Some(fps);
    ds.episodes = finished
        .into_iter()
        .map(|(i, mut ep)| {
            ep.source_index = i as i64;
            ep
        })
        .collect();
    Ok(Played {
        dataset: ds,
        incidents,
    })
}

/// Run `plans` in parallel; `make` builds an environment and a policy for each
/// plan. `progress(done, total)` is called as episodes finish. An episode a
/// transient failure interrupted is played again, up to its env's retries.
pub fn run(
    task_features: Vec<FeatureSpec>,
    fps: f64,
    plans: &[EpisodePlan],
    make: &MakeEpisode,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Played, SimError> {
    let done = std::sync::atomic::AtomicUsize::new(0);
    let parts: Vec<Part> = plans
        .par_iter()
        .enumerate()
        .map(|(i, plan)| {
            let mut incidents = Vec::new();
            let mut attempt = 1;
            let result = loop {
                let (mut env, mut policy) = make(plan);
                let mut ep = rollout(env.as_mut(), policy.as_mut(), plan.seed);
                ep.strategy = plan.strategy.clone();
                let Some(f) = env.failure() else {
                    break (vec![(i, ep)], Vec::new());
                };
                if !env.failure_is_transient() {
                    break (
                        Vec::new(),
                        vec![failed_episode(&env.spec(), i, plan.seed, &f)],
                    );
                }
                let retried = attempt <= env.retries();
                incidents.push(Incident {
                    episode: i,
                    seed: plan.seed,
                    attempt,
                    cause: f,
                    retried,
                });
                if !retried {
                    break (Vec::new(), Vec::new());
                }
                attempt += 1;
            };
            progress(
                done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1,
                plans.len(),
            );
            Part {
                finished: result.0,
                incidents,
                failures: result.1,
            }
        })
        .collect();
    collect_played(task_features, fps, plans.len(), parts)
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
