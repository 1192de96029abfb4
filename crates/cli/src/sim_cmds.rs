//! `demo-score tasks` and `demo-score collect`.

use std::path::PathBuf;

use clap::Args;
use demo_score_data::{self as data, Format, FrameSource};
use demo_score_sim::collect;
use indicatif::{ProgressBar, ProgressStyle};

use crate::exit::CliError;

#[derive(Args)]
#[command(allow_negative_numbers = true)]
pub struct TasksArgs {
    /// Print JSON (name, strategies, observation features, ...) instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn tasks(a: TasksArgs) -> Result<(), CliError> {
    let tasks = demo_score_sim::tasks();
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&tasks).map_err(|e| CliError::runtime(e.to_string()))?
        );
        return Ok(());
    }
    for t in &tasks {
        let obs: Vec<String> = t
            .observation
            .iter()
            .map(|(k, d)| format!("{k} [{d}]"))
            .collect();
        println!("{}  —  {}", t.name, t.description);
        println!(
            "  observation {}   action [{}]   {} steps   mujoco: {}",
            obs.join(", "),
            t.action_dims,
            t.max_steps,
            if t.mujoco { "yes" } else { "no" }
        );
        for s in &t.strategies {
            println!(
                "  {:<10} {}{}",
                s.name,
                s.description,
                if s.reliable { "" } else { "  (unreliable)" }
            );
        }
    }
    Ok(())
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
pub struct CollectArgs {
    /// Simulated task: gap-reach or aloha-insertion (`demo-score tasks` lists them).
    #[arg(long)]
    pub task: String,
    /// Strategies with optional demo counts: `NAME[=COUNT][,...]`
    #[arg(long)]
    pub strategy: String,
    /// Total demos; strategies without a count share what the counts leave.
    #[arg(long)]
    pub episodes: Option<usize>,
    /// First episode seed (episodes use seed, seed+1, ...).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output dataset: a folder (LeRobot, ALOHA) or a .hdf5 file (robomimic).
    #[arg(long)]
    pub out: PathBuf,
    /// Dataset format to write.
    #[arg(long, default_value = "lerobot")]
    pub format: String,
    /// Make every episode this long by holding its last frame, as ACT
    /// records its sim episodes (its loader needs one length; ALOHA
    /// insertion's is 400).
    #[arg(long)]
    pub episode_len: Option<usize>,
    /// Render these cameras offscreen into every frame (ALOHA insertion,
    /// `--format aloha`): `top`, `angle`, `front_close`, `left_pillar`,
    /// `right_pillar`, `left_wrist`, `right_wrist`; stored as
    /// `observations/images/<camera>`, as ACT records them. Needs EGL.
    #[arg(long)]
    pub cameras: Option<String>,
    /// Camera image size, HEIGHTxWIDTH (ACT's sim data: 480x640).
    #[arg(long, default_value = "480x640")]
    pub image_size: String,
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

/// Checked before collecting, so a bad camera name costs no collection time.
fn camera_renderer(
    a: &CollectArgs,
    format: Format,
) -> Result<Option<demo_score_sim::camera::AlohaFrames>, CliError> {
    let Some(cameras) = &a.cameras else {
        return Ok(None);
    };
    if a.task != demo_score_sim::aloha::NAME {
        return Err(CliError::bad_input(format!(
            "--cameras: only {} renders camera images; {} has none",
            demo_score_sim::aloha::NAME,
            a.task
        )));
    }
    if format != Format::Aloha {
        return Err(CliError::bad_input(format!(
            "--cameras: images are written to ALOHA folders; add --format aloha (got {format})"
        )));
    }
    let spec = demo_score_sim::camera::CameraSpec::parse(cameras, &a.image_size)
        .map_err(CliError::bad_input)?;
    demo_score_sim::camera::AlohaFrames::new(&spec)
        .map(Some)
        .map_err(CliError::bad_input)
}

pub fn collect(a: CollectArgs) -> Result<(), CliError> {
    let format = Format::parse(&a.format).ok_or_else(|| {
        CliError::bad_input(format!(
            "--format: expected lerobot, robomimic or aloha, got {:?}",
            a.format
        ))
    })?;
    let mut renderer = camera_renderer(&a, format)?;
    let items = collect::parse_strategies(&a.strategy).map_err(CliError::bad_input)?;
    let counts = collect::resolve_counts(&items, a.episodes).map_err(CliError::bad_input)?;
    let total: usize = counts.iter().map(|c| c.1).sum();
    if total == 0 {
        return Err(CliError::bad_input(
            "nothing to collect: every strategy count is 0",
        ));
    }
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template("collect [{bar:30}] {pos}/{len} demos  {per_sec}  ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let ds = collect::collect(&a.task, &counts, a.seed, &|d, _| bar.set_position(d as u64))
        .map_err(CliError::bad_input)?;
    bar.finish_and_clear();
    let ds = match a.episode_len {
        Some(n) => collect::pad_to(ds, n).map_err(CliError::bad_input)?,
        None => ds,
    };
    let ds = collect::for_format(ds, format);
    match renderer.as_mut() {
        None => data::write_new(&ds, format, &a.out)?,
        Some(r) => {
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
            data::write_new_with_frames(&ds, format, &a.out, &mut source)?;
            bar.finish_and_clear();
            let secs = started.elapsed().as_secs_f64();
            let images = ds.num_frames() * source.cameras().len();
            println!(
                "rendered {images} images ({} cameras, {}) in {secs:.1} s: {:.1} images/s",
                source.cameras().len(),
                a.image_size,
                images as f64 / secs.max(1e-9)
            );
        }
    }
    let parts: Vec<String> = counts.iter().map(|(n, c)| format!("{n} {c}")).collect();
    println!(
        "wrote {} demos ({}) of {} as {} to {}",
        ds.episodes.len(),
        parts.join(", "),
        a.task,
        format,
        a.out.display()
    );
    Ok(())
}
