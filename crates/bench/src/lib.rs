//! # demo-score-bench
//!
//! Benchmarks and experiments that print their figures: the I/O benchmark
//! ([`io`]) against pyarrow, curation ([`curate_bench`]) and policies
//! ([`policy_bench`]) against PyTorch, the simulator ([`sim_bench`]). Nothing here is run by `cargo test` except
//! tiny smoke configurations.

pub mod curate_bench;
pub mod io;
pub mod policy_bench;
pub mod python;
pub mod sim_bench;
