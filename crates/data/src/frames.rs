//! Camera images that are rendered while a dataset is written instead of
//! being held in the [`Dataset`](crate::Dataset): a 400-frame 480×640 episode
//! is 368 MB per camera, so a writer asks a [`FrameSource`] for one episode's
//! frames at a time and streams them to disk. The renderer lives with the
//! simulator (`demo-score-sim`'s `camera` module); this crate only knows the
//! contract.

use crate::Episode;

/// Renders the camera images of recorded episodes.
pub trait FrameSource {
    /// Camera names, in the order [`FrameSource::render`] fills `out`.
    fn cameras(&self) -> Vec<String>;
    /// Each frame's (height, width); frames are RGB, 3 bytes per pixel.
    fn frame_shape(&self) -> (usize, usize);
    /// Episode `ep`'s frames: `out[c]` is replaced by `ep.len` frames of
    /// camera `c`, each height × width × 3 bytes, rows top to bottom.
    fn render(&mut self, ep: &Episode, out: &mut [Vec<u8>]) -> std::result::Result<(), String>;
}
