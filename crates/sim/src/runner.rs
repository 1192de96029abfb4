//! Run many episodes across cores, each with its own environment and policy,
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

/// Roll out one episode.
pub fn rollout(env: &mut dyn Env, policy: &mut dyn Policy, seed: u64) -> Episode {
    let spec = env.spec();
    let mut obs = env.reset(seed);
    policy.reset(seed);
    let mut ep = Episode {
        source_index: 0,
        ..Default::default()
    };
    let mut columns: Vec<Vec<f32>> = vec![Vec::new(); spec.observation.len()];
    let (mut actions, mut rewards, mut successes) = (Vec::new(), Vec::new(), Vec::new());
    let mut action = vec![0f32; spec.action_dims];
    let mut success = false;
    for _ in 0..spec.max_steps {
        policy.act(&obs, &mut action);
        for (c, v) in columns.iter_mut().zip(&obs.0) {
            c.extend_from_slice(v);
        }
        actions.extend_from_slice(&action);
        let step = env.step(&action);
        rewards.push(step.reward);
        successes.push(step.success as u8 as f32);
        success |= step.success;
        obs = step.observation;
        if step.done {
            break;
        }
    }
    ep.len = rewards.len();
    for ((key, _), c) in spec.observation.iter().zip(columns) {
        ep.features.insert(key.to_string(), c);
    }
    ep.features.insert("action".into(), actions);
    ep.features
        .insert(demo_score_data::keys::NEXT_REWARD.into(), rewards);
    ep.features
        .insert(demo_score_data::keys::NEXT_SUCCESS.into(), successes);
    ep.success = Some(success as u8 as f32);
    ep
}

/// Run `plans` in parallel; `make` builds an environment and a policy for each
/// plan. `progress(done, total)` is called as episodes finish.
pub fn run(
    task_features: Vec<FeatureSpec>,
    fps: f64,
    plans: &[EpisodePlan],
    make: &MakeEpisode,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Dataset {
    let done = std::sync::atomic::AtomicUsize::new(0);
    let episodes: Vec<Episode> = plans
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
            ep
        })
        .collect();
    let mut ds = Dataset::new(Format::LeRobot, task_features);
    ds.fps = Some(fps);
    ds.episodes = episodes;
    ds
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
