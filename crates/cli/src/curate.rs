//! `demo-score curate`.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use demo_score_curate::job::InputPaths;
use demo_score_curate::output::OutputOptions;
use demo_score_curate::scorers::PolicyProbe;
use demo_score_curate::{
    BagPool, ClassifierKind, CurateConfig, Level, OnNoSignal, Scorer, Selection, Threshold,
};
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
    /// Output folder (replaced atomically if it exists; never one of the inputs).
    #[arg(long, required_unless_present = "check")]
    pub out: Option<PathBuf>,
    /// Before training anything: are the rollouts enough? Print each set's
    /// outcomes and what to collect more of, check the features, and exit
    /// (nothing trained, nothing written).
    #[arg(long)]
    pub check: bool,
    /// Rollout label = 1 when the episode's final reward is at least R.
    #[arg(long, value_name = "R")]
    pub success_reward: Option<f32>,
    /// CSV `episode_index,success` per rollout set, in the order of --rollouts then --val.
    #[arg(long = "labels", value_name = "CSV")]
    pub labels: Vec<PathBuf>,
    /// Write only the scores.
    #[arg(long)]
    pub dry_run: bool,
    /// Also write report.html: verdict and warnings, keep counts, score
    /// histogram with γ, rollout success per checkpoint, loss curves, the
    /// Figure 5 view, and the demos ranked by score (self-contained).
    #[arg(long)]
    pub report: bool,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Exit 1 and write nothing when the chosen classifier has no signal
    /// (held-out AUROC indistinguishable from chance).
    #[arg(long)]
    pub require_signal: bool,
    /// The base policy the rollouts came from (a checkpoint folder, or a
    /// `train` run whose last checkpoint is taken): the policy-loss and
    /// gradient-similarity scorers read it.
    #[arg(long, value_name = "DIR")]
    pub policy: Option<PathBuf>,
    #[command(flatten)]
    pub options: CurateOptions,
}

/// Demo-SCORE's options: the flags that make a [`CurateConfig`] (also what
/// `pipeline --curate-arg` and `bench --curate-arg` take).
#[derive(Args, Debug, Clone)]
pub struct CurateOptions {
    /// Feature keys concatenated as classifier input (default: the format's state key).
    #[arg(long, value_delimiter = ',')]
    pub features: Vec<String>,
    /// The same features' keys in the rollouts, where they are named
    /// differently there (e.g. robomimic demos with --features obs/state and
    /// LeRobot rollouts with --rollout-features observation.state).
    #[arg(long, value_delimiter = ',')]
    pub rollout_features: Vec<String>,
    /// Standardise inputs with mean/std of the training rollouts.
    #[arg(long)]
    pub normalize: bool,
    /// Step classifier (per state; the paper's) or trajectory classifier.
    #[arg(long, value_enum, default_value = "step")]
    pub classifier: ClassifierArg,
    /// Hidden layer sizes of the step classifier.
    #[arg(long, value_delimiter = ',', default_value = "8,8")]
    pub hidden: Vec<usize>,
    /// Dropout between hidden layers, in [0, 1).
    #[arg(long, default_value_t = 0.3)]
    pub dropout: f32,
    /// AdamW learning rate (positive).
    #[arg(long, default_value_t = 1e-4)]
    pub lr: f32,
    /// AdamW weight decay (0 or more).
    #[arg(long, default_value_t = 0.1)]
    pub weight_decay: f32,
    /// Training epochs (default 3000 for step, 300 for trajectory).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// States per training batch.
    #[arg(long, default_value_t = 1024)]
    pub batch: usize,
    /// Successful states weigh this many times failed ones (4: weight = label + 1/3; positive).
    #[arg(long, default_value_t = 4.0)]
    pub success_weight: f32,
    /// Keep or drop whole demos (episode) or policy training windows (chunk).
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
    /// Seeds classifier initialisation, batches and the no-cross-val split.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads (0 = all cores; capped at the core count).
    #[arg(long, default_value_t = 0, value_parser = crate::args::threads)]
    pub threads: usize,
    /// The [8, 8] classifier's kernels: 16 states per SIMD lane group, or the
    /// per-state reference (same results to float rounding, several times slower).
    #[arg(long, value_enum, default_value_t = KernelArg::Lanes)]
    pub kernel: KernelArg,
    /// When the deciding signal is not to be trusted: keep every demo and
    /// successful rollout unless it is informative (`curate`'s default: weak
    /// and no-signal keep sets landed from −96 to +31 points against base on
    /// the recorded runs, a draw), keep every one only on no signal (keep-all), or keep the demos
    /// above γ regardless (threshold, the paper's rule, with a warning;
    /// the default of `pipeline` and `bench`, whose records were made with it).
    #[arg(long, value_enum)]
    pub on_no_signal: Option<OnNoSignalArg>,
    /// Which signal decides the keep set: demo-score (the paper's), bagged,
    /// rollout-similarity, mutual-info, policy-loss and gradient-similarity
    /// (these two read the base policy: --policy), ensemble, the nulls
    /// length and random, or auto (the scorer that best predicts the held-out
    /// checkpoint's rollout outcomes, or every demo if none is informative).
    #[arg(long, value_parser = parse_scorer, default_value = "demo-score")]
    pub scorer: Scorer,
    /// Also score the demos with every other scorer, side by side in
    /// scores.json, scores.csv and the report (seconds each; bagged costs
    /// --bags curations).
    #[arg(long)]
    pub compare_scorers: bool,
    /// bagged: classifiers, each on a stratified half of the training rollouts.
    #[arg(long, default_value_t = 8)]
    pub bags: usize,
    /// bagged: keep a demo when at least this share of the bags keep it.
    #[arg(long, default_value_t = 0.5)]
    pub bag_keep_frequency: f32,
    /// bagged: count every bag, or only the bags whose own held-out signal
    /// is informative (every demo is then kept where fewer than half are).
    #[arg(long, value_enum, default_value_t = BagPoolArg::All)]
    pub bag_pool: BagPoolArg,
    /// bagged: the share of each rollout set's successes and failures each
    /// bag trains on.
    #[arg(long, default_value_t = 0.5)]
    pub bag_fraction: f32,
    /// gradient-similarity: the ridge term λ, in units of the demos' mean
    /// gradient variance per sketch dimension (0: the plain inverse; the
    /// default 100 is close to plain inner products).
    #[arg(long, default_value_t = 100.0)]
    pub gradient_ridge: f64,
    /// gradient-similarity: dimensions of the gradient sketch.
    #[arg(long, default_value_t = 512)]
    pub gradient_dims: usize,
    /// policy scorers: training windows per episode each gradient reads.
    #[arg(long, default_value_t = 128)]
    pub probe_windows: usize,
    /// policy scorers: draws of the training noise each frame's loss and each
    /// window's gradient average.
    #[arg(long, default_value_t = 4)]
    pub loss_draws: usize,
    /// Also curate N times on seeded subsamples of the rollouts, each with
    /// its own classifier seed, and report how often each demo keeps its flag
    /// (N more curations' time): a keep set that moves with the draw of
    /// rollouts is not to be trusted.
    #[arg(long, default_value_t = 0)]
    pub stability: usize,
    /// Share of every rollout set each --stability subsample keeps.
    #[arg(long, default_value_t = 0.8)]
    pub stability_fraction: f32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BagPoolArg {
    /// Every bag.
    All,
    /// The bags whose own held-out signal is informative.
    Informative,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OnNoSignalArg {
    /// The demos above γ regardless (the paper's rule), with a warning.
    Threshold,
    /// Every demo and every successful rollout on no signal: nothing is known to be worth dropping.
    KeepAll,
    /// Every demo and every successful rollout unless the signal is informative.
    KeepAllUnlessInformative,
}

impl OnNoSignalArg {
    fn rule(self) -> OnNoSignal {
        match self {
            OnNoSignalArg::Threshold => OnNoSignal::Threshold,
            OnNoSignalArg::KeepAll => OnNoSignal::KeepAll,
            OnNoSignalArg::KeepAllUnlessInformative => OnNoSignal::KeepAllUnlessInformative,
        }
    }
}

fn parse_scorer(s: &str) -> Result<Scorer, String> {
    Scorer::parse(s).ok_or_else(|| {
        let names: Vec<&str> = Scorer::ALL
            .iter()
            .chain([Scorer::Auto].iter())
            .map(|k| k.name())
            .collect();
        format!("expected one of {}", names.join(", "))
    })
}

/// `--curate-arg` lists: the curate options alone, parsed as `curate` would.
#[derive(clap::Parser)]
#[command(no_binary_name = true, allow_negative_numbers = true)]
struct CurateFlags {
    #[command(flatten)]
    options: CurateOptions,
}

/// A [`CurateConfig`] from `curate` flags (e.g. `["--select", "auc"]`).
pub fn config_from_flags(flags: &[String]) -> Result<CurateConfig, CliError> {
    use clap::Parser;
    let parsed = CurateFlags::try_parse_from(flags)
        .map_err(|e| CliError::bad_input(format!("--curate-arg {flags:?}: {e}")))?;
    // The pipeline's and bench's default stays the paper's rule: their
    // committed records were made with it, and a run is the same run only
    // under the same config.
    parsed.options.config(CurateConfig::default().on_no_signal)
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum ClassifierArg {
    /// Per-state MLP; a demo's score is its states' mean probability.
    Step,
    /// A small transformer over the first --traj-steps states.
    Trajectory,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum SelectArg {
    /// Lowest held-out BCE (the paper).
    Loss,
    /// Highest held-out AUROC.
    Auc,
    /// Lowest held-out BCE after refitting only the output bias (calibration-free).
    LossRefit,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum KernelArg {
    /// Sixteen states per SIMD lane group (AVX-512, AVX2 or portable).
    Lanes,
    /// One state at a time (the reference).
    PerState,
}

impl KernelArg {
    /// The library's value.
    pub fn kernel(self) -> demo_score_curate::Kernel {
        match self {
            KernelArg::Lanes => demo_score_curate::Kernel::Lanes,
            KernelArg::PerState => demo_score_curate::Kernel::PerState,
        }
    }
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum LevelArg {
    /// Keep or drop whole demos.
    Episode,
    /// Keep or drop policy training windows.
    Chunk,
}

impl CurateOptions {
    /// The validated config these flags describe.
    /// The config, `on_no_signal` defaulting to `default_rule` where the flag is not given.
    pub fn config(&self, default_rule: OnNoSignal) -> Result<CurateConfig, CliError> {
        let threshold = match &self.threshold {
            None => Threshold::Gamma,
            Some(t) => Threshold::parse(t).ok_or_else(|| {
                CliError::bad_input(format!(
                    "--threshold: expected gamma, gamma-states or a number, got {t:?}"
                ))
            })?,
        };
        let cfg = CurateConfig {
            features: self.features.clone(),
            rollout_features: self.rollout_features.clone(),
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
                SelectArg::LossRefit => Selection::LossRefit,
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
            kernel: self.kernel.kernel(),
            on_no_signal: self.on_no_signal.map_or(default_rule, OnNoSignalArg::rule),
            stability: self.stability,
            stability_fraction: self.stability_fraction,
            scorer: self.scorer,
            compare_scorers: self.compare_scorers,
            bags: self.bags,
            bag_keep_frequency: self.bag_keep_frequency,
            bag_pool: match self.bag_pool {
                BagPoolArg::All => BagPool::All,
                BagPoolArg::Informative => BagPool::Informative,
            },
            bag_fraction: self.bag_fraction,
            gradient_ridge: self.gradient_ridge,
            gradient_dims: self.gradient_dims,
            probe_windows: self.probe_windows,
            loss_draws: self.loss_draws,
        };
        cfg.validate()
            .map_err(|e| CliError::bad_input(e.to_string()))?;
        Ok(cfg)
    }
}

pub fn run(a: CurateArgs) -> Result<(), CliError> {
    let cfg = a.options.config(OnNoSignal::RECOMMENDED)?;
    let paths = InputPaths {
        demos: a.demos.clone(),
        rollouts: a.rollouts.clone(),
        val: a.val.clone(),
        labels: a.labels.clone(),
        success_reward: a.success_reward,
    };
    if a.check {
        return check(&paths, &cfg, a.json);
    }
    let Some(out) = a.out.clone() else {
        return Err(CliError::bad_input("--out: give the output folder"));
    };
    let inputs = paths.open(Some(&out))?;
    // Before anything trains: are the rollouts enough?
    let readiness = inputs.readiness();
    if !a.json || a.dry_run {
        eprintln!("rollouts per set (held-out last):");
        for line in readiness.lines() {
            eprintln!("{line}");
        }
    }
    let candidates = inputs.candidates(&cfg);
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
    if cfg.stability > 0 && !a.json {
        eprintln!(
            "then --stability: {} more curations, each on {:.0}% of every rollout set and with its own seed",
            cfg.stability,
            100.0 * cfg.stability_fraction
        );
    }
    let probe = match &a.policy {
        Some(dir) => demo_score_experiment::policy_probe::BaseProbe::if_needed(dir, &cfg)?,
        None => None,
    };
    let started = Instant::now();
    let result = inputs.curate(&cfg, probe.as_ref().map(|p| p as &dyn PolicyProbe), &|p| {
        if let Some(b) = bars.get(p.candidate) {
            b.set_position(p.epoch as u64);
            b.set_message(format!("held-out BCE {:.4}", p.val_loss));
        }
    })?;
    for b in &bars {
        b.finish();
    }
    let elapsed = started.elapsed().as_secs_f64();
    if let Some(st) = result.stability.as_ref().filter(|s| !s.stable) {
        eprintln!("warning: {}", st.line());
    }
    let verdict = result.signal.verdict;
    let deciding_is_demo_score = result
        .scorers
        .as_ref()
        .is_none_or(|c| c.chosen == Scorer::DemoScore && cfg.scorer != Scorer::Auto);
    if deciding_is_demo_score && verdict != demo_score_curate::signal::Verdict::Informative {
        if result.kept_all_for_no_signal {
            eprintln!(
                "warning: the chosen classifier's signal is {}, so every demo and successful rollout is kept (--on-no-signal {}): on the recorded runs with such a verdict, its keep set landed anywhere from −96 to +31 points against base, a draw; every demo is base's own training set. {}",
                verdict.name(),
                cfg.on_no_signal.name(),
                result.signal.line()
            );
        } else {
            eprintln!(
                "warning: the chosen classifier's signal is {}: its keep set may be noise around γ: on the recorded runs with such a verdict it landed anywhere from −96 to +31 points against base (--on-no-signal keep-all-unless-informative keeps every demo instead). {}",
                verdict.name(),
                result.signal.line()
            );
        }
    }
    if verdict == demo_score_curate::signal::Verdict::NoSignal && a.require_signal {
        return Err(CliError::runtime(
            "--require-signal: the chosen classifier has no signal; nothing was written (more rollouts per checkpoint, or checkpoints with both outcomes, give it something to learn)",
        ));
    }
    let written = inputs.write(
        &out,
        &result,
        &cfg,
        &OutputOptions {
            dry_run: a.dry_run,
            report: a.report,
        },
    )?;
    let s = &written.summary;
    if let Some(w) = &s.warning {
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
            result.gamma, s.chosen.name, s.chosen.epoch, s.chosen.held_out_loss
        );
        for c in &s.candidates {
            let auc = c
                .best_held_out_auc
                .map(|a| format!(", AUROC {a:.3}"))
                .unwrap_or_default();
            let skill = c
                .best_held_out_skill
                .map(|k| format!(", skill {k:.3}"))
                .unwrap_or_default();
            println!(
                "  candidate {}: held-out BCE {:.4}{skill}{auc} at epoch {}",
                c.name, c.best_held_out_loss, c.best_epoch
            );
        }
        println!("{}", result.signal.line());
        if let Some(st) = &result.stability {
            println!("{}", st.line());
            for (name, rates) in &st.keep_rate_per_strategy {
                let (lo, hi) = rates
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &r| {
                        (l.min(r), h.max(r))
                    });
                println!(
                    "  {name}: kept {:.0}–{:.0}% across the subsamples",
                    100.0 * lo,
                    100.0 * hi
                );
            }
        }
        println!("demos kept {} / {}", s.demos_kept, s.demos_total);
        for (name, v) in &s.demos_per_strategy {
            let distance = s
                .coverage
                .rollout_distance_per_strategy
                .get(name)
                .map(|d| format!(", distance to rollouts {d:.2}"))
                .unwrap_or_default();
            println!(
                "  {name}: kept {} dropped {} ({:.0}%){distance}",
                v.kept,
                v.dropped,
                100.0 * v.keep_rate
            );
        }
        println!(
            "successful rollouts kept {} / {}{}",
            s.successful_rollouts_kept,
            s.successful_rollouts,
            s.kept_rollouts_distance_to_demos
                .map(|d| format!(" (median distance to the demos {d:.2}; 1 = as close as a demo is to the others)"))
                .unwrap_or_default()
        );
        if let Some(w) = s.extrapolation_warning() {
            eprintln!("{w}");
        }
        if result.windows_total > 0 {
            println!(
                "windows kept {} / {}",
                result.kept_windows.len(),
                result.windows_total
            );
        }
        if let Some(c) = &s.scorers {
            print_scorers(c);
        }
        println!("curated in {elapsed:.1} s; outputs in {}", out.display());
        if let Some(set) = s.train_on {
            let what = if s.kept_all_for_no_signal {
                "every demo: the deciding signal was not informative, so nothing is known to be worth dropping"
            } else {
                "the kept demos alone: recommended over the paper's kept demos + kept rollouts, which trained worse policies in docs/experiments.md"
            };
            println!("train on {} ({what})", out.join(set.dir_name()).display());
        }
        if a.report {
            println!("report: {}", out.join("report.html").display());
        }
    }
    Ok(())
}

/// The scorers side by side: keep counts, held-out check, ρ with length.
fn print_scorers(c: &demo_score_curate::summary::ScorersSummary) {
    println!("scorers (held-out check: AUROC of each scorer's ranking of the held-out rollouts, first frames only):");
    for s in &c.scorers {
        let held = s
            .held_out
            .as_ref()
            .map(|h| {
                format!(
                    "AUROC {:.3} [{:.3}, {:.3}] on {} rollouts",
                    h.auroc, h.auroc_ci90.0, h.auroc_ci90.1, h.rollouts
                )
            })
            .unwrap_or_else(|| "no held-out check".into());
        let rho = s
            .length_spearman
            .map(|r| format!("ρ with length {r:+.2}"))
            .unwrap_or_default();
        let per: Vec<String> = s
            .demos_per_strategy
            .iter()
            .map(|(k, v)| format!("{k} {:.0}%", 100.0 * v.keep_rate))
            .collect();
        let per = if per.is_empty() {
            String::new()
        } else {
            format!(" ({})", per.join(", "))
        };
        println!(
            "  {:<19} kept {:>4}{per}; {held}; {rho}{}",
            s.scorer.name(),
            s.demos_kept,
            if s.scorer == c.chosen && !c.kept_all {
                "  <- decides"
            } else {
                ""
            }
        );
    }
    for (scorer, why) in &c.skipped {
        println!("  {:<19} not run: {why}", scorer.name());
    }
    println!("choice: {}", c.reason);
}

/// `curate --check`: the rollouts' readiness and the features, before
/// anything trains.
fn check(paths: &InputPaths, cfg: &CurateConfig, json: bool) -> Result<(), CliError> {
    let inputs = paths.open(None)?;
    let (demo_keys, set_keys) = (
        cfg.demo_keys(&inputs.demos),
        cfg.rollout_keys(&inputs.demos),
    );
    let dims = inputs.demos.feature_dims(&demo_keys)?;
    for (name, set) in &inputs.sets {
        let d = set.feature_dims(&set_keys)?;
        if d != dims {
            return Err(CliError::bad_input(format!(
                "{name}: features {set_keys:?} have {d} dims here but {demo_keys:?} have {dims} in the demos"
            )));
        }
    }
    let readiness = inputs.readiness();
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&readiness)
                .map_err(|e| CliError::runtime(e.to_string()))?
        );
        return Ok(());
    }
    println!(
        "demos: {} episodes; classifier input {} ({dims} dims)",
        inputs.demos.episodes.len(),
        demo_keys.join(",")
    );
    println!("rollouts per set (held-out last):");
    for line in readiness.lines() {
        println!("{line}");
    }
    if readiness.advice.is_empty() {
        println!(
            "ready: every set has both outcomes, at least {} of each; nothing was trained",
            demo_score_curate::readiness::FEW_OUTCOMES
        );
    } else {
        println!("not ready yet: collect what the advice names (a candidate learns from its checkpoint's minority outcome); nothing was trained");
    }
    Ok(())
}
