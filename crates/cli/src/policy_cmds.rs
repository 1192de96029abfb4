//! `demo-score train`, `rollout`, `eval`.

use std::path::{Path, PathBuf};

use clap::Args;
use demo_score_bench::rollouts::{rollouts, wilson90};
use demo_score_data::{self as data, Format, ReadOptions};
use demo_score_policy::diffusion::DiffusionConfig;
use demo_score_policy::train::{checkpoint_path, even_checkpoints, train, TrainRequest};
use indicatif::{ProgressBar, ProgressStyle};

use crate::exit::CliError;

#[derive(Args)]
pub struct TrainArgs {
    /// Demonstrations (any supported format).
    #[arg(long)]
    pub data: PathBuf,
    /// Policy class (diffusion; ACT is planned).
    #[arg(long, default_value = "diffusion")]
    pub policy: String,
    /// cpu (MLP denoiser); the paper's U-Net preset is planned.
    #[arg(long, default_value = "cpu")]
    pub preset: String,
    #[arg(long, default_value_t = 20000)]
    pub steps: usize,
    /// Number of evenly spaced checkpoints (the last at --steps).
    #[arg(long, default_value_t = 4)]
    pub checkpoints: usize,
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Observation feature keys (default: the format's state key).
    #[arg(long, value_delimiter = ',')]
    pub obs: Vec<String>,
    #[arg(long, default_value = "action")]
    pub action: String,
    #[arg(long)]
    pub batch: Option<usize>,
    #[arg(long)]
    pub lr: Option<f64>,
    /// cpu only for now (CUDA needs libtorch_cuda linked; planned).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// LibTorch intra-op threads (0 = LibTorch's default).
    #[arg(long, default_value_t = 0)]
    pub threads: i32,
}

pub fn train_cmd(a: TrainArgs) -> Result<(), CliError> {
    if a.policy != "diffusion" {
        return Err(CliError::bad_input(format!(
            "--policy {}: only `diffusion` is implemented so far (ACT is planned)",
            a.policy
        )));
    }
    if a.preset != "cpu" {
        return Err(CliError::bad_input(format!(
            "--preset {}: only `cpu` (MLP denoiser) is implemented so far",
            a.preset
        )));
    }
    if a.device != "cpu" && a.device != "auto" {
        return Err(CliError::bad_input(format!(
            "--device {}: only cpu is supported so far",
            a.device
        )));
    }
    if a.threads > 0 {
        tch::set_num_threads(a.threads);
    }
    let ds = data::open(&a.data, &ReadOptions::default())?;
    let mut config = DiffusionConfig::cpu();
    if let Some(b) = a.batch {
        config.batch = b.max(1);
    }
    if let Some(lr) = a.lr {
        config.lr = lr;
    }
    let obs = if a.obs.is_empty() {
        vec![ds.format.default_state_key().to_string()]
    } else {
        a.obs.clone()
    };
    let action = if ds.format == Format::Robomimic && a.action == "action" {
        "actions".to_string()
    } else {
        a.action.clone()
    };
    let req = TrainRequest {
        config,
        steps: a.steps,
        checkpoints: even_checkpoints(a.steps, a.checkpoints),
        obs_keys: obs,
        action_key: action,
        seed: a.seed,
    };
    let bar = ProgressBar::new(a.steps as u64);
    bar.set_style(
        ProgressStyle::with_template("train [{bar:30}] {pos}/{len} steps  {msg}  ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let saved = train(&ds, &req, &a.out, None, &mut |p| {
        bar.set_position(p.step as u64);
        bar.set_message(format!("loss {:.4}  {:.0} steps/s", p.loss, p.steps_per_s));
    })?;
    bar.finish_and_clear();
    println!(
        "trained {} steps on {} demos; checkpoints at steps {saved:?} in {}",
        a.steps,
        ds.episodes.len(),
        a.out.join("checkpoints").display()
    );
    Ok(())
}

fn resolve(run: &Path, checkpoint: &str) -> Result<PathBuf, CliError> {
    let step = match checkpoint {
        "last" | "best" => None,
        s => Some(s.parse::<usize>().map_err(|_| {
            CliError::bad_input(format!(
                "--checkpoint: expected a step, `last` or `best`, got {s:?}"
            ))
        })?),
    };
    checkpoint_path(run, step).map_err(CliError::bad_input)
}

#[derive(Args)]
pub struct RolloutArgs {
    #[arg(long)]
    pub run: PathBuf,
    /// A checkpoint step, or `last`.
    #[arg(long, default_value = "last")]
    pub checkpoint: String,
    #[arg(long)]
    pub task: String,
    #[arg(long, default_value_t = 50)]
    pub episodes: usize,
    #[arg(long, default_value_t = 1_000_000)]
    pub seed: u64,
    #[arg(long)]
    pub out: PathBuf,
}

fn bar(n: usize, what: &str) -> ProgressBar {
    let b = ProgressBar::new(n as u64);
    b.set_style(
        ProgressStyle::with_template(&format!(
            "{what} [{{bar:30}}] {{pos}}/{{len}} episodes  {{per_sec}}  ETA {{eta}}"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    b
}

/// Roll out a run's checkpoint with a progress bar: (checkpoint label, rollouts).
fn roll_out_checkpoint(
    run: &Path,
    checkpoint: &str,
    task: &str,
    episodes: usize,
    seed: u64,
    what: &str,
) -> Result<(String, demo_score_data::Dataset), CliError> {
    let dir = resolve(run, checkpoint)?;
    let label = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let b = bar(episodes, what);
    let ds = rollouts(&dir, task, episodes, seed, &label, &|d, _| {
        b.set_position(d as u64)
    })
    .map_err(CliError::bad_input)?;
    b.finish_and_clear();
    Ok((label, ds))
}

pub fn rollout_cmd(a: RolloutArgs) -> Result<(), CliError> {
    let (label, ds) = roll_out_checkpoint(
        &a.run,
        &a.checkpoint,
        &a.task,
        a.episodes,
        a.seed,
        "rollout",
    )?;
    data::write_new(&ds, Format::LeRobot, &a.out)?;
    let ok = ds
        .episodes
        .iter()
        .filter(|e| e.success == Some(1.0))
        .count();
    println!(
        "{ok}/{} rollouts of {label} succeeded; labelled LeRobot dataset in {}",
        ds.episodes.len(),
        a.out.display()
    );
    Ok(())
}

#[derive(Args)]
pub struct EvalArgs {
    #[arg(long)]
    pub run: PathBuf,
    #[arg(long, default_value = "last")]
    pub checkpoint: String,
    #[arg(long)]
    pub task: String,
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    #[arg(long, default_value_t = 2_000_000)]
    pub seed: u64,
    #[arg(long)]
    pub json: bool,
}

pub fn eval_cmd(a: EvalArgs) -> Result<(), CliError> {
    let (label, ds) =
        roll_out_checkpoint(&a.run, &a.checkpoint, &a.task, a.episodes, a.seed, "eval")?;
    let ok = ds
        .episodes
        .iter()
        .filter(|e| e.success == Some(1.0))
        .count();
    let r = wilson90(ok, ds.episodes.len());
    if a.json {
        println!("{}", serde_json::to_string_pretty(&serde_json::json!({"checkpoint": label, "task": a.task, "interval": "90% Wilson score", "result": r})).map_err(|e| CliError::runtime(e.to_string()))?);
    } else {
        println!(
            "{label} on {}: success {:.1}% ({ok}/{}), 90% Wilson score interval [{:.1}%, {:.1}%]",
            a.task,
            100.0 * r.rate,
            r.episodes,
            100.0 * r.ci90_low,
            100.0 * r.ci90_high
        );
    }
    Ok(())
}
