//! # demo-score-data
//!
//! The data model every part of demo-score shares ([`Dataset`] of [`Episode`]s)
//! and the readers and writers for the formats robot-learning engineers have:
//! LeRobot (v3.0, v2.1 read), robomimic HDF5 and ACT/ALOHA episode folders.
//! Also what every crate shares below that: feature-key constants ([`keys`]),
//! the seeded generators ([`rng`]) and small parquet tables ([`table`]).
//!
//! Readers validate as they go and report the file, episode and field of any
//! problem ([`DataError::BadInput`]). Writers never touch their input and build
//! outputs in a temporary place that is renamed into position; [`atomic`] also
//! refuses an output that overlaps an input and a second writer of the same
//! output.
//!
//! ```
//! use demo_score_data::{self as data, Dataset, Episode, FeatureSpec, Format, ReadOptions};
//!
//! let mut ds = Dataset::new(Format::LeRobot, vec![FeatureSpec::new("observation.state", 2), FeatureSpec::new("action", 2)]);
//! for i in 0..3 {
//!     let mut ep = Episode { source_index: i, len: 4, ..Default::default() };
//!     ep.features.insert("observation.state".into(), vec![i as f32; 8]);
//!     ep.features.insert("action".into(), vec![0.5; 8]);
//!     ds.episodes.push(ep);
//! }
//! let dir = std::env::temp_dir().join(format!("data-doc-{}", std::process::id()));
//! data::write_new(&ds, Format::LeRobot, &dir).unwrap();
//! let back = data::open(&dir, &ReadOptions::default()).unwrap();
//! assert_eq!(back.episodes.len(), 3);
//! assert_eq!(back.episodes[2].feature("observation.state").unwrap()[0], 2.0);
//! # std::fs::remove_dir_all(&dir).unwrap();
//! ```

#![warn(missing_docs)]

pub mod atomic;
pub mod error;
mod frames;
pub mod keys;
pub mod lerobot;
mod model;
pub mod rng;
pub mod stored_frames;

pub use error::{panic_is_quiet, DataError, Location, Result};
pub use frames::FrameSource;
pub use model::{Dataset, Episode, FeatureSpec, Format};
#[cfg(feature = "hdf5")]
pub mod aloha;
#[cfg(feature = "hdf5")]
mod h5;
#[cfg(feature = "hdf5")]
mod h5_watchdog;
mod io;
#[cfg(not(feature = "hdf5"))]
mod no_hdf5;
#[cfg(not(feature = "hdf5"))]
pub use no_hdf5::{aloha, robomimic};
#[cfg(feature = "hdf5")]
pub mod robomimic;

pub use io::{
    detect, open, summarize, write_new, write_new_with_frames, write_robomimic_mask, write_subset,
    FeatureSummary, LabelSummary, LengthSummary, ReadOptions, Summary,
};
pub use model::OtherFeature;
pub mod table;
