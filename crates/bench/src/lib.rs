//! # demo-score-bench
//!
//! Performance benchmarks that print their figures beside a reference: the
//! I/O benchmark ([`io`]) against pyarrow, curation ([`curate_bench`]) and
//! policies ([`policy_bench`]) against PyTorch, the simulator
//! ([`sim_bench`]), and evaluation with batched inference against one call
//! per episode ([`eval_bench`]). Nothing here is run by `cargo test` except tiny smoke
//! configurations; the curation experiments over mixtures are
//! `demo-score-experiment`'s, not this crate's.
//!
//! ```
//! use demo_score_bench::sim_bench;
//!
//! // 4 episodes per strategy of the fast task, scripted and with noise 0.2.
//! let r = sim_bench::run("gap-reach", 4, &[0.0, 0.2]).unwrap();
//! assert!(sim_bench::format_report(&r).contains("gap-reach"));
//! ```

#![warn(missing_docs)]

pub mod curate_bench;
pub mod eval_bench;
pub mod io;
pub mod policy_bench;
pub mod python;
pub mod sim_bench;
