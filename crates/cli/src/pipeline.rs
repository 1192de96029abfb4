//! `demo-score pipeline`: Algorithm 1 of the paper end to end, with the
//! baselines, on one base run and one set of rollouts.
//!
//! Stages, each writing into the run folder and skipped when its output
//! exists (outputs are atomic, so a killed run resumes where it stopped;
//! `--force STAGE` redoes one):
//!
//! 1. `demos/` — scripted demos of the configured mixture (or `--demos PATH`);
//! 2. `base/` — the base policy on all demos, C evenly spaced checkpoints;
//! 3. `rollouts/step_XXXXXXX/` — M labelled rollouts per checkpoint;
//! 4. `curate/<variant>/` — Demo-SCORE (and its chunk, trajectory, no-CV variants);
//! 5. `train/<method>/` — each method's policy (`base` reuses the base run);
//! 6. `eval/<method>.json` — N evaluation episodes per method, the same seeds for all;
//! 7. `results.{json,csv,md}`, `run.json`, `report.html`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, Parser};
use demo_score_bench::rollouts::{rollouts, wilson90, SuccessRate};
use demo_score_data::{self as data, atomic, DataError, Dataset, Format, ReadOptions};
use demo_score_policy::train::{
    checkpoint_path, episode_losses, even_checkpoints, saved_checkpoints, train, TrainRequest,
};
use demo_score_policy::PolicyConfig;
use demo_score_sim::collect;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

use crate::curate::CurateArgs;
use crate::exit::CliError;

/// Every method the pipeline knows, in report order.
pub const METHODS: [&str; 9] = [
    "base",
    "auto-il",
    "rcp",
    "loss-weight",
    "demo-score",
    "demo-score-demos",
    "demo-score-chunk",
    "demo-score-traj",
    "demo-score-no-cv",
];

const STAGES: [&str; 7] = [
    "demos", "base", "rollouts", "curate", "train", "eval", "report",
];

/// A run's configuration (`--config RUN.toml`; every field is also a flag).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineConfig {
    pub task: String,
    /// Existing demos (any format); when absent, `mixture` is collected.
    pub demos: Option<PathBuf>,
    /// Scripted demos to collect: `NAME=COUNT,...`.
    pub mixture: String,
    pub policy: String,
    pub preset: String,
    /// A whole policy config, replacing `policy`/`preset` (`--policy-config
    /// FILE.json`: the `config` object of a checkpoint's config.json);
    /// recorded in run.json, so a changed config is a changed run.
    pub policy_config: Option<PolicyConfig>,
    /// Training steps of the base policy and of every retrained policy.
    pub steps: usize,
    pub checkpoints: usize,
    /// Rollouts per checkpoint.
    pub rollouts: usize,
    pub eval_episodes: usize,
    pub seed: u64,
    pub methods: Vec<String>,
    /// `scratch` (the paper) or `finetune` (continue from the base policy).
    pub retrain: String,
    /// Extra `demo-score curate` flags for every Demo-SCORE variant.
    pub curate: Vec<String>,
    /// LibTorch threads for training (rollouts use one per worker).
    pub threads: usize,
    /// Policy input features (default: the task's; ALOHA adds the peg and
    /// socket poses, `observation.environment_state`, to the joint state).
    pub obs: Vec<String>,
    /// Override the preset's batch size, learning rate, warm-up steps.
    pub batch: Option<usize>,
    pub lr: Option<f64>,
    pub warmup_steps: Option<usize>,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            task: "gap-reach".into(),
            demos: None,
            mixture: "wide=40,wide-loop=30,narrow=30".into(),
            policy: "diffusion".into(),
            preset: "cpu".into(),
            policy_config: None,
            steps: 3000,
            checkpoints: 4,
            rollouts: 60,
            eval_episodes: 200,
            seed: 0,
            methods: METHODS.iter().map(|m| m.to_string()).collect(),
            retrain: "scratch".into(),
            curate: Vec::new(),
            threads: 2,
            obs: Vec::new(),
            batch: None,
            lr: None,
            warmup_steps: None,
        }
    }
}

#[derive(Args, Debug, Default)]
#[command(allow_negative_numbers = true)]
pub struct PipelineArgs {
    /// TOML file with any of the fields below (flags override it).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The run folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Redo these stages (demos, base, rollouts, curate, train, eval, report) and what follows from them.
    #[arg(long, value_delimiter = ',')]
    pub force: Vec<String>,
    #[arg(long)]
    pub task: Option<String>,
    #[arg(long)]
    pub demos: Option<PathBuf>,
    #[arg(long)]
    pub mixture: Option<String>,
    #[arg(long)]
    pub policy: Option<String>,
    #[arg(long)]
    pub preset: Option<String>,
    /// A policy config as JSON, replacing --policy/--preset.
    #[arg(long)]
    pub policy_config: Option<PathBuf>,
    #[arg(long)]
    pub steps: Option<usize>,
    #[arg(long)]
    pub checkpoints: Option<usize>,
    #[arg(long)]
    pub rollouts: Option<usize>,
    #[arg(long)]
    pub eval_episodes: Option<usize>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Comma-separated subset of: base, auto-il, rcp, loss-weight, demo-score, demo-score-demos, demo-score-chunk, demo-score-traj, demo-score-no-cv.
    #[arg(long, value_delimiter = ',')]
    pub methods: Option<Vec<String>>,
    #[arg(long)]
    pub retrain: Option<String>,
    /// One extra `curate` flag (repeat), e.g. --curate-arg=--normalize.
    #[arg(long = "curate-arg", allow_hyphen_values = true)]
    pub curate: Option<Vec<String>>,
    /// LibTorch threads for training (capped at the core count).
    #[arg(long, value_parser = crate::args::threads)]
    pub threads: Option<usize>,
    /// Policy input feature keys, comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub obs: Option<Vec<String>>,
    #[arg(long)]
    pub batch: Option<usize>,
    #[arg(long)]
    pub lr: Option<f64>,
    #[arg(long)]
    pub warmup_steps: Option<usize>,
}

impl PipelineArgs {
    pub fn resolve(&self) -> Result<PipelineConfig, CliError> {
        let mut c = match &self.config {
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .map_err(|e| CliError::bad_input(format!("{}: {e}", p.display())))?;
                toml::from_str::<PipelineConfig>(&text)
                    .map_err(|e| CliError::bad_input(format!("{}: {e}", p.display())))?
            }
            None => PipelineConfig::default(),
        };
        macro_rules! over {
            ($($f:ident),*) => { $( if let Some(v) = &self.$f { c.$f = v.clone(); } )* };
        }
        over!(
            obs,
            task,
            mixture,
            policy,
            preset,
            steps,
            checkpoints,
            rollouts,
            eval_episodes,
            seed,
            methods,
            retrain,
            curate,
            threads
        );
        if self.demos.is_some() {
            c.demos = self.demos.clone();
        }
        if let Some(p) = &self.policy_config {
            c.policy_config = Some(read_policy_config(p)?);
        }
        if let Some(pc) = &c.policy_config {
            c.policy = pc.name().into();
            c.preset = "custom".into();
        }
        for (dst, src) in [
            (&mut c.batch, self.batch),
            (&mut c.warmup_steps, self.warmup_steps),
        ] {
            if src.is_some() {
                *dst = src;
            }
        }
        if self.lr.is_some() {
            c.lr = self.lr;
        }
        for m in &c.methods {
            if !METHODS.contains(&m.as_str()) {
                return Err(CliError::bad_input(format!(
                    "unknown method {m:?}; one of {}",
                    METHODS.join(", ")
                )));
            }
        }
        if c.retrain != "scratch" && c.retrain != "finetune" {
            return Err(CliError::bad_input(format!(
                "retrain = {:?}: scratch or finetune",
                c.retrain
            )));
        }
        if c.checkpoints < 2 {
            return Err(CliError::bad_input(
                "checkpoints: Demo-SCORE needs at least 2 (one to train on, the last to cross-validate)",
            ));
        }
        if c.policy_config.is_none() {
            PolicyConfig::preset(&c.policy, &c.preset).map_err(CliError::bad_input)?;
        }
        Ok(c)
    }
}

/// A policy config from a JSON file (bad input names the file).
pub fn read_policy_config(path: &Path) -> Result<PolicyConfig, CliError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::bad_input(format!("{}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| CliError::bad_input(format!("{}: {e}", path.display())))
}

/// One method's evaluation.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MethodResult {
    pub method: String,
    pub success: SuccessRateJson,
    /// Training episodes and frames the method's policy saw.
    pub train_episodes: usize,
    /// Kept demos per strategy (Demo-SCORE variants) or demos with non-zero weight.
    pub demos_kept_per_strategy: BTreeMap<String, (usize, usize)>,
    pub rollouts_used: usize,
    pub train_seconds: f64,
    pub eval_seconds: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SuccessRateJson {
    pub successes: usize,
    pub episodes: usize,
    pub rate: f64,
    pub ci90_low: f64,
    pub ci90_high: f64,
}

impl From<SuccessRate> for SuccessRateJson {
    fn from(r: SuccessRate) -> Self {
        SuccessRateJson {
            successes: r.successes,
            episodes: r.episodes,
            rate: r.rate,
            ci90_low: r.ci90_low,
            ci90_high: r.ci90_high,
        }
    }
}

fn log(msg: &str) {
    eprintln!("[pipeline] {msg}");
}

fn rt<E: std::fmt::Display>(e: E) -> CliError {
    CliError::runtime(e.to_string())
}

fn write_json(path: &Path, v: &impl Serialize) -> Result<(), CliError> {
    let text = serde_json::to_string_pretty(v).map_err(rt)?;
    atomic::write_file(path, |tmp| {
        std::fs::write(tmp, &text)
            .map_err(|e| DataError::io(format!("writing {}", path.display()), e))
    })?;
    Ok(())
}

/// `parts` combined into one dataset of their shared numeric features.
fn combine(parts: &[&Dataset]) -> Result<Dataset, CliError> {
    let first = parts
        .first()
        .ok_or_else(|| CliError::runtime("nothing to combine"))?;
    let features: Vec<_> = first
        .features
        .iter()
        .filter(|f| {
            parts
                .iter()
                .all(|p| p.feature_spec(&f.key).map(|g| g.dims) == Some(f.dims))
        })
        .cloned()
        .collect();
    let mut out = Dataset::new(first.format, features.clone());
    out.fps = first.fps;
    let mut index = 0;
    for p in parts {
        for ep in &p.episodes {
            let mut e = ep.clone();
            e.features
                .retain(|k, _| features.iter().any(|f| &f.key == k));
            e.source_index = index;
            index += 1;
            out.episodes.push(e);
        }
    }
    Ok(out)
}

struct Ctx<'a> {
    cfg: &'a PipelineConfig,
    force: &'a [String],
    timings: BTreeMap<String, f64>,
}

impl Ctx<'_> {
    fn forced(&self, stage: &str) -> bool {
        // Redoing a stage redoes everything downstream of it.
        let pos = |s: &str| STAGES.iter().position(|x| *x == s).unwrap_or(usize::MAX);
        self.force.iter().any(|f| pos(f) <= pos(stage))
    }

    fn clear(&self, path: &Path, stage: &str) -> Result<(), CliError> {
        if self.forced(stage) && path.exists() {
            if path.is_dir() {
                std::fs::remove_dir_all(path).map_err(rt)?;
            } else {
                std::fs::remove_file(path).map_err(rt)?;
            }
        }
        Ok(())
    }

    fn obs_keys(&self) -> Vec<String> {
        if !self.cfg.obs.is_empty() {
            return self.cfg.obs.clone();
        }
        let mut keys = vec!["observation.state".to_string()];
        if self.cfg.task == demo_score_sim::aloha::NAME {
            keys.push("observation.environment_state".into());
        }
        keys
    }

    fn policy_config(&self) -> PolicyConfig {
        let mut c = match &self.cfg.policy_config {
            Some(c) => c.clone(),
            None => PolicyConfig::preset(&self.cfg.policy, &self.cfg.preset).unwrap_or_else(|_| {
                PolicyConfig::Diffusion(demo_score_policy::DiffusionConfig::cpu())
            }),
        };
        let o = c.optim_mut();
        if let Some(b) = self.cfg.batch {
            o.batch = b.max(1);
        }
        if let Some(lr) = self.cfg.lr {
            o.lr = lr;
        }
        if let Some(w) = self.cfg.warmup_steps {
            o.warmup_steps = w;
        }
        c
    }

    fn request(
        &self,
        checkpoints: Vec<usize>,
        success_flag: bool,
        init_from: Option<PathBuf>,
    ) -> TrainRequest {
        TrainRequest {
            config: self.policy_config(),
            steps: self.cfg.steps,
            checkpoints,
            obs_keys: self.obs_keys(),
            action_key: "action".into(),
            seed: self.cfg.seed,
            success_flag,
            init_from,
        }
    }

    fn train_run(
        &mut self,
        ds: &Dataset,
        req: &TrainRequest,
        run: &Path,
        weights: Option<&[Vec<f32>]>,
        what: &str,
    ) -> Result<f64, CliError> {
        let seconds_file = run.join("pipeline_train_seconds.json");
        if saved_checkpoints(run).last() == Some(&req.steps) {
            log(&format!("{what}: trained already, skipped"));
            // The time the earlier invocation took, so results rebuilt from a
            // cached run do not report 0 (absent for runs trained before this).
            let earlier = read_json(&seconds_file)
                .ok()
                .and_then(|v| v["seconds"].as_f64());
            return Ok(earlier.unwrap_or(0.0));
        }
        tch::set_num_threads(self.cfg.threads.max(1) as i32);
        log(&format!(
            "{what}: training {} ({}) on {} episodes for {} steps",
            self.cfg.policy,
            self.cfg.preset,
            ds.episodes.len(),
            req.steps
        ));
        let t = Instant::now();
        train(
            ds,
            req,
            run,
            weights,
            tch::Device::cuda_if_available(),
            &mut |p| {
                if p.step % 1000 == 0 || p.step == p.steps {
                    log(&format!(
                        "  {what} step {}/{}  loss {:.4}  {:.0} steps/s  ETA {:.0} s",
                        p.step,
                        p.steps,
                        p.loss,
                        p.steps_per_s,
                        (p.steps - p.step) as f64 / p.steps_per_s.max(1e-9)
                    ));
                }
            },
        )?;
        let secs = t.elapsed().as_secs_f64();
        self.timings.insert(format!("train {what}"), secs);
        write_json(&seconds_file, &json!({ "seconds": secs }))?;
        Ok(secs)
    }
}

fn curate_variant_flags(method: &str) -> Option<Vec<&'static str>> {
    match method {
        "demo-score" | "demo-score-demos" => Some(vec![]),
        "demo-score-chunk" => Some(vec!["--level", "chunk"]),
        "demo-score-traj" => Some(vec!["--classifier", "trajectory"]),
        "demo-score-no-cv" => Some(vec!["--no-cross-val"]),
        _ => None,
    }
}

#[derive(Parser)]
struct CurateOnly {
    #[command(flatten)]
    args: CurateArgs,
}

/// Per-strategy (kept, total) counts from a curate `scores.json`.
fn kept_per_strategy(scores: &Value) -> BTreeMap<String, (usize, usize)> {
    let mut out = BTreeMap::new();
    if let Some(per) = scores["summary"]["demos_per_strategy"].as_object() {
        for (name, v) in per {
            let k = v["kept"].as_u64().unwrap_or(0) as usize;
            let d = v["dropped"].as_u64().unwrap_or(0) as usize;
            out.insert(name.clone(), (k, k + d));
        }
    }
    out
}

/// The `results` of a run folder's `results.json`.
pub fn read_results(path: &Path) -> Result<Vec<MethodResult>, CliError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::runtime(format!("{}: {e}", path.display())))?;
    let v: Value = serde_json::from_str(&text)
        .map_err(|e| CliError::bad_input(format!("{}: {e}", path.display())))?;
    serde_json::from_value(v["results"].clone())
        .map_err(|e| CliError::bad_input(format!("{}: results: {e}", path.display())))
}

fn read_json(path: &Path) -> Result<Value, CliError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::runtime(format!("{}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| CliError::runtime(format!("{}: {e}", path.display())))
}

/// Loss weighting (DESIGN §5): w = 1 / mean loss per demo, normalised (w − min) / std.
pub fn loss_weights(losses: &[f64]) -> Vec<f32> {
    let w: Vec<f64> = losses.iter().map(|l| 1.0 / l.max(1e-12)).collect();
    let n = w.len().max(1) as f64;
    let mean = w.iter().sum::<f64>() / n;
    let std = (w.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
    let min = w.iter().cloned().fold(f64::INFINITY, f64::min);
    w.iter()
        .map(|x| {
            if std > 0.0 {
                ((x - min) / std) as f32
            } else {
                1.0
            }
        })
        .collect()
}

pub fn run(a: &PipelineArgs) -> Result<Vec<MethodResult>, CliError> {
    let cfg = a.resolve()?;
    for f in &a.force {
        if !STAGES.contains(&f.as_str()) {
            return Err(CliError::bad_input(format!(
                "--force {f}: one of {}",
                STAGES.join(", ")
            )));
        }
    }
    let out = a.out.as_path();
    let mut inputs: Vec<(&str, &Path)> = Vec::new();
    inputs.extend(a.config.iter().map(|p| ("--config", p.as_path())));
    inputs.extend(cfg.demos.iter().map(|p| ("--demos", p.as_path())));
    inputs.extend(
        a.policy_config
            .iter()
            .map(|p| ("--policy-config", p.as_path())),
    );
    atomic::refuse_overlap("--out", out, &inputs)?;
    let _lock = atomic::OutputLock::acquire(out)?;
    std::fs::create_dir_all(out).map_err(rt)?;
    for stale in atomic::clean_stale(out) {
        log(&format!(
            "removed {}, left by a killed run",
            stale.display()
        ));
    }
    let mut ctx = Ctx {
        cfg: &cfg,
        force: &a.force,
        timings: BTreeMap::new(),
    };
    let started = Instant::now();

    // 1. Demos.
    let demos_path = match &cfg.demos {
        Some(p) => p.clone(),
        None => {
            let p = out.join("demos");
            ctx.clear(&p, "demos")?;
            if p.exists() {
                log("demos: exist, skipped");
            } else {
                let items = collect::parse_strategies(&cfg.mixture).map_err(CliError::bad_input)?;
                let counts = collect::resolve_counts(&items, None).map_err(CliError::bad_input)?;
                log(&format!(
                    "demos: collecting {} on {}",
                    cfg.mixture, cfg.task
                ));
                let t = Instant::now();
                let ds = collect::collect(&cfg.task, &counts, cfg.seed, &|_, _| {})
                    .map_err(CliError::bad_input)?;
                data::write_new(&ds, Format::LeRobot, &p)?;
                ctx.timings
                    .insert("demos".into(), t.elapsed().as_secs_f64());
            }
            p
        }
    };
    let demos = data::open(&demos_path, &ReadOptions::default())?;

    // 2. Base policy.
    let base = out.join("base");
    ctx.clear(&base, "base")?;
    let base_req = ctx.request(even_checkpoints(cfg.steps, cfg.checkpoints), false, None);
    let base_train_secs = ctx.train_run(&demos, &base_req, &base, None, "base")?;
    let steps = saved_checkpoints(&base);

    // 3. Rollouts per checkpoint.
    let mut sets = Vec::new();
    let mut rollout_rates = Vec::new();
    let t = Instant::now();
    for &step in &steps {
        let p = out.join("rollouts").join(format!("step_{step:07}"));
        ctx.clear(&p, "rollouts")?;
        if !p.exists() {
            let dir = checkpoint_path(&base, Some(step)).map_err(CliError::runtime)?;
            // Seeds distinct from the demos' (0..) and evaluation's (9e6..).
            let ds = rollouts(
                &dir,
                &cfg.task,
                cfg.rollouts,
                1_000_000 * (step as u64 + 1) + cfg.seed,
                &format!("step_{step}"),
                &|_, _| {},
            )
            .map_err(CliError::runtime)?;
            data::write_new(&ds, Format::LeRobot, &p)?;
        }
        let ds = data::open(&p, &ReadOptions::default())?;
        let ok = ds
            .episodes
            .iter()
            .filter(|e| e.success == Some(1.0))
            .count();
        log(&format!(
            "rollouts of step {step}: {ok}/{} succeeded",
            ds.episodes.len()
        ));
        rollout_rates.push((step, ok, ds.episodes.len()));
        sets.push((p, ds));
    }
    ctx.timings
        .insert("rollouts".into(), t.elapsed().as_secs_f64());
    let total_ok: usize = rollout_rates.iter().map(|r| r.1).sum();
    let total: usize = rollout_rates.iter().map(|r| r.2).sum();
    let mut warnings = Vec::new();
    if total > 0 && (total_ok as f64) < 0.05 * total as f64 {
        warnings.push(format!("only {total_ok}/{total} rollouts succeeded: the base policy is undertrained, and a classifier of success learned from so few successes can invert (keep the unreliable demos); train longer before trusting the scores"));
    }
    if total > 0 && (total_ok as f64) > 0.95 * total as f64 {
        warnings.push(format!("{total_ok}/{total} rollouts succeeded: with almost no failures there is little for Demo-SCORE to learn from"));
    }
    for w in &warnings {
        log(&format!("warning: {w}"));
    }

    // 4. Curation variants. A checkpoint whose rollouts all failed (or all
    // succeeded) cannot train or validate a success classifier: leave it out.
    let usable: Vec<(PathBuf, Dataset)> = sets
        .iter()
        .filter(|(p, d)| {
            let ok = d.episodes.iter().filter(|e| e.success == Some(1.0)).count();
            let both = ok > 0 && ok < d.episodes.len();
            if !both {
                let w = format!(
                    "{}: {ok}/{} successes, left out of curation (a classifier needs both outcomes)",
                    p.display(),
                    d.episodes.len()
                );
                log(&format!("warning: {w}"));
                warnings.push(w);
            }
            both
        })
        .cloned()
        .collect();
    let needs_curation = cfg
        .methods
        .iter()
        .any(|m| curate_variant_flags(m).is_some());
    if needs_curation && usable.len() < 2 {
        return Err(CliError::runtime(format!(
            "only {} checkpoint(s) have both successful and failed rollouts; Demo-SCORE needs 2 \
             (train longer, or roll out more episodes per checkpoint)",
            usable.len()
        )));
    }
    let mut curated: BTreeMap<String, PathBuf> = BTreeMap::new();
    for m in &cfg.methods {
        let Some(flags) = curate_variant_flags(m) else {
            continue;
        };
        // The demos-only ablation trains on the same curation as Demo-SCORE.
        let name = if m == "demo-score-demos" {
            "demo-score"
        } else {
            m.as_str()
        };
        let dir = out.join("curate").join(name);
        if curated.values().any(|d| d == &dir) {
            curated.insert(m.clone(), dir);
            continue;
        }
        ctx.clear(&dir, "curate")?;
        if !dir.join("scores.json").exists() {
            log(&format!("{m}: curating"));
            let t = Instant::now();
            let mut argv: Vec<String> = vec![
                "curate".into(),
                "--demos".into(),
                demos_path.display().to_string(),
            ];
            // The no-cross-validation ablation trains on one checkpoint (the
            // last) with a random split instead of choosing among checkpoints.
            let used: &[(PathBuf, Dataset)] = if m == "demo-score-no-cv" {
                &usable[usable.len() - 1..]
            } else {
                &usable
            };
            for (p, _) in used {
                argv.push("--rollouts".into());
                argv.push(p.display().to_string());
            }
            argv.extend([
                "--out".into(),
                dir.display().to_string(),
                "--seed".into(),
                cfg.seed.to_string(),
            ]);
            argv.extend(flags.iter().map(|s| s.to_string()));
            argv.extend(cfg.curate.iter().cloned());
            let parsed = CurateOnly::try_parse_from(&argv)
                .map_err(|e| CliError::bad_input(format!("curate flags {:?}: {e}", cfg.curate)))?;
            crate::curate::run(parsed.args)?;
            ctx.timings
                .insert(format!("curate {m}"), t.elapsed().as_secs_f64());
        } else {
            log(&format!("{m}: curation exists, skipped"));
        }
        curated.insert(m.clone(), dir);
    }

    // 5–6. Train and evaluate each method.
    let strategies_all = |ds: &Dataset, weights: Option<&[f32]>| {
        let mut m: BTreeMap<String, (usize, usize)> = BTreeMap::new();
        for (i, e) in ds.episodes.iter().enumerate() {
            let s = m
                .entry(e.strategy.clone().unwrap_or_else(|| "demos".into()))
                .or_default();
            s.1 += 1;
            if weights.map(|w| w[i] > 0.0).unwrap_or(true) {
                s.0 += 1;
            }
        }
        m
    };
    let all_rollouts: Vec<&Dataset> = sets.iter().map(|(_, d)| d).collect();
    let successes = |d: &Dataset| {
        let mut s = d.clone();
        s.episodes.retain(|e| e.success == Some(1.0));
        s
    };
    let mut results = Vec::new();
    let finetune = cfg.retrain == "finetune";
    let base_last = checkpoint_path(&base, None).map_err(CliError::runtime)?;
    for m in &cfg.methods {
        let run = if m == "base" {
            base.clone()
        } else {
            out.join("train").join(m)
        };
        if m != "base" {
            ctx.clear(&run, "train")?;
        }
        let init = finetune.then(|| base_last.clone());
        let ckpts = vec![cfg.steps];
        let (train_eps, kept, used_rollouts, secs) = match m.as_str() {
            "base" => (
                demos.episodes.len(),
                strategies_all(&demos, None),
                0,
                base_train_secs,
            ),
            "auto-il" => {
                let succ: Vec<Dataset> = all_rollouts.iter().map(|d| successes(d)).collect();
                let mut parts = vec![&demos];
                parts.extend(succ.iter());
                let ds = combine(&parts)?;
                let n = ds.episodes.len() - demos.episodes.len();
                let req = ctx.request(ckpts, false, init);
                let s = ctx.train_run(&ds, &req, &run, None, m)?;
                (ds.episodes.len(), strategies_all(&demos, None), n, s)
            }
            "rcp" => {
                let mut d = demos.clone();
                for e in &mut d.episodes {
                    e.success = Some(1.0);
                }
                let mut parts = vec![&d];
                parts.extend(all_rollouts.iter().copied());
                let ds = combine(&parts)?;
                let n = ds.episodes.len() - demos.episodes.len();
                // Fine-tuning cannot add the flag input to the base network.
                let req = ctx.request(ckpts, true, None);
                let s = ctx.train_run(&ds, &req, &run, None, m)?;
                (ds.episodes.len(), strategies_all(&demos, None), n, s)
            }
            "loss-weight" => {
                let losses_path = out.join("train").join("loss-weight.losses.json");
                ctx.clear(&losses_path, "train")?;
                let losses: Vec<f64> = if losses_path.exists() {
                    serde_json::from_value(read_json(&losses_path)?).map_err(rt)?
                } else {
                    let l = episode_losses(
                        &demos,
                        &base_last,
                        8,
                        cfg.seed,
                        tch::Device::cuda_if_available(),
                    )?;
                    write_json(&losses_path, &l)?;
                    l
                };
                let w = loss_weights(&losses);
                let frames: Vec<Vec<f32>> = demos
                    .episodes
                    .iter()
                    .zip(&w)
                    .map(|(e, &w)| vec![w; e.len])
                    .collect();
                let req = ctx.request(ckpts, false, init);
                let s = ctx.train_run(&demos, &req, &run, Some(&frames), m)?;
                (demos.episodes.len(), strategies_all(&demos, Some(&w)), 0, s)
            }
            "demo-score-chunk" => {
                let dir = &curated[m];
                let scores = read_json(&dir.join("scores.json"))?;
                let mut frames: Vec<Vec<f32>> =
                    demos.episodes.iter().map(|e| vec![0.0; e.len]).collect();
                let by_index: BTreeMap<i64, usize> = demos
                    .episodes
                    .iter()
                    .enumerate()
                    .map(|(i, e)| (e.source_index, i))
                    .collect();
                for w in scores["kept_windows"].as_array().into_iter().flatten() {
                    let (ep, start) = (
                        w[0].as_i64().unwrap_or(-1),
                        w[1].as_u64().unwrap_or(0) as usize,
                    );
                    if let Some(&i) = by_index.get(&ep) {
                        if let Some(f) = frames[i].get_mut(start) {
                            *f = 1.0;
                        }
                    }
                }
                // Chunk level keeps windows, not demos: count kept windows per strategy.
                let mut per: BTreeMap<String, (usize, usize)> = BTreeMap::new();
                for (e, f) in demos.episodes.iter().zip(&frames) {
                    let s = per
                        .entry(format!(
                            "{} (windows)",
                            e.strategy.as_deref().unwrap_or("demos")
                        ))
                        .or_default();
                    s.0 += f.iter().filter(|&&w| w > 0.0).count();
                    s.1 += f.len();
                }
                let req = ctx.request(ckpts, false, init);
                let s = ctx.train_run(&demos, &req, &run, Some(&frames), m)?;
                (demos.episodes.len(), per, 0, s)
            }
            _ => {
                // Episode-level Demo-SCORE variants: kept demos + kept successful rollouts.
                let dir = &curated[m];
                let scores = read_json(&dir.join("scores.json"))?;
                // Algorithm 1 retrains on kept demos + kept successful rollouts;
                // `demo-score-demos` is the ablation without the rollouts.
                let train_path = if m == "demo-score-demos" {
                    dir.join("demos")
                } else {
                    dir.join("demos_plus_rollouts")
                };
                if !train_path.exists() {
                    return Err(CliError::runtime(format!(
                        "{m}: Demo-SCORE kept no demos; see {}",
                        dir.join("scores.json").display()
                    )));
                }
                let ds = data::open(&train_path, &ReadOptions::default())?;
                let kept = kept_per_strategy(&scores);
                let kept_demos: usize = kept.values().map(|v| v.0).sum();
                let req = ctx.request(ckpts, false, init);
                let s = ctx.train_run(&ds, &req, &run, None, m)?;
                (
                    ds.episodes.len(),
                    kept,
                    ds.episodes.len().saturating_sub(kept_demos),
                    s,
                )
            }
        };
        let eval_path = out.join("eval").join(format!("{m}.json"));
        ctx.clear(&eval_path, "eval")?;
        ctx.clear(&out.join("eval").join(m), "eval")?;
        let (rate, eval_secs) = if eval_path.exists() {
            let v = read_json(&eval_path)?;
            (
                serde_json::from_value::<SuccessRateJson>(v["success"].clone()).map_err(rt)?,
                v["seconds"].as_f64().unwrap_or(0.0),
            )
        } else {
            let t = Instant::now();
            let dir = checkpoint_path(&run, None).map_err(CliError::runtime)?;
            let ds = rollouts(
                &dir,
                &cfg.task,
                cfg.eval_episodes,
                9_000_000 + cfg.seed,
                "eval",
                &|_, _| {},
            )
            .map_err(CliError::runtime)?;
            let ok = ds
                .episodes
                .iter()
                .filter(|e| e.success == Some(1.0))
                .count();
            let r: SuccessRateJson = wilson90(ok, ds.episodes.len()).into();
            // Kept for the report's view of the final policy's states.
            data::write_new(&ds, Format::LeRobot, &out.join("eval").join(m))?;
            let secs = t.elapsed().as_secs_f64();
            write_json(
                &eval_path,
                &json!({"method": m, "success": r, "seconds": secs, "interval": "90% Wilson score"}),
            )?;
            ctx.timings.insert(format!("eval {m}"), secs);
            (r, secs)
        };
        log(&format!(
            "{m}: success {:.1}% [{:.1}, {:.1}]",
            100.0 * rate.rate,
            100.0 * rate.ci90_low,
            100.0 * rate.ci90_high
        ));
        results.push(MethodResult {
            method: m.clone(),
            success: rate,
            train_episodes: train_eps,
            demos_kept_per_strategy: kept,
            rollouts_used: used_rollouts,
            train_seconds: secs,
            eval_seconds: eval_secs,
        });
    }

    // 7. Results, run.json, report.
    let results = with_earlier_results(out, results, a.force.is_empty())?;
    write_results(out, &cfg, &results, &rollout_rates, &warnings)?;
    let run_json = json!({
        "config": cfg,
        "versions": {"demo-score": env!("CARGO_PKG_VERSION"), "libtorch": "2.13.0 (PyPI torch wheel)"},
        "seeds": {"demos": cfg.seed, "training": cfg.seed, "rollouts": "1e6·(step+1) + seed", "evaluation": 9_000_000 + cfg.seed},
        "rollouts_per_checkpoint": rollout_rates.iter().map(|(s, ok, n)| json!({"step": s, "successes": ok, "episodes": n})).collect::<Vec<_>>(),
        "timings_seconds_this_invocation": ctx.timings,
        "wall_seconds_this_invocation": started.elapsed().as_secs_f64(),
        "warnings": warnings,
        "results": results,
    });
    write_json(&out.join("run.json"), &run_json)?;
    let report = out.join("report.html");
    ctx.clear(&report, "report")?;
    crate::report::write(out, &demos, &sets, &curated, &results, &cfg)?;
    Ok(results)
}

/// This invocation's results plus those of methods an earlier invocation
/// evaluated in the same run folder (so `--methods rcp` after a full run adds
/// a row instead of replacing the table), in `METHODS` order. Earlier results
/// are kept only when nothing was forced (a forced stage may have made them
/// stale) and their evaluation is still on disk.
fn with_earlier_results(
    out: &Path,
    mut results: Vec<MethodResult>,
    keep_earlier: bool,
) -> Result<Vec<MethodResult>, CliError> {
    let path = out.join("results.json");
    if keep_earlier && path.is_file() {
        for r in read_results(&path)? {
            let evaluated = out
                .join("eval")
                .join(format!("{}.json", r.method))
                .is_file();
            if evaluated && !results.iter().any(|x| x.method == r.method) {
                results.push(r);
            }
        }
    }
    let rank = |m: &str| METHODS.iter().position(|x| *x == m).unwrap_or(usize::MAX);
    results.sort_by_key(|r| rank(&r.method));
    Ok(results)
}

fn write_results(
    out: &Path,
    cfg: &PipelineConfig,
    results: &[MethodResult],
    rollout_rates: &[(usize, usize, usize)],
    warnings: &[String],
) -> Result<(), CliError> {
    write_json(
        &out.join("results.json"),
        &json!({"task": cfg.task, "mixture": cfg.mixture, "interval": "90% Wilson score", "results": results}),
    )?;
    let mut csv = String::from("method,successes,episodes,rate,ci90_low,ci90_high,train_episodes,rollouts_used,train_seconds,eval_seconds\n");
    let mut md = format!(
        "# {} — {}\n\n{} policy ({}), {} steps, {} checkpoints × {} rollouts (successes: {}), {} evaluation episodes, seed {}.\n\n| method | success | 90% CI | demos kept per strategy | rollouts used | train s |\n|---|---|---|---|---|---|\n",
        cfg.task,
        cfg.mixture,
        cfg.policy,
        cfg.preset,
        cfg.steps,
        cfg.checkpoints,
        cfg.rollouts,
        rollout_rates.iter().map(|r| r.1.to_string()).collect::<Vec<_>>().join(", "),
        cfg.eval_episodes,
        cfg.seed
    );
    for r in results {
        let s = &r.success;
        csv.push_str(&format!(
            "{},{},{},{:.4},{:.4},{:.4},{},{},{:.1},{:.1}\n",
            r.method,
            s.successes,
            s.episodes,
            s.rate,
            s.ci90_low,
            s.ci90_high,
            r.train_episodes,
            r.rollouts_used,
            r.train_seconds,
            r.eval_seconds
        ));
        let kept = r
            .demos_kept_per_strategy
            .iter()
            .map(|(k, (a, b))| format!("{k} {a}/{b}"))
            .collect::<Vec<_>>()
            .join(", ");
        md.push_str(&format!(
            "| {} | {:.1}% | [{:.1}, {:.1}] | {kept} | {} | {:.0} |\n",
            r.method,
            100.0 * s.rate,
            100.0 * s.ci90_low,
            100.0 * s.ci90_high,
            r.rollouts_used,
            r.train_seconds
        ));
    }
    for w in warnings {
        md.push_str(&format!("\n**Warning:** {w}\n"));
    }
    for (name, text) in [("results.csv", csv), ("results.md", md)] {
        let p = out.join(name);
        atomic::write_file(&p, |tmp| {
            std::fs::write(tmp, &text)
                .map_err(|e| DataError::io(format!("writing {}", p.display()), e))
        })?;
    }
    Ok(())
}

/// The closing lines of `pipeline` and `demo`: success per method, keep rates, where things are.
pub fn print_summary(out: &Path, results: &[MethodResult]) {
    let Some(first) = results.first() else {
        return;
    };
    println!();
    println!(
        "success (90% Wilson score intervals, {} evaluation episodes each):",
        first.success.episodes
    );
    for r in results {
        println!(
            "  {:<18} {:5.1}%  [{:.1}%, {:.1}%]",
            r.method,
            100.0 * r.success.rate,
            100.0 * r.success.ci90_low,
            100.0 * r.success.ci90_high
        );
    }
    for r in results
        .iter()
        .filter(|r| r.method.starts_with("demo-score"))
    {
        println!("keep rate per strategy ({}):", r.method);
        for (s, (k, n)) in &r.demos_kept_per_strategy {
            println!(
                "  {s:<10} {:3.0}%  ({k} of {n})",
                100.0 * *k as f64 / (*n).max(1) as f64
            );
        }
    }
    println!(
        "report: {}; results: {}",
        out.join("report.html").display(),
        out.join("results.md").display()
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_policy_config_table_replaces_policy_and_preset() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.toml");
        std::fs::write(
            &path,
            r#"
task = "gap-reach"
policy = "act"

[policy_config]
policy = "diffusion"
obs_horizon = 2
pred_horizon = 8
action_horizon = 4
train_timesteps = 50
inference_steps = 5
prediction = "sample"
ema_power = 0.75
ema_max = 0.9999

[policy_config.denoiser]
kind = "res_mlp"
width = 32
blocks = 1
expansion = 2
timestep_embedding = 16

[policy_config.optim]
lr = 1e-3
weight_decay = 1e-6
beta1 = 0.95
beta2 = 0.999
warmup_steps = 5
cosine = true
batch = 16
"#,
        )
        .unwrap();
        let args = PipelineArgs {
            config: Some(path),
            ..Default::default()
        };
        let c = args.resolve().unwrap();
        assert_eq!(
            (c.policy.as_str(), c.preset.as_str()),
            ("diffusion", "custom")
        );
        let ctx_cfg = c.policy_config.clone().unwrap();
        assert_eq!(ctx_cfg.pred_horizon(), 8);

        // A JSON file given as a flag; a bad one names the file.
        let json = dir.path().join("p.json");
        std::fs::write(&json, serde_json::to_string(&ctx_cfg).unwrap()).unwrap();
        let c2 = PipelineArgs {
            policy_config: Some(json.clone()),
            ..Default::default()
        }
        .resolve()
        .unwrap();
        assert_eq!(c2.policy_config, Some(ctx_cfg));
        std::fs::write(&json, "{\"policy\": \"transformer\"}").unwrap();
        let err = PipelineArgs {
            policy_config: Some(json),
            ..Default::default()
        }
        .resolve()
        .unwrap_err();
        assert!(format!("{err}").contains("p.json"), "{err}");
    }
}
