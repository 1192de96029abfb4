//! The simulators' generator: SplitMix64 from the shared
//! [`demo_score_data::rng`] module, salted with [`SIM_STREAM`] (the stream
//! this crate always had): `Rng::salted(seed, SIM_STREAM)`.

pub use demo_score_data::rng::{SplitMix64 as Rng, SIM_STREAM};
