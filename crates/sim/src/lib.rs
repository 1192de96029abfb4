//! # demo-score-sim
//!
//! Where rollouts come from. An [`Env`] is reset with a seed and stepped with
//! actions; its observations are named features matching the data model, so a
//! rollout *is* an [`Episode`](demo_score_data::Episode). A [`Policy`] maps
//! observations to actions: scripted demonstrators (one per strategy) here,
//! learned policies in `demo-score-policy`. [`runner`] runs many episodes
//! across cores, one environment per episode.
//!
//! Tasks: [`gap_reach`], a fast pure-Rust task for tests and the quick demo,
//! and [`aloha`], gym-aloha's bimanual peg insertion on MuJoCo (its scripted
//! demonstrator and strategies are not written yet).

pub mod aloha;
pub mod aloha_script;
pub mod collect;
pub mod gap_reach;
pub mod rng;
pub mod runner;

use serde::Serialize;

/// What a task exposes: its observation features (key, dims), action width,
/// and episode horizon.
#[derive(Debug, Clone, Serialize)]
pub struct EnvSpec {
    pub name: &'static str,
    pub observation: Vec<(&'static str, usize)>,
    pub action_dims: usize,
    pub max_steps: usize,
    pub fps: f64,
}

/// One observation: values per feature, in [`EnvSpec::observation`] order.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation(pub Vec<Vec<f32>>);

#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub observation: Observation,
    pub reward: f32,
    /// The episode is over (success or an unrecoverable failure).
    pub done: bool,
    pub success: bool,
}

/// A simulated task. Deterministic given the reset seed and the actions.
pub trait Env: Send {
    fn spec(&self) -> EnvSpec;
    fn reset(&mut self, seed: u64) -> Observation;
    fn step(&mut self, action: &[f32]) -> Step;
}

/// Anything that chooses actions: a scripted strategy or a learned policy.
pub trait Policy: Send {
    /// Called at the start of each episode.
    fn reset(&mut self, seed: u64);
    fn act(&mut self, observation: &Observation, action: &mut [f32]);
}

/// A task as listed by `demo-score tasks`.
#[derive(Debug, Clone, Serialize)]
pub struct TaskInfo {
    pub name: &'static str,
    pub description: &'static str,
    pub strategies: Vec<StrategyInfo>,
    pub observation: Vec<(&'static str, usize)>,
    pub action_dims: usize,
    pub max_steps: usize,
    /// Whether the task needs the MuJoCo library.
    pub mujoco: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct StrategyInfo {
    pub name: &'static str,
    pub description: &'static str,
    /// Whether a policy imitating it is expected to be reliable.
    pub reliable: bool,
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
    ]
}

/// A fresh environment for `task` (`None` for an unknown task or one whose
/// simulator cannot be loaded; [`try_make_env`] says why).
pub fn make_env(task: &str) -> Option<Box<dyn Env>> {
    try_make_env(task).ok()
}

pub fn try_make_env(task: &str) -> Result<Box<dyn Env>, String> {
    match task {
        gap_reach::NAME => Ok(Box::new(gap_reach::GapReach::new())),
        aloha::NAME => Ok(Box::new(aloha::AlohaInsertion::new()?)),
        other => Err(format!(
            "unknown task {other:?}; `demo-score tasks` lists them"
        )),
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
        _ => None,
    }
}
