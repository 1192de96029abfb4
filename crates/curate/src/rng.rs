//! The classifiers' generator: xoshiro256++ from the shared
//! [`demo_score_data::rng`] module (the stream this crate always had).

pub use demo_score_data::rng::Xoshiro256pp as Rng;
