//! LeRobot datasets: v3.0 read and write, v2.1 read (v1.x refused with advice).
//!
//! Positions are identities in LeRobot (row k of `meta/episodes` is episode k,
//! `index` is the row position across sorted data files), so every write
//! renumbers; see [`write`](mod@write).

mod columns;
pub mod info;
pub mod read;
pub mod video;
pub mod video_write;
pub mod write;

pub use read::read;
pub use write::{write_new, write_new_with_frames, write_subset};

/// Extra `meta/episodes` columns demo-score writes (LeRobot ignores them):
/// the scripted strategy, the checkpoint a rollout came from, and its label.
pub const META_STRATEGY: &str = "demo_score/strategy";
/// `meta/episodes` column: the checkpoint a rollout came from.
pub const META_CHECKPOINT: &str = "demo_score/checkpoint";
/// `meta/episodes` column: the episode's success label.
pub const META_SUCCESS: &str = "demo_score/success";
