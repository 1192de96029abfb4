//! # demo-score-data
//!
//! The data model every part of demo-score shares ([`Dataset`] of [`Episode`]s)
//! and the readers and writers for the formats robot-learning engineers have:
//! LeRobot (v3.0, v2.1 read), robomimic HDF5 and ACT/ALOHA episode folders.
//!
//! Readers validate as they go and report the file, episode and field of any
//! problem ([`DataError::BadInput`]). Writers never touch their input and build
//! outputs in a temporary place that is renamed into position ([`atomic`]).

pub mod atomic;
pub mod error;
pub mod keys;
pub mod lerobot;
mod model;
pub mod rng;

pub use error::{DataError, Location, Result};
pub use model::{Dataset, Episode, FeatureSpec, Format};
pub mod aloha;
mod h5;
mod io;
pub mod robomimic;

pub use io::{
    detect, open, summarize, write_new, write_robomimic_mask, write_subset, FeatureSummary,
    LabelSummary, LengthSummary, ReadOptions, Summary,
};
pub use model::OtherFeature;
pub mod table;
