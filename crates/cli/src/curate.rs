//! `demo-score curate`.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use demo_score_curate::output::{write_outputs, OutputOptions};
use demo_score_curate::{
    curate, ClassifierKind, CurateConfig, Level, RolloutSet, Selection, Threshold,
};
use demo_score_data::{self as data, ReadOptions};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use crate::exit::CliError;

#[derive(Args)]
#[command(allow_negative_numbers = true)]
pub struct CurateArgs {
    /// The demonstrations to score (LeRobot folder, robomimic .hdf5, ALOHA folder).
    #[arg(long)]
    pub demos: PathBuf,
    /// Labelled rollouts of one checkpoint; repeat in checkpoint order. The last
    /// one is the cross-validation set unless --val is given.
    #[arg(long = "rollouts", required = true)]
    pub rollouts: Vec<PathBuf>,
    /// Held-out rollouts for cross-validation (then every --rollouts trains a candidate).
    #[arg(long)]
    pub val: Option<PathBuf>,
    /// Output folder (replaced atomically if it exists).
    #[arg(long)]
    pub out: PathBuf,
    /// Feature keys concatenated as classifier input (default: the format's state key).
    #[arg(long, value_delimiter = ',')]
    pub features: Vec<String>,
    /// Standardise inputs with mean/std of the training rollouts.
    #[arg(long)]
    pub normalize: bool,
    #[arg(long, value_enum, default_value = "step")]
    pub classifier: ClassifierArg,
    /// Hidden layer sizes of the step classifier.
    #[arg(long, value_delimiter = ',', default_value = "8,8")]
    pub hidden: Vec<usize>,
    #[arg(long, default_value_t = 0.3)]
    pub dropout: f32,
    #[arg(long, default_value_t = 1e-4)]
    pub lr: f32,
    #[arg(long, default_value_t = 0.1)]
    pub weight_decay: f32,
    /// Training epochs (default 3000 for step, 300 for trajectory).
    #[arg(long)]
    pub epochs: Option<usize>,
    #[arg(long, default_value_t = 1024)]
    pub batch: usize,
    /// Successful states weigh this many times failed ones (4: weight = label + 1/3).
    #[arg(long, default_value_t = 4.0)]
    pub success_weight: f32,
    #[arg(long, value_enum, default_value = "episode")]
    pub level: LevelArg,
    /// Chunk level: policy training window length.
    #[arg(long, default_value_t = 16)]
    pub chunk_len: usize,
    /// gamma (mean of per-rollout means; the default), gamma-states (mean
    /// over states), or a fixed probability in [0, 1].
    #[arg(long, conflicts_with = "keep_fraction")]
    pub threshold: Option<String>,
    /// Keep this top fraction of demos by score instead of thresholding.
    #[arg(long)]
    pub keep_fraction: Option<f32>,
    /// Trajectory classifier: leading steps it sees.
    #[arg(long, default_value_t = 100)]
    pub traj_steps: usize,
    /// The paper's ablation: one checkpoint, random 50/50 rollout split.
    #[arg(long)]
    pub no_cross_val: bool,
    /// Choose (checkpoint, epoch) by held-out BCE (the paper) or by held-out
    /// AUROC, which ignores how the held-out checkpoint's success rate differs.
    #[arg(long, value_enum, default_value = "loss")]
    pub select: SelectArg,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads (0 = all cores; capped at the core count).
    #[arg(long, default_value_t = 0, value_parser = crate::args::threads)]
    pub threads: usize,
    /// Rollout label = 1 when the episode's final reward is at least R.
    #[arg(long, value_name = "R")]
    pub success_reward: Option<f32>,
    /// CSV `episode_index,success` per rollout set, in the order of --rollouts then --val.
    #[arg(long = "labels", value_name = "CSV")]
    pub labels: Vec<PathBuf>,
    /// Write only the scores.
    #[arg(long)]
    pub dry_run: bool,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum ClassifierArg {
    Step,
    Trajectory,
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum SelectArg {
    Loss,
    Auc,
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum LevelArg {
    Episode,
    Chunk,
}

impl CurateArgs {
    pub fn config(&self) -> Result<CurateConfig, CliError> {
        let threshold = match &self.threshold {
            None => Threshold::Gamma,
            Some(t) => Threshold::parse(t).ok_or_else(|| {
                CliError::bad_input(format!(
                    "--threshold: expected gamma, gamma-states or a number, got {t:?}"
                ))
            })?,
        };
        if let Some(r) = self.success_reward {
            if !r.is_finite() {
                return Err(CliError::bad_input(format!(
                    "--success-reward must be a finite reward, got {r}"
                )));
            }
        }
        let cfg = CurateConfig {
            features: self.features.clone(),
            normalize: self.normalize,
            classifier: match self.classifier {
                ClassifierArg::Step => ClassifierKind::Step,
                ClassifierArg::Trajectory => ClassifierKind::Trajectory,
            },
            hidden: self.hidden.clone(),
            dropout: self.dropout,
            lr: self.lr,
            weight_decay: self.weight_decay,
            batch: self.batch,
            epochs: self.epochs,
            success_weight: self.success_weight,
            cross_val: !self.no_cross_val,
            select: match self.select {
                SelectArg::Loss => Selection::Loss,
                SelectArg::Auc => Selection::Auc,
            },
            level: match self.level {
                LevelArg::Episode => Level::Episode,
                LevelArg::Chunk => Level::Chunk,
            },
            chunk_len: self.chunk_len,
            threshold,
            keep_fraction: self.keep_fraction,
            traj_steps: self.traj_steps,
            traj_batch: 32,
            seed: self.seed,
            threads: self.threads,
        };
        cfg.validate()
            .map_err(|e| CliError::bad_input(e.to_string()))?;
        Ok(cfg)
    }
}

pub fn run(a: CurateArgs) -> Result<(), CliError> {
    let cfg = a.config()?;
    let set_paths: Vec<PathBuf> = a.rollouts.iter().chain(a.val.iter()).cloned().collect();
    if !a.labels.is_empty() && a.labels.len() != set_paths.len() {
        return Err(CliError::bad_input(format!(
            "--labels: give one CSV per rollout set ({} sets, {} CSVs)",
            set_paths.len(),
            a.labels.len()
        )));
    }
    let mut inputs: Vec<(&str, &std::path::Path)> = vec![("--demos", a.demos.as_path())];
    inputs.extend(a.rollouts.iter().map(|p| ("--rollouts", p.as_path())));
    inputs.extend(a.val.iter().map(|p| ("--val", p.as_path())));
    inputs.extend(a.labels.iter().map(|p| ("--labels", p.as_path())));
    data::atomic::refuse_overlap("--out", &a.out, &inputs)?;
    refuse_repeated_sets(&set_paths)?;
    let demos = data::open(&a.demos, &ReadOptions::default())?;
    let mut sets = Vec::new();
    for (i, p) in set_paths.iter().enumerate() {
        let opts = ReadOptions {
            success_reward: a.success_reward,
            labels_csv: a.labels.get(i).cloned(),
        };
        sets.push(data::open(p, &opts)?);
    }
    let named: Vec<RolloutSet> = set_paths
        .iter()
        .zip(&sets)
        .map(|(p, d)| RolloutSet {
            name: p.display().to_string(),
            data: d,
        })
        .collect();
    let (train, val): (&[RolloutSet], Option<&RolloutSet>) =
        if a.val.is_some() || (cfg.cross_val && named.len() >= 2) {
            (&named[..named.len() - 1], named.last())
        } else {
            (&named[..], None)
        };
    let candidates = if cfg.cross_val { train.len() } else { 1 };
    let multi = MultiProgress::new();
    let style = ProgressStyle::with_template(
        "{prefix:>14} [{bar:30}] {pos}/{len} epochs  {msg}  {per_sec} ETA {eta}",
    )
    .unwrap_or_else(|_| ProgressStyle::default_bar())
    .progress_chars("=> ");
    let bars: Vec<ProgressBar> = (0..candidates)
        .map(|k| {
            let b = multi.add(ProgressBar::new(cfg.epochs() as u64));
            b.set_style(style.clone());
            b.set_prefix(format!("candidate {k}"));
            b
        })
        .collect();
    if a.json {
        multi.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let started = Instant::now();
    let result = curate(&demos, train, val, &cfg, &|p| {
        if let Some(b) = bars.get(p.candidate) {
            b.set_position(p.epoch as u64);
            b.set_message(format!("held-out BCE {:.4}", p.val_loss));
        }
    })?;
    for b in &bars {
        b.finish();
    }
    let elapsed = started.elapsed().as_secs_f64();
    let written = write_outputs(
        &a.out,
        &demos,
        &named,
        a.val.is_some(),
        &result,
        &cfg,
        &OutputOptions { dry_run: a.dry_run },
    )?;
    let s = &written.summary;
    if let Some(w) = s["warning"].as_str() {
        eprintln!("warning: {w}");
    }
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(s).map_err(|e| CliError::runtime(e.to_string()))?
        );
    } else {
        println!(
            "γ = {:.4}  (chosen: {} at epoch {}, held-out BCE {:.4})",
            result.gamma,
            s["chosen"]["name"].as_str().unwrap_or(""),
            s["chosen"]["epoch"],
            s["chosen"]["held_out_loss"].as_f64().unwrap_or(f64::NAN)
        );
        for c in &result.candidates {
            let auc = c
                .best_auc
                .map(|a| format!(", AUROC {a:.3}"))
                .unwrap_or_default();
            println!(
                "  candidate {}: held-out BCE {:.4}{auc} at epoch {}",
                c.name, c.best_loss, c.best_epoch
            );
        }
        println!("demos kept {} / {}", s["demos_kept"], s["demos_total"]);
        if let Some(per) = s["demos_per_strategy"].as_object() {
            for (name, v) in per {
                let distance = s["coverage"]["rollout_distance_per_strategy"][name]
                    .as_f64()
                    .map(|d| format!(", distance to rollouts {d:.2}"))
                    .unwrap_or_default();
                println!(
                    "  {name}: kept {} dropped {} ({:.0}%){distance}",
                    v["kept"],
                    v["dropped"],
                    100.0 * v["keep_rate"].as_f64().unwrap_or(0.0)
                );
            }
        }
        println!(
            "successful rollouts kept {} / {}",
            s["successful_rollouts_kept"], s["successful_rollouts"]
        );
        if let Some(w) = extrapolation_warning(s) {
            eprintln!("{w}");
        }
        if result.windows_total > 0 {
            println!(
                "windows kept {} / {}",
                result.kept_windows.len(),
                result.windows_total
            );
        }
        println!("curated in {elapsed:.1} s; outputs in {}", a.out.display());
    }
    Ok(())
}

/// The same rollout folder given twice (say `--val` equal to a `--rollouts`)
/// would cross-validate a classifier on its own training data.
fn refuse_repeated_sets(paths: &[PathBuf]) -> Result<(), CliError> {
    let mut seen: Vec<(PathBuf, &PathBuf)> = Vec::new();
    for p in paths {
        let r = data::atomic::resolve(p).unwrap_or_else(|_| p.clone());
        if let Some((_, first)) = seen.iter().find(|(q, _)| *q == r) {
            return Err(CliError::bad_input(format!(
                "{} and {} are the same rollout set: every --rollouts and --val must be a different checkpoint's rollouts",
                first.display(),
                p.display()
            )));
        }
        seen.push((r, p));
    }
    Ok(())
}

/// A warning when demos lie outside the chosen classifier's rollouts, naming
/// how many per strategy: their scores are extrapolation, not evidence.
pub fn extrapolation_warning(summary: &serde_json::Value) -> Option<String> {
    let c = &summary["coverage"];
    let n = c["demos_extrapolated"].as_u64().unwrap_or(0);
    if n == 0 {
        return None;
    }
    let per: Vec<String> = c["demos_extrapolated_per_strategy"]
        .as_object()
        .map(|m| {
            m.iter()
                .filter(|(_, v)| v["extrapolated"].as_u64().unwrap_or(0) > 0)
                .map(|(k, v)| format!("{k} {}/{}", v["extrapolated"], v["of"]))
                .collect()
        })
        .unwrap_or_default();
    let per = if per.is_empty() {
        String::new()
    } else {
        format!(" ({})", per.join(", "))
    };
    Some(format!(
        "warning: {n} of {} demos{per} lie mostly outside the rollouts the chosen classifier was trained on \
         (over half their frames are farther from every rollout frame than 99% of rollout frames are from another rollout); \
         their scores are extrapolation, not evidence. The policy may never have tried their strategy: \
         check the rollouts cover it (per-demo `outside_rollouts` in scores.csv)",
        summary["demos_total"]
    ))
}
