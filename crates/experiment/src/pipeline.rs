//! Algorithm 1 of the paper end to end, with the baselines: the local
//! executor of a run's [`StageGraph`].
//!
//! Every node writes its outputs under the run folder atomically and is
//! skipped when they exist, so a killed run resumes where it stopped;
//! `force` redoes the named stages and everything downstream of them.
//! Nodes read their inputs from disk, not from each other's memory, which is
//! what lets another executor run the same graph elsewhere.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::Instant;

use demo_score_curate::output::{write_outputs, OutputOptions};
use demo_score_curate::{RolloutSet, ScoresFile};
use demo_score_data::{self as data, atomic, Dataset, Format, ReadOptions};
use demo_score_policy::train::{
    checkpoint_path, episode_losses, saved_checkpoints, train_seeing, TrainRequest,
};
use demo_score_sim::collect;
use serde::{Deserialize, Serialize};

use crate::config::PipelineConfig;
use crate::error::{Error, Result};
use crate::method::{Method, Retrain, TrainingData};
use crate::results::{
    markdown_table, read_json, write_json, write_text, MethodResult, Row, RunResults,
};
use crate::rollout::{rollouts, wilson90, SuccessRate};
use crate::stage::{Job, Stage, StageGraph, StageNode};

/// What the training node records beside a method's run, so results can be
/// rebuilt without retraining.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainRecord {
    /// Training episodes the policy saw.
    pub train_episodes: usize,
    /// (kept, total) per strategy.
    pub demos_kept_per_strategy: BTreeMap<String, (usize, usize)>,
    /// Rollouts in the training set.
    pub rollouts_used: usize,
    /// Training wall time.
    pub seconds: f64,
    /// Why no policy was trained (a curation that kept no demos): the
    /// evaluation then counts every episode as a failure, which is what a
    /// user following the method would get.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub untrained: Option<String>,
}

/// What the evaluation node writes (`eval/<method>.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalRecord {
    /// The method.
    pub method: Method,
    /// Its success over the evaluation episodes.
    pub success: SuccessRate,
    /// Evaluation wall time.
    pub seconds: f64,
    /// Always "90% Wilson score".
    pub interval: String,
    /// Each evaluation episode's success, in seed order (the same seeds for
    /// every method, so two methods' outcomes pair up); empty in records
    /// written before it was kept.
    #[serde(default)]
    pub outcomes: Vec<bool>,
    /// Episodes whose env worker crashed, hung or leaked: each retry with
    /// its cause, and those lost after their retries (false in `outcomes`,
    /// left out of `success`, whose `episodes` are those played).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub incidents: Vec<demo_score_sim::runner::Incident>,
}

/// ", over N of M episodes (K lost: …)" when episodes were lost.
fn lost_note(played: &demo_score_sim::runner::Played, asked: usize) -> String {
    let lost = played.lost();
    if lost.is_empty() {
        return String::new();
    }
    format!(
        " — over {} of {asked} episodes: {} lost after their retries (their env's worker crashed, hung or leaked)",
        played.dataset.episodes.len(),
        lost.len()
    )
}

fn log_incidents(log: &dyn Fn(&str), played: &demo_score_sim::runner::Played) {
    for i in &played.incidents {
        log(&format!(
            "episode {} (seed {}), try {}: {}; {}",
            i.episode,
            i.seed,
            i.attempt,
            i.cause,
            if i.retried { "played again" } else { "lost" }
        ));
    }
}

/// Rollout success of one base checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointRollouts {
    /// The checkpoint's step.
    pub step: usize,
    /// Successful rollouts.
    pub successes: usize,
    /// Rollouts.
    pub episodes: usize,
}

/// One pipeline run: a validated config, its run folder, what to redo.
#[derive(Debug, Clone)]
pub struct Pipeline {
    /// The configuration.
    pub config: PipelineConfig,
    /// The run folder.
    pub out: PathBuf,
    /// Stages to redo, with everything downstream of them.
    pub force: Vec<Stage>,
    /// Files the caller read the config from (`--config`, `--policy-config`),
    /// which the run folder must not overlap: `(flag, path)`.
    pub config_files: Vec<(String, PathBuf)>,
}

const TRAIN_RECORD: &str = "pipeline_train.json";
/// Training time so far, while a run trains: a resumed run adds the time
/// earlier invocations spent reaching the checkpoint it resumes from.
const TRAIN_PARTIAL: &str = "pipeline_train_partial.json";

/// Seconds of training up to `step`, across invocations.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct PartialTime {
    step: usize,
    seconds: f64,
}
/// Written by earlier versions: the training time alone.
const TRAIN_SECONDS_OLD: &str = "pipeline_train_seconds.json";

/// Shared state of one invocation: what was read, what was timed.
struct Ctx<'a> {
    p: &'a Pipeline,
    graph: StageGraph,
    forced: BTreeSet<String>,
    log: &'a dyn Fn(&str),
    timings: BTreeMap<String, f64>,
    cpu: BTreeMap<String, f64>,
    demos: Option<Dataset>,
    rollouts: BTreeMap<usize, Dataset>,
}

impl Pipeline {
    /// The stage graph this run executes.
    pub fn plan(&self) -> StageGraph {
        StageGraph::plan(&self.config, &self.out)
    }

    /// This invocation's state: the graph, what `--force` redoes, nothing read yet.
    fn context<'a>(&'a self, log: &'a dyn Fn(&str)) -> Ctx<'a> {
        // A Python environment's workers read its config when they make it.
        if let Some(env) = &self.config.env {
            demo_score_sim::python_env::set_config(&self.config.task, env.clone());
        }
        let graph = self.plan();
        let forced = graph.forced(&self.force);
        Ctx {
            p: self,
            graph,
            forced,
            log,
            timings: BTreeMap::new(),
            cpu: BTreeMap::new(),
            demos: None,
            rollouts: BTreeMap::new(),
        }
    }

    /// A valid config, and a run folder that overlaps none of the inputs.
    fn check_inputs(&self) -> Result<()> {
        self.config.validate()?;
        let mut inputs: Vec<(&str, &Path)> = self
            .config_files
            .iter()
            .map(|(f, p)| (f.as_str(), p.as_path()))
            .collect();
        if let Some(d) = &self.config.demos {
            inputs.push(("--demos", d));
        }
        atomic::refuse_overlap("--out", &self.out, &inputs)?;
        Ok(())
    }

    /// Run every node not already done; returns each method's result.
    /// `log` receives one line per event (the CLI prints it).
    pub fn run(&self, log: &dyn Fn(&str)) -> Result<Vec<MethodResult>> {
        self.check_inputs()?;
        let out = self.out.as_path();
        let _lock = atomic::OutputLock::acquire(out)?;
        std::fs::create_dir_all(out)
            .map_err(|e| Error::runtime(format!("creating {}: {e}", out.display())))?;
        for stale in atomic::clean_stale(out) {
            log(&format!(
                "removed {}, left by a killed run",
                stale.display()
            ));
        }
        let mut ctx = self.context(log);
        let started = Instant::now();
        let nodes = ctx.graph.nodes.clone();
        let mut results = Vec::new();
        for node in &nodes {
            if ctx.forced.contains(&node.id) {
                clear(node)?;
            }
            if let Some(r) = ctx.execute(node, started)? {
                results = r;
            }
        }
        Ok(results)
    }

    /// Run one node of the graph, as a cluster executor's task does: its
    /// upstream nodes must be done; a done node is skipped. Unlike [`run`],
    /// it locks only the node's own output and leaves the rest of the run
    /// folder alone, so that other nodes of the same run can run at the same
    /// time (on this machine or others sharing the folder). Returns the
    /// results when the node is the report.
    ///
    /// [`run`]: Pipeline::run
    pub fn run_node(&self, id: &str, log: &dyn Fn(&str)) -> Result<Option<Vec<MethodResult>>> {
        self.check_inputs()?;
        let out = self.out.as_path();
        std::fs::create_dir_all(out)
            .map_err(|e| Error::runtime(format!("creating {}: {e}", out.display())))?;
        let mut ctx = self.context(log);
        let node = ctx.graph.node(id).cloned().ok_or_else(|| {
            let ids: Vec<&str> = ctx.graph.nodes.iter().map(|n| n.id.as_str()).collect();
            Error::bad(format!(
                "--node {id}: no such node in this run's graph (its nodes: {})",
                ids.join(", ")
            ))
        })?;
        for up in &node.after {
            if let Some(u) = ctx.graph.node(up) {
                if !is_done(&ctx, u) {
                    return Err(Error::bad(format!(
                        "--node {id}: it runs after {up}, which is not done yet"
                    )));
                }
            }
        }
        // One process per node: a lock beside the node's output (its own
        // name, since the node's writers lock the output itself).
        let _lock = match node.outputs.first() {
            Some(o) if node.stage != Stage::Report => {
                let name = o.file_name().map(|n| n.to_string_lossy().into_owned());
                let stage = o.with_file_name(format!("{}.stage", name.unwrap_or_default()));
                Some(atomic::OutputLock::acquire_within(
                    &stage,
                    std::time::Duration::from_secs(15),
                )?)
            }
            _ => None,
        };
        if ctx.forced.contains(&node.id) {
            clear(&node)?;
        }
        if node.stage == Stage::Report {
            // Each node ran in its own process: its timing is in its sidecar.
            for n in &ctx.graph.nodes {
                if let Ok(t) = crate::results::read_json::<NodeTiming>(&self.timing_path(&n.id)) {
                    ctx.timings.insert(n.id.clone(), t.wall_seconds);
                    ctx.cpu.insert(n.id.clone(), t.cpu_seconds);
                }
            }
        }
        let r = ctx.execute(&node, Instant::now())?;
        if let (Some(wall), Some(cpu)) = (ctx.timings.get(&node.id), ctx.cpu.get(&node.id)) {
            let timing = NodeTiming {
                wall_seconds: *wall,
                cpu_seconds: *cpu,
            };
            write_json(&self.timing_path(&node.id), &timing)?;
        }
        Ok(r)
    }

    /// Where a node run on its own (`--node`) leaves its wall and CPU
    /// seconds for the report's `run.json`.
    fn timing_path(&self, id: &str) -> PathBuf {
        self.out
            .join(".node-timings")
            .join(format!("{}.json", id.replace('/', "__")))
    }
}

/// One node's wall and CPU seconds, left by `--node` for the report.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct NodeTiming {
    wall_seconds: f64,
    cpu_seconds: f64,
}

impl Ctx<'_> {
    /// Run `node` unless it is done; the report returns the results.
    fn execute(&mut self, node: &StageNode, started: Instant) -> Result<Option<Vec<MethodResult>>> {
        if node.stage != Stage::Report && is_done(self, node) {
            (self.log)(&format!("{}: done, skipped", node.id));
            return Ok(None);
        }
        let t = Instant::now();
        let cpu0 = cpu_seconds();
        match &node.job {
            Job::CollectDemos {
                task,
                mixture,
                seed,
            } => self.collect_demos(task, mixture, *seed, &node.outputs[0])?,
            Job::UseDemos { .. } => {}
            Job::TrainBase { checkpoints } => self.train_base(checkpoints)?,
            Job::RollOut {
                step,
                episodes,
                seed,
            } => self.roll_out(*step, *episodes, *seed, &node.outputs[0])?,
            Job::Curate { curation } => self.curate(*curation, &node.outputs[0])?,
            Job::Train { method } => self.train_method(*method)?,
            Job::Evaluate {
                method,
                episodes,
                seed,
            } => self.evaluate(*method, *episodes, *seed)?,
            Job::Report => return Ok(Some(self.report(started)?)),
        }
        self.timings
            .insert(node.id.clone(), t.elapsed().as_secs_f64());
        self.cpu.insert(node.id.clone(), cpu_seconds() - cpu0);
        Ok(None)
    }
}

/// This process's CPU time so far, user + system, in seconds.
fn cpu_seconds() -> f64 {
    // SAFETY: getrusage writes into the zeroed struct it is given.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return f64::NAN;
    }
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(u.ru_utime) + t(u.ru_stime)
}

fn remove(p: &Path) -> Result<()> {
    let r = if p.is_dir() {
        std::fs::remove_dir_all(p)
    } else if p.exists() {
        std::fs::remove_file(p)
    } else {
        Ok(())
    };
    r.map_err(|e| Error::runtime(format!("removing {}: {e}", p.display())))
}

/// Remove a forced node's outputs (never a user's input: `UseDemos` has none).
fn clear(node: &StageNode) -> Result<()> {
    if node.stage == Stage::Report {
        return Ok(());
    }
    node.outputs.iter().try_for_each(|p| remove(p))
}

fn is_done(ctx: &Ctx, node: &StageNode) -> bool {
    let cfg = &ctx.p.config;
    match &node.job {
        Job::UseDemos { .. } => true,
        Job::CollectDemos { .. } | Job::RollOut { .. } => node.outputs[0].exists(),
        Job::TrainBase { .. } | Job::Train { .. } => {
            let run = &node.outputs[0];
            let record = run.join(TRAIN_RECORD);
            let untrained = read_json::<TrainRecord>(&record).is_ok_and(|r| r.untrained.is_some());
            let steps = match node.job {
                Job::TrainBase { .. } => cfg.steps,
                _ => cfg.retrain_steps(),
            };
            record.is_file() && (untrained || saved_checkpoints(run).last() == Some(&steps))
        }
        Job::Curate { .. } => curation_complete(&node.outputs[0]),
        Job::Evaluate { .. } => node.outputs[0].is_file(),
        Job::Report => false,
    }
}

/// A curation folder is written whole (atomically), so its `scores.csv`
/// beside `scores.json`, and `demos/` where it kept any, show it was written
/// here. A lone `scores.json` is a committed record (the evidence runs track
/// it) whose datasets are on another machine: the curation reruns (same
/// seed, same scores) rather than training on a folder that is not there.
fn curation_complete(dir: &Path) -> bool {
    let Ok(s) = ScoresFile::read(&dir.join("scores.json")) else {
        return false;
    };
    dir.join("scores.csv").is_file() && (s.summary.demos_kept == 0 || dir.join("demos").is_dir())
}

fn has_both_outcomes(d: &Dataset) -> bool {
    let ok = d.episodes.iter().filter(|e| e.success == Some(1.0)).count();
    ok > 0 && ok < d.episodes.len()
}

/// What a method's policy trains on.
struct TrainingSet {
    /// The episodes.
    data: Dataset,
    /// Per episode, per frame: its loss weight (`None`: every frame 1).
    frame_weights: Option<Vec<Vec<f32>>>,
    /// Demos kept per strategy, (kept, total), as the results report them.
    kept: BTreeMap<String, (usize, usize)>,
    /// Rollouts added to the demos.
    rollouts_used: usize,
    /// The policy sees each episode's success flag (return-conditioned).
    success_conditioned: bool,
}

impl TrainingSet {
    /// Every demo, unweighted.
    fn demos(demos: Dataset) -> TrainingSet {
        TrainingSet {
            kept: crate::training_sets::kept_per_strategy(&demos, None),
            data: demos,
            frame_weights: None,
            rollouts_used: 0,
            success_conditioned: false,
        }
    }

    /// Every demo and the `extra` rollout episodes.
    fn demos_plus<'d>(
        demos: &'d Dataset,
        extra: impl Iterator<Item = &'d Dataset>,
        success_conditioned: bool,
    ) -> Result<TrainingSet> {
        let mut parts = vec![demos];
        parts.extend(extra);
        let data = crate::training_sets::combine(&parts)?;
        Ok(TrainingSet {
            rollouts_used: data.episodes.len() - demos.episodes.len(),
            kept: crate::training_sets::kept_per_strategy(demos, None),
            data,
            frame_weights: None,
            success_conditioned,
        })
    }

    /// The demos at `picks`.
    fn picked(demos: &Dataset, picks: &[usize]) -> TrainingSet {
        use crate::training_sets as ts;
        let w = ts::pick_weights(demos.episodes.len(), picks);
        TrainingSet {
            kept: ts::kept_per_strategy(demos, Some(&w)),
            data: ts::subset(demos, picks),
            frame_weights: None,
            rollouts_used: 0,
            success_conditioned: false,
        }
    }

    /// No episode, or none with any weight.
    fn is_empty(&self) -> bool {
        self.data.episodes.is_empty()
            || self
                .frame_weights
                .as_ref()
                .is_some_and(|w| w.iter().flatten().all(|&x| x == 0.0))
    }
}

/// A method's training set, or why it has none.
enum Built {
    Set(Box<TrainingSet>),
    Untrained {
        why: String,
        kept: BTreeMap<String, (usize, usize)>,
    },
}

/// A curation that kept no demos: nothing to train.
fn kept_nothing(dir: &Path, s: &ScoresFile) -> Built {
    Built::Untrained {
        why: format!(
            "Demo-SCORE kept no demos (see {})",
            dir.join("scores.json").display()
        ),
        kept: s.summary.kept_per_strategy(),
    }
}

/// The kept demos and some of the kept successful rollouts: the last
/// checkpoint's only, every one at a quarter of a demo's weight, or those
/// scoring above the kept demos' median (the rollout studies).
fn kept_demos_and_some_rollouts(
    td: TrainingData,
    dir: &Path,
    s: &ScoresFile,
) -> Result<TrainingSet> {
    use crate::training_sets as ts;
    let kept_demos = data::open(&dir.join("demos"), &ReadOptions::default())?;
    let mut kept_scores: Vec<f32> = s.demos.iter().filter(|d| d.keep).map(|d| d.score).collect();
    kept_scores.sort_by(f32::total_cmp);
    let median = kept_scores
        .get(kept_scores.len() / 2)
        .copied()
        .unwrap_or(0.0);
    let last = s.summary.rollouts.len().saturating_sub(1);
    let chosen: Vec<&demo_score_curate::summary::RolloutRow> = s
        .successful_rollouts
        .iter()
        .filter(|r| r.keep)
        .filter(|r| td != TrainingData::KeptDemosAndLastRollouts || r.set == last)
        .filter(|r| td != TrainingData::KeptDemosAndStrictRollouts || r.score > median)
        .collect();
    let mut parts_owned: Vec<Dataset> = Vec::new();
    for (si, info) in s.summary.rollouts.iter().enumerate() {
        let picks: Vec<usize> = chosen
            .iter()
            .filter(|r| r.set == si)
            .map(|r| r.episode)
            .collect();
        if picks.is_empty() {
            continue;
        }
        let set = data::open(Path::new(&info.path), &ReadOptions::default())?;
        parts_owned.push(ts::subset(&set, &picks));
    }
    let mut parts = vec![&kept_demos];
    parts.extend(parts_owned.iter());
    let data = ts::combine(&parts)?;
    let demos_n = kept_demos.episodes.len();
    // Light: the rollouts' frames count a quarter of a demo's.
    let frame_weights = (td == TrainingData::KeptDemosAndLightRollouts).then(|| {
        data.episodes
            .iter()
            .enumerate()
            .map(|(i, e)| vec![if i < demos_n { 1.0 } else { 0.25 }; e.len])
            .collect::<Vec<_>>()
    });
    Ok(TrainingSet {
        rollouts_used: data.episodes.len() - demos_n,
        data,
        frame_weights,
        kept: s.summary.kept_per_strategy(),
        success_conditioned: false,
    })
}

impl Ctx<'_> {
    fn cfg(&self) -> &PipelineConfig {
        &self.p.config
    }

    fn path(&self, id: &str) -> PathBuf {
        self.p.out.join(id)
    }

    fn demos_path(&self) -> PathBuf {
        self.cfg()
            .demos
            .clone()
            .unwrap_or_else(|| self.path("demos"))
    }

    fn demos(&mut self) -> Result<&Dataset> {
        if self.demos.is_none() {
            self.demos = Some(data::open(&self.demos_path(), &ReadOptions::default())?);
        }
        Ok(self.demos.as_ref().expect("read above"))
    }

    fn rollout_steps(&self) -> Vec<usize> {
        self.graph
            .nodes
            .iter()
            .filter_map(|n| match n.job {
                Job::RollOut { step, .. } => Some(step),
                _ => None,
            })
            .collect()
    }

    /// Read every base checkpoint's rollouts from disk, once per invocation.
    fn load_rollouts(&mut self) -> Result<()> {
        for step in self.rollout_steps() {
            if let std::collections::btree_map::Entry::Vacant(e) = self.rollouts.entry(step) {
                let p = self.p.out.join(crate::stage::rollouts_id(step));
                e.insert(data::open(&p, &ReadOptions::default())?);
            }
        }
        Ok(())
    }

    /// The rollout sets of every base checkpoint, in step order (after
    /// [`Ctx::load_rollouts`]), borrowed rather than copied.
    fn rollout_sets(&self) -> Vec<(usize, PathBuf, &Dataset)> {
        self.rollout_steps()
            .into_iter()
            .map(|s| {
                (
                    s,
                    self.path(&crate::stage::rollouts_id(s)),
                    &self.rollouts[&s],
                )
            })
            .collect()
    }

    fn collect_demos(&mut self, task: &str, mixture: &str, seed: u64, out: &Path) -> Result<()> {
        let items = collect::parse_strategies(mixture)?;
        let counts = collect::resolve_counts(&items, None)?;
        (self.log)(&format!("demos: collecting {mixture} on {task}"));
        let ds = collect::collect(task, &counts, seed, &|_, _| {})?;
        data::write_new(&ds, Format::LeRobot, out)?;
        Ok(())
    }

    fn request(
        &self,
        steps: usize,
        checkpoints: Vec<usize>,
        success_flag: bool,
        init_from: Option<PathBuf>,
    ) -> Result<TrainRequest> {
        Ok(TrainRequest {
            config: self.cfg().policy()?,
            steps,
            checkpoints,
            obs_keys: self.cfg().obs_keys(),
            action_key: demo_score_data::keys::ACTION.into(),
            seed: self.cfg().seed,
            success_flag,
            init_from,
        })
    }

    /// Train (or resume) into `run`; returns the seconds of training, summed
    /// with what earlier invocations recorded for a run that was already
    /// complete.
    fn train_run(
        &mut self,
        ds: &Dataset,
        req: &TrainRequest,
        run: &Path,
        weights: Option<&[Vec<f32>]>,
        what: &str,
    ) -> Result<f64> {
        if saved_checkpoints(run).last() == Some(&req.steps) {
            (self.log)(&format!("{what}: trained already"));
            let earlier = read_json::<TrainRecord>(&run.join(TRAIN_RECORD))
                .map(|r| r.seconds)
                .or_else(|_| {
                    read_json::<serde_json::Value>(&run.join(TRAIN_SECONDS_OLD))
                        .map(|v| v["seconds"].as_f64().unwrap_or(0.0))
                })
                .unwrap_or(0.0);
            return Ok(earlier);
        }
        tch::set_num_threads(self.cfg().training_threads() as i32);
        // What earlier (killed) invocations spent reaching the checkpoint this
        // one resumes from, scaled from the last time they recorded.
        let partial_path = run.join(TRAIN_PARTIAL);
        let resumed_from = saved_checkpoints(run).last().copied().unwrap_or(0);
        let earlier = match read_json::<PartialTime>(&partial_path) {
            Ok(p) if resumed_from > 0 && p.step > 0 => {
                p.seconds * resumed_from.min(p.step) as f64 / p.step as f64
            }
            _ => 0.0,
        };
        (self.log)(&format!(
            "{what}: training {} ({}) on {} episodes for {} steps{}",
            self.cfg().policy,
            self.cfg().preset,
            ds.episodes.len(),
            req.steps,
            if resumed_from > 0 {
                format!(", resuming at step {resumed_from}")
            } else {
                String::new()
            }
        ));
        // A policy that sees a camera trains on the task's own rendering of
        // each frame's observation, as its rollouts render them.
        let mut frames = crate::rollout::training_frames(
            &req.config,
            &self.cfg().task,
            ds,
            Some(&self.path("frames")),
        )
        .map_err(Error::bad)?;
        let t = Instant::now();
        let log = self.log;
        train_seeing(
            ds,
            req,
            run,
            weights,
            frames
                .as_mut()
                .map(|f| f as &mut dyn demo_score_data::FrameSource),
            tch::Device::cuda_if_available(),
            &mut |p| {
                if p.step % 500 == 0 || p.step == p.steps {
                    let seconds = earlier + t.elapsed().as_secs_f64();
                    // Best effort: a failed write only loses a time figure.
                    let _ = write_json(
                        &partial_path,
                        &PartialTime {
                            step: p.step,
                            seconds,
                        },
                    );
                }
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
        Ok(earlier + t.elapsed().as_secs_f64())
    }

    fn train_base(&mut self, checkpoints: &[usize]) -> Result<()> {
        let run = self.path("base");
        let req = self.request(self.cfg().steps, checkpoints.to_vec(), false, None)?;
        let demos = self.demos()?.clone();
        let seconds = self.train_run(&demos, &req, &run, None, "base")?;
        write_json(
            &run.join(TRAIN_RECORD),
            &TrainRecord {
                train_episodes: demos.episodes.len(),
                demos_kept_per_strategy: crate::training_sets::kept_per_strategy(&demos, None),
                rollouts_used: 0,
                seconds,
                untrained: None,
            },
        )
    }

    fn roll_out(&mut self, step: usize, episodes: usize, seed: u64, out: &Path) -> Result<()> {
        let dir = checkpoint_path(&self.path("base"), Some(step)).map_err(Error::runtime)?;
        let rendered = crate::rollout::camera_frames_rendered();
        let played = rollouts(
            &dir,
            &self.cfg().task,
            episodes,
            seed,
            &format!("step_{step}"),
            &|_, _| {},
        )
        .map_err(Error::runtime)?;
        if let Some(note) = crate::rollout::rendering_note(rendered) {
            (self.log)(&note);
        }
        let ds = &played.dataset;
        let ok = ds
            .episodes
            .iter()
            .filter(|e| e.success == Some(1.0))
            .count();
        (self.log)(&format!(
            "rollouts of step {step}: {ok}/{} succeeded{}",
            ds.episodes.len(),
            lost_note(&played, episodes)
        ));
        log_incidents(self.log, &played);
        // Beside the rollouts, when any: what interrupted which episode.
        let sidecar = out.with_file_name(format!(
            "{}.incidents.json",
            out.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        ));
        if !played.incidents.is_empty() {
            write_json(&sidecar, &played.incidents)?;
        }
        // Not cached: the stages after this one read the rollouts back from
        // disk, so their scores.json names the folders (as on a resumed run).
        data::write_new(ds, Format::LeRobot, out)?;
        Ok(())
    }

    /// A checkpoint whose rollouts all failed (or all succeeded) cannot train
    /// or validate a success classifier: it is left out.
    fn curate(&mut self, curation: crate::method::Curation, out: &Path) -> Result<()> {
        self.load_rollouts()?;
        let demos = self.demos()?.clone();
        let sets = self.rollout_sets();
        let usable: Vec<(usize, PathBuf, &Dataset)> = sets
            .into_iter()
            .filter(|(_, _, d)| has_both_outcomes(d))
            .collect();
        if usable.len() < 2 {
            return Err(Error::runtime(format!(
                "only {} checkpoint(s) have both successful and failed rollouts; Demo-SCORE needs 2 \
                 (train longer, or roll out more episodes per checkpoint)",
                usable.len()
            )));
        }
        let used = if curation.last_checkpoint_only() {
            &usable[usable.len() - 1..]
        } else {
            &usable[..]
        };
        // The "rollouts needed" ablation: a seeded subsample per checkpoint,
        // of which the sets with both outcomes are used.
        let subsampled: Vec<(usize, PathBuf, Dataset)> = match curation.rollouts_per_checkpoint() {
            Some(k) => used
                .iter()
                .map(|(step, p, d)| {
                    let picks =
                        crate::training_sets::random_picks(d, k, self.cfg().seed ^ *step as u64);
                    (*step, p.clone(), crate::training_sets::subset(d, &picks))
                })
                .filter(|(_, _, d)| has_both_outcomes(d))
                .collect(),
            None => Vec::new(),
        };
        let used: Vec<(usize, PathBuf, &Dataset)> = if curation.rollouts_per_checkpoint().is_some()
        {
            if subsampled.len() < 2 {
                return Err(Error::runtime(format!(
                    "{}: only {} checkpoint(s) keep both outcomes in their subsample; the ablation needs 2",
                    curation.dir_name(),
                    subsampled.len()
                )));
            }
            subsampled
                .iter()
                .map(|(s, p, d)| (*s, p.clone(), d))
                .collect()
        } else {
            used.to_vec()
        };
        let cfg = curation.config(&self.cfg().curate_config());
        let named: Vec<RolloutSet> = used
            .iter()
            .map(|(_, p, d)| RolloutSet {
                name: p.display().to_string(),
                data: d,
            })
            .collect();
        (self.log)(&format!(
            "curate {}: {} rollout sets",
            curation.dir_name(),
            named.len()
        ));
        let advice = demo_score_curate::readiness::check(&named).advice;
        // The one entry point `curate` and the Python package use: the
        // stability measurement and the other scorers come with it.
        let probe = crate::policy_probe::BaseProbe::if_needed(&self.path("base"), &cfg)?;
        let r = demo_score_curate::job::curate_sets(
            &demos,
            &named,
            false,
            &cfg,
            probe
                .as_ref()
                .map(|p| p as &dyn demo_score_curate::scorers::PolicyProbe),
            &|_| {},
        )?;
        // Few of a checkpoint's minority outcome moved keep sets between
        // draws of rollouts on ALOHA insertion and did not on gap-reach: where
        // the run measured its own stability, that decides whether the advice
        // to collect more stands.
        match r.stability.as_ref().filter(|_| !advice.is_empty()) {
            Some(st) if st.stable => (self.log)(&format!(
                "curate {}: {} rollout set(s) have fewer than {} of their minority outcome, yet the keep set is stable over {} subsamples of {:.0}% of the rollouts ({:.1}% agreement): these rollouts sufficed",
                curation.dir_name(),
                advice.len(),
                demo_score_curate::readiness::FEW_OUTCOMES,
                st.draws,
                100.0 * st.fraction,
                100.0 * st.agreement
            )),
            measured => {
                for a in &advice {
                    (self.log)(&format!("curate {}: advice: {a}", curation.dir_name()));
                }
                if let Some(st) = measured {
                    (self.log)(&format!(
                        "curate {}: and the keep set moves between rollout subsamples ({:.1}% agreement over {} draws)",
                        curation.dir_name(),
                        100.0 * st.agreement,
                        st.draws
                    ));
                }
            }
        }
        let w = write_outputs(
            out,
            &demos,
            &named,
            false,
            &r,
            &cfg,
            &OutputOptions {
                dry_run: false,
                report: false,
            },
        )?;
        let s = &w.summary;
        (self.log)(&format!(
            "curate {}: γ = {:.3}, kept {} / {} demos, {} / {} successful rollouts (median distance to the demos {})",
            curation.dir_name(),
            s.gamma,
            s.demos_kept,
            s.demos_total,
            s.successful_rollouts_kept,
            s.successful_rollouts,
            s.kept_rollouts_distance_to_demos
                .map(|d| format!("{d:.2}"))
                .unwrap_or_else(|| "—".into())
        ));
        (self.log)(&format!(
            "curate {}: {}",
            curation.dir_name(),
            r.signal.line()
        ));
        if let Some(w) = &s.warning {
            (self.log)(&format!("warning: {w}"));
        }
        Ok(())
    }

    fn train_method(&mut self, m: Method) -> Result<()> {
        let run = self.path(&StageGraph::run_id(m));
        let set = match self.training_set(m)? {
            Built::Set(set) => *set,
            Built::Untrained { why, kept } => return self.record_untrained(m, &run, why, kept),
        };
        // A control sized by a curation that kept nothing (random, length) has
        // nothing to train either.
        if set.is_empty() {
            let why = format!("{m}'s training set is empty");
            return self.record_untrained(m, &run, why, set.kept);
        }
        let base_last = checkpoint_path(&self.path("base"), None).map_err(Error::runtime)?;
        let init = (self.cfg().retrain == Retrain::Finetune && !m.success_conditioned())
            .then_some(base_last);
        let steps = self.cfg().retrain_steps();
        let flag = set.success_conditioned;
        let req = self.request(steps, vec![steps], flag, if flag { None } else { init })?;
        let seconds = self.train_run(
            &set.data,
            &req,
            &run,
            set.frame_weights.as_deref(),
            m.name(),
        )?;
        write_json(
            &run.join(TRAIN_RECORD),
            &TrainRecord {
                train_episodes: set.data.episodes.len(),
                demos_kept_per_strategy: set.kept,
                rollouts_used: set.rollouts_used,
                seconds,
                untrained: None,
            },
        )
    }

    /// What method `m`'s policy trains on, from the run's demos, rollouts
    /// and curation.
    fn training_set(&mut self, m: Method) -> Result<Built> {
        use crate::training_sets as ts;
        let demos = self.demos()?.clone();
        let curation = match m.curation() {
            Some(c) => {
                let dir = self.path(&format!("curate/{}", c.dir_name()));
                let scores = ScoresFile::read(&dir.join("scores.json"))?;
                Some((dir, scores))
            }
            None => None,
        };
        let curated = || {
            curation
                .as_ref()
                .ok_or_else(|| Error::runtime(format!("{m}: its curation is missing")))
        };
        let set = match m.training_data() {
            TrainingData::AllDemos => TrainingSet::demos(demos),
            TrainingData::DemosAndSuccessfulRollouts => {
                self.load_rollouts()?;
                let successes: Vec<Dataset> = self
                    .rollout_sets()
                    .iter()
                    .map(|(_, _, d)| ts::successes(d))
                    .collect();
                TrainingSet::demos_plus(&demos, successes.iter(), false)?
            }
            TrainingData::DemosAndRolloutsConditioned => {
                let mut flagged = demos.clone();
                for e in &mut flagged.episodes {
                    e.success = Some(1.0);
                }
                self.load_rollouts()?;
                let sets = self.rollout_sets();
                let mut set =
                    TrainingSet::demos_plus(&flagged, sets.iter().map(|(_, _, s)| *s), true)?;
                set.kept = ts::kept_per_strategy(&demos, None);
                set
            }
            TrainingData::LossWeightedDemos => self.loss_weighted(m, demos)?,
            TrainingData::KeptWindows => {
                let (_, s) = curated()?;
                let frames = ts::window_weights(&demos, s.kept_windows.as_deref().unwrap_or(&[]));
                TrainingSet {
                    kept: ts::kept_windows_per_strategy(&demos, &frames),
                    frame_weights: Some(frames),
                    ..TrainingSet::demos(demos)
                }
            }
            TrainingData::RandomDemos | TrainingData::ShortestDemos => {
                let (_, s) = curated()?;
                let k = s.summary.demos_kept;
                let picks = if m.training_data() == TrainingData::RandomDemos {
                    ts::random_picks(&demos, k, self.cfg().seed)
                } else {
                    ts::shortest_picks(&demos, k)
                };
                TrainingSet::picked(&demos, &picks)
            }
            TrainingData::ReliableStrategyDemos => {
                let task = demo_score_sim::tasks()
                    .into_iter()
                    .find(|t| t.name == self.cfg().task)
                    .ok_or_else(|| {
                        Error::bad(format!("oracle: unknown task {}", self.cfg().task))
                    })?;
                let reliable: Vec<&str> = task
                    .strategies
                    .iter()
                    .filter(|s| s.reliable)
                    .map(|s| s.name)
                    .collect();
                TrainingSet::picked(&demos, &ts::reliable_picks(&demos, &reliable)?)
            }
            TrainingData::KeptDemos | TrainingData::KeptDemosAndRollouts => {
                let (dir, s) = curated()?;
                if s.summary.demos_kept == 0 {
                    return Ok(kept_nothing(dir, s));
                }
                // Algorithm 1 retrains on kept demos + kept successful rollouts;
                // `demo-score-demos` is the ablation without the rollouts.
                let folder = if m.training_data() == TrainingData::KeptDemos {
                    "demos"
                } else {
                    "demos_plus_rollouts"
                };
                let data = data::open(&dir.join(folder), &ReadOptions::default())?;
                let kept = s.summary.kept_per_strategy();
                let kept_demos: usize = kept.values().map(|v| v.0).sum();
                TrainingSet {
                    rollouts_used: data.episodes.len().saturating_sub(kept_demos),
                    data,
                    frame_weights: None,
                    kept,
                    success_conditioned: false,
                }
            }
            TrainingData::KeptDemosAndLastRollouts
            | TrainingData::KeptDemosAndLightRollouts
            | TrainingData::KeptDemosAndStrictRollouts => {
                let (dir, s) = curated()?;
                if s.summary.demos_kept == 0 {
                    return Ok(kept_nothing(dir, s));
                }
                kept_demos_and_some_rollouts(m.training_data(), dir, s)?
            }
        };
        Ok(Built::Set(Box::new(set)))
    }

    /// The demos, each weighted by the base policy's loss on it (computed
    /// once per run and kept beside the trainings).
    fn loss_weighted(&mut self, m: Method, demos: Dataset) -> Result<TrainingSet> {
        use crate::training_sets as ts;
        let losses_path = self.path("train").join("loss-weight.losses.json");
        if self.forced.contains(&format!("train/{m}")) {
            remove(&losses_path)?;
        }
        let losses: Vec<f64> = if losses_path.exists() {
            read_json(&losses_path)?
        } else {
            let base_last = checkpoint_path(&self.path("base"), None).map_err(Error::runtime)?;
            let l = episode_losses(
                &demos,
                &base_last,
                8,
                self.cfg().seed,
                tch::Device::cuda_if_available(),
            )?;
            write_json(&losses_path, &l)?;
            l
        };
        let w = ts::loss_weights(&losses);
        let frames: Vec<Vec<f32>> = demos
            .episodes
            .iter()
            .zip(&w)
            .map(|(e, &w)| vec![w; e.len])
            .collect();
        Ok(TrainingSet {
            kept: ts::kept_per_strategy(&demos, Some(&w)),
            frame_weights: Some(frames),
            ..TrainingSet::demos(demos)
        })
    }

    fn record_untrained(
        &mut self,
        m: Method,
        run: &Path,
        why: String,
        kept: BTreeMap<String, (usize, usize)>,
    ) -> Result<()> {
        (self.log)(&format!(
            "{m}: {why}: nothing to train; its evaluation counts every episode as a failure"
        ));
        std::fs::create_dir_all(run)
            .map_err(|e| Error::runtime(format!("creating {}: {e}", run.display())))?;
        write_json(
            &run.join(TRAIN_RECORD),
            &TrainRecord {
                train_episodes: 0,
                demos_kept_per_strategy: kept,
                rollouts_used: 0,
                seconds: 0.0,
                untrained: Some(why),
            },
        )
    }

    fn evaluate(&mut self, m: Method, episodes: usize, seed: u64) -> Result<()> {
        let t = Instant::now();
        let run = self.path(&StageGraph::run_id(m));
        let record: Option<TrainRecord> = read_json(&run.join(TRAIN_RECORD)).ok();
        if let Some(why) = record.and_then(|r| r.untrained) {
            (self.log)(&format!("{m}: success 0.0% ({why}: no policy)"));
            return write_json(
                &self.path(&format!("eval/{m}.json")),
                &EvalRecord {
                    method: m,
                    success: wilson90(0, episodes),
                    seconds: 0.0,
                    interval: "90% Wilson score".into(),
                    outcomes: vec![false; episodes],
                    incidents: Vec::new(),
                },
            );
        }
        let dir = checkpoint_path(&run, None).map_err(Error::runtime)?;
        let rendered = crate::rollout::camera_frames_rendered();
        let played = rollouts(&dir, &self.cfg().task, episodes, seed, "eval", &|_, _| {})
            .map_err(Error::runtime)?;
        if let Some(note) = crate::rollout::rendering_note(rendered) {
            (self.log)(&note);
        }
        log_incidents(self.log, &played);
        let ds = &played.dataset;
        // Aligned with the evaluation seeds (a lost episode: false, and
        // left out of the rate, which is over the episodes played).
        let mut outcomes = vec![false; episodes];
        for e in &ds.episodes {
            if let Some(o) = outcomes.get_mut(e.source_index as usize) {
                *o = e.success == Some(1.0);
            }
        }
        let ok = outcomes.iter().filter(|&&o| o).count();
        let r = wilson90(ok, ds.episodes.len());
        // Kept for the report's view of the final policy's states.
        data::write_new(ds, Format::LeRobot, &self.path(&format!("eval/{m}")))?;
        (self.log)(&format!(
            "{m}: success {:.1}% [{:.1}, {:.1}]{}",
            100.0 * r.rate,
            100.0 * r.ci90_low,
            100.0 * r.ci90_high,
            lost_note(&played, episodes)
        ));
        write_json(
            &self.path(&format!("eval/{m}.json")),
            &EvalRecord {
                method: m,
                success: r,
                seconds: t.elapsed().as_secs_f64(),
                interval: "90% Wilson score".into(),
                outcomes,
                incidents: played.incidents.clone(),
            },
        )
    }

    /// This invocation's methods' results, read back from their records.
    fn method_results(&self) -> Result<Vec<MethodResult>> {
        let mut out = Vec::new();
        for &m in &self.cfg().methods {
            let train: TrainRecord =
                read_json(&self.path(&StageGraph::run_id(m)).join(TRAIN_RECORD))?;
            let eval: EvalRecord = read_json(&self.path(&format!("eval/{m}.json")))?;
            out.push(MethodResult {
                method: m,
                success: eval.success,
                train_episodes: train.train_episodes,
                demos_kept_per_strategy: train.demos_kept_per_strategy,
                rollouts_used: train.rollouts_used,
                train_seconds: train.seconds,
                eval_seconds: eval.seconds,
                episode_incidents: eval.incidents,
            });
        }
        Ok(out)
    }

    fn report(&mut self, started: Instant) -> Result<Vec<MethodResult>> {
        let out = self.p.out.clone();
        self.load_rollouts()?;
        let demos = self.demos()?.clone();
        let sets = self.rollout_sets();
        let rates: Vec<CheckpointRollouts> = sets
            .iter()
            .map(|(step, _, d)| CheckpointRollouts {
                step: *step,
                successes: d.episodes.iter().filter(|e| e.success == Some(1.0)).count(),
                episodes: d.episodes.len(),
            })
            .collect();
        let mut warnings = Vec::new();
        let total_ok: usize = rates.iter().map(|r| r.successes).sum();
        let total: usize = rates.iter().map(|r| r.episodes).sum();
        if total > 0 && (total_ok as f64) < 0.05 * total as f64 {
            warnings.push(format!("only {total_ok}/{total} rollouts succeeded: the base policy is undertrained, and a classifier of success learned from so few successes can invert (keep the unreliable demos); train longer before trusting the scores"));
        }
        if total > 0 && (total_ok as f64) > 0.95 * total as f64 {
            warnings.push(format!("{total_ok}/{total} rollouts succeeded: with almost no failures there is little for Demo-SCORE to learn from"));
        }
        for (_, p, d) in &sets {
            if !has_both_outcomes(d) {
                let ok = d.episodes.iter().filter(|e| e.success == Some(1.0)).count();
                warnings.push(format!(
                    "{}: {ok}/{} successes, left out of curation (a classifier needs both outcomes)",
                    p.display(),
                    d.episodes.len()
                ));
            }
        }
        for w in &warnings {
            (self.log)(&format!("warning: {w}"));
        }
        // Do the scores mostly track episode length? (Curation audits find many do.)
        let mut correlations: BTreeMap<String, Option<f64>> = BTreeMap::new();
        let curations: BTreeSet<crate::method::Curation> = self
            .cfg()
            .methods
            .iter()
            .filter_map(|m| m.curation())
            .collect();
        for c in curations {
            let path = self.path(&format!("curate/{}/scores.json", c.dir_name()));
            if let Ok(s) = ScoresFile::read(&path) {
                let score: Vec<f64> = s.demos.iter().map(|d| d.score as f64).collect();
                let length: Vec<f64> = s.demos.iter().map(|d| d.length as f64).collect();
                correlations.insert(
                    c.dir_name().to_string(),
                    crate::training_sets::spearman(&score, &length),
                );
            }
        }
        let earlier = earlier_record(&out, self.cfg())?;
        let keep_earlier = self.p.force.is_empty();
        let results =
            with_earlier_results(&out, self.method_results()?, keep_earlier, earlier.as_ref())?;
        let mut earlier_commits = Vec::new();
        let machine = crate::machine::Machine::this();
        if let Some(e) = earlier.as_ref().filter(|_| keep_earlier) {
            // Kept rows came from that invocation's base policy: the same
            // seed must give the same rollouts, or the rows do not belong
            // together.
            if e.rollouts_per_checkpoint != rates {
                let w = format!(
                    "the rollouts ({}) differ from those run.json recorded earlier ({}): the base policy did not reproduce, so the results kept from the earlier invocation came from another base policy",
                    successes_text(&rates),
                    successes_text(&e.rollouts_per_checkpoint)
                );
                let w = format!("{w} ({})", machine_note(e.machine.as_ref(), &machine));
                (self.log)(&format!("warning: {w}"));
                warnings.push(w);
            }
            for (c, rho) in &e.score_length_correlation {
                correlations.entry(c.clone()).or_insert(*rho);
            }
            earlier_commits = e.versions.earlier_commits.clone();
            let c = e
                .versions
                .commit
                .clone()
                .unwrap_or_else(|| "not recorded".into());
            if !earlier_commits.contains(&c) {
                earlier_commits.push(c);
            }
        }
        let cfg = self.cfg().clone();
        write_json(
            &out.join("results.json"),
            &RunResults {
                task: cfg.task.clone(),
                mixture: mixture_label(&cfg),
                interval: "90% Wilson score".into(),
                results: results.clone(),
            },
        )?;
        let rows: Vec<Row> = results
            .iter()
            .map(|r| Row {
                keys: vec![],
                result: r,
            })
            .collect();
        write_text(&out.join("results.csv"), &crate::results::csv_table(&rows)?)?;
        let heading = format!(
            "# {} — {}\n\n{} policy ({}), {} steps, {} checkpoints × {} rollouts (successes: {}), {} evaluation episodes, seed {}.",
            cfg.task,
            mixture_label(&cfg),
            cfg.policy,
            cfg.preset,
            cfg.steps,
            cfg.checkpoints,
            cfg.rollouts,
            successes_text(&rates),
            cfg.eval_episodes,
            cfg.seed
        );
        let mut md = markdown_table(&heading, &rows, &warnings);
        if results.iter().any(|r| r.method == Method::RECOMMENDED) {
            md.push_str(&format!("\n{}\n", Method::recommended_note()));
        }
        for (c, rho) in &correlations {
            md.push_str(&format!(
                "\nSpearman correlation of `{c}`'s demo scores with episode length: {}.\n",
                rho.map(|r| format!("{r:.3}"))
                    .unwrap_or_else(|| "undefined".into())
            ));
        }
        write_text(&out.join("results.md"), &md)?;
        write_json(
            &out.join("run.json"),
            &RunRecord {
                schema: RUN_RECORD_SCHEMA,
                config: cfg.clone(),
                versions: Versions {
                    demo_score: env!("CARGO_PKG_VERSION").into(),
                    libtorch: "2.13.0 (PyPI torch wheel)".into(),
                    commit: Some(env!("DEMO_SCORE_COMMIT").into()),
                    earlier_commits,
                },
                machine: Some(machine),
                seeds: Seeds {
                    demos: cfg.seed,
                    training: cfg.seed,
                    rollouts: "1e6·(step+1) + seed".into(),
                    evaluation: crate::stage::eval_seed(cfg.seed),
                },
                rollouts_per_checkpoint: rates,
                timings_seconds_this_invocation: self.timings.clone(),
                cpu_seconds_this_invocation: self.cpu.clone(),
                wall_seconds_this_invocation: started.elapsed().as_secs_f64(),
                warnings,
                score_length_correlation: correlations,
                results: results.clone(),
            },
        )?;
        let curated: BTreeMap<Method, PathBuf> = cfg
            .methods
            .iter()
            .filter_map(|m| {
                m.curation()
                    .map(|c| (*m, out.join("curate").join(c.dir_name())))
            })
            .collect();
        let set_data: Vec<(PathBuf, &Dataset)> = sets.into_iter().map(|(_, p, d)| (p, d)).collect();
        crate::report::write(&out, &demos, &set_data, &curated, &results, &cfg)?;
        Ok(results)
    }
}

/// "25, 45, 54, 61": successful rollouts per checkpoint.
fn successes_text(rates: &[CheckpointRollouts]) -> String {
    let s: Vec<String> = rates.iter().map(|r| r.successes.to_string()).collect();
    s.join(", ")
}

/// The demos' description in tables: the mixture, or the user's path.
fn mixture_label(cfg: &PipelineConfig) -> String {
    match &cfg.demos {
        Some(p) => p.display().to_string(),
        None => cfg.mixture.clone(),
    }
}

/// `run.json`: everything needed to know what this run was.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunRecord {
    /// The record's layout ([`RUN_RECORD_SCHEMA`] when written by this
    /// binary), so a binary meets a newer record with a clear error.
    #[serde(default = "schema_1")]
    pub schema: u32,
    /// The whole config.
    pub config: PipelineConfig,
    /// Tool and LibTorch versions.
    pub versions: Versions,
    /// The machine this invocation ran on (its CPU decides LibTorch's code
    /// paths, so whether a retrained stage reproduces); absent in runs
    /// recorded before it was.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub machine: Option<crate::machine::Machine>,
    /// How each stage was seeded.
    pub seeds: Seeds,
    /// Rollout success per base checkpoint.
    pub rollouts_per_checkpoint: Vec<CheckpointRollouts>,
    /// Seconds per node this invocation ran (skipped nodes are absent).
    pub timings_seconds_this_invocation: BTreeMap<String, f64>,
    /// CPU seconds (user + system, every thread of this process; an env
    /// worker process's own are not counted) per node this invocation ran:
    /// beside the wall seconds, how well a stage used the cores.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub cpu_seconds_this_invocation: BTreeMap<String, f64>,
    /// This invocation's wall time.
    pub wall_seconds_this_invocation: f64,
    /// Warnings about the rollouts.
    pub warnings: Vec<String>,
    /// Per curation: Spearman correlation of the demos' scores with their
    /// lengths (a score that mostly tracks length is no better than the
    /// `length` control).
    #[serde(default)]
    pub score_length_correlation: BTreeMap<String, Option<f64>>,
    /// The results table.
    pub results: Vec<MethodResult>,
}

/// Why a retrained base may differ, as far as the records tell.
fn machine_note(
    earlier: Option<&crate::machine::Machine>,
    this: &crate::machine::Machine,
) -> String {
    match earlier {
        None => format!(
            "the earlier machine was not recorded; this one: {}",
            this.describe()
        ),
        Some(e) if e.same_kernels(this) => format!(
            "the same instruction sets and kernel pins as the earlier machine ({}): the CPU does not explain it",
            this.describe()
        ),
        Some(e) => format!(
            "another machine: earlier {}, now {}; LibTorch's CPU kernels differ between them",
            e.describe(),
            this.describe()
        ),
    }
}

/// Versions recorded in run.json.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Versions {
    /// This tool.
    #[serde(rename = "demo-score")]
    pub demo_score: String,
    /// The LibTorch it links.
    pub libtorch: String,
    /// The git commit the binary was built from (`-dirty`: with uncommitted
    /// changes); absent in runs recorded before it was.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub commit: Option<String>,
    /// The commits of the earlier invocations whose results this record
    /// keeps beside this one's (a run completed from its record by a later
    /// binary); "not recorded" for one that predates `commit`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub earlier_commits: Vec<String>,
}

/// The record an earlier invocation left in `out/run.json`, when it ran
/// `cfg` (its methods aside): its results are results of this run, whether
/// or not their stage files are still on disk (on a new machine only the
/// committed records are).
pub fn earlier_record(out: &Path, cfg: &PipelineConfig) -> Result<Option<RunRecord>> {
    let Some(record) = read_record(&out.join("run.json"))? else {
        return Ok(None);
    };
    let mut recorded = record.config.clone();
    recorded.methods = cfg.methods.clone();
    Ok((recorded == *cfg).then_some(record))
}

/// The layout of `run.json` this binary writes: 2 added `schema` and
/// `machine`; a record without `schema` is 1.
pub const RUN_RECORD_SCHEMA: u32 = 2;

fn schema_1() -> u32 {
    1
}

/// A run's `run.json`, `None` where there is none. One that exists but does
/// not parse is an error, not "no record": taking it for a run not started
/// would train the run again and overwrite its results (an older binary
/// meeting a newer record did exactly that).
pub fn read_record(path: &Path) -> Result<Option<RunRecord>> {
    if !path.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::runtime(format!("{}: {e}", path.display())))?;
    let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
        Error::bad(format!(
            "{}: not JSON ({e}); move it aside to run this folder again",
            path.display()
        ))
    })?;
    let schema = value.get("schema").and_then(|v| v.as_u64()).unwrap_or(1);
    if schema > u64::from(RUN_RECORD_SCHEMA) {
        return Err(Error::bad(format!(
            "{}: written by a newer demo-score (record schema {schema}; this one, {}, reads up to {RUN_RECORD_SCHEMA}): run that version, or move the record aside to run this folder again",
            path.display(),
            env!("CARGO_PKG_VERSION")
        )));
    }
    serde_json::from_value(value).map(Some).map_err(|e| {
        Error::bad(format!(
            "{}: not a run record this demo-score reads ({e}); move it aside to run this folder again",
            path.display()
        ))
    })
}

/// Seeds recorded in run.json.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Seeds {
    /// Demos are collected with seeds `demos..`.
    pub demos: u64,
    /// Every training run's seed.
    pub training: u64,
    /// How rollout seeds are derived.
    pub rollouts: String,
    /// First evaluation seed.
    pub evaluation: u64,
}

/// This invocation's results plus those of methods an earlier invocation
/// evaluated in the same run folder (so `--methods rcp` after a full run adds
/// a row instead of replacing the table), in report order. Earlier results
/// are kept only when nothing was forced (a forced stage may have made them
/// stale), and only when their evaluation is still on disk or `earlier` (the
/// run's record under this same config) holds them.
fn with_earlier_results(
    out: &Path,
    mut results: Vec<MethodResult>,
    keep_earlier: bool,
    earlier: Option<&RunRecord>,
) -> Result<Vec<MethodResult>> {
    let path = out.join("results.json");
    if keep_earlier && path.is_file() {
        for r in RunResults::read(&path)?.results {
            let evaluated = out
                .join("eval")
                .join(format!("{}.json", r.method))
                .is_file();
            if evaluated && !results.iter().any(|x| x.method == r.method) {
                results.push(r);
            }
        }
    }
    if keep_earlier {
        for r in earlier.iter().flat_map(|e| &e.results) {
            if !results.iter().any(|x| x.method == r.method) {
                results.push(r.clone());
            }
        }
    }
    results.sort_by_key(|r| r.method);
    Ok(results)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(m: Method, successes: usize) -> MethodResult {
        MethodResult {
            method: m,
            success: wilson90(successes, 10),
            train_episodes: 1,
            demos_kept_per_strategy: BTreeMap::new(),
            rollouts_used: 0,
            train_seconds: 1.0,
            eval_seconds: 1.0,
            episode_incidents: Vec::new(),
        }
    }

    #[test]
    fn earlier_results_are_kept_only_while_their_evaluation_is_on_disk() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path();
        std::fs::create_dir_all(out.join("eval")).unwrap();
        std::fs::write(out.join("eval/rcp.json"), "{}").unwrap();
        write_json(
            &out.join("results.json"),
            &RunResults {
                task: "t".into(),
                mixture: "m".into(),
                interval: "90% Wilson score".into(),
                results: vec![
                    result(Method::Rcp, 2),
                    result(Method::AutoIl, 3),
                    result(Method::Base, 9),
                ],
            },
        )
        .unwrap();
        let now = vec![result(Method::DemoScore, 5), result(Method::Base, 4)];
        let merged = with_earlier_results(out, now.clone(), true, None).unwrap();
        let got: Vec<(Method, usize)> = merged
            .iter()
            .map(|r| (r.method, r.success.successes))
            .collect();
        assert_eq!(
            got,
            [(Method::Base, 4), (Method::Rcp, 2), (Method::DemoScore, 5)]
        );
        assert_eq!(
            with_earlier_results(out, now, false, None).unwrap().len(),
            2
        );
    }
}
