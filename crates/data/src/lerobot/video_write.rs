//! Camera frames as LeRobot stores them: per camera, episodes back to back in
//! AV1 mp4 files (a new file past `video_files_size_in_mb`), encoded as
//! LeRobot 0.4.4's `encode_video_frames` does (libsvtav1, yuv420p, a keyframe
//! every 2 frames, CRF 30), and each camera's per-channel statistics, in
//! [0, 1], for `meta/stats.json`.
//!
//! Why ffmpeg as a subprocess: LeRobot encodes through PyAV, which is
//! FFmpeg's libavcodec; the `ffmpeg` binary runs the same encoder without a
//! second copy of FFmpeg linked into demo-score. Frames are piped in raw (RGB,
//! one episode at a time), so nothing but the encoder's own buffers is held.
//!
//! Statistics are exact over every frame written (a 256-level histogram per
//! channel), where LeRobot samples 100 to 10,000 frames an episode and
//! approximates its quantiles; both describe the same pixels.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};

use serde_json::{json, Value};

use crate::error::{DataError, Location, Result};

/// LeRobot's encoder settings (`encode_video_frames`' defaults).
pub const VCODEC: &str = "libsvtav1";
/// Pixel format of the encoded stream.
pub const PIX_FMT: &str = "yuv420p";
/// Keyframe interval: every other frame, so a random frame decodes fast.
pub const GOP: u32 = 2;
/// Constant rate factor.
pub const CRF: u32 = 30;
/// SVT-AV1's smallest frame side.
pub const MIN_SIDE: usize = 64;

/// The `ffmpeg` to encode with: `DEMO_SCORE_FFMPEG`, else the first on `PATH`.
pub fn find_ffmpeg() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("DEMO_SCORE_FFMPEG") {
        return Some(p.into());
    }
    std::env::split_paths(&std::env::var_os("PATH")?)
        .map(|d| d.join("ffmpeg"))
        .find(|p| p.is_file())
}

/// One running encoder: raw RGB frames in, one mp4 out.
struct Encoder {
    child: Child,
    stdin: Option<ChildStdin>,
    path: PathBuf,
}

impl Encoder {
    fn spawn(ffmpeg: &Path, path: &Path, (h, w): (usize, usize), fps: f64) -> Result<Encoder> {
        if let Some(p) = path.parent() {
            std::fs::create_dir_all(p)
                .map_err(|e| DataError::io(format!("creating {}", p.display()), e))?;
        }
        let mut child = Command::new(ffmpeg)
            .args(["-nostdin", "-hide_banner", "-loglevel", "error", "-y"])
            .args(["-f", "rawvideo", "-pix_fmt", "rgb24"])
            .args(["-s", &format!("{w}x{h}"), "-framerate", &format!("{fps}")])
            .args(["-i", "pipe:0", "-an", "-c:v", VCODEC])
            .args(["-g", &GOP.to_string(), "-crf", &CRF.to_string()])
            .args(["-pix_fmt", PIX_FMT])
            .arg(path)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| {
                DataError::bad(
                    Location::file(ffmpeg),
                    format!("cannot run ffmpeg to encode camera videos: {e}"),
                )
            })?;
        let stdin = child.stdin.take();
        Ok(Encoder {
            child,
            stdin,
            path: path.to_path_buf(),
        })
    }

    fn push(&mut self, frames: &[u8]) -> Result<()> {
        let Some(stdin) = self.stdin.as_mut() else {
            return Err(self.failure("its input was closed"));
        };
        if let Err(e) = stdin.write_all(frames) {
            // The encoder died: its own message says why.
            self.stdin = None;
            return Err(self.failure(&e.to_string()));
        }
        Ok(())
    }

    /// The encoder's own error, after it exited.
    fn failure(&mut self, what: &str) -> DataError {
        let _ = self.child.wait();
        let mut err = String::new();
        if let Some(mut s) = self.child.stderr.take() {
            let _ = std::io::Read::read_to_string(&mut s, &mut err);
        }
        DataError::bad(
            Location::file(&self.path),
            format!("ffmpeg ({VCODEC}) failed: {what}: {}", err.trim()),
        )
    }

    fn finish(mut self) -> Result<()> {
        drop(self.stdin.take());
        let status = self.child.wait().map_err(|e| {
            DataError::io(format!("waiting for ffmpeg on {}", self.path.display()), e)
        })?;
        if !status.success() {
            return Err(self.failure(&status.to_string()));
        }
        Ok(())
    }
}

/// Per-channel 256-level histograms of the frames written.
#[derive(Debug, Clone)]
pub struct ImageStats {
    hist: [[u64; 256]; 3],
    frames: u64,
}

impl Default for ImageStats {
    fn default() -> Self {
        ImageStats {
            hist: [[0; 256]; 3],
            frames: 0,
        }
    }
}

impl ImageStats {
    /// Add `frames`, each `pixels` RGB pixels.
    pub fn add(&mut self, frames: &[u8], pixels: usize) {
        for px in frames.chunks_exact(3) {
            for (c, &v) in px.iter().enumerate() {
                self.hist[c][v as usize] += 1;
            }
        }
        self.frames += (frames.len() / (3 * pixels.max(1))) as u64;
    }

    /// Frames counted (`count` in LeRobot's stats).
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Merge another's counts into this one.
    pub fn merge(&mut self, other: &ImageStats) {
        for c in 0..3 {
            for v in 0..256 {
                self.hist[c][v] += other.hist[c][v];
            }
        }
        self.frames += other.frames;
    }

    /// LeRobot's stats entry for an image feature: each of min, max, mean,
    /// std and the quantiles q01…q99 per channel, shape (3, 1, 1), in [0, 1];
    /// `count`: the frames.
    pub fn to_json(&self) -> Value {
        let per_channel = |f: &dyn Fn(&[u64; 256]) -> f64| -> Value {
            Value::Array(self.hist.iter().map(|h| json!([[f(h) / 255.0]])).collect())
        };
        let total = |h: &[u64; 256]| h.iter().sum::<u64>().max(1) as f64;
        let mean = |h: &[u64; 256]| {
            h.iter()
                .enumerate()
                .map(|(v, &n)| v as f64 * n as f64)
                .sum::<f64>()
                / total(h)
        };
        let std = |h: &[u64; 256]| {
            let m = mean(h);
            let var = h
                .iter()
                .enumerate()
                .map(|(v, &n)| (v as f64 - m).powi(2) * n as f64)
                .sum::<f64>()
                / total(h);
            var.sqrt()
        };
        // The smallest level at or below which a share q of the pixels lie.
        let quantile = |h: &[u64; 256], q: f64| {
            let target = q * total(h);
            let mut seen = 0u64;
            for (v, &n) in h.iter().enumerate() {
                seen += n;
                if seen as f64 >= target && n > 0 {
                    return v as f64;
                }
            }
            255.0
        };
        let min = |h: &[u64; 256]| h.iter().position(|&n| n > 0).unwrap_or(0) as f64;
        let max = |h: &[u64; 256]| h.iter().rposition(|&n| n > 0).unwrap_or(0) as f64;
        let mut out = serde_json::Map::new();
        out.insert("min".into(), per_channel(&min));
        out.insert("max".into(), per_channel(&max));
        out.insert("mean".into(), per_channel(&mean));
        out.insert("std".into(), per_channel(&std));
        out.insert("count".into(), json!([self.frames]));
        for (name, q) in [
            ("q01", 0.01),
            ("q10", 0.10),
            ("q50", 0.50),
            ("q90", 0.90),
            ("q99", 0.99),
        ] {
            out.insert(name.into(), per_channel(&|h| quantile(h, q)));
        }
        Value::Object(out)
    }
}

/// Where one episode's frames of one camera went.
#[derive(Debug, Clone, PartialEq)]
pub struct ClipRow {
    /// `videos/<key>/chunk_index`.
    pub chunk: i64,
    /// `videos/<key>/file_index`.
    pub file: i64,
    /// Seconds into the file where the episode starts.
    pub from_timestamp: f64,
    /// Seconds into the file where it ends.
    pub to_timestamp: f64,
}

/// One camera's mp4 files under `root`, episodes appended in order.
pub struct CameraVideos {
    ffmpeg: PathBuf,
    root: PathBuf,
    /// The feature key, e.g. `observation.images.top`.
    pub key: String,
    shape: (usize, usize),
    fps: f64,
    limit_bytes: u64,
    chunks_size: i64,
    chunk: i64,
    file: i64,
    frames_in_file: usize,
    encoder: Option<Encoder>,
    /// One row per episode written.
    pub rows: Vec<ClipRow>,
    /// Per-episode statistics, in order.
    pub stats: Vec<ImageStats>,
}

impl CameraVideos {
    /// Videos of feature `key`, frames `shape` (height, width), at `fps`.
    pub fn new(
        ffmpeg: &Path,
        root: &Path,
        key: &str,
        shape: (usize, usize),
        fps: f64,
        file_limit_mb: f64,
        chunks_size: i64,
    ) -> CameraVideos {
        CameraVideos {
            ffmpeg: ffmpeg.to_path_buf(),
            root: root.to_path_buf(),
            key: key.to_string(),
            shape,
            fps,
            limit_bytes: (file_limit_mb * 1024.0 * 1024.0) as u64,
            chunks_size: chunks_size.max(2),
            chunk: 0,
            file: 0,
            frames_in_file: 0,
            encoder: None,
            rows: Vec::new(),
            stats: Vec::new(),
        }
    }

    fn path(&self) -> PathBuf {
        self.root.join(format!(
            "videos/{}/chunk-{:03}/file-{:03}.mp4",
            self.key, self.chunk, self.file
        ))
    }

    /// Append one episode's frames (`len` frames, height × width × 3 each).
    pub fn push_episode(&mut self, frames: &[u8], len: usize) -> Result<()> {
        let (h, w) = self.shape;
        if frames.len() != len * h * w * 3 {
            return Err(DataError::bad(
                Location::file(self.path()).field(self.key.clone()),
                format!(
                    "{} bytes of frames for {len} frames of {h}×{w}×3",
                    frames.len()
                ),
            ));
        }
        // A new file once this one has reached the size limit (LeRobot's
        // rule, by the bytes ffmpeg has written so far).
        if self.encoder.is_some() {
            let written = std::fs::metadata(self.path()).map(|m| m.len()).unwrap_or(0);
            if written >= self.limit_bytes {
                self.close_file()?;
                self.file += 1;
                if self.file >= self.chunks_size {
                    self.file = 0;
                    self.chunk += 1;
                }
            }
        }
        if self.encoder.is_none() {
            self.encoder = Some(Encoder::spawn(
                &self.ffmpeg,
                &self.path(),
                self.shape,
                self.fps,
            )?);
            self.frames_in_file = 0;
        }
        if let Some(enc) = self.encoder.as_mut() {
            enc.push(frames)?;
        }
        let from = self.frames_in_file as f64 / self.fps;
        self.frames_in_file += len;
        self.rows.push(ClipRow {
            chunk: self.chunk,
            file: self.file,
            from_timestamp: from,
            to_timestamp: self.frames_in_file as f64 / self.fps,
        });
        let mut s = ImageStats::default();
        s.add(frames, h * w);
        self.stats.push(s);
        Ok(())
    }

    fn close_file(&mut self) -> Result<()> {
        match self.encoder.take() {
            Some(e) => e.finish(),
            None => Ok(()),
        }
    }

    /// Finish the last file.
    pub fn finish(&mut self) -> Result<()> {
        self.close_file()
    }

    /// `meta/info.json`'s declaration of this feature, as LeRobot's
    /// `get_video_info` describes what it encoded.
    pub fn feature_json(&self) -> Value {
        let (h, w) = self.shape;
        json!({
            "dtype": "video",
            "shape": [h, w, 3],
            "names": ["height", "width", "channels"],
            "info": {
                "video.height": h,
                "video.width": w,
                "video.codec": "av1",
                "video.pix_fmt": PIX_FMT,
                "video.is_depth_map": false,
                "video.fps": self.fps.round() as i64,
                "video.channels": 3,
                "video.g": GOP,
                "video.crf": CRF,
                "has_audio": false
            }
        })
    }

    /// The statistics over every episode.
    pub fn total_stats(&self) -> ImageStats {
        let mut t = ImageStats::default();
        for s in &self.stats {
            t.merge(s);
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_stats_are_exact_per_channel() {
        // Two pixels: (0, 255, 10) and (255, 255, 30).
        let mut s = ImageStats::default();
        s.add(&[0, 255, 10, 255, 255, 30], 2);
        let j = s.to_json();
        let at = |k: &str, c: usize| j[k][c][0][0].as_f64().unwrap();
        assert_eq!((at("min", 0), at("max", 0)), (0.0, 1.0));
        assert!((at("mean", 0) - 0.5).abs() < 1e-12);
        assert!((at("std", 0) - 0.5).abs() < 1e-12);
        assert_eq!((at("min", 1), at("std", 1)), (1.0, 0.0));
        assert!((at("mean", 2) - 20.0 / 255.0).abs() < 1e-12);
        assert!((at("q50", 2) - 10.0 / 255.0).abs() < 1e-12);
        assert!((at("q99", 2) - 30.0 / 255.0).abs() < 1e-12);
        assert_eq!(j["count"], json!([1]));
        let mut t = ImageStats::default();
        t.merge(&s);
        t.merge(&s);
        assert_eq!(t.to_json()["mean"], j["mean"]);
    }
}
