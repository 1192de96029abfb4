//! `demo-score train`, `rollout`, `eval`.

use std::path::{Path, PathBuf};

use clap::Args;
use demo_score_data::{self as data, Format, ReadOptions};
use demo_score_experiment::rollout::{
    camera_frames_rendered, rendering_note, rollouts, training_frames, wilson90,
};
use demo_score_policy::train::{
    checkpoint_path, episode_losses, even_checkpoints, train_seeing, TrainRequest,
};
use demo_score_policy::{parse_device, PolicyConfig};
use indicatif::{ProgressBar, ProgressStyle};

use crate::exit::CliError;

#[derive(Args)]
#[command(allow_negative_numbers = true)]
pub struct TrainArgs {
    /// Demonstrations (any supported format).
    #[arg(long)]
    pub data: PathBuf,
    /// Policy class: diffusion | act.
    #[arg(long, default_value = "diffusion")]
    pub policy: String,
    /// cpu (MLP denoiser / small ACT) | resmlp (diffusion: residual-MLP x0 denoiser, for harder CPU tasks such as ALOHA) | paper (U-Net [256, 512, 1024] / LeRobot's ACT; for GPUs) | cpu-vision (resmlp / ACT cpu seeing the `top` camera through a small CNN, 48×64) | paper-vision (seeing it through a ResNet-18, 240×320; for GPUs). A vision policy trains on the camera frames the dataset stores, or renders ALOHA insertion's from the observations.
    #[arg(long, default_value = "cpu")]
    pub preset: String,
    /// A policy config as JSON, replacing --policy/--preset: the `config`
    /// object of any checkpoint's config.json is one (edit a preset's to
    /// tune it). --batch, --lr and --temporal-ensemble still override it.
    #[arg(long, conflicts_with_all = ["policy", "preset"])]
    pub policy_config: Option<PathBuf>,
    /// Training steps.
    #[arg(long, default_value_t = 20000)]
    pub steps: usize,
    /// Number of evenly spaced checkpoints (the last at --steps).
    #[arg(long, default_value_t = 4)]
    pub checkpoints: usize,
    /// Run folder: checkpoints/step_XXXXXXX/ and run.json; a rerun resumes it.
    #[arg(long)]
    pub out: PathBuf,
    /// Seeds initialisation, batches and noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Observation feature keys (default: the format's state key).
    #[arg(long, value_delimiter = ',')]
    pub obs: Vec<String>,
    /// Action feature key (robomimic datasets use `actions`).
    #[arg(long, default_value = "action")]
    pub action: String,
    /// Override the preset's batch size.
    #[arg(long)]
    pub batch: Option<usize>,
    /// Override the preset's learning rate.
    #[arg(long)]
    pub lr: Option<f64>,
    /// Condition on each episode's success label (return-conditioned policy; set to 1 when acting).
    #[arg(long)]
    pub success_flag: bool,
    /// ACT only: temporal ensembling with this coefficient (ACT uses 0.01;
    /// the `cpu` preset's default); 0 turns it off (execute `n_action_steps`
    /// of each chunk).
    #[arg(long)]
    pub temporal_ensemble: Option<f64>,
    /// cpu | cuda | auto (CUDA when LibTorch sees a GPU).
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// LibTorch intra-op threads (0 = LibTorch's default; capped at the core count).
    #[arg(long, default_value_t = 0, value_parser = crate::args::threads)]
    pub threads: usize,
    /// Also write the loss curve as CSV (`step,loss,steps_per_s`, every 50
    /// steps; written whole at the end): what tools/gpu_check.sh compares
    /// between devices.
    #[arg(long, value_name = "CSV")]
    pub loss_log: Option<PathBuf>,
}

fn default_keys(
    ds: &demo_score_data::Dataset,
    obs: &[String],
    action: &str,
) -> (Vec<String>, String) {
    let obs = if obs.is_empty() {
        vec![ds.format.default_state_key().to_string()]
    } else {
        obs.to_vec()
    };
    let action = if ds.format == Format::Robomimic && action == "action" {
        "actions".to_string()
    } else {
        action.to_string()
    };
    (obs, action)
}

/// The frames a policy that sees `camera` trains on: the ones the dataset
/// stores, else rendered from its observations in ALOHA insertion's scene
/// (at the policy's image size, shadows off, as its rollouts render them).
fn camera_frames(
    data: &Path,
    ds: &data::Dataset,
    config: &PolicyConfig,
    camera: &str,
) -> Result<Box<dyn data::FrameSource>, CliError> {
    match data::stored_frames::StoredFrames::open(data, &[camera.to_string()]) {
        Ok(stored) => {
            eprintln!("camera {camera}: the frames {} stores", data.display());
            Ok(Box::new(stored))
        }
        Err(stored) => match training_frames(config, demo_score_sim::aloha::NAME, ds, None) {
            Ok(Some(rendered)) => {
                eprintln!(
                    "camera {camera}: {} stores none ({stored}); rendering ALOHA insertion's scene from each frame's observation",
                    data.display()
                );
                Ok(Box::new(rendered))
            }
            Ok(None) => Err(CliError::bad_input(format!("{stored}"))),
            Err(render) => Err(CliError::bad_input(format!(
                "{stored}; and the frames cannot be rendered: {render}"
            ))),
        },
    }
}

pub fn train_cmd(a: TrainArgs) -> Result<(), CliError> {
    let mut inputs = vec![("--data", a.data.as_path())];
    inputs.extend(
        a.policy_config
            .iter()
            .map(|p| ("--policy-config", p.as_path())),
    );
    data::atomic::refuse_overlap("--out", &a.out, &inputs)?;
    let _lock = data::atomic::OutputLock::acquire(&a.out)?;
    let mut config = match &a.policy_config {
        Some(path) => crate::pipeline::read_policy_config(path)?,
        None => PolicyConfig::preset(&a.policy, &a.preset)?,
    };
    let device = parse_device(&a.device)?;
    if a.threads > 0 {
        tch::set_num_threads(a.threads as i32);
    }
    let ds = data::open(&a.data, &ReadOptions::default())?;
    if let Some(b) = a.batch {
        config.optim_mut().batch = b.max(1);
    }
    if let Some(lr) = a.lr {
        config.optim_mut().lr = lr;
    }
    if let Some(k) = a.temporal_ensemble {
        match &mut config {
            PolicyConfig::Act(c) => c.temporal_ensemble_coeff = (k > 0.0).then_some(k),
            PolicyConfig::Diffusion(_) => {
                return Err(CliError::bad_input(
                    "--temporal-ensemble applies to --policy act only",
                ))
            }
        }
    }
    let config_name = config.name();
    let config_source = match &a.policy_config {
        Some(p) => p.display().to_string(),
        None => a.preset.clone(),
    };
    let (obs_keys, action_key) = default_keys(&ds, &a.obs, &a.action);
    let mut frames = match config.vision() {
        Some(v) => Some(camera_frames(&a.data, &ds, &config, &v.camera)?),
        None => None,
    };
    let req = TrainRequest {
        config,
        steps: a.steps,
        checkpoints: even_checkpoints(a.steps, a.checkpoints),
        obs_keys,
        action_key,
        seed: a.seed,
        success_flag: a.success_flag,
        init_from: None,
    };
    let bar = ProgressBar::new(a.steps as u64);
    bar.set_style(
        ProgressStyle::with_template("train [{bar:30}] {pos}/{len} steps  {msg}  ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let mut curve: Vec<(usize, f64, f64)> = Vec::new();
    let saved = train_seeing(
        &ds,
        &req,
        &a.out,
        None,
        frames
            .as_mut()
            .map(|f| f.as_mut() as &mut dyn data::FrameSource),
        device,
        &mut |p| {
            bar.set_position(p.step as u64);
            bar.set_message(format!("loss {:.4}  {:.0} steps/s", p.loss, p.steps_per_s));
            curve.push((p.step, p.loss, p.steps_per_s));
        },
    )?;
    bar.finish_and_clear();
    if let Some(path) = &a.loss_log {
        let mut text = String::from("step,loss,steps_per_s\n");
        for (step, loss, rate) in &curve {
            text.push_str(&format!("{step},{loss},{rate}\n"));
        }
        data::atomic::write_file(path, |tmp| {
            std::fs::write(tmp, &text)
                .map_err(|e| data::DataError::io(format!("writing {}", tmp.display()), e))
        })?;
    }
    println!(
        "trained {} ({}, {}) for {} steps on {} demos on {device:?}; checkpoints at steps {saved:?} in {}",
        config_name,
        config_source,
        if a.success_flag { "success-conditioned" } else { "unconditioned" },
        a.steps,
        ds.episodes.len(),
        a.out.join("checkpoints").display()
    );
    Ok(())
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
pub struct LossesArgs {
    /// A training run folder.
    #[arg(long)]
    pub run: PathBuf,
    /// A checkpoint step, or `last`.
    #[arg(long, default_value = "last")]
    pub checkpoint: String,
    /// The episodes to score (usually the demos the run trained on).
    #[arg(long)]
    pub data: PathBuf,
    /// Draws of the training noise per frame (8, as DESIGN §5 sets for diffusion).
    #[arg(long, default_value_t = 8)]
    pub draws: usize,
    /// Seeds the noise draws.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write `episode_index,mean_loss` here (stdout when absent).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// cpu | cuda | auto (CUDA when LibTorch sees a GPU).
    #[arg(long, default_value = "auto")]
    pub device: String,
}

/// `demo-score losses`: each episode's mean training loss under a checkpoint.
pub fn losses_cmd(a: LossesArgs) -> Result<(), CliError> {
    if let Some(out) = &a.out {
        data::atomic::refuse_overlap(
            "--out",
            out,
            &[("--run", a.run.as_path()), ("--data", a.data.as_path())],
        )?;
    }
    let device = parse_device(&a.device)?;
    let dir = resolve(&a.run, &a.checkpoint)?;
    let ds = data::open(&a.data, &ReadOptions::default())?;
    let losses = episode_losses(&ds, &dir, a.draws, a.seed, device)?;
    let mut csv = String::from("episode_index,mean_loss\n");
    for (ep, l) in ds.episodes.iter().zip(&losses) {
        csv.push_str(&format!("{},{l:.6}\n", ep.source_index));
    }
    match &a.out {
        Some(p) => {
            data::atomic::write_file(p, |tmp| {
                std::fs::write(tmp, &csv)
                    .map_err(|e| data::DataError::io(format!("writing {}", p.display()), e))
            })?;
            println!(
                "{} episodes' mean training loss in {}",
                losses.len(),
                p.display()
            );
        }
        None => print!("{csv}"),
    }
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
    Ok(checkpoint_path(run, step)?)
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
pub struct RolloutArgs {
    /// A training run folder.
    #[arg(long)]
    pub run: PathBuf,
    /// A checkpoint step, or `last`.
    #[arg(long, default_value = "last")]
    pub checkpoint: String,
    /// Simulated task to roll out in: a built-in one (`demo-score tasks`), or your
    /// own Python environment, `gym:ID` (e.g. `gym:gym_aloha/AlohaInsertion-v0`)
    /// or `python:MODULE:FACTORY`, stepped in worker processes.
    #[arg(long, visible_alias = "env")]
    pub task: String,
    /// For a Python environment: a JSON file saying how to read it
    /// (`observation` key map, `success_key` or `success_reward`, `max_steps`,
    /// `fps`, constructor `kwargs`; see tools/gym_worker.py).
    #[arg(long)]
    pub env_config: Option<PathBuf>,
    /// Rollouts.
    #[arg(long, default_value_t = 50)]
    pub episodes: usize,
    /// First episode seed (disjoint from the demos' and the evaluation's by default).
    #[arg(long, default_value_t = 1_000_000)]
    pub seed: u64,
    /// Output: a labelled dataset (LeRobot: next.success per frame; ALOHA:
    /// a `success` attribute per episode file).
    #[arg(long)]
    pub out: PathBuf,
    /// Output format: lerobot or aloha (the one that stores camera images).
    #[arg(long, default_value = "lerobot")]
    pub format: String,
    #[command(flatten)]
    pub cameras: crate::cameras::CameraArgs,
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
    let rendered = camera_frames_rendered();
    let played = rollouts(&dir, task, episodes, seed, &label, &|d, _| {
        b.set_position(d as u64)
    })
    .map_err(CliError::bad_input)?;
    b.finish_and_clear();
    if let Some(note) = rendering_note(rendered) {
        eprintln!("{}", note.trim_start());
    }
    // What interrupted an episode (its env worker crashed, hung or leaked):
    // each retry, and the episodes lost after theirs.
    for i in &played.incidents {
        eprintln!(
            "warning: episode {} (seed {}), try {}: {}; {}",
            i.episode,
            i.seed,
            i.attempt,
            i.cause,
            if i.retried { "played again" } else { "lost" }
        );
    }
    let lost = played.lost().len();
    if lost > 0 {
        eprintln!(
            "warning: {lost} of {episodes} episodes lost after their retries; figures are over the {} played",
            played.dataset.episodes.len()
        );
    }
    Ok((label, played.dataset))
}

/// Hand `--env-config` to the Python bridge before any environment is made.
pub fn env_config(task: &str, file: Option<&Path>) -> Result<(), CliError> {
    let Some(file) = file else {
        return Ok(());
    };
    let config = demo_score_sim::python_env::EnvConfig::from_json_file(file)?;
    if !demo_score_sim::python_env::is_python_task(task) {
        return Err(CliError::bad_input(format!(
            "--env-config is for Python environments (gym:ID, python:MODULE:FACTORY), not {task}"
        )));
    }
    demo_score_sim::python_env::set_config(task, config);
    Ok(())
}

pub fn rollout_cmd(a: RolloutArgs) -> Result<(), CliError> {
    data::atomic::refuse_overlap("--out", &a.out, &[("--run", a.run.as_path())])?;
    env_config(&a.task, a.env_config.as_deref())?;
    let format = match Format::parse(&a.format) {
        Some(f @ (Format::LeRobot | Format::Aloha)) => f,
        _ => {
            return Err(CliError::bad_input(format!(
                "--format: rollouts are written as lerobot or aloha, got {:?}",
                a.format
            )))
        }
    };
    let mut renderer = a.cameras.renderer(&a.task, format)?;
    let (label, ds) = roll_out_checkpoint(
        &a.run,
        &a.checkpoint,
        &a.task,
        a.episodes,
        a.seed,
        "rollout",
    )?;
    let ds = demo_score_sim::collect::for_format(ds, format);
    crate::cameras::write(
        &ds,
        format,
        &a.out,
        renderer.as_mut().map(|r| r as &mut dyn data::FrameSource),
    )?;
    let ok = ds
        .episodes
        .iter()
        .filter(|e| e.success == Some(1.0))
        .count();
    println!(
        "{ok}/{} rollouts of {label} succeeded; labelled {format} dataset in {}",
        ds.episodes.len(),
        a.out.display()
    );
    Ok(())
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
pub struct EvalArgs {
    /// A training run folder.
    #[arg(long)]
    pub run: PathBuf,
    /// A checkpoint step, or `last`.
    #[arg(long, default_value = "last")]
    pub checkpoint: String,
    /// Simulated task to evaluate in: a built-in one (`demo-score tasks`), or your
    /// own Python environment, `gym:ID` (e.g. `gym:gym_aloha/AlohaInsertion-v0`)
    /// or `python:MODULE:FACTORY`, stepped in worker processes.
    #[arg(long, visible_alias = "env")]
    pub task: String,
    /// For a Python environment: a JSON file saying how to read it
    /// (`observation` key map, `success_key` or `success_reward`, `max_steps`,
    /// `fps`, constructor `kwargs`; see tools/gym_worker.py).
    #[arg(long)]
    pub env_config: Option<PathBuf>,
    /// Evaluation episodes.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// First episode seed (the pipeline evaluates every method on the same seeds).
    #[arg(long, default_value_t = 2_000_000)]
    pub seed: u64,
    /// Print JSON instead of a sentence.
    #[arg(long)]
    pub json: bool,
}

pub fn eval_cmd(a: EvalArgs) -> Result<(), CliError> {
    env_config(&a.task, a.env_config.as_deref())?;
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
