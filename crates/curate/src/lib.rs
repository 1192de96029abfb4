//! # demo-score-curate
//!
//! The Demo-SCORE method (Chen, Lessing, Liu, Finn, 2025): from demos plus
//! labelled rollouts of several checkpoints of a policy trained on them, learn
//! which states look like the policy's successes, and keep the demos that do.
//!
//! 1. One small step classifier per training checkpoint ([`mlp`]), trained on
//!    that checkpoint's rollouts, cross-validated after every epoch on the
//!    held-out checkpoint; the (checkpoint, epoch) with the lowest held-out BCE
//!    wins ([`engine::curate`]).
//! 2. γ = the winner's mean probability on its own training rollouts.
//! 3. Demos (and successful rollouts) scoring above γ are kept; at chunk level,
//!    policy training windows are kept instead.
//! 4. Each demo's coverage by the chosen classifier's rollouts is measured
//!    ([`coverage`]): a demo mostly outside them was scored by extrapolation.
//!
//! Everything is deterministic given [`CurateConfig::seed`]. The crate knows
//! nothing of files beyond `demo-score-data`'s `Dataset`; writing the output
//! folder is the CLI's job (`demo-score curate`).

pub mod config;
pub mod coverage;
pub mod engine;
pub mod features;
pub mod mlp;
pub mod output;
pub mod rng;
pub mod summary;
pub mod synthetic;
mod traj;

pub use config::{ClassifierKind, ConfigError, CurateConfig, Level, Selection, Threshold};
pub use engine::{
    curate, CandidateReport, CurateResult, Progress, RolloutScore, RolloutSet, Window,
};
pub use summary::{ScoresFile, ScoresSummary};
