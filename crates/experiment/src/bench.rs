//! Benchmarks of curation (`demo-score bench --task T --mixture M[,M]
//! --methods … --scale quick|cpu|paper [--seeds S]`): the pipeline over mixtures × seeds, one run folder each (so
//! the benchmark resumes like the pipeline), aggregated into
//! `results.{md,csv,json}` beside them.
//!
//! Instead of scripted mixtures, `--demos DIR[,DIR]` benchmarks your own
//! datasets (each run named by its folder), on a built-in task or on your own
//! Python environment (`--env gym:ID | python:MODULE:FACTORY`, which gets the
//! non-ALOHA budgets of each scale).
//!
//! Mixture names: a named mixture of the task (`even`, `few-unreliable`,
//! `mostly-unreliable`, `all-reliable`, `default`; ALOHA adds `paper`) or tokens joined by `_`,
//! each a strategy (or its short name) followed by a count, e.g.
//! `wide40_loop30_narrow30`; the count may follow a `-` (`off2-50`), as in
//! the paper's `center100_off2-50_off3-50`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use demo_score_curate::CurateConfig;
use demo_score_policy::PolicyConfig;
use serde::{Deserialize, Serialize};

use crate::config::PipelineConfig;
use crate::error::{Error, Result};
use crate::method::Method;
use crate::pipeline::Pipeline;
use crate::results::{
    csv_table, markdown_table, read_json, write_json, write_text, MethodResult, Row, RunResults,
};
use crate::stage::StageGraph;

/// A benchmark: the pipeline over mixtures × seeds at one scale.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchConfig {
    /// The task.
    pub task: String,
    /// Mixture names (see the module docs).
    pub mixtures: Vec<String>,
    /// Methods (all when `None`).
    pub methods: Option<Vec<Method>>,
    /// The budgets.
    pub scale: ScaleName,
    /// Seeds per mixture: `0..seeds`.
    pub seeds: u64,
    /// Root folder; runs go to `OUT/TASK/SCALE/MIXTURE/seedS`.
    pub out: PathBuf,
    /// Policy class instead of the scale's (it then gets that class's
    /// preset of the scale).
    pub policy: Option<String>,
    /// A whole policy config instead of the scale's policy and preset.
    pub policy_config: Option<PolicyConfig>,
    /// Demo-SCORE's options for every variant.
    pub curate: CurateConfig,
    /// How `curate` was given, recorded in the results (e.g. the flags).
    pub curate_note: String,
    /// How retrained policies start (`scratch`, the paper's, or `finetune`
    /// from the base's last checkpoint).
    pub retrain: crate::method::Retrain,
    /// Training steps of every retrained policy (default: `steps`).
    pub retrain_steps: Option<usize>,
    /// Training steps of the base policy, and of the retrained ones unless
    /// `retrain_steps` says otherwise (default: the scale's): a schedule
    /// measured against the scale's own.
    pub steps: Option<usize>,
    /// Another benchmark root whose runs of the same units share this one's
    /// demos, base policy, rollouts and curations: where its `run.json`
    /// records the same config in everything that shapes those stages (all
    /// but the methods, the retraining and the evaluation count), they are
    /// copied in before the run instead of made again (a retraining study
    /// paired with the recorded runs, at the cost of its retrainings alone).
    pub stages_from: Option<PathBuf>,
    /// Files the config was read from, which `out` must not overlap.
    pub config_files: Vec<(String, PathBuf)>,
    /// Your own demo datasets, each benchmarked as a "mixture" named by its
    /// folder, instead of collecting `mixtures` (needed for a Python env).
    pub demos: Vec<PathBuf>,
    /// For a Python environment as `task`: how to read it.
    pub env: Option<demo_score_sim::python_env::EnvConfig>,
    /// Policy (and curation) input features; empty: the task's default.
    pub obs: Vec<String>,
}

/// The benchmark scales.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ScaleName {
    /// Test-sized (gap-reach: 300 steps, 2 checkpoints × 20 rollouts, 20
    /// evaluation episodes): checks that a run completes, not what it finds.
    Smoke,
    /// The demo's budget.
    Quick,
    /// Sized so one mixture × all methods fits 90 min on 2 cores.
    Cpu,
    /// The paper's (C = 4, 100 rollouts per checkpoint, 256 evaluation
    /// episodes, the paper presets); for GPUs.
    Paper,
    /// `cpu`'s budgets with policies that see the `top` camera (the
    /// `cpu-vision` presets: 48×64 frames, a small CNN), as the paper's ALOHA
    /// policy does: ALOHA insertion only.
    #[serde(rename = "cpu-vision")]
    #[value(name = "cpu-vision")]
    CpuVision,
    /// `paper`'s budgets with policies that see the `top` camera through a
    /// ResNet-18 (the `paper-vision` presets); for GPUs.
    #[serde(rename = "paper-vision")]
    #[value(name = "paper-vision")]
    PaperVision,
}

impl ScaleName {
    /// Its name in paths and tables.
    pub fn name(self) -> &'static str {
        match self {
            ScaleName::Smoke => "smoke",
            ScaleName::Quick => "quick",
            ScaleName::Cpu => "cpu",
            ScaleName::Paper => "paper",
            ScaleName::CpuVision => "cpu-vision",
            ScaleName::PaperVision => "paper-vision",
        }
    }
}

/// Short names of a task's strategies and its named mixtures.
fn task_names(
    task: &str,
) -> (
    BTreeMap<&'static str, &'static str>,
    BTreeMap<&'static str, &'static str>,
) {
    match task {
        "gap-reach" => (
            BTreeMap::from([
                ("wide", "wide"),
                ("loop", "wide-loop"),
                ("narrow", "narrow"),
            ]),
            BTreeMap::from([
                ("default", "wide40_loop30_narrow30"),
                ("even", "wide50_narrow50"),
                ("few-unreliable", "wide80_narrow20"),
                ("mostly-unreliable", "wide20_narrow80"),
                ("all-reliable", "wide50_loop50"),
            ]),
        ),
        // Each mixture keeps 100 reliable demos where it can, so a curation
        // that drops the unreliable ones is left with as much good data as
        // a policy trained on `peg-center` alone. The unreliable strategy of
        // the two-strategy mixtures is `steep-wrist`, the least reliable one
        // for both policies (100 demos of one strategy, README): the `cpu`
        // scale's Diffusion Policy succeeds 90% on `peg-center`, 43% on
        // `peg-offset-3cm` and 28% on `steep-wrist`; ACT `cpu` 42%, 24%
        // and 14%. Mixed 100/100 with `peg-center`, `steep-wrist` costs the
        // Diffusion Policy 30 points, `peg-offset-3cm` only 10.
        demo_score_sim::aloha::NAME => (
            BTreeMap::from([
                ("center", "peg-center"),
                ("off2", "peg-offset-2cm"),
                ("off3", "peg-offset-3cm"),
                ("steep", "steep-wrist"),
                ("high", "high-meet"),
            ]),
            BTreeMap::from([
                ("default", "center100_off2-50_off3-50"),
                ("paper", "center100_off2-50_off3-50"),
                ("even", "center100_steep100"),
                ("few-unreliable", "center100_steep25"),
                ("mostly-unreliable", "center25_steep100"),
                ("all-reliable", "center100_high100"),
            ]),
        ),
        // The reliable strategy is `handle-far`, the one a learned policy
        // imitates best (79% on 100 demos alone, against 52% for
        // `handle-center` and 53% for `unaligned`; docs/experiments.md).
        // There is no second reliable strategy, so no `all-reliable`.
        demo_score_sim::square::NAME => (
            BTreeMap::from([
                ("center", "handle-center"),
                ("far", "handle-far"),
                ("unaligned", "unaligned"),
            ]),
            BTreeMap::from([
                ("default", "far100_center50_unaligned50"),
                ("paper", "far100_center50_unaligned50"),
                ("even", "far100_unaligned100"),
                ("few-unreliable", "far100_unaligned25"),
                ("mostly-unreliable", "far25_unaligned100"),
            ]),
        ),
        _ => (BTreeMap::new(), BTreeMap::new()),
    }
}

/// `NAME` → the pipeline's `strategy=count,...` form.
pub fn parse_mixture(task: &str, name: &str) -> Result<String, String> {
    let (short, named) = task_names(task);
    let spec = named.get(name).copied().unwrap_or(name);
    let mut out = Vec::new();
    for tok in spec.split('_').filter(|t| !t.is_empty()) {
        let digits = tok.len() - tok.trim_end_matches(|c: char| c.is_ascii_digit()).len();
        if digits == 0 {
            return Err(format!(
                "mixture {name:?}: {tok:?} has no count (e.g. wide40)"
            ));
        }
        let (head, count) = tok.split_at(tok.len() - digits);
        let head = head.strip_suffix('-').unwrap_or(head);
        let strategy = short.get(head).copied().unwrap_or(head);
        out.push(format!("{strategy}={count}"));
    }
    if out.is_empty() {
        return Err(format!("mixture {name:?} is empty"));
    }
    Ok(out.join(","))
}

/// A benchmark scale's budgets for one task.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scale {
    /// Policy class.
    pub policy: &'static str,
    /// Its preset.
    pub preset: &'static str,
    /// Training steps.
    pub steps: usize,
    /// Base checkpoints.
    pub checkpoints: usize,
    /// Rollouts per checkpoint.
    pub rollouts: usize,
    /// Evaluation episodes per method.
    pub eval_episodes: usize,
}

/// `cpu` is sized so one mixture × all methods fits 90 min on 2 cores. On
/// ALOHA that is Diffusion Policy with the residual-MLP x₀ denoiser
/// (`resmlp`) for 20k steps, about 7 min a policy: it succeeds 90% on
/// `peg-center` alone where ACT `cpu` succeeds 42%, and it samples one
/// strategy per chunk where ACT blends them (which is what Demo-SCORE's
/// rollouts need to show the unreliable strategy failing).
pub fn scale(task: &str, s: ScaleName) -> Scale {
    enum Kind {
        Fast,
        Aloha,
        Square,
    }
    let kind = match task {
        demo_score_sim::aloha::NAME => Kind::Aloha,
        demo_score_sim::square::NAME => Kind::Square,
        _ => Kind::Fast,
    };
    // Square steps robosuite through the bridge at about 90 steps/s on 2
    // cores (ALOHA's built-in MuJoCo: thousands), so its `cpu` scale rolls
    // out and evaluates half as many episodes as ALOHA's.
    let (policy, preset, steps, checkpoints, rollouts, eval_episodes) = match (s, kind) {
        (ScaleName::Smoke, Kind::Fast) => ("diffusion", "cpu", 3000, 2, 40, 40),
        (ScaleName::Smoke, _) => ("diffusion", "resmlp", 200, 2, 4, 4),
        (ScaleName::Quick, Kind::Fast) => ("diffusion", "cpu", 3000, 4, 60, 200),
        (ScaleName::Cpu, Kind::Fast) => ("diffusion", "cpu", 6000, 4, 100, 200),
        (ScaleName::Quick, _) => ("diffusion", "resmlp", 10_000, 4, 50, 50),
        (ScaleName::Cpu, Kind::Aloha) => ("diffusion", "resmlp", 20_000, 4, 100, 200),
        (ScaleName::Cpu, Kind::Square) => ("diffusion", "resmlp", 20_000, 4, 50, 100),
        (ScaleName::Paper, _) => ("diffusion", "paper", 50_000, 4, 100, 256),
        (ScaleName::CpuVision, _) => ("diffusion", "cpu-vision", 20_000, 4, 100, 200),
        (ScaleName::PaperVision, _) => ("diffusion", "paper-vision", 50_000, 4, 100, 256),
    };
    Scale {
        policy,
        preset,
        steps,
        checkpoints,
        rollouts,
        eval_episodes,
    }
}

/// One row of a benchmark: the run it came from and a method's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchRow {
    /// The mixture's name.
    pub mixture: String,
    /// The seed.
    pub seed: u64,
    /// The method's result in that run.
    pub result: MethodResult,
}

/// The benchmark's `results.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchResults {
    /// The task.
    pub task: String,
    /// The scale.
    pub scale: ScaleName,
    /// Always "90% Wilson score".
    pub interval: String,
    /// How curation was configured.
    pub curation: String,
    /// Every mixture × seed × method run at this scale.
    pub rows: Vec<BenchRow>,
    /// Per mixture × method, over its seeds.
    #[serde(default)]
    pub over_seeds: Vec<crate::aggregate::MethodAggregate>,
}

/// One mixture × seed of a benchmark: its pipeline run.
#[derive(Debug, Clone)]
pub struct BenchRun {
    /// The mixture's name as given.
    pub mixture: String,
    /// The seed.
    pub seed: u64,
    /// The run (its folder is `OUT/TASK/SCALE/MIXTURE/seedS`).
    pub pipeline: Pipeline,
}

/// A benchmark's plan, for a cluster executor: every run's stage graph and
/// where the aggregate tables go. `demo-score bench ... --plan` prints it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchPlan {
    /// The folder of the aggregate `results.{md,csv,json}`.
    pub root: PathBuf,
    /// One entry per mixture × seed, in the order the local executor runs them.
    pub runs: Vec<PlannedRun>,
}

/// One run of a [`BenchPlan`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannedRun {
    /// `MIXTURE/seedS`: what `bench --node` names the run by.
    pub run: String,
    /// The mixture's name.
    pub mixture: String,
    /// The seed.
    pub seed: u64,
    /// Its stage graph.
    pub graph: StageGraph,
}

/// The benchmark's runs, mixture by mixture, seed by seed.
pub fn runs(b: &BenchConfig) -> Result<Vec<BenchRun>> {
    let sc = scale(&b.task, b.scale);
    let policy = b.policy.clone().unwrap_or_else(|| sc.policy.into());
    // Another policy class than the scale's gets its own preset of the scale.
    let preset = match (policy == sc.policy, b.scale) {
        (true, _) => sc.preset,
        (false, ScaleName::Paper) => "paper",
        (false, ScaleName::CpuVision) => "cpu-vision",
        (false, ScaleName::PaperVision) => "paper-vision",
        (false, _) => "cpu",
    };
    let root = root(b);
    // (name, scripted mixture, the user's demos)
    let sources: Vec<(String, String, Option<PathBuf>)> = if b.demos.is_empty() {
        b.mixtures
            .iter()
            .map(|name| {
                Ok((
                    name.clone(),
                    parse_mixture(&b.task, name).map_err(Error::bad)?,
                    None,
                ))
            })
            .collect::<Result<_>>()?
    } else {
        let mut v: Vec<(String, String, Option<PathBuf>)> = Vec::new();
        for d in &b.demos {
            let name = demos_name(d)?;
            if v.iter().any(|(n, _, _)| *n == name) {
                return Err(Error::bad(format!(
                    "--demos: two datasets are named {name:?}; runs are named by the demos' folder"
                )));
            }
            v.push((name, String::new(), Some(d.clone())));
        }
        v
    };
    let mut out = Vec::new();
    for (name, mixture, demos) in &sources {
        for seed in 0..b.seeds.max(1) {
            let config = PipelineConfig {
                task: b.task.clone(),
                env: b.env.clone(),
                demos: demos.clone(),
                obs: b.obs.clone(),
                mixture: mixture.clone(),
                policy: policy.clone(),
                preset: preset.into(),
                policy_config: b.policy_config.clone(),
                steps: b.steps.unwrap_or(sc.steps),
                checkpoints: sc.checkpoints,
                rollouts: sc.rollouts,
                eval_episodes: sc.eval_episodes,
                seed,
                methods: b.methods.clone().unwrap_or_else(Method::defaults),
                curate: b.curate.clone(),
                retrain: b.retrain,
                retrain_steps: b.retrain_steps,
                ..Default::default()
            };
            out.push(BenchRun {
                mixture: name.clone(),
                seed,
                pipeline: Pipeline {
                    config,
                    out: root.join(name).join(format!("seed{seed}")),
                    force: vec![],
                    config_files: b.config_files.clone(),
                },
            });
        }
    }
    Ok(out)
}

/// The stage folders a retraining study shares with the run it pairs with.
const SHARED_STAGES: [&str; 4] = ["demos", "base", "rollouts", "curate"];

/// [`BenchConfig::stages_from`]: copy `from`'s demos, base, rollouts and
/// curations of `r`'s unit into `r`'s folder where its config shapes them the
/// same way and `r` has none of its own (copies, not links: the source is an
/// input and stays untouched).
fn copy_shared_stages(
    b: &BenchConfig,
    from: &Path,
    r: &BenchRun,
    log: &dyn Fn(&str),
) -> Result<()> {
    let src = root(&BenchConfig {
        out: from.to_path_buf(),
        ..b.clone()
    })
    .join(&r.mixture)
    .join(format!("seed{}", r.seed));
    let Ok(record) = crate::results::read_json::<crate::pipeline::RunRecord>(&src.join("run.json"))
    else {
        log(&format!(
            "[bench] {}: no run.json, nothing to share",
            src.display()
        ));
        return Ok(());
    };
    let ours = &r.pipeline.config;
    let mut theirs = record.config.clone();
    theirs.methods = ours.methods.clone();
    theirs.retrain = ours.retrain;
    theirs.retrain_steps = ours.retrain_steps;
    theirs.eval_episodes = ours.eval_episodes;
    if theirs != *ours {
        log(&format!(
            "[bench] {}: its config shapes the shared stages differently; they are made here",
            src.display()
        ));
        return Ok(());
    }
    for stage in SHARED_STAGES {
        let (s, d) = (src.join(stage), r.pipeline.out.join(stage));
        if s.exists() && !d.exists() {
            copy_tree(&s, &d).map_err(|e| {
                Error::runtime(format!("copying {} to {}: {e}", s.display(), d.display()))
            })?;
            log(&format!("[bench] {stage}: copied from {}", s.display()));
        }
    }
    Ok(())
}

/// Copy a file or folder tree, through a temporary sibling renamed into place.
fn copy_tree(src: &Path, dst: &Path) -> std::io::Result<()> {
    fn copy(src: &Path, dst: &Path) -> std::io::Result<()> {
        if src.is_dir() {
            std::fs::create_dir_all(dst)?;
            for e in std::fs::read_dir(src)? {
                let e = e?;
                copy(&e.path(), &dst.join(e.file_name()))?;
            }
            Ok(())
        } else {
            std::fs::copy(src, dst).map(|_| ())
        }
    }
    let name = dst.file_name().unwrap_or_default().to_string_lossy();
    let tmp = dst.with_file_name(format!(".{name}.copying-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    if let Some(parent) = dst.parent() {
        std::fs::create_dir_all(parent)?;
    }
    copy(src, &tmp)?;
    std::fs::rename(&tmp, dst)
}

fn check_out(b: &BenchConfig) -> Result<()> {
    let mut inputs: Vec<(&str, &Path)> = b
        .config_files
        .iter()
        .map(|(f, p)| (f.as_str(), p.as_path()))
        .collect();
    inputs.extend(b.demos.iter().map(|d| ("--demos", d.as_path())));
    demo_score_data::atomic::refuse_overlap("--out", &b.out, &inputs)?;
    Ok(())
}

/// The folder of the aggregate tables: `OUT/TASK/SCALE`, a Python env's
/// name made a single folder name (`python:envs.pick:make` → `python-envs.pick-make`).
pub fn root(b: &BenchConfig) -> PathBuf {
    let task: String = b
        .task
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "._-".contains(c) {
                c
            } else {
                '-'
            }
        })
        .collect();
    b.out.join(task).join(b.scale.name())
}

/// A demos dataset's run name: its folder's (or file's) name without extension.
fn demos_name(d: &Path) -> Result<String> {
    d.file_stem()
        .map(|n| n.to_string_lossy().into_owned())
        .filter(|n| !n.is_empty() && n != "..")
        .ok_or_else(|| {
            Error::bad(format!(
                "--demos {}: no folder name to name its runs by",
                d.display()
            ))
        })
}

/// Every run's stage graph (nothing is run).
pub fn plan(b: &BenchConfig) -> Result<BenchPlan> {
    let runs = runs(b)?
        .into_iter()
        .map(|r| PlannedRun {
            run: format!("{}/seed{}", r.mixture, r.seed),
            mixture: r.mixture,
            seed: r.seed,
            graph: r.pipeline.plan(),
        })
        .collect();
    Ok(BenchPlan {
        root: root(b),
        runs,
    })
}

/// Run one node of one run (`run` = `MIXTURE/seedS`), as a cluster task.
pub fn run_node(b: &BenchConfig, run: &str, id: &str, log: &dyn Fn(&str)) -> Result<()> {
    check_out(b)?;
    let all = runs(b)?;
    let r = all
        .iter()
        .find(|r| format!("{}/seed{}", r.mixture, r.seed) == run)
        .ok_or_else(|| {
            let names: Vec<String> = all
                .iter()
                .map(|r| format!("{}/seed{}", r.mixture, r.seed))
                .collect();
            Error::bad(format!(
                "--run {run}: not a run of this benchmark (its runs: {})",
                names.join(", ")
            ))
        })?;
    r.pipeline.run_node(id, log)?;
    Ok(())
}

/// Write the aggregate tables from the runs' `results.json` on disk (after a
/// cluster executor ran them); returns the Markdown table.
pub fn aggregate(b: &BenchConfig) -> Result<String> {
    check_out(b)?;
    write_aggregate(&root(b), b, &[])
}

/// Run every mixture × seed (each a resumable pipeline run) and write the
/// aggregate `results.{md,csv,json}`; returns the Markdown table.
pub fn run(b: &BenchConfig, log: &dyn Fn(&str)) -> Result<String> {
    run_selected(b, &|_, _| true, log)
}

/// [`run`] for the mixture × seed runs `selected(mixture, seed)` picks (an
/// experiment spec's seed list); the aggregate covers every run on disk.
pub fn run_selected(
    b: &BenchConfig,
    selected: &dyn Fn(&str, u64) -> bool,
    log: &dyn Fn(&str),
) -> Result<String> {
    check_out(b)?;
    let root = root(b);
    let mut rows: Vec<BenchRow> = Vec::new();
    for r in runs(b)?
        .into_iter()
        .filter(|r| selected(&r.mixture, r.seed))
    {
        log(&format!(
            "[bench] {} ({}), seed {} → {}",
            r.mixture,
            r.pipeline.config.mixture,
            r.seed,
            r.pipeline.out.display()
        ));
        let results = match resume(&r.pipeline)? {
            Resume::Finished(results) => {
                log(&format!(
                    "[bench] {}/seed{}: finished earlier (run.json records this config and every method), skipped",
                    r.mixture, r.seed
                ));
                results
            }
            Resume::Partly(rest) => {
                log(&format!(
                    "[bench] {}/seed{}: run.json records this config with some of the methods; running only {}",
                    r.mixture,
                    r.seed,
                    rest.config
                        .methods
                        .iter()
                        .map(|m| m.name())
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
                rest.run(log)?
            }
            Resume::Whole => {
                if let Some(from) = &b.stages_from {
                    copy_shared_stages(b, from, &r, log)?;
                }
                r.pipeline.run(log)?
            }
        };
        for result in results {
            rows.push(BenchRow {
                mixture: r.mixture.clone(),
                seed: r.seed,
                result,
            });
        }
        // The aggregate after every finished run, so a long benchmark
        // shows where it stands (and a stopped one keeps its tables).
        write_aggregate(&root, b, &rows)?;
    }
    write_aggregate(&root, b, &rows)
}

/// Where a run stands on disk, for `experiment status`.
#[derive(Debug, Clone, PartialEq)]
pub enum RunState {
    /// `run.json` records this config and every method; the commit it names.
    Recorded(String),
    /// `run.json` records this config with only some methods: those missing.
    Partly(Vec<Method>, String),
    /// A `run.json` with another config (a changed spec, or another binary's
    /// defaults): the run would be trained again.
    OtherConfig(String),
    /// A process holds the run's lock: its PID.
    Running(u32),
    /// No record; the stage folders already there.
    Missing(Vec<String>),
}

/// What [`run`] would do with this run, without running anything.
pub fn run_state(p: &Pipeline) -> Result<RunState> {
    if let Some(pid) = demo_score_data::atomic::OutputLock::holder(&p.out) {
        return Ok(RunState::Running(pid));
    }
    let recorded = crate::pipeline::read_record(&p.out.join("run.json"))?;
    let has_results = p.out.join("results.json").is_file();
    match (recorded, has_results) {
        (Some(rec), true) => match crate::pipeline::earlier_record(&p.out, &p.config)? {
            Some(_) => {
                let missing: Vec<Method> = p
                    .config
                    .methods
                    .iter()
                    .copied()
                    .filter(|m| !rec.results.iter().any(|r| r.method == *m))
                    .collect();
                let commit = rec
                    .versions
                    .commit
                    .clone()
                    .unwrap_or_else(|| "commit not recorded".into());
                Ok(if missing.is_empty() {
                    RunState::Recorded(commit)
                } else {
                    RunState::Partly(missing, commit)
                })
            }
            None => Ok(RunState::OtherConfig(config_difference(
                &rec.config,
                &p.config,
            ))),
        },
        _ => {
            let mut stages: Vec<String> = std::fs::read_dir(&p.out)
                .map(|d| {
                    d.flatten()
                        .filter(|e| e.path().is_dir())
                        .map(|e| e.file_name().to_string_lossy().into_owned())
                        .collect()
                })
                .unwrap_or_default();
            stages.sort();
            Ok(RunState::Missing(stages))
        }
    }
}

/// The top-level fields in which a recorded config differs from the asked
/// one (methods aside), e.g. `curate.stability: 0 → 4`.
fn config_difference(recorded: &PipelineConfig, asked: &PipelineConfig) -> String {
    let (Ok(serde_json::Value::Object(a)), Ok(serde_json::Value::Object(b))) =
        (serde_json::to_value(recorded), serde_json::to_value(asked))
    else {
        return "the config".into();
    };
    let mut out = Vec::new();
    for (k, va) in &a {
        if k == "methods" {
            continue;
        }
        let vb = b.get(k).unwrap_or(&serde_json::Value::Null);
        match (va, vb) {
            (serde_json::Value::Object(oa), serde_json::Value::Object(ob)) => {
                for (k2, x) in oa {
                    let y = ob.get(k2).unwrap_or(&serde_json::Value::Null);
                    if x != y {
                        out.push(format!("{k}.{k2}: {} → {}", show(x), show(y)));
                    }
                }
            }
            _ if va != vb => out.push(format!("{k}: {} → {}", show(va), show(vb))),
            _ => {}
        }
    }
    if out.is_empty() {
        "the config".into()
    } else {
        out.join(", ")
    }
}

/// A config value as it was written: an `f32` option reads back as the
/// decimal it was given (`0.9`, not `0.8999999761581421`).
pub(crate) fn show(v: &serde_json::Value) -> String {
    match v.as_f64() {
        Some(x) if v.is_f64() && f64::from(x as f32) == x => format!("{}", x as f32),
        _ => v.to_string(),
    }
}

/// Where a run stands against the records an earlier invocation left.
#[derive(Debug)]
enum Resume {
    /// Its `run.json` records the same config and a result for every method
    /// asked for: skipped whole, so a benchmark resumes from its small
    /// records alone (`run.json`, `results.json`) after its stage files are
    /// gone, e.g. on a new machine where only those records were kept.
    Finished(Vec<MethodResult>),
    /// Its `run.json` records this config with only some of the methods (a
    /// method added later, e.g. the oracle on seed 0): the pipeline for the
    /// methods it lacks. Their stages run (the base policy and its rollouts
    /// again, where their files are gone: same seed, same rollouts, which
    /// the report checks), the recorded methods are not retrained, and the
    /// report keeps their rows.
    Partly(Box<Pipeline>),
    /// Nothing recorded, another config, or stages forced: the whole run.
    Whole,
}

/// The run's `run.json` read once and compared with what this invocation
/// asks for. A record that exists but cannot be read is an error
/// (`pipeline::earlier_record`), never `Whole`: a rerun would overwrite the
/// results it holds.
fn resume(p: &Pipeline) -> Result<Resume> {
    if !p.out.join("results.json").is_file() {
        return Ok(Resume::Whole);
    }
    let Some(record) = crate::pipeline::earlier_record(&p.out, &p.config)? else {
        return Ok(Resume::Whole);
    };
    let missing: Vec<Method> = p
        .config
        .methods
        .iter()
        .copied()
        .filter(|m| !record.results.iter().any(|r| r.method == *m))
        .collect();
    if missing.is_empty() {
        return Ok(Resume::Finished(record.results));
    }
    if !p.force.is_empty() || missing.len() == p.config.methods.len() {
        return Ok(Resume::Whole);
    }
    let mut rest = p.clone();
    rest.config.methods = missing;
    Ok(Resume::Partly(Box::new(rest)))
}

/// This invocation's rows plus the earlier invocations' (other mixture ×
/// seed folders under `root`), written as the benchmark's tables.
fn write_aggregate(root: &Path, b: &BenchConfig, ran_rows: &[BenchRow]) -> Result<String> {
    let mut rows = ran_rows.to_vec();
    let ran: Vec<(String, u64)> = rows.iter().map(|r| (r.mixture.clone(), r.seed)).collect();
    rows.extend(earlier_rows(root, &ran)?);
    rows.sort_by(|a, b| (&a.mixture, a.seed).cmp(&(&b.mixture, b.seed)));
    write(root, b, &rows)
}

/// Results of mixture × seed folders under `root` that this invocation did
/// not run (earlier invocations'), so that the aggregate covers every
/// mixture benchmarked at this scale, not only the latest.
fn earlier_rows(root: &Path, ran: &[(String, u64)]) -> Result<Vec<BenchRow>> {
    let mut out = Vec::new();
    let Ok(mixtures) = std::fs::read_dir(root) else {
        return Ok(out);
    };
    for m in mixtures.flatten() {
        let name = m.file_name().to_string_lossy().to_string();
        let Ok(seeds) = std::fs::read_dir(m.path()) else {
            continue;
        };
        for s in seeds.flatten() {
            let seed_name = s.file_name().to_string_lossy().to_string();
            let Some(seed) = seed_name
                .strip_prefix("seed")
                .and_then(|x| x.parse::<u64>().ok())
            else {
                continue;
            };
            let path = s.path().join("results.json");
            if ran.contains(&(name.clone(), seed)) || !path.is_file() {
                continue;
            }
            for result in RunResults::read(&path)?.results {
                out.push(BenchRow {
                    mixture: name.clone(),
                    seed,
                    result,
                });
            }
        }
    }
    Ok(out)
}

fn write(root: &Path, b: &BenchConfig, rows: &[BenchRow]) -> Result<String> {
    let curation = if b.curate_note.is_empty() {
        String::new()
    } else {
        format!(" Curation: `{}`.", b.curate_note)
    };
    let heading = format!(
        "# demo-score bench — {}, scale {}\n\nSuccess rate with 90% Wilson interval per mixture × method × seed; demos kept per strategy.{curation}",
        b.task,
        b.scale.name()
    );
    let table: Vec<Row> = rows
        .iter()
        .map(|r| Row {
            keys: vec![("mixture", r.mixture.clone()), ("seed", r.seed.to_string())],
            result: &r.result,
        })
        .collect();
    // What the aggregate said before, for the runs whose per-episode
    // outcomes are no longer on disk.
    let earlier: Vec<crate::aggregate::MethodAggregate> =
        read_json::<BenchResults>(&root.join("results.json"))
            .map(|b| b.over_seeds)
            .unwrap_or_default();
    let over_seeds = crate::aggregate::aggregate(root, rows, &earlier);
    let md =
        markdown_table(&heading, &table, &[]) + "\n" + &crate::aggregate::markdown(&over_seeds);
    std::fs::create_dir_all(root)
        .map_err(|e| Error::runtime(format!("creating {}: {e}", root.display())))?;
    write_text(&root.join("results.md"), &md)?;
    write_text(&root.join("results.csv"), &csv_table(&table)?)?;
    write_json(
        &root.join("results.json"),
        &BenchResults {
            task: b.task.clone(),
            scale: b.scale,
            interval: "90% Wilson score".into(),
            curation: b.curate_note.clone(),
            rows: rows.to_vec(),
            over_seeds,
        },
    )?;
    Ok(md)
}

/// Where the time of the benchmark's runs went, per kind of stage (demos,
/// base, rollouts, curate, train, eval), from each run's `run.json`: wall
/// and CPU seconds summed over the runs, as the invocation that last wrote
/// each record measured them. A Markdown table; empty when no run has one.
pub fn stage_breakdown(b: &BenchConfig) -> Result<String> {
    let mut by_kind: BTreeMap<String, (usize, f64, f64)> = BTreeMap::new();
    let mut recorded = 0;
    for r in runs(b)? {
        let path = r.pipeline.out.join("run.json");
        let Ok(rec) = crate::results::read_json::<crate::pipeline::RunRecord>(&path) else {
            continue;
        };
        recorded += 1;
        for (id, wall) in &rec.timings_seconds_this_invocation {
            let kind = id.split('/').next().unwrap_or(id).to_string();
            let e = by_kind.entry(kind).or_default();
            e.0 += 1;
            e.1 += wall;
            e.2 += rec
                .cpu_seconds_this_invocation
                .get(id)
                .copied()
                .unwrap_or(f64::NAN);
        }
    }
    if by_kind.is_empty() {
        return Ok(String::new());
    }
    let total: f64 = by_kind.values().map(|v| v.1).sum();
    let mut md = format!(
        "\n## Where the time went ({recorded} run(s), from run.json)\n\n| stage | nodes | wall s | share | CPU s | cores busy |\n|---|---|---|---|---|---|\n"
    );
    for (kind, (n, wall, cpu)) in &by_kind {
        let busy = if cpu.is_finite() && *wall > 0.0 {
            format!("{:.2}", cpu / wall)
        } else {
            "—".into()
        };
        let cpu = if cpu.is_finite() {
            format!("{cpu:.1}")
        } else {
            "—".into()
        };
        md.push_str(&format!(
            "| {kind} | {n} | {wall:.1} | {:.0}% | {cpu} | {busy} |\n",
            100.0 * wall / total.max(f64::MIN_POSITIVE)
        ));
    }
    Ok(md)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_aggregate_keeps_mixtures_of_earlier_invocations() {
        let root = tempfile::tempdir().unwrap();
        let result = |method: Method, successes: usize| MethodResult {
            method,
            success: crate::rollout::wilson90(successes, 10),
            train_episodes: 10,
            demos_kept_per_strategy: Default::default(),
            rollouts_used: 0,
            train_seconds: 1.0,
            eval_seconds: 1.0,
            episode_incidents: Vec::new(),
        };
        for (mixture, seed, rate) in [("even", 0, 3), ("few-unreliable", 1, 7)] {
            let dir = root.path().join(mixture).join(format!("seed{seed}"));
            std::fs::create_dir_all(&dir).unwrap();
            let r = RunResults {
                task: "gap-reach".into(),
                mixture: mixture.into(),
                interval: "90% Wilson score".into(),
                results: vec![
                    result(Method::Base, rate),
                    result(Method::DemoScore, rate + 1),
                ],
            };
            write_json(&dir.join("results.json"), &r).unwrap();
        }
        // A folder without results (a run still going) is skipped.
        std::fs::create_dir_all(root.path().join("paper/seed0")).unwrap();
        let rows = earlier_rows(root.path(), &[("even".into(), 0)]).unwrap();
        let got: Vec<(String, u64, Method, usize)> = rows
            .into_iter()
            .map(|r| {
                (
                    r.mixture,
                    r.seed,
                    r.result.method,
                    r.result.success.successes,
                )
            })
            .collect();
        assert_eq!(
            got,
            vec![
                ("few-unreliable".into(), 1, Method::Base, 7),
                ("few-unreliable".into(), 1, Method::DemoScore, 8),
            ],
            "this invocation's (even, 0) is not read back; the earlier one is"
        );
    }

    #[test]
    fn a_run_recorded_whole_is_skipped_and_any_difference_reruns_it() {
        let out = tempfile::tempdir().unwrap();
        let b = BenchConfig {
            task: "gap-reach".into(),
            mixtures: vec!["even".into()],
            methods: Some(vec![Method::Base, Method::Random]),
            scale: ScaleName::Smoke,
            seeds: 1,
            out: out.path().to_path_buf(),
            policy: None,
            policy_config: None,
            curate: CurateConfig::default(),
            curate_note: String::new(),
            retrain: Default::default(),
            retrain_steps: None,
            steps: None,
            stages_from: None,
            config_files: vec![],
            demos: vec![],
            env: None,
            obs: vec![],
        };
        let p = runs(&b).unwrap().remove(0).pipeline;
        let result = |method| MethodResult {
            method,
            success: crate::rollout::wilson90(3, 10),
            train_episodes: 10,
            demos_kept_per_strategy: Default::default(),
            rollouts_used: 0,
            train_seconds: 1.0,
            eval_seconds: 1.0,
            episode_incidents: Vec::new(),
        };
        let record = |config: PipelineConfig, methods: &[Method]| crate::pipeline::RunRecord {
            schema: crate::pipeline::RUN_RECORD_SCHEMA,
            config,
            versions: crate::pipeline::Versions {
                demo_score: "test".into(),
                libtorch: "test".into(),
                commit: None,
                earlier_commits: vec![],
            },
            machine: None,
            seeds: crate::pipeline::Seeds {
                demos: 0,
                training: 0,
                rollouts: String::new(),
                evaluation: 0,
            },
            rollouts_per_checkpoint: vec![],
            timings_seconds_this_invocation: Default::default(),
            cpu_seconds_this_invocation: Default::default(),
            wall_seconds_this_invocation: 0.0,
            warnings: vec![],
            score_length_correlation: Default::default(),
            results: methods.iter().map(|m| result(*m)).collect(),
        };
        std::fs::create_dir_all(&p.out).unwrap();
        let write = |r: &crate::pipeline::RunRecord| {
            write_json(&p.out.join("run.json"), r).unwrap();
        };
        // Recorded with more methods, in another order: finished.
        let mut cfg = p.config.clone();
        cfg.methods = vec![Method::Random, Method::Base, Method::Length];
        write(&record(
            cfg.clone(),
            &[Method::Random, Method::Base, Method::Length],
        ));
        assert!(
            matches!(resume(&p).unwrap(), Resume::Whole),
            "no results.json: not finished"
        );
        std::fs::write(p.out.join("results.json"), "{}").unwrap();
        let Resume::Finished(got) = resume(&p).unwrap() else {
            panic!("finished")
        };
        assert_eq!(got.len(), 3);
        // A method it lacks, or any other difference of config: rerun.
        write(&record(cfg.clone(), &[Method::Base]));
        // ... only the lacking method, when the config is the same.
        let Resume::Partly(rest) = resume(&p).unwrap() else {
            panic!("partly recorded")
        };
        assert_eq!(rest.config.methods, [Method::Random]);
        let mut forced = p.clone();
        forced.force = vec![crate::stage::Stage::Eval];
        assert!(
            matches!(resume(&forced).unwrap(), Resume::Whole),
            "forced: rerun whole"
        );
        let mut other = cfg.clone();
        other.steps += 1;
        write(&record(
            other,
            &[Method::Random, Method::Base, Method::Length],
        ));
        assert!(
            matches!(resume(&p).unwrap(), Resume::Whole),
            "another config: rerun whole"
        );
        // A record it cannot read is an error, not "not started": a rerun
        // would overwrite the results it holds.
        std::fs::write(p.out.join("run.json"), "not json").unwrap();
        let err = resume(&p).unwrap_err().to_string();
        assert!(err.contains("run.json: not JSON"), "{err}");
        let mut newer = serde_json::to_value(record(cfg.clone(), &[Method::Base])).unwrap();
        newer["schema"] = serde_json::json!(crate::pipeline::RUN_RECORD_SCHEMA + 1);
        std::fs::write(p.out.join("run.json"), newer.to_string()).unwrap();
        let err = resume(&p).unwrap_err().to_string();
        assert!(err.contains("written by a newer demo-score"), "{err}");
        // A record from before `schema` existed (schema 1) still reads.
        let mut old = serde_json::to_value(record(cfg.clone(), &[Method::Base])).unwrap();
        old.as_object_mut().unwrap().remove("schema");
        std::fs::write(p.out.join("run.json"), old.to_string()).unwrap();
        let Resume::Partly(rest) = resume(&p).unwrap() else {
            panic!("lacks methods")
        };
        assert_eq!(rest.config.methods, [Method::Random]);
    }

    #[test]
    fn mixture_names() {
        assert_eq!(
            parse_mixture("gap-reach", "even").unwrap(),
            "wide=50,narrow=50"
        );
        assert_eq!(
            parse_mixture("gap-reach", "wide40_loop30_narrow30").unwrap(),
            "wide=40,wide-loop=30,narrow=30"
        );
        assert_eq!(
            parse_mixture("aloha-insertion", "peg-center100_off2-50").unwrap(),
            "peg-center=100,peg-offset-2cm=50"
        );
        assert!(parse_mixture("gap-reach", "wide_narrow").is_err());
        assert_eq!(
            parse_mixture("aloha-insertion", "paper").unwrap(),
            "peg-center=100,peg-offset-2cm=50,peg-offset-3cm=50"
        );
        assert_eq!(
            parse_mixture("aloha-insertion", "few-unreliable").unwrap(),
            "peg-center=100,steep-wrist=25"
        );
        assert_eq!(
            parse_mixture("square", "default").unwrap(),
            "handle-far=100,handle-center=50,unaligned=50"
        );
    }

    #[test]
    fn scales_per_task() {
        let aloha = scale("aloha-insertion", ScaleName::Cpu);
        assert_eq!(
            (aloha.policy, aloha.preset, aloha.steps),
            ("diffusion", "resmlp", 20_000)
        );
        assert_eq!(scale("gap-reach", ScaleName::Quick).policy, "diffusion");
        let square = scale("square", ScaleName::Cpu);
        assert_eq!((square.preset, square.rollouts), ("resmlp", 50));
    }

    #[test]
    fn a_steps_override_sets_base_and_retrained_steps() {
        let dir = tempfile::tempdir().unwrap();
        let mut b = BenchConfig {
            task: "aloha-insertion".into(),
            mixtures: vec!["paper".into()],
            methods: Some(vec![Method::Base, Method::Oracle]),
            scale: ScaleName::Cpu,
            seeds: 1,
            out: dir.path().to_path_buf(),
            policy: None,
            policy_config: None,
            curate: CurateConfig::default(),
            curate_note: String::new(),
            retrain: Default::default(),
            retrain_steps: None,
            steps: None,
            stages_from: None,
            config_files: vec![],
            demos: vec![],
            env: None,
            obs: vec![],
        };
        let cfg = |b: &BenchConfig| runs(b).unwrap().remove(0).pipeline.config;
        assert_eq!(cfg(&b).steps, 20_000);
        b.steps = Some(6000);
        let c = cfg(&b);
        assert_eq!((c.steps, c.retrain_steps()), (6000, 6000));
        b.retrain_steps = Some(3000);
        let c = cfg(&b);
        assert_eq!((c.steps, c.retrain_steps()), (6000, 3000));
    }
}
