//! # demo-score-experiment
//!
//! Everything about running Demo-SCORE as an experiment, as a library: the
//! CLI only parses arguments and prints.
//!
//! - [`config::PipelineConfig`]: one run's configuration (RUN.toml), with
//!   Demo-SCORE's own options as a typed [`demo_score_curate::CurateConfig`].
//! - [`method::Method`]: the methods compared (Demo-SCORE's variants and
//!   the paper's baselines); each knows what it trains on and which curation
//!   it needs.
//! - [`stage::StageGraph`]: the run as an explicit graph of stages (inputs,
//!   outputs, resources), and [`pipeline::Pipeline`], its local executor:
//!   resumable, each node atomic.
//! - [`bench`](mod@bench): named mixtures and scales, the pipeline over mixtures × seeds;
//!   [`aggregate`]: success over seeds with intervals that include seed
//!   variation, and paired comparisons against base.
//! - [`results`] and [`report`]: the tables and the self-contained HTML report;
//!   [`render`]: a benchmark's pages for `docs/`, from its results files.
//! - [`rollout`]: rolling out a checkpoint in simulation, Wilson intervals.
//! - [`machine`]: the CPU a run trained on, which decides whether a
//!   retrained stage reproduces.
//! - [`spec`]: experiments as files (`experiments/*.toml`): what runs, where
//!   its records live, and the pages rendered from them
//!   ([`scorers_page`] renders the curation signals side by side).
//!
//! Dependencies point one way: this crate uses `data`, `curate`, `sim`,
//! `policy` and `plot`; only the CLI uses this crate.
//!
//! ```
//! use demo_score_experiment::{Method, PipelineConfig, StageGraph};
//!
//! let config = PipelineConfig {
//!     methods: vec![Method::Base, Method::DemoScore],
//!     ..Default::default()
//! };
//! config.validate().unwrap();
//! let graph = StageGraph::plan(&config, std::path::Path::new("runs/x"));
//! // demos, base, 4 rollout sets, 1 curation, 1 retraining, 2 evaluations, report.
//! assert_eq!(graph.nodes.len(), 11);
//! assert!(graph.node("curate/demo-score").is_some());
//! ```

#![warn(missing_docs)]

pub mod aggregate;
pub mod bench;
pub mod config;
pub mod error;
pub mod machine;
pub mod method;
pub mod pipeline;
pub mod policy_probe;
pub mod render;
pub mod report;
pub mod results;
pub mod rollout;
pub mod scorers_page;
pub mod spec;
pub mod stage;
pub mod training_sets;

pub use config::PipelineConfig;
pub use error::{Error, Result};
pub use method::{Curation, Method, Retrain, TrainingData};
pub use pipeline::Pipeline;
pub use results::MethodResult;
pub use stage::{Stage, StageGraph};
