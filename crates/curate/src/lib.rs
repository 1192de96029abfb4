//! # demo-score-curate
//!
//! The Demo-SCORE method (Chen, Lessing, Liu, Finn, 2025): from demos plus
//! labelled rollouts of several checkpoints of a policy trained on them, learn
//! which states look like the policy's successes, and keep the demos that do.
//!
//! 1. One small step classifier per training checkpoint ([`mlp`]), trained on
//!    that checkpoint's rollouts, cross-validated after every epoch on the
//!    held-out checkpoint; the (checkpoint, epoch) with the lowest held-out BCE
//!    wins ([`engine::curate`]; [`selection`] holds the criteria).
//! 2. γ = the winner's mean probability on its own training rollouts.
//! 3. Demos (and successful rollouts) scoring above γ are kept; at chunk level,
//!    policy training windows are kept instead.
//! 4. Each demo's coverage by the chosen classifier's rollouts is measured
//!    ([`coverage`]): a demo mostly outside them was scored by extrapolation.
//!
//! Everything is deterministic given [`CurateConfig::seed`]. [`curate`]
//! returns the curation in memory; [`output::write_outputs`] writes the
//! output folder (scores, filtered datasets, plots) atomically, with
//! `scores.json` as the typed [`ScoresFile`]. The pipeline calls these two;
//! the CLI's `curate` and the Python package run [`job`], which wraps them
//! with the input checks a user's own paths need.
//!
//! ```
//! use demo_score_curate::synthetic::{generate, SyntheticConfig};
//! use demo_score_curate::{curate, CurateConfig, RolloutSet};
//!
//! // Demos of a reliable and an unreliable strategy, and rollouts of 3 checkpoints.
//! let (demos, sets) = generate(&SyntheticConfig::two_strategies(1));
//! let named: Vec<RolloutSet> = sets
//!     .iter()
//!     .enumerate()
//!     .map(|(c, d)| RolloutSet { name: format!("checkpoint {c}"), data: d })
//!     .collect();
//! let cfg = CurateConfig { epochs: Some(100), lr: 3e-3, batch: 256, ..Default::default() };
//! cfg.validate().unwrap();
//! let (train, val) = named.split_at(named.len() - 1);
//! let r = curate(&demos, train, val.first(), &cfg, &|_| {}).unwrap();
//! assert_eq!(r.demo_keep.len(), demos.episodes.len());
//! assert!(r.gamma > 0.0 && r.gamma < 1.0);
//! ```

#![warn(missing_docs)]

pub mod config;
pub mod coverage;
pub mod engine;
pub mod features;
pub mod job;
pub mod lanes;
pub mod mlp;
pub mod output;
pub mod readiness;
pub mod report;
pub mod rng;
pub mod scorers;
pub mod selection;
pub mod signal;
pub mod stability;
pub mod summary;
pub mod synthetic;
#[cfg(feature = "trajectory")]
mod traj;

pub use config::{
    BagPool, ClassifierKind, ConfigError, CurateConfig, Kernel, Level, OnNoSignal, Scorer,
    Selection, Threshold,
};
pub use engine::{
    curate, CandidateReport, CurateResult, HeldOutScores, Progress, RolloutScore, RolloutSet,
    Window,
};
pub use summary::{ScoresFile, ScoresSummary, TrainingSet};
