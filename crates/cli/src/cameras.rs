//! `--cameras` / `--image-size` of `collect` and `rollout`: camera images
//! rendered offscreen into ALOHA folders, LeRobot videos or robomimic
//! image observations while they are written.

use std::path::Path;

use clap::Args;
use demo_score_data::{self as data, Dataset, Format, FrameSource};
use demo_score_sim::camera::{AlohaFrames, CameraSpec};
use indicatif::{ProgressBar, ProgressStyle};

use crate::exit::CliError;

#[derive(Args, Debug, Clone)]
pub struct CameraArgs {
    /// Render these cameras offscreen into every frame (ALOHA insertion):
    /// `top`, `angle`, `front_close`, `left_pillar`, `right_pillar`,
    /// `left_wrist`, `right_wrist`; stored as ACT records them
    /// (`--format aloha`: `observations/images/<camera>`) or as LeRobot does
    /// (`--format lerobot`: the video feature `observation.images.<camera>`,
    /// AV1 mp4s encoded by ffmpeg as LeRobot encodes them) or as robomimic
    /// does (`--format robomimic`: `obs/<camera>_image`). Needs EGL.
    #[arg(long)]
    pub cameras: Option<String>,
    /// Camera image size, HEIGHTxWIDTH (ACT's sim data: 480x640).
    #[arg(long, default_value = "480x640")]
    pub image_size: String,
    /// Render without the lights' shadow maps: about 3× faster on a CPU,
    /// images about one intensity level apart on average.
    #[arg(long)]
    pub no_shadows: bool,
}

impl CameraArgs {
    /// The renderer, checked before any episode is played, so a bad camera
    /// name, a size the format's encoder refuses or a missing EGL costs no
    /// collection time.
    pub fn renderer(&self, task: &str, format: Format) -> Result<Option<AlohaFrames>, CliError> {
        let Some(cameras) = &self.cameras else {
            return Ok(None);
        };
        if task != demo_score_sim::aloha::NAME {
            return Err(CliError::bad_input(format!(
                "--cameras: only {} renders camera images; {task} has none",
                demo_score_sim::aloha::NAME
            )));
        }
        let mut spec = CameraSpec::parse(cameras, &self.image_size)?;
        let min = data::lerobot::video_write::MIN_SIDE;
        if format == Format::LeRobot && (spec.height < min || spec.width < min) {
            return Err(CliError::bad_input(format!(
                "--image-size {}x{}: LeRobot's video encoder (SVT-AV1) takes frames of at least {min}x{min}; use a larger size or --format aloha",
                spec.height, spec.width
            )));
        }
        spec.shadows = !self.no_shadows;
        Ok(Some(AlohaFrames::new(&spec)?))
    }
}

/// A frame source that advances a progress bar per rendered episode.
struct WithProgress<'a> {
    inner: &'a mut dyn FrameSource,
    bar: ProgressBar,
}

impl FrameSource for WithProgress<'_> {
    fn cameras(&self) -> Vec<String> {
        self.inner.cameras()
    }
    fn frame_shape(&self) -> (usize, usize) {
        self.inner.frame_shape()
    }
    fn render(&mut self, ep: &data::Episode, out: &mut [Vec<u8>]) -> Result<(), String> {
        let r = self.inner.render(ep, out);
        self.bar.inc(1);
        r
    }
}

/// Write `ds`, rendering its camera images when there is a renderer, and
/// say what the rendering cost.
pub fn write(
    ds: &Dataset,
    format: Format,
    out: &Path,
    renderer: Option<&mut dyn FrameSource>,
) -> Result<(), CliError> {
    let Some(r) = renderer else {
        return Ok(data::write_new(ds, format, out)?);
    };
    let bar = ProgressBar::new(ds.episodes.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "render [{bar:30}] {pos}/{len} episodes  {per_sec}  ETA {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let started = std::time::Instant::now();
    let mut source = WithProgress {
        inner: r,
        bar: bar.clone(),
    };
    data::write_new_with_frames(ds, format, out, &mut source)?;
    bar.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    let (h, w) = source.frame_shape();
    let images = ds.num_frames() * source.cameras().len();
    println!(
        "{images} camera images ({} at {h}x{w}) in {secs:.1} s: {:.1} images/s",
        source.cameras().join(", "),
        images as f64 / secs.max(1e-9)
    );
    Ok(())
}
