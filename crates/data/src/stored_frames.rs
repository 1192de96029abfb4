//! The camera frames a dataset on disk already holds, as a [`FrameSource`]:
//! ALOHA's `observations/images/<camera>`, robomimic's `obs/<camera>_image`
//! (raw uint8, read as stored) and LeRobot's video features
//! `observation.images.<camera>` (each episode's clip decoded by `ffmpeg` from
//! its `from_timestamp`, as LeRobot seeks it).
//!
//! Why: an image policy trains on what a dataset's cameras recorded,
//! whoever recorded it (a simulator's renderer or a real robot); rendering
//! again from the observations is only possible for our own simulated tasks.
//! Episodes are looked up by their `source_index` (the episode or demo number
//! in the file), one episode's frames in memory at a time; an episode asked
//! for longer than stored (held to one length for ACT) holds its last frame,
//! as its held observations do.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::error::{DataError, Location, Result};
use crate::lerobot::video::{video_clips, VideoClip};
use crate::{Episode, Format, FrameSource};

/// A dataset's stored camera frames.
pub struct StoredFrames {
    root: PathBuf,
    format: Format,
    cameras: Vec<String>,
    shape: (usize, usize),
    /// LeRobot: each episode's clips and the decoder.
    clips: BTreeMap<i64, Vec<VideoClip>>,
    /// LeRobot: each episode's stored length.
    lengths: BTreeMap<i64, usize>,
    ffmpeg: Option<PathBuf>,
}

/// `frames` (RGB, `frame` bytes each) extended to `len` frames by holding the last.
fn hold_last(frames: &mut Vec<u8>, frame: usize, len: usize) {
    if frame == 0 || frames.len() < frame {
        return;
    }
    let last = frames[frames.len() - frame..].to_vec();
    while frames.len() < len * frame {
        frames.extend_from_slice(&last);
    }
}

impl StoredFrames {
    /// The frames of `cameras` in the dataset at `path` (LeRobot folder,
    /// robomimic file or ALOHA folder); a camera the dataset does not store
    /// is bad input naming what it has.
    pub fn open(path: &Path, cameras: &[String]) -> Result<StoredFrames> {
        let format = crate::detect(path)?;
        let mut s = StoredFrames {
            root: path.to_path_buf(),
            format,
            cameras: cameras.to_vec(),
            shape: (0, 0),
            clips: BTreeMap::new(),
            lengths: BTreeMap::new(),
            ffmpeg: None,
        };
        if cameras.is_empty() {
            return Err(DataError::bad(
                Location::file(path),
                "name at least one camera",
            ));
        }
        s.shape = match format {
            Format::LeRobot => s.open_lerobot()?,
            Format::Aloha | Format::Robomimic => s.open_hdf5()?,
        };
        Ok(s)
    }

    fn open_lerobot(&mut self) -> Result<(usize, usize)> {
        let info = crate::lerobot::info::Info::read(&self.root)?;
        let mut shape = None;
        for cam in &self.cameras {
            let key = format!("{}.{cam}", crate::keys::IMAGES);
            let Some(f) = info.features.iter().find(|f| f.name == key) else {
                let have: Vec<&str> = info
                    .features
                    .iter()
                    .filter(|f| f.dtype == "video" || f.dtype == "image")
                    .map(|f| f.name.as_str())
                    .collect();
                return Err(DataError::bad(
                    Location::file(self.root.join("meta/info.json")).field(key),
                    format!("no such camera feature; the dataset has: {have:?}"),
                ));
            };
            if f.dtype != "video" || f.shape.len() != 3 {
                return Err(DataError::bad(
                    Location::file(self.root.join("meta/info.json")).field(key),
                    format!(
                        "{} of shape {:?}: camera frames are read from video features (H, W, 3)",
                        f.dtype, f.shape
                    ),
                ));
            }
            let s = (f.shape[0], f.shape[1]);
            if shape.is_some_and(|x| x != s) {
                return Err(DataError::bad(
                    Location::file(self.root.join("meta/info.json")).field(key),
                    "the cameras' frame sizes differ",
                ));
            }
            shape = Some(s);
        }
        self.clips = video_clips(&self.root)?;
        self.lengths = crate::lerobot::read(&self.root)?
            .episodes
            .iter()
            .map(|e| (e.source_index, e.len))
            .collect();
        self.ffmpeg = Some(crate::lerobot::video_write::find_ffmpeg().ok_or_else(|| {
            DataError::bad(
                Location::file(&self.root),
                "decoding camera videos needs ffmpeg (on PATH or DEMO_SCORE_FFMPEG)",
            )
        })?);
        Ok(shape.unwrap_or((0, 0)))
    }

    #[cfg(feature = "hdf5")]
    fn open_hdf5(&mut self) -> Result<(usize, usize)> {
        let (file, group) = self.hdf5_location(None)?;
        let f = crate::h5::open_ro(&file)
            .map_err(|e| DataError::bad(Location::file(&file), e.to_string()))?;
        let mut shape = None;
        for cam in &self.cameras {
            let name = self.dataset_name(&group, cam);
            let d = f.dataset(&name).map_err(|_| {
                DataError::bad(
                    Location::file(&file).field(name.clone()),
                    "no such camera dataset",
                )
            })?;
            let dims = d.shape();
            if dims.len() != 4 || dims[3] != 3 {
                return Err(DataError::bad(
                    Location::file(&file).field(name),
                    format!("shape {dims:?}: camera images are (T, H, W, 3)"),
                ));
            }
            shape = Some((dims[1], dims[2]));
        }
        Ok(shape.unwrap_or((0, 0)))
    }

    #[cfg(not(feature = "hdf5"))]
    fn open_hdf5(&mut self) -> Result<(usize, usize)> {
        crate::error::bad_file(
            &self.root,
            "reading stored camera images from HDF5 needs the `hdf5` feature (the `make test` build)",
        )
    }

    /// The HDF5 file and group of episode `ep` (the first one when `None`).
    #[cfg(feature = "hdf5")]
    fn hdf5_location(&self, ep: Option<i64>) -> Result<(PathBuf, String)> {
        Ok(match self.format {
            Format::Aloha => {
                let files = crate::aloha::episode_files(&self.root)?;
                let i = match ep {
                    Some(i) => i,
                    None => files.first().map(|f| f.0).unwrap_or(0),
                };
                (self.root.join(format!("episode_{i}.hdf5")), String::new())
            }
            _ => {
                let i = match ep {
                    Some(i) => i,
                    None => {
                        let f = crate::h5::open_ro(&self.root).map_err(|e| {
                            DataError::bad(Location::file(&self.root), e.to_string())
                        })?;
                        let mut ids: Vec<i64> = f
                            .group("data")
                            .and_then(|g| g.member_names())
                            .unwrap_or_default()
                            .iter()
                            .filter_map(|n| n.strip_prefix("demo_")?.parse().ok())
                            .collect();
                        ids.sort();
                        ids.first().copied().unwrap_or(0)
                    }
                };
                (self.root.clone(), format!("data/demo_{i}/"))
            }
        })
    }

    #[cfg(feature = "hdf5")]
    fn dataset_name(&self, group: &str, cam: &str) -> String {
        match self.format {
            Format::Aloha => format!("observations/images/{cam}"),
            _ => format!("{group}obs/{cam}_image"),
        }
    }

    fn decode(&self, clip: &VideoClip, frames: usize, out: &mut Vec<u8>) -> Result<()> {
        let ffmpeg = self.ffmpeg.as_deref().unwrap_or(Path::new("ffmpeg"));
        let o = Command::new(ffmpeg)
            .args([
                "-v",
                "error",
                "-nostdin",
                "-ss",
                &format!("{:.6}", clip.from_timestamp),
            ])
            .arg("-i")
            .arg(&clip.file)
            .args(["-frames:v", &frames.to_string()])
            .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
            .output()
            .map_err(|e| DataError::io(format!("running {}", ffmpeg.display()), e))?;
        let want = frames * self.shape.0 * self.shape.1 * 3;
        if !o.status.success() || o.stdout.len() != want {
            return Err(DataError::bad(
                Location::file(&clip.file).field(clip.key.clone()),
                format!(
                    "decoded {} of {want} bytes from {:.3} s: {}",
                    o.stdout.len(),
                    clip.from_timestamp,
                    String::from_utf8_lossy(&o.stderr).trim()
                ),
            ));
        }
        out.extend_from_slice(&o.stdout);
        Ok(())
    }

    fn read_episode(&self, ep: &Episode, out: &mut [Vec<u8>]) -> Result<()> {
        for o in out.iter_mut() {
            o.clear();
        }
        match self.format {
            Format::LeRobot => {
                let clips = self.clips.get(&ep.source_index).ok_or_else(|| {
                    DataError::bad(
                        Location::file(&self.root).episode(ep.source_index),
                        "no video clip for this episode in meta/episodes",
                    )
                })?;
                for (k, cam) in self.cameras.iter().enumerate() {
                    let key = format!("{}.{cam}", crate::keys::IMAGES);
                    let clip = clips.iter().find(|c| c.key == key).ok_or_else(|| {
                        DataError::bad(
                            Location::file(&self.root)
                                .episode(ep.source_index)
                                .field(key.clone()),
                            "no clip of this camera",
                        )
                    })?;
                    let stored = self
                        .lengths
                        .get(&ep.source_index)
                        .copied()
                        .unwrap_or(ep.len);
                    self.decode(clip, stored.min(ep.len), &mut out[k])?;
                    hold_last(&mut out[k], self.shape.0 * self.shape.1 * 3, ep.len);
                }
                Ok(())
            }
            _ => self.read_hdf5(ep, out),
        }
    }

    #[cfg(feature = "hdf5")]
    fn read_hdf5(&self, ep: &Episode, out: &mut [Vec<u8>]) -> Result<()> {
        let (file, group) = self.hdf5_location(Some(ep.source_index))?;
        let f = crate::h5::open_ro(&file)
            .map_err(|e| DataError::bad(Location::file(&file), e.to_string()))?;
        for (k, cam) in self.cameras.iter().enumerate() {
            let name = self.dataset_name(&group, cam);
            let at = || {
                Location::file(&file)
                    .episode(ep.source_index)
                    .field(name.clone())
            };
            let d = f
                .dataset(&name)
                .map_err(|e| DataError::bad(at(), e.to_string()))?;
            let mut px: Vec<u8> = d
                .read_raw()
                .map_err(|e| DataError::bad(at(), e.to_string()))?;
            let frame = self.shape.0 * self.shape.1 * 3;
            px.truncate(ep.len * frame);
            hold_last(&mut px, frame, ep.len);
            if px.len() != ep.len * frame {
                return Err(DataError::bad(
                    at(),
                    format!("{} bytes of images for {} frames", px.len(), ep.len),
                ));
            }
            out[k] = px;
        }
        Ok(())
    }

    #[cfg(not(feature = "hdf5"))]
    fn read_hdf5(&self, _ep: &Episode, _out: &mut [Vec<u8>]) -> Result<()> {
        crate::error::bad_file(&self.root, "reading HDF5 needs the `hdf5` feature")
    }
}

impl FrameSource for StoredFrames {
    fn cameras(&self) -> Vec<String> {
        self.cameras.clone()
    }

    fn frame_shape(&self) -> (usize, usize) {
        self.shape
    }

    fn render(&mut self, ep: &Episode, out: &mut [Vec<u8>]) -> std::result::Result<(), String> {
        self.read_episode(ep, out).map_err(|e| e.to_string())
    }
}
