//! Experiments as files: `experiments/NAME.toml`, read here and run by
//! `demo-score experiment run | status | render SPEC`.
//!
//! A spec says what an experiment runs and where its records live, so that
//! the same file resumes it on any machine from what is committed, tells what
//! is done, missing or running (and which commit made each record), and
//! renders its pages again from the records alone:
//!
//! - `[[bench]]`: mixtures × seeds × methods of one task and scale (the
//!   pipeline per run, as `demo-score bench` runs it), with Demo-SCORE's
//!   options as a typed `[bench.curate]` table;
//! - `[[sweep]]`: curation only, on the same runs' demos and rollouts (no
//!   retraining): each unit's `scores.json` under `seedS/sweep/NAME/`;
//! - `[[measure]]`: a tool in `tools/` run on each run's stage files (say,
//!   which demonstrated strategy each rollout follows), one record per run;
//! - `[[page]]`: the pages in `docs/results/` rendered from those records:
//!   a bench's success over seeds, a sweep's scorers side by side, or the
//!   table a measurement tool in `tools/` prints from its committed records
//!   (`table = "tool"`, for analyses that are not a bench or a sweep).
//!
//! Runs and records share `out` (under `evidence/`): `evidence/.gitignore`
//! keeps the small records tracked and the stage files (policies, rollouts)
//! local, and a run whose committed `run.json` records the spec's config and
//! every method is skipped whole.

use std::path::{Path, PathBuf};

use demo_score_curate::job::{InputPaths, Inputs};
use demo_score_curate::output::OutputOptions;
use demo_score_curate::summary::ScoresFile;
use demo_score_curate::CurateConfig;
use serde::Deserialize;

use crate::bench::{self, BenchConfig, RunState, ScaleName};
use crate::error::{Error, Result};
use crate::method::Method;
use crate::pipeline::Pipeline;
use crate::stage::Stage;

/// One experiment, as its TOML file says.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSpec {
    /// What the experiment asks, in a line (shown by `status`).
    pub question: String,
    /// Where it was pre-registered (e.g. a docs/experiments.md heading).
    #[serde(default)]
    pub registered: Option<String>,
    /// The folder of its runs and records (`OUT/TASK/SCALE/MIXTURE/seedS`).
    pub out: PathBuf,
    /// Benchmarks: the pipeline over mixtures × seeds.
    #[serde(default, rename = "bench")]
    pub benches: Vec<BenchSpec>,
    /// Curation-only sweeps on the benchmarks' runs.
    #[serde(default, rename = "sweep")]
    pub sweeps: Vec<SweepSpec>,
    /// Measurements by a tool in `tools/` on each run's stage files.
    #[serde(default, rename = "measure")]
    pub measures: Vec<MeasureSpec>,
    /// The pages rendered from the records.
    #[serde(default, rename = "page")]
    pub pages: Vec<PageSpec>,
    /// The file it was read from (set by [`ExperimentSpec::read`]).
    #[serde(skip)]
    pub path: PathBuf,
}

/// Which runs: a task at a scale, its mixtures and seeds.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BenchSpec {
    /// The task (a built-in one).
    pub task: String,
    /// The budgets.
    pub scale: ScaleName,
    /// Mixture names (`demo-score bench`'s module docs).
    pub mixtures: Vec<String>,
    /// The seeds (each a run per mixture).
    pub seeds: Vec<u64>,
    /// The methods trained and evaluated per run.
    pub methods: Vec<Method>,
    /// Policy class instead of the scale's.
    #[serde(default)]
    pub policy: Option<String>,
    /// Policy (and curation) input features; empty: the task's.
    #[serde(default)]
    pub obs: Vec<String>,
    /// Demo-SCORE's options for every variant (defaults: the paper's).
    #[serde(default)]
    pub curate: CurateConfig,
    /// How the curation is described in the aggregate table's heading
    /// (the flags it was first run with, e.g. `--select=auc`).
    #[serde(default)]
    pub curate_note: String,
    /// How retrained policies start: `scratch` (the paper's) or `finetune`.
    #[serde(default)]
    pub retrain: crate::method::Retrain,
    /// Training steps of every retrained policy (default: `steps`).
    #[serde(default)]
    pub retrain_steps: Option<usize>,
    /// Training steps of the base policy, and of the retrained ones unless
    /// `retrain_steps` says otherwise (default: the scale's). Give the
    /// bench its own `out`: its runs are not the scale's.
    #[serde(default)]
    pub steps: Option<usize>,
    /// A root of recorded runs (e.g. `evidence`) whose demos, base policy,
    /// rollouts and curations of the same units this bench starts from where
    /// their config matches ([`BenchConfig::stages_from`]): a retraining
    /// study paired with the recorded runs.
    #[serde(default)]
    pub stages_from: Option<PathBuf>,
}

/// A curation of each run's demos against its rollouts, nothing retrained.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    /// Its records' folder name: `seedS/sweep/NAME/scores.json`.
    pub name: String,
    /// The task.
    pub task: String,
    /// The budgets (of the base policy and rollouts it curates).
    pub scale: ScaleName,
    /// Mixture names.
    pub mixtures: Vec<String>,
    /// The seeds; each unit curates with its run's seed.
    pub seeds: Vec<u64>,
    /// The options (`seed` is the run's).
    #[serde(default)]
    pub curate: CurateConfig,
}

/// A measurement of each run by a tool (a Python script in `tools/`) that
/// reads the run's stage files (its demos, base checkpoints, rollouts) and
/// writes one record: for analyses that are not a curation, such as which
/// demonstrated strategy each rollout follows.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeasureSpec {
    /// Its name (shown by `status`).
    pub name: String,
    /// The task.
    pub task: String,
    /// The budgets (of the runs it measures).
    pub scale: ScaleName,
    /// The mixtures.
    pub mixtures: Vec<String>,
    /// The seeds.
    pub seeds: Vec<u64>,
    /// The script, run by the project's `.venv/bin/python` (else `python3`).
    pub tool: PathBuf,
    /// Its arguments: `{run}` is the run's folder, `{record}` the file to
    /// write (a temporary, renamed to the record when the tool succeeds).
    pub args: Vec<String>,
    /// The record's path: `{mixture}` and `{seed}` are the unit's.
    pub record: String,
}

impl MeasureSpec {
    fn record_of(&self, mixture: &str, seed: u64) -> PathBuf {
        PathBuf::from(
            self.record
                .replace("{mixture}", mixture)
                .replace("{seed}", &seed.to_string()),
        )
    }
}

/// A page and how it renders.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PageSpec {
    /// The Markdown page.
    pub out: PathBuf,
    /// What renders it.
    pub table: PageTable,
    /// `bench`: the task and scale whose aggregate it shows.
    #[serde(default)]
    pub task: Option<String>,
    /// `bench`: the scale.
    #[serde(default)]
    pub scale: Option<ScaleName>,
    /// `bench`: also this self-contained HTML report with the charts.
    #[serde(default)]
    pub html: Option<PathBuf>,
    /// `scorers`: the sweep whose records it reads.
    #[serde(default)]
    pub sweep: Option<String>,
    /// `tool`: the Python script that prints the page's table (run by the
    /// project's `.venv/bin/python`, else `python3`).
    #[serde(default)]
    pub tool: Option<PathBuf>,
    /// `tool`: its arguments; a `*` in an argument's last component expands
    /// to the matching paths, sorted (as the shell would).
    #[serde(default)]
    pub args: Vec<String>,
    /// `tool`: the page's title.
    #[serde(default)]
    pub title: Option<String>,
    /// `tool`: what the table shows and where its records came from,
    /// printed under the title.
    #[serde(default)]
    pub about: Option<String>,
}

/// The renderers of pages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PageTable {
    /// A benchmark's success over seeds (`demo-score bench render`).
    Bench,
    /// Curation signals side by side ([`crate::scorers_page`]).
    Scorers,
    /// The table a tool prints from committed records ([`PageSpec::tool`]).
    Tool,
}

impl ExperimentSpec {
    /// Read and validate a spec file.
    pub fn read(path: &Path) -> Result<ExperimentSpec> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::bad(format!("{}: {e}", path.display())))?;
        let mut spec: ExperimentSpec =
            toml::from_str(&text).map_err(|e| Error::bad(format!("{}: {e}", path.display())))?;
        spec.path = path.to_path_buf();
        spec.validate()
            .map_err(|e| Error::bad(format!("{}: {e}", path.display())))?;
        Ok(spec)
    }

    /// Every mixture parses, every block has seeds, methods and mixtures,
    /// names are unique, and every page says what it renders.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let only_tool_pages =
            !self.pages.is_empty() && self.pages.iter().all(|p| p.table == PageTable::Tool);
        if self.benches.is_empty()
            && self.sweeps.is_empty()
            && self.measures.is_empty()
            && !only_tool_pages
        {
            return Err("no [[bench]], [[sweep]] or [[measure]]: nothing to run".into());
        }
        for m in &self.measures {
            let at = format!("measure {:?}", m.name);
            check_runs(&at, &m.task, &m.mixtures, &m.seeds)?;
            if !m.args.iter().any(|a| a.contains("{record}")) {
                return Err(format!(
                    "{at}: no argument names {{record}}, the file the tool writes"
                ));
            }
            if !(m.record.contains("{mixture}") && m.record.contains("{seed}")) {
                return Err(format!(
                    "{at}: record must contain {{mixture}} and {{seed}}"
                ));
            }
        }
        for (i, b) in self.benches.iter().enumerate() {
            let at = format!("bench {}", i + 1);
            check_runs(&at, &b.task, &b.mixtures, &b.seeds)?;
            if b.methods.is_empty() {
                return Err(format!("{at}: methods is empty"));
            }
            b.curate
                .validate()
                .map_err(|e| format!("{at}.curate: {e}"))?;
        }
        for s in &self.sweeps {
            let at = format!("sweep {:?}", s.name);
            if s.name.is_empty() || s.name.contains(['/', '\\']) || s.name.starts_with('.') {
                return Err(format!("{at}: name must be a plain folder name"));
            }
            if self.sweeps.iter().filter(|o| o.name == s.name).count() > 1 {
                return Err(format!("{at}: two sweeps have this name"));
            }
            check_runs(&at, &s.task, &s.mixtures, &s.seeds)?;
            s.curate
                .validate()
                .map_err(|e| format!("{at}.curate: {e}"))?;
        }
        for p in &self.pages {
            let at = format!("page {}", p.out.display());
            match p.table {
                PageTable::Bench => {
                    let (Some(task), Some(scale)) = (&p.task, p.scale) else {
                        return Err(format!("{at}: a bench page names its task and scale"));
                    };
                    if !self
                        .benches
                        .iter()
                        .any(|b| &b.task == task && b.scale == scale)
                    {
                        return Err(format!(
                            "{at}: no [[bench]] of {task} at scale {} to render",
                            scale.name()
                        ));
                    }
                }
                PageTable::Scorers => match &p.sweep {
                    Some(n) if self.sweeps.iter().any(|s| &s.name == n) => {}
                    Some(n) => return Err(format!("{at}: no [[sweep]] named {n:?}")),
                    None => return Err(format!("{at}: a scorers page names its sweep")),
                },
                PageTable::Tool => {
                    if p.tool.is_none() || p.title.is_none() {
                        return Err(format!("{at}: a tool page names its tool and title"));
                    }
                }
            }
        }
        Ok(())
    }

    /// The spec's name: its file's stem.
    pub fn name(&self) -> String {
        self.path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    }

    /// The command that renders its pages (written on them).
    pub fn render_command(&self) -> String {
        format!("demo-score experiment render {}", self.path.display())
    }

    fn bench_config(&self, b: &BenchSpec) -> BenchConfig {
        BenchConfig {
            task: b.task.clone(),
            mixtures: b.mixtures.clone(),
            methods: Some(b.methods.clone()),
            scale: b.scale,
            seeds: b.seeds.iter().max().map(|s| s + 1).unwrap_or(1),
            out: self.out.clone(),
            policy: b.policy.clone(),
            policy_config: None,
            curate: b.curate.clone(),
            curate_note: b.curate_note.clone(),
            retrain: b.retrain,
            retrain_steps: b.retrain_steps,
            steps: b.steps,
            stages_from: b.stages_from.clone(),
            config_files: vec![("experiment spec".into(), self.path.clone())],
            demos: Vec::new(),
            env: None,
            obs: b.obs.clone(),
        }
    }

    /// The run of (task, scale, mixture, seed) that a sweep or a measure
    /// reads: the first bench's that covers it (so that they share the base
    /// policy and rollouts), else the scale's pipeline with Demo-SCORE's
    /// kept demos as its only method.
    fn unit_pipeline(
        &self,
        task: &str,
        scale: ScaleName,
        mixture: &str,
        seed: u64,
    ) -> Result<Pipeline> {
        let covering = self.benches.iter().find(|b| {
            b.task == task
                && b.scale == scale
                && b.mixtures.iter().any(|m| m == mixture)
                && b.seeds.contains(&seed)
        });
        let b = match covering {
            Some(b) => self.bench_config(b),
            None => BenchConfig {
                task: task.to_string(),
                mixtures: vec![mixture.to_string()],
                methods: Some(vec![Method::DemoScoreDemos]),
                scale,
                seeds: seed + 1,
                out: self.out.clone(),
                policy: None,
                policy_config: None,
                curate: CurateConfig::default(),
                curate_note: String::new(),
                retrain: Default::default(),
                retrain_steps: None,
                steps: None,
                stages_from: None,
                config_files: vec![("experiment spec".into(), self.path.clone())],
                demos: Vec::new(),
                env: None,
                obs: Vec::new(),
            },
        };
        bench::runs(&b)?
            .into_iter()
            .find(|r| r.mixture == mixture && r.seed == seed)
            .map(|r| r.pipeline)
            .ok_or_else(|| Error::runtime(format!("no run {mixture}/seed{seed}")))
    }
}

fn check_runs(
    at: &str,
    task: &str,
    mixtures: &[String],
    seeds: &[u64],
) -> std::result::Result<(), String> {
    if mixtures.is_empty() {
        return Err(format!("{at}: mixtures is empty"));
    }
    if seeds.is_empty() {
        return Err(format!("{at}: seeds is empty"));
    }
    for m in mixtures {
        bench::parse_mixture(task, m).map_err(|e| format!("{at}: mixture {m:?}: {e}"))?;
    }
    Ok(())
}

/// Who made a sweep unit's record: `seedS/sweep/NAME/made.json`, beside
/// its `scores.json` (which names only the tool's version).
#[derive(Debug, Clone, serde::Serialize, Deserialize)]
pub struct SweepRecord {
    /// The git commit the binary was built from (`-dirty`: with uncommitted changes).
    pub commit: String,
    /// The CPU it ran on and the kernel choices pinned.
    pub machine: crate::machine::Machine,
    /// Wall seconds of the curation (the stages before it not counted).
    pub curate_seconds: f64,
}

/// One line of `status`: a run or a sweep unit and where it stands.
#[derive(Debug, Clone, PartialEq)]
pub struct UnitStatus {
    /// `bench` or `sweep NAME`.
    pub part: String,
    /// `TASK/SCALE/MIXTURE/seedS`.
    pub unit: String,
    /// Where it stands.
    pub state: UnitState,
}

/// Where a unit stands.
#[derive(Debug, Clone, PartialEq)]
pub enum UnitState {
    /// Recorded whole; the commit that made it.
    Done(String),
    /// Recorded in part: what is missing; the commit of what is there.
    Partly(String, String),
    /// Recorded with other options than the spec's: which.
    Other(String),
    /// A process is running it.
    Running(u32),
    /// Not recorded; the stages already on this machine.
    Missing(Vec<String>),
}

impl UnitState {
    /// One word for the summary line.
    pub fn word(&self) -> &'static str {
        match self {
            UnitState::Done(_) => "done",
            UnitState::Partly(..) => "partly",
            UnitState::Other(_) => "other-config",
            UnitState::Running(_) => "running",
            UnitState::Missing(_) => "missing",
        }
    }

    /// The state, with its detail, in words.
    pub fn describe(&self) -> String {
        match self {
            UnitState::Done(c) => format!("done ({c})"),
            UnitState::Partly(m, c) => format!("partly ({c}); missing {m}"),
            UnitState::Other(d) => format!("recorded with other options: {d}"),
            UnitState::Running(pid) => format!("running (pid {pid})"),
            UnitState::Missing(st) if st.is_empty() => "missing".into(),
            UnitState::Missing(st) => format!("missing (on this machine: {})", st.join(", ")),
        }
    }
}

/// Every run and sweep unit of the spec and where it stands (nothing runs).
pub fn status(spec: &ExperimentSpec) -> Result<Vec<UnitStatus>> {
    let mut out = Vec::new();
    for b in &spec.benches {
        let cfg = spec.bench_config(b);
        for r in bench::runs(&cfg)?
            .into_iter()
            .filter(|r| b.seeds.contains(&r.seed))
        {
            let state = match bench::run_state(&r.pipeline)? {
                RunState::Recorded(c) => UnitState::Done(c),
                RunState::Partly(m, c) => {
                    UnitState::Partly(m.iter().map(|m| m.name()).collect::<Vec<_>>().join(", "), c)
                }
                RunState::OtherConfig(d) => UnitState::Other(d),
                RunState::Running(pid) => UnitState::Running(pid),
                RunState::Missing(st) => UnitState::Missing(st),
            };
            out.push(UnitStatus {
                part: "bench".into(),
                unit: unit_name(&b.task, b.scale, &r.mixture, r.seed),
                state,
            });
        }
    }
    for s in &spec.sweeps {
        for m in &s.mixtures {
            for &seed in &s.seeds {
                let p = spec.unit_pipeline(&s.task, s.scale, m, seed)?;
                out.push(UnitStatus {
                    part: format!("sweep {}", s.name),
                    unit: unit_name(&s.task, s.scale, m, seed),
                    state: sweep_state(&p, s, seed)?,
                });
            }
        }
    }
    for m in &spec.measures {
        for mixture in &m.mixtures {
            for &seed in &m.seeds {
                let record = m.record_of(mixture, seed);
                let state = if record.is_file() {
                    // A tool's record names no commit: the tool stands for it.
                    UnitState::Done(
                        m.tool
                            .file_name()
                            .map(|n| n.to_string_lossy().into_owned())
                            .unwrap_or_default(),
                    )
                } else {
                    let p = spec.unit_pipeline(&m.task, m.scale, mixture, seed)?;
                    UnitState::Missing(stages_on_disk(&p))
                };
                out.push(UnitStatus {
                    part: format!("measure {}", m.name),
                    unit: unit_name(&m.task, m.scale, mixture, seed),
                    state,
                });
            }
        }
    }
    Ok(out)
}

/// The stages of `p` a sweep or a measure reads that are on this machine.
fn stages_on_disk(p: &Pipeline) -> Vec<String> {
    ["demos", "base", "rollouts"]
        .into_iter()
        .filter(|st| p.out.join(st).is_dir())
        .map(String::from)
        .collect()
}

fn unit_name(task: &str, scale: ScaleName, mixture: &str, seed: u64) -> String {
    format!("{task}/{}/{mixture}/seed{seed}", scale.name())
}

fn sweep_record(p: &Pipeline, s: &SweepSpec) -> PathBuf {
    p.out.join("sweep").join(&s.name)
}

fn sweep_options(s: &SweepSpec, seed: u64) -> CurateConfig {
    CurateConfig {
        seed,
        ..s.curate.clone()
    }
}

fn sweep_state(p: &Pipeline, s: &SweepSpec, seed: u64) -> Result<UnitState> {
    let dir = sweep_record(p, s);
    if let Some(pid) = demo_score_data::atomic::OutputLock::holder(&dir) {
        return Ok(UnitState::Running(pid));
    }
    let file = dir.join("scores.json");
    if !file.is_file() {
        return Ok(UnitState::Missing(stages_on_disk(p)));
    }
    let record = ScoresFile::read(&file)?;
    let asked = sweep_options(s, seed);
    if record.summary.options == asked {
        // Records from before made.json: the tool's version stands for the commit.
        let made = crate::results::read_json::<SweepRecord>(&dir.join("made.json"))
            .map(|m| m.commit)
            .unwrap_or_else(|_| record.summary.tool.clone());
        Ok(UnitState::Done(made))
    } else {
        Ok(UnitState::Other(options_difference(
            &record.summary.options,
            &asked,
        )))
    }
}

fn options_difference(recorded: &CurateConfig, asked: &CurateConfig) -> String {
    let (Ok(serde_json::Value::Object(a)), Ok(serde_json::Value::Object(b))) =
        (serde_json::to_value(recorded), serde_json::to_value(asked))
    else {
        return "the options".into();
    };
    let diffs: Vec<String> = a
        .iter()
        .filter(|(k, v)| b.get(*k) != Some(v))
        .map(|(k, v)| {
            format!(
                "{k}: {} → {}",
                bench::show(v),
                bench::show(b.get(k).unwrap_or(&serde_json::Value::Null))
            )
        })
        .collect();
    if diffs.is_empty() {
        "the options".into()
    } else {
        diffs.join(", ")
    }
}

/// Run what is missing: every bench (each run resumes, a recorded run is
/// skipped whole), then every sweep unit not recorded with the spec's
/// options (after the demos, base policy and rollouts it curates).
pub fn run(spec: &ExperimentSpec, log: &dyn Fn(&str)) -> Result<()> {
    for b in &spec.benches {
        let cfg = spec.bench_config(b);
        log(&format!(
            "[experiment {}] bench {} {}: {} mixture(s) × seeds {:?}",
            spec.name(),
            b.task,
            b.scale.name(),
            b.mixtures.len(),
            b.seeds
        ));
        bench::run_selected(&cfg, &|_, seed| b.seeds.contains(&seed), log)?;
    }
    for s in &spec.sweeps {
        for m in &s.mixtures {
            for &seed in &s.seeds {
                let p = spec.unit_pipeline(&s.task, s.scale, m, seed)?;
                let unit = unit_name(&s.task, s.scale, m, seed);
                match sweep_state(&p, s, seed)? {
                    UnitState::Done(_) => {
                        log(&format!("[sweep {}] {unit}: recorded, skipped", s.name));
                        continue;
                    }
                    UnitState::Running(pid) => {
                        return Err(Error::bad(format!(
                            "[sweep {}] {unit}: process {pid} is running it",
                            s.name
                        )))
                    }
                    _ => {}
                }
                sweep_unit(&p, s, seed, &unit, log)?;
            }
        }
    }
    for m in &spec.measures {
        for mixture in &m.mixtures {
            for &seed in &m.seeds {
                let unit = unit_name(&m.task, m.scale, mixture, seed);
                let record = m.record_of(mixture, seed);
                if record.is_file() {
                    log(&format!("[measure {}] {unit}: recorded, skipped", m.name));
                    continue;
                }
                let p = spec.unit_pipeline(&m.task, m.scale, mixture, seed)?;
                measure_unit(&p, m, &record, &unit, log)?;
            }
        }
    }
    Ok(())
}

/// The run's demos, base policy and rollouts (resumed or made), then the
/// tool, writing its record whole or not at all.
fn measure_unit(
    p: &Pipeline,
    m: &MeasureSpec,
    record: &Path,
    unit: &str,
    log: &dyn Fn(&str),
) -> Result<()> {
    for node in p.plan().nodes {
        if matches!(node.stage, Stage::Demos | Stage::Base | Stage::Rollouts) {
            log(&format!("[measure {}] {unit}: {}", m.name, node.id));
            p.run_node(&node.id, log)?;
        }
    }
    log(&format!(
        "[measure {}] {unit}: {}",
        m.name,
        m.tool.display()
    ));
    demo_score_data::atomic::write_file(record, |tmp| {
        let args: Vec<String> = m
            .args
            .iter()
            .map(|a| {
                a.replace("{run}", &p.out.display().to_string())
                    .replace("{record}", &tmp.display().to_string())
            })
            .collect();
        let out = std::process::Command::new(python())
            .arg(&m.tool)
            .args(&args)
            .output()
            .map_err(|e| {
                demo_score_data::DataError::io(format!("running {}", m.tool.display()), e)
            })?;
        if !out.status.success() || !tmp.is_file() {
            return Err(demo_score_data::DataError::runtime(
                format!("{} on {unit}", m.tool.display()),
                format!(
                    "failed ({}): {}",
                    out.status,
                    String::from_utf8_lossy(&out.stderr).trim()
                ),
            ));
        }
        Ok(())
    })?;
    Ok(())
}

/// The project's Python (`.venv/bin/python`, made by `make setup`), else `python3`.
fn python() -> PathBuf {
    let venv = Path::new(".venv/bin/python");
    if venv.exists() {
        venv.to_path_buf()
    } else {
        PathBuf::from("python3")
    }
}

fn sweep_unit(
    p: &Pipeline,
    s: &SweepSpec,
    seed: u64,
    unit: &str,
    log: &dyn Fn(&str),
) -> Result<()> {
    for node in p.plan().nodes {
        if matches!(node.stage, Stage::Demos | Stage::Base | Stage::Rollouts) {
            log(&format!("[sweep {}] {unit}: {}", s.name, node.id));
            p.run_node(&node.id, log)?;
        }
    }
    // As the pipeline's curate node: the checkpoints whose rollouts have
    // both outcomes, in checkpoint order (the held-out one last).
    let mut sets: Vec<PathBuf> = std::fs::read_dir(p.out.join("rollouts"))
        .map_err(|e| Error::runtime(format!("{}: {e}", p.out.join("rollouts").display())))?
        .flatten()
        .map(|e| e.path())
        .filter(|d| {
            d.is_dir()
                && d.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("step_"))
        })
        .collect();
    sets.sort();
    let all = InputPaths {
        demos: p.out.join("demos"),
        rollouts: sets,
        ..Default::default()
    }
    .open(None)?;
    let usable: Vec<(String, demo_score_data::Dataset)> = all
        .sets
        .into_iter()
        .filter(|(_, d)| {
            let ok = d.episodes.iter().filter(|e| e.success == Some(1.0)).count();
            ok > 0 && ok < d.episodes.len()
        })
        .collect();
    if usable.len() < 2 {
        return Err(Error::runtime(format!(
            "[sweep {}] {unit}: only {} checkpoint(s) have both successful and failed rollouts; a curation needs 2",
            s.name,
            usable.len()
        )));
    }
    let inputs = Inputs {
        demos: all.demos,
        sets: usable,
        val_given: false,
    };
    let cfg = sweep_options(s, seed);
    let started = std::time::Instant::now();
    let probe = crate::policy_probe::BaseProbe::if_needed(&p.out.join("base"), &cfg)?;
    let r = inputs.curate(
        &cfg,
        probe
            .as_ref()
            .map(|p| p as &dyn demo_score_curate::scorers::PolicyProbe),
        &|_| {},
    )?;
    let curate_seconds = started.elapsed().as_secs_f64();
    let dir = sweep_record(p, s);
    inputs.write(
        &dir,
        &r,
        &cfg,
        &OutputOptions {
            dry_run: true,
            report: false,
        },
    )?;
    // Beside scores.json, which names only the tool's version.
    crate::results::write_json(
        &dir.join("made.json"),
        &SweepRecord {
            commit: env!("DEMO_SCORE_COMMIT").into(),
            machine: crate::machine::Machine::this(),
            curate_seconds,
        },
    )?;
    log(&format!(
        "[sweep {}] {unit}: {}; kept {} / {} demos → {}",
        s.name,
        r.signal.line(),
        r.demo_keep.iter().filter(|k| **k).count(),
        r.demo_keep.len(),
        dir.join("scores.json").display()
    ));
    Ok(())
}

/// A page rendered, and whether it equals the committed one.
#[derive(Debug, Clone, PartialEq)]
pub struct PageOutcome {
    /// The page (and its HTML report, if any).
    pub files: Vec<PathBuf>,
    /// With `check`: the files whose rendering differs from what is there.
    pub differs: Vec<PathBuf>,
    /// A bench or scorers page whose runs have not run yet (no aggregate, no
    /// sweep record) and that is not in the tree either: nothing to render,
    /// nothing out of sync.
    pub pending: bool,
}

/// Render every page of the spec from its records. With `check`, nothing
/// is written: each page is rendered into a temporary folder and compared
/// byte for byte with the one in the tree.
pub fn render(spec: &ExperimentSpec, check: bool) -> Result<Vec<PageOutcome>> {
    let mut outcomes = Vec::new();
    let command = spec.render_command();
    for page in &spec.pages {
        let tmp = tempdir_near(&page.out)?;
        let md_tmp = tmp.join("page.md");
        let html_tmp = page.html.as_ref().map(|_| tmp.join("page.html"));
        match page.table {
            PageTable::Bench => {
                let (Some(task), Some(scale)) = (&page.task, page.scale) else {
                    return Err(Error::bad("a bench page names its task and scale"));
                };
                let root = self_root(&spec.out, task, scale);
                if !root.join("results.json").is_file() && !page.out.exists() {
                    let _ = std::fs::remove_dir_all(&tmp);
                    outcomes.push(PageOutcome {
                        files: vec![page.out.clone()],
                        differs: vec![],
                        pending: true,
                    });
                    continue;
                }
                crate::render::render(&root, &md_tmp, html_tmp.as_deref(), &command)?;
            }
            PageTable::Scorers => {
                let sweep = page.sweep.as_deref().unwrap_or_default();
                if !crate::scorers_page::has_records(&spec.out, sweep) && !page.out.exists() {
                    let _ = std::fs::remove_dir_all(&tmp);
                    outcomes.push(PageOutcome {
                        files: vec![page.out.clone()],
                        differs: vec![],
                        pending: true,
                    });
                    continue;
                }
                let md = crate::scorers_page::markdown(&spec.out, sweep, &command)?;
                crate::results::write_text(&md_tmp, &md)?;
            }
            PageTable::Tool => {
                let md = tool_page(page, &command)?;
                crate::results::write_text(&md_tmp, &md)?;
            }
        }
        let mut files = vec![(md_tmp, page.out.clone())];
        if let (Some(h), Some(out)) = (html_tmp, &page.html) {
            files.push((h, out.clone()));
        }
        let mut differs = Vec::new();
        for (made, committed) in &files {
            let new = std::fs::read(made)
                .map_err(|e| Error::runtime(format!("{}: {e}", made.display())))?;
            if check {
                if std::fs::read(committed).ok().as_deref() != Some(new.as_slice()) {
                    differs.push(committed.clone());
                }
            } else {
                crate::results::write_text(committed, &String::from_utf8_lossy(&new))?;
            }
        }
        let _ = std::fs::remove_dir_all(&tmp);
        outcomes.push(PageOutcome {
            files: files.into_iter().map(|(_, c)| c).collect(),
            differs,
            pending: false,
        });
    }
    Ok(outcomes)
}

/// A tool page: its title, the line naming the spec's command and the
/// tool's, what it shows, then what the tool prints.
fn tool_page(page: &PageSpec, command: &str) -> Result<String> {
    let (Some(tool), Some(title)) = (&page.tool, &page.title) else {
        return Err(Error::bad("a tool page names its tool and title"));
    };
    let mut args = Vec::new();
    for a in &page.args {
        args.extend(expand_glob(a)?);
    }
    let out = std::process::Command::new(python())
        .arg(tool)
        .args(&args)
        .output()
        .map_err(|e| Error::runtime(format!("running {}: {e}", tool.display())))?;
    if !out.status.success() {
        return Err(Error::runtime(format!(
            "{} {} failed ({}): {}",
            tool.display(),
            page.args.join(" "),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    let shown = std::iter::once(tool.display().to_string())
        .chain(page.args.iter().cloned())
        .collect::<Vec<_>>()
        .join(" ");
    let mut md = format!(
        "# {title}\n\nRendered by `{command}` (which runs `{shown}`); do not edit by hand."
    );
    if let Some(about) = &page.about {
        md.push(' ');
        md.push_str(about.trim());
    }
    md.push_str("\n\n");
    md.push_str(&String::from_utf8_lossy(&out.stdout));
    Ok(md)
}

/// `dir/pre*post` → the sorted paths in `dir` whose names match (one `*`
/// per argument, in the last component); an argument without `*` as is.
fn expand_glob(arg: &str) -> Result<Vec<String>> {
    let path = Path::new(arg);
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let Some((pre, post)) = name.split_once('*') else {
        return Ok(vec![arg.to_string()]);
    };
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let mut found: Vec<String> = std::fs::read_dir(dir)
        .map_err(|e| Error::bad(format!("{arg}: {}: {e}", dir.display())))?
        .flatten()
        .filter_map(|e| {
            let n = e.file_name().to_string_lossy().into_owned();
            (n.len() >= pre.len() + post.len() && n.starts_with(pre) && n.ends_with(post))
                .then(|| dir.join(n).to_string_lossy().into_owned())
        })
        .collect();
    if found.is_empty() {
        return Err(Error::bad(format!("{arg}: no file matches")));
    }
    found.sort();
    Ok(found)
}

fn self_root(out: &Path, task: &str, scale: ScaleName) -> PathBuf {
    out.join(task).join(scale.name())
}

/// A fresh folder beside `page` (same file system), removed by the caller.
fn tempdir_near(page: &Path) -> Result<PathBuf> {
    let parent = page
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent)
        .map_err(|e| Error::runtime(format!("creating {}: {e}", parent.display())))?;
    for i in 0..1000u32 {
        let d = parent.join(format!(".render-{}-{i}", std::process::id()));
        if std::fs::create_dir(&d).is_ok() {
            return Ok(d);
        }
    }
    Err(Error::runtime(format!(
        "no temporary folder could be made in {}",
        parent.display()
    )))
}

/// Every `OUT/TASK/SCALE/MIXTURE/seedS` folder: (task, scale, mixture, seed, path).
pub(crate) fn seed_dirs(out: &Path) -> Vec<(String, String, String, u64, PathBuf)> {
    let list = |p: &Path| -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(p)
            .map(|d| {
                d.flatten()
                    .map(|e| e.path())
                    .filter(|p| p.is_dir())
                    .collect()
            })
            .unwrap_or_default();
        v.sort();
        v
    };
    let name = |p: &Path| {
        p.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    let mut found = Vec::new();
    for t in list(out) {
        for sc in list(&t) {
            for m in list(&sc) {
                for s in list(&m) {
                    if let Some(seed) = name(&s).strip_prefix("seed").and_then(|x| x.parse().ok()) {
                        found.push((name(&t), name(&sc), name(&m), seed, s.clone()));
                    }
                }
            }
        }
    }
    found
}

/// Call `f` on every file under `root` (symlinks not followed).
pub(crate) fn walk_files(root: &Path, f: &mut dyn FnMut(&Path)) {
    let Ok(entries) = std::fs::read_dir(root) else {
        return;
    };
    for e in entries.flatten() {
        let Ok(kind) = e.file_type() else { continue };
        if kind.is_dir() {
            walk_files(&e.path(), f);
        } else if kind.is_file() {
            f(&e.path());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> std::result::Result<ExperimentSpec, String> {
        let spec: ExperimentSpec = toml::from_str(text).map_err(|e| e.to_string())?;
        spec.validate().map(|_| spec)
    }

    const BENCH: &str = "question = \"q\"\nout = \"evidence/x\"\n[[bench]]\ntask = \"gap-reach\"\nscale = \"quick\"\nmixtures = [\"even\"]\nseeds = [0, 1]\nmethods = [\"base\", \"demo-score-demos\"]\n";

    #[test]
    fn every_committed_spec_reads_and_validates() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments");
        let mut n = 0;
        for e in std::fs::read_dir(&dir).unwrap().flatten() {
            if e.path().extension().is_some_and(|x| x == "toml") {
                ExperimentSpec::read(&e.path()).unwrap();
                n += 1;
            }
        }
        assert!(n >= 8, "{n} specs in {}", dir.display());
    }

    #[test]
    fn a_spec_validates_its_blocks_and_pages() {
        let s = parse(BENCH).unwrap();
        assert_eq!(s.benches[0].seeds, vec![0, 1]);
        assert_eq!(s.benches[0].curate, CurateConfig::default());
        let cases = [
            ("question = \"q\"\nout = \"e\"\n", "nothing to run"),
            (&BENCH.replace("seeds = [0, 1]", "seeds = []"), "seeds is empty"),
            (&BENCH.replace("\"even\"", "\"evne\""), "evne"),
            (
                &format!("{BENCH}[[page]]\nout = \"p.md\"\ntable = \"bench\"\ntask = \"aloha-insertion\"\nscale = \"cpu\"\n"),
                "no [[bench]] of aloha-insertion",
            ),
            (
                &format!("{BENCH}[[page]]\nout = \"p.md\"\ntable = \"scorers\"\nsweep = \"auto\"\n"),
                "no [[sweep]] named \"auto\"",
            ),
            (
                &format!("{BENCH}[[sweep]]\nname = \"a/b\"\ntask = \"gap-reach\"\nscale = \"quick\"\nmixtures = [\"even\"]\nseeds = [0]\n"),
                "plain folder name",
            ),
            (
                &format!("{BENCH}[bench.curate]\nbag_keep_frequency = 1.5\n"),
                "bench 1.curate",
            ),
            (
                &format!("{BENCH}[[page]]\nout = \"p.md\"\ntable = \"tool\"\ntitle = \"t\"\n"),
                "names its tool and title",
            ),
            (
                &format!("{BENCH}[[measure]]\nname = \"m\"\ntask = \"gap-reach\"\nscale = \"quick\"\nmixtures = [\"even\"]\nseeds = [0]\ntool = \"t.py\"\nargs = [\"{{run}}\"]\nrecord = \"r/{{mixture}}-{{seed}}.json\"\n"),
                "no argument names {record}",
            ),
            (
                &format!("{BENCH}[[measure]]\nname = \"m\"\ntask = \"gap-reach\"\nscale = \"quick\"\nmixtures = [\"even\"]\nseeds = [0]\ntool = \"t.py\"\nargs = [\"{{record}}\"]\nrecord = \"r/{{mixture}}.json\"\n"),
                "record must contain {mixture} and {seed}",
            ),
        ];
        for (text, want) in cases {
            let e = parse(text).err().unwrap_or_default();
            assert!(e.contains(want), "{want:?} not in {e:?}");
        }
    }

    #[test]
    fn a_tool_page_is_its_title_the_commands_and_what_the_tool_prints() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        for n in ["b.json", "a.json", "c.txt"] {
            std::fs::write(d.join(n), "").unwrap();
        }
        let tool = d.join("table.py");
        std::fs::write(
            &tool,
            "import sys, os\nprint('|' + ' | '.join(os.path.basename(a) for a in sys.argv[1:]) + '|')\n",
        )
        .unwrap();
        let spec = parse(&format!(
            "question = \"q\"\nout = \"e\"\n[[page]]\nout = \"p.md\"\ntable = \"tool\"\ntool = {:?}\nargs = [\"--table\", {:?}]\ntitle = \"T\"\nabout = \"From x.\"\n",
            tool.display().to_string(),
            d.join("*.json").display().to_string(),
        ))
        .unwrap();
        let md = tool_page(&spec.pages[0], "demo-score experiment render s.toml").unwrap();
        let shown = format!("{} --table {}", tool.display(), d.join("*.json").display());
        assert_eq!(
            md,
            format!("# T\n\nRendered by `demo-score experiment render s.toml` (which runs `{shown}`); do not edit by hand. From x.\n\n|--table | a.json | b.json|\n")
        );
        let none = expand_glob(&d.join("*.csv").display().to_string()).unwrap_err();
        assert!(none.to_string().contains("no file matches"), "{none}");
        // A tool that fails names itself and what it printed.
        std::fs::write(&tool, "import sys\nsys.exit('no records here')\n").unwrap();
        let e = tool_page(&spec.pages[0], "c").unwrap_err().to_string();
        assert!(
            e.contains("table.py") && e.contains("no records here"),
            "{e}"
        );
    }

    #[test]
    fn a_bench_page_whose_runs_have_not_run_is_pending_not_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path().display().to_string();
        let text = BENCH.replace("evidence/x", &format!("{d}/evidence"))
            + &format!("[[page]]\nout = \"{d}/p.md\"\ntable = \"bench\"\ntask = \"gap-reach\"\nscale = \"quick\"\n");
        let s = parse(&text).unwrap();
        let out = render(&s, true).unwrap();
        assert!(out[0].pending && out[0].differs.is_empty(), "{out:?}");
        // A committed page without its records is out of sync, not pending.
        std::fs::write(dir.path().join("p.md"), "# old\n").unwrap();
        assert!(render(&s, true).is_err());
    }

    #[test]
    fn a_scorers_page_whose_sweep_has_not_run_is_pending_not_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path().display().to_string();
        let text = format!(
            "question = \"q\"\nregistered = \"r\"\nout = \"{d}/evidence\"\n\
             [[sweep]]\nname = \"s\"\ntask = \"gap-reach\"\nscale = \"quick\"\n\
             mixtures = [\"even\"]\nseeds = [0]\n[sweep.curate]\ncompare_scorers = true\n\
             [[page]]\nout = \"{d}/p.md\"\ntable = \"scorers\"\nsweep = \"s\"\n"
        );
        let s = parse(&text).unwrap();
        let out = render(&s, true).unwrap();
        assert!(out[0].pending && out[0].differs.is_empty(), "{out:?}");
        std::fs::write(dir.path().join("p.md"), "# old\n").unwrap();
        assert!(render(&s, true).is_err());
    }

    #[test]
    fn a_measure_unit_is_done_when_its_record_exists() {
        let dir = tempfile::tempdir().unwrap();
        let record = dir.path().join("{mixture}-seed{seed}.json");
        let s = parse(&format!(
            "{BENCH}[[measure]]\nname = \"m\"\ntask = \"gap-reach\"\nscale = \"quick\"\nmixtures = [\"even\"]\nseeds = [0, 1]\ntool = \"tools/t.py\"\nargs = [\"{{run}}\", \"{{record}}\"]\nrecord = {:?}\n",
            record.display().to_string()
        ))
        .unwrap();
        std::fs::write(dir.path().join("even-seed1.json"), "{}").unwrap();
        let units: Vec<_> = status(&s)
            .unwrap()
            .into_iter()
            .filter(|u| u.part == "measure m")
            .map(|u| (u.unit, u.state.word()))
            .collect();
        assert_eq!(
            units,
            vec![
                ("gap-reach/quick/even/seed0".to_string(), "missing"),
                ("gap-reach/quick/even/seed1".to_string(), "done"),
            ]
        );
    }

    #[test]
    fn a_sweep_unit_shares_the_run_of_the_bench_that_covers_it() {
        let s = parse(&format!(
            "{BENCH}[[sweep]]\nname = \"auto\"\ntask = \"gap-reach\"\nscale = \"quick\"\nmixtures = [\"even\"]\nseeds = [1, 3]\n"
        ))
        .unwrap();
        let covered = s
            .unit_pipeline("gap-reach", ScaleName::Quick, "even", 1)
            .unwrap();
        assert_eq!(
            covered.config.methods,
            vec![Method::Base, Method::DemoScoreDemos]
        );
        assert_eq!(
            covered.out,
            Path::new("evidence/x/gap-reach/quick/even/seed1")
        );
        // Seed 3 has no bench: the scale's pipeline, the same stages' seeds.
        let alone = s
            .unit_pipeline("gap-reach", ScaleName::Quick, "even", 3)
            .unwrap();
        assert_eq!(alone.config.methods, vec![Method::DemoScoreDemos]);
        assert_eq!(alone.config.seed, 3);
        assert_eq!(alone.config.steps, covered.config.steps);
    }
}
