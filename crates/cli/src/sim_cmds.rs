//! `demo-score tasks` and `demo-score collect`.

use std::path::PathBuf;

use clap::Args;
use demo_score_data::{self as data, Format};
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
    /// insertion's is 400). `--format aloha` does this by default, to 400
    /// frames on ALOHA insertion and to the longest episode elsewhere.
    #[arg(long)]
    pub episode_len: Option<usize>,
    /// `--format aloha`: keep each episode's own length (ACT's loader
    /// cannot stack them).
    #[arg(long, conflicts_with = "episode_len")]
    pub ragged: bool,
    #[command(flatten)]
    pub cameras: crate::cameras::CameraArgs,
}

/// The length episodes are held to: the one asked for, or ACT's where the
/// format is ALOHA's (unless ragged).
fn held_length(
    ds: &data::Dataset,
    task: &str,
    format: Format,
    asked: Option<usize>,
    ragged: bool,
) -> Option<usize> {
    match asked {
        Some(n) => Some(n),
        None if format == Format::Aloha && !ragged => Some(collect::act_episode_len(ds, task)),
        None => None,
    }
}

pub fn collect(a: CollectArgs) -> Result<(), CliError> {
    let format = Format::parse(&a.format).ok_or_else(|| {
        CliError::bad_input(format!(
            "--format: expected lerobot, robomimic or aloha, got {:?}",
            a.format
        ))
    })?;
    let mut renderer = a.cameras.renderer(&a.task, format)?;
    let items = collect::parse_strategies(&a.strategy)?;
    let counts = collect::resolve_counts(&items, a.episodes)?;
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
    let ds = collect::collect(&a.task, &counts, a.seed, &|d, _| bar.set_position(d as u64))?;
    bar.finish_and_clear();
    let ds = match held_length(&ds, &a.task, format, a.episode_len, a.ragged) {
        Some(n) => collect::pad_to(ds, n)?,
        None => ds,
    };
    let ds = collect::for_format(ds, format);
    crate::cameras::write(
        &ds,
        format,
        &a.out,
        renderer.as_mut().map(|r| r as &mut dyn data::FrameSource),
    )?;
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

#[derive(Args)]
#[command(allow_negative_numbers = true)]
pub struct CamerasArgs {
    /// An ALOHA-insertion dataset in any format demo-score reads (collected
    /// demos, rollouts, a curated copy): each frame's joints and peg and
    /// socket poses decide what the cameras see.
    #[arg(long)]
    pub data: PathBuf,
    /// The dataset to write: the same episodes, labels and features, plus
    /// the camera images (`--format aloha`: an ALOHA folder with
    /// `observations/images/<camera>`; `lerobot`: LeRobot v3.0 with the
    /// video feature `observation.images.<camera>`; `robomimic`: a .hdf5 file
    /// with `obs/<camera>_image`).
    #[arg(long)]
    pub out: PathBuf,
    /// aloha (ACT's layout), lerobot (AV1 videos, as LeRobot records them)
    /// or robomimic (a .hdf5 file with `obs/<camera>_image`).
    #[arg(long, default_value = "aloha")]
    pub format: String,
    /// Take the images the dataset already stores (its cameras, any task:
    /// ALOHA folders, robomimic `obs/<camera>_image`, LeRobot videos)
    /// instead of rendering them: converts a camera dataset between formats.
    #[arg(long)]
    pub stored: bool,
    /// Hold each episode's last frame to this length first (ACT's loader
    /// needs one length; by default 400 frames, ALOHA insertion's, or the
    /// longest episode's if longer).
    #[arg(long)]
    pub episode_len: Option<usize>,
    /// Keep each episode's own length (ACT's loader cannot stack them).
    #[arg(long, conflicts_with = "episode_len")]
    pub ragged: bool,
    #[command(flatten)]
    pub cameras: crate::cameras::CameraArgs,
}

pub fn cameras(a: CamerasArgs) -> Result<(), CliError> {
    data::atomic::refuse_overlap("--out", &a.out, &[("--data", a.data.as_path())])?;
    if a.cameras.cameras.is_none() {
        return Err(CliError::bad_input(
            "--cameras: name the cameras to render, e.g. --cameras top",
        ));
    }
    let format = match Format::parse(&a.format) {
        Some(f) => f,
        None => {
            return Err(CliError::bad_input(format!(
                "--format: expected aloha, lerobot or robomimic, got {:?}",
                a.format
            )))
        }
    };
    // Checked first: a bad camera, a missing EGL or a camera the dataset
    // does not store costs no reading.
    let mut source: Box<dyn data::FrameSource> = if a.stored {
        let names: Vec<String> = a
            .cameras
            .cameras
            .iter()
            .flat_map(|c| c.split(','))
            .map(|c| c.trim().to_string())
            .filter(|c| !c.is_empty())
            .collect();
        Box::new(data::stored_frames::StoredFrames::open(&a.data, &names)?)
    } else {
        let r = a.cameras.renderer(demo_score_sim::aloha::NAME, format)?;
        Box::new(r.ok_or_else(|| CliError::bad_input("--cameras: name the cameras to render"))?)
    };
    let ds = data::open(&a.data, &data::ReadOptions::default())?;
    // Stored images may be any task's: held to the longest episode.
    let task = if a.stored {
        ""
    } else {
        demo_score_sim::aloha::NAME
    };
    let ds = match held_length(&ds, task, format, a.episode_len, a.ragged) {
        Some(n) => collect::pad_to(ds, n)?,
        None => ds,
    };
    let ds = collect::for_format(ds, format);
    crate::cameras::write(&ds, format, &a.out, Some(source.as_mut()))?;
    println!(
        "wrote {} episodes of {} with camera images to {}",
        ds.episodes.len(),
        a.data.display(),
        a.out.display()
    );
    Ok(())
}

#[derive(Args)]
pub struct OcclusionArgs {
    /// An ALOHA-insertion dataset in any format demo-score reads (its joint
    /// state and peg and socket poses decide what the camera sees).
    #[arg(long)]
    pub data: PathBuf,
    /// The scene's camera (`top`: the paper's overhead view).
    #[arg(long, default_value = "top")]
    pub camera: String,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// The scripted insertion's phases, by its waypoint steps (frame t follows
/// action t): reach and grasp, lift and carry to the meeting point, insert.
const PHASES: [(&str, usize, usize); 3] = [
    ("grasp", 0, 220),
    ("carry", 220, 285),
    ("insert", 285, usize::MAX),
];

/// One (strategy, phase)'s sums over its frames.
#[derive(Default)]
struct PhaseSums {
    episodes: usize,
    frames: usize,
    peg: f64,
    socket: f64,
    mostly_hidden: usize,
}

/// Mean share of the peg's and socket's points the camera sees.
#[derive(serde::Serialize)]
struct OcclusionRow {
    strategy: String,
    phase: &'static str,
    episodes: usize,
    frames: usize,
    peg_visible: f64,
    socket_visible: f64,
    /// Frames in which less than half of the peg or of the socket is seen.
    frames_mostly_hidden: f64,
}

pub fn occlusion(a: OcclusionArgs) -> Result<(), CliError> {
    let mut rays = demo_score_sim::occlusion::Occlusion::new(&a.camera)?;
    let ds = data::open(&a.data, &data::ReadOptions::default())?;
    let mut acc: std::collections::BTreeMap<(String, usize), PhaseSums> = Default::default();
    for ep in &ds.episodes {
        let seen = rays.episode(ep).map_err(|e| {
            CliError::bad_input(format!(
                "{}, episode {}: {e}",
                a.data.display(),
                ep.source_index
            ))
        })?;
        let strategy = ep.strategy.clone().unwrap_or_else(|| "(unlabelled)".into());
        for (p, &(_, from, to)) in PHASES.iter().enumerate() {
            let frames = &seen[from.min(seen.len())..to.min(seen.len())];
            if frames.is_empty() {
                continue;
            }
            let e = acc.entry((strategy.clone(), p)).or_default();
            e.episodes += 1;
            e.frames += frames.len();
            for v in frames {
                e.peg += v.peg as f64;
                e.socket += v.socket as f64;
                e.mostly_hidden += (v.peg < 0.5 || v.socket < 0.5) as usize;
            }
        }
    }
    let rows: Vec<OcclusionRow> = acc
        .into_iter()
        .map(|((strategy, p), e)| OcclusionRow {
            strategy,
            phase: PHASES[p].0,
            episodes: e.episodes,
            frames: e.frames,
            peg_visible: e.peg / e.frames as f64,
            socket_visible: e.socket / e.frames as f64,
            frames_mostly_hidden: e.mostly_hidden as f64 / e.frames as f64,
        })
        .collect();
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&rows).map_err(|e| CliError::runtime(e.to_string()))?
        );
        return Ok(());
    }
    println!(
        "what camera `{}` sees of the peg and the socket ({}): mean share of each object's points seen, and of frames with less than half of either seen",
        a.camera,
        a.data.display()
    );
    println!("| strategy | phase | episodes | peg seen | socket seen | frames mostly hidden |");
    println!("|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {} | {} | {:.1}% | {:.1}% | {:.1}% |",
            r.strategy,
            r.phase,
            r.episodes,
            100.0 * r.peg_visible,
            100.0 * r.socket_visible,
            100.0 * r.frames_mostly_hidden
        );
    }
    Ok(())
}
