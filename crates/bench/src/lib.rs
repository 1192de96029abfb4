//! # demo-score-bench
//!
//! Benchmarks and experiments that print their figures: the I/O benchmark
//! ([`io`]) against pyarrow, and (with later crates) curation and the
//! mixtures × methods comparison. Nothing here is run by `cargo test` except
//! tiny smoke configurations.

pub mod curate_bench;
pub mod io;
pub mod python;
pub mod rollouts;
pub mod sim_bench;
