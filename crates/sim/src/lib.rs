//! # demo-score-sim
//!
//! Where rollouts come from. An [`Env`] is reset with a seed and stepped with
//! actions; its observations are named features matching the data model, so a
//! rollout *is* an [`Episode`](demo_score_data::Episode). A [`Policy`] maps
//! observations to actions: the scripted demonstrators (one per strategy)
//! live here; learned policies are `demo-score-policy`'s, joined to a task by
//! `demo-score-experiment`'s rollout module. [`runner`] runs many episodes
//! across cores, one environment per episode, and [`collect`] records
//! labelled demos of a strategy mix.
//!
//! Tasks: [`gap_reach`], a fast pure-Rust task for tests and the quick demo,
//! and [`aloha`], gym-aloha's bimanual peg insertion on MuJoCo 3.3.7, with the
//! scripted insertion demonstrator and its strategies in [`aloha_script`];
//! [`square`], robomimic's Square (robosuite's `NutAssemblySquare`) hosted
//! by the bridge, with its scripted grasps; and any Python gymnasium
//! environment, `gym:ID` or `python:MODULE:FACTORY`, through worker
//! processes ([`python_env`]).
//!
//! ```
//! use demo_score_sim::{make_env, make_script, Env, Policy};
//!
//! let mut env = make_env("gap-reach").unwrap();
//! let mut script = make_script("gap-reach", "wide", 0.0).unwrap();
//! let mut obs = env.reset(3);
//! script.reset(3);
//! let mut action = vec![0.0; env.spec().action_dims];
//! let mut success = false;
//! for _ in 0..env.spec().max_steps {
//!     script.act(&obs, &mut action);
//!     let step = env.step(&action);
//!     obs = step.observation;
//!     success |= step.success;
//!     if step.done {
//!         break;
//!     }
//! }
//! assert!(success, "the scripted wide-gap strategy succeeds without noise");
//! ```

#![warn(missing_docs)]

pub mod aloha;
pub mod aloha_script;
pub mod camera;
pub mod collect;
pub mod error;
pub mod gap_reach;
pub mod occlusion;
pub mod python_env;
pub mod rng;
pub mod runner;
pub mod square;

pub use error::SimError;

use serde::Serialize;

/// What a task exposes: its observation features (key, dims), action width,
/// and episode horizon.
#[derive(Debug, Clone, Serialize)]
pub struct EnvSpec {
    /// The task's name.
    pub name: &'static str,
    /// Observation features: (key, width), in order.
    pub observation: Vec<(&'static str, usize)>,
    /// Action width.
    pub action_dims: usize,
    /// Episode horizon in steps.
    pub max_steps: usize,
    /// Control rate (frames per second).
    pub fps: f64,
}

/// One observation: values per feature, in [`EnvSpec::observation`] order.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation(pub Vec<Vec<f32>>);

/// What one environment step returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// The observation after the step.
    pub observation: Observation,
    /// The reward.
    pub reward: f32,
    /// The episode is over (success or an unrecoverable failure).
    pub done: bool,
    /// Whether the task is solved.
    pub success: bool,
}

/// A simulated task. Deterministic given the reset seed and the actions.
pub trait Env: Send {
    /// The task's observation and action layout.
    fn spec(&self) -> EnvSpec;
    /// Start an episode from `seed`; returns the first observation.
    fn reset(&mut self, seed: u64) -> Observation;
    /// Apply one action.
    fn step(&mut self, action: &[f32]) -> Step;
    /// Why the environment could not go on (a Python environment's exception
    /// or a dead worker), once it happened; the episode then ends there.
    fn failure(&self) -> Option<String> {
        None
    }
    /// Was the failure its host's (a worker that crashed, hung past its
    /// deadline or passed its memory cap), so that the same seed may play
    /// through on a fresh one? The runner then plays the episode again.
    fn failure_is_transient(&self) -> bool {
        false
    }
    /// How many times the runner plays an episode again after a transient
    /// failure (the built-in tasks have none).
    fn retries(&self) -> usize {
        0
    }
}

/// Anything that chooses actions: a scripted strategy or a learned policy.
pub trait Policy: Send {
    /// Called at the start of each episode.
    fn reset(&mut self, seed: u64);
    /// Write the action for `observation` into `action`.
    fn act(&mut self, observation: &Observation, action: &mut [f32]);
}

/// A task as listed by `demo-score tasks`.
#[derive(Debug, Clone, Serialize)]
pub struct TaskInfo {
    /// The task's name.
    pub name: &'static str,
    /// What it is.
    pub description: &'static str,
    /// Its scripted strategies.
    pub strategies: Vec<StrategyInfo>,
    /// Observation features: (key, width).
    pub observation: Vec<(&'static str, usize)>,
    /// Action width.
    pub action_dims: usize,
    /// Episode horizon in steps.
    pub max_steps: usize,
    /// Whether the task needs the MuJoCo library.
    pub mujoco: bool,
}

/// A scripted strategy as `demo-score tasks` lists it.
#[derive(Debug, Clone, Serialize)]
pub struct StrategyInfo {
    /// The strategy's name.
    pub name: &'static str,
    /// What it does.
    pub description: &'static str,
    /// Whether a policy imitating it is expected to be reliable.
    pub reliable: bool,
}

/// A task's scripted strategies: (name, its script's parameters,
/// description, reliable for a learned policy).
pub(crate) type StrategyTable<V> = [(&'static str, V, &'static str, bool)];

/// A strategy table as `demo-score tasks` lists it.
pub(crate) fn strategy_infos<V>(table: &StrategyTable<V>) -> Vec<StrategyInfo> {
    table
        .iter()
        .map(|&(name, _, description, reliable)| StrategyInfo {
            name,
            description,
            reliable,
        })
        .collect()
}

/// The script parameters of a strategy name, `None` for an unknown one.
pub(crate) fn strategy_variant<V: Copy>(table: &StrategyTable<V>, strategy: &str) -> Option<V> {
    table.iter().find(|s| s.0 == strategy).map(|s| s.1)
}

/// Every task demo-score can simulate.
pub fn tasks() -> Vec<TaskInfo> {
    let a = aloha::spec();
    vec![
        gap_reach::info(),
        TaskInfo {
            name: aloha::NAME,
            description: "gym-aloha bimanual peg insertion on MuJoCo 3.3.7 (50 Hz, 400 steps, reward 0-4, success = peg touches pin); demos scripted in the mocap scene and replayed in joint space",
            strategies: aloha_script::strategies(),
            observation: a.observation,
            action_dims: a.action_dims,
            max_steps: a.max_steps,
            mujoco: true,
        },
        {
            let q = square::spec();
            TaskInfo {
                name: square::NAME,
                description: "robomimic's Square: robosuite 1.5.2 NutAssemblySquare (Panda, OSC_POSE, 20 Hz, 400 steps, success = nut on the square peg, gripper away) through the gymnasium bridge; needs `make square-setup`",
                strategies: square::strategies(),
                observation: q.observation,
                action_dims: q.action_dims,
                max_steps: q.max_steps,
                mujoco: true,
            }
        },
    ]
}

/// A fresh environment for `task` (`None` for an unknown task or one whose
/// simulator cannot be loaded; [`try_make_env`] says why).
pub fn make_env(task: &str) -> Option<Box<dyn Env>> {
    try_make_env(task).ok()
}

/// A fresh environment for `task`, or why there is none.
pub fn try_make_env(task: &str) -> Result<Box<dyn Env>, SimError> {
    match task {
        gap_reach::NAME => Ok(Box::new(gap_reach::GapReach::new())),
        aloha::NAME => Ok(Box::new(aloha::AlohaInsertion::new()?)),
        square::NAME => Ok(Box::new(square::make()?)),
        t if python_env::is_python_task(t) => Ok(Box::new(python_env::PyEnv::make(t)?)),
        other => Err(SimError::bad(format!(
            "unknown task {other:?}; `demo-score tasks` lists them"
        ))),
    }
}

/// The scripted demonstrator of `strategy` on `task`; `action_noise` (σ) adds
/// Gaussian noise to its actions, standing in for a learned policy's errors.
pub fn make_script(task: &str, strategy: &str, action_noise: f32) -> Option<Box<dyn Policy>> {
    match task {
        gap_reach::NAME => {
            gap_reach::Script::new(strategy, action_noise).map(|s| Box::new(s) as Box<dyn Policy>)
        }
        // Noise on the replayed joint targets (radians), grippers untouched.
        aloha::NAME => aloha_script::AlohaScript::new(strategy, action_noise)
            .map(|s| Box::new(s) as Box<dyn Policy>),
        // Noise on the normalised OSC actions, the gripper untouched.
        square::NAME => square::SquareScript::new(strategy, action_noise)
            .map(|s| Box::new(s) as Box<dyn Policy>),
        _ => None,
    }
}
