//! # demo-score-perf
//!
//! Performance benchmarks (`demo-score perf …`) that print their figures
//! beside a reference: the I/O benchmark ([`io`]) against pyarrow, curation
//! ([`curate_bench`]) and policies ([`policy_bench`]) against PyTorch, the
//! simulator ([`sim_bench`]), and evaluation with batched inference against
//! one call per episode ([`eval_bench`]). Nothing here is run by `cargo test`
//! except tiny smoke configurations. The curation benchmark over mixtures ×
//! seeds (`demo-score bench`, whether curation helps) is
//! `demo-score-experiment`'s: this crate measures speed, that one measures
//! success.
//!
//! ```
//! use demo_score_perf::sim_bench;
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
