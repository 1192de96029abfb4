//! One curation from inputs to outputs: open and check the inputs, curate,
//! write the output folder. The CLI's `curate` and the Python package both run
//! exactly this, so a user gets the same checks, the same errors and the same
//! files from either; each only adds its own progress display and printout.
//!
//! [`InputPaths`] names datasets on disk; [`Inputs`] holds them in memory
//! (opened from paths, or built from arrays by the Python package).

use std::path::{Path, PathBuf};

use demo_score_data::{self as data, atomic, DataError, Dataset, ReadOptions};

use crate::config::{CurateConfig, OnNoSignal};
use crate::engine::{curate, CurateResult, Progress, RolloutSet};
use crate::output::{write_outputs, OutputOptions, Written};
use crate::readiness::{self, Readiness};
use crate::scorers::PolicyProbe;
use crate::summary::{ScoresFile, ScoresSummary};

/// The datasets of one curation, by path, as `curate`'s flags give them.
#[derive(Debug, Clone, Default)]
pub struct InputPaths {
    /// The demonstrations to score.
    pub demos: PathBuf,
    /// Labelled rollouts, one set per checkpoint in checkpoint order.
    pub rollouts: Vec<PathBuf>,
    /// Held-out rollouts (then every `rollouts` set trains a candidate).
    pub val: Option<PathBuf>,
    /// One `episode_index,success` CSV per rollout set (rollouts, then val), or none.
    pub labels: Vec<PathBuf>,
    /// Label = 1 when an episode's final reward is at least this.
    pub success_reward: Option<f32>,
}

impl InputPaths {
    /// Every rollout set in order, the held-out one last.
    pub fn sets(&self) -> Vec<&Path> {
        self.rollouts
            .iter()
            .chain(self.val.iter())
            .map(PathBuf::as_path)
            .collect()
    }

    /// Refuse options that contradict each other, and an `out` that would
    /// destroy an input (checked before anything is read).
    pub fn check(&self, out: Option<&Path>) -> Result<(), DataError> {
        if let Some(r) = self.success_reward {
            if !r.is_finite() {
                return Err(DataError::option(
                    "--success-reward",
                    format!("must be a finite reward, got {r}"),
                ));
            }
        }
        let sets = self.sets();
        if sets.is_empty() {
            return Err(DataError::option(
                "--rollouts",
                "give the labelled rollouts of at least two checkpoints (one with --no-cross-val)",
            ));
        }
        if !self.labels.is_empty() && self.labels.len() != sets.len() {
            return Err(DataError::option(
                "--labels",
                format!(
                    "give one CSV per rollout set ({} sets, {} CSVs)",
                    sets.len(),
                    self.labels.len()
                ),
            ));
        }
        if let Some(out) = out {
            let mut inputs: Vec<(&str, &Path)> = vec![("--demos", self.demos.as_path())];
            inputs.extend(self.rollouts.iter().map(|p| ("--rollouts", p.as_path())));
            inputs.extend(self.val.iter().map(|p| ("--val", p.as_path())));
            inputs.extend(self.labels.iter().map(|p| ("--labels", p.as_path())));
            atomic::refuse_overlap("--out", out, &inputs)?;
        }
        refuse_repeated_sets(&sets)
    }

    /// Check, then read every dataset (labels applied).
    pub fn open(&self, out: Option<&Path>) -> Result<Inputs, DataError> {
        self.check(out)?;
        let demos = data::open(&self.demos, &ReadOptions::default())?;
        let mut sets = Vec::new();
        for (i, p) in self.sets().into_iter().enumerate() {
            let opts = ReadOptions {
                success_reward: self.success_reward,
                labels_csv: self.labels.get(i).cloned(),
            };
            sets.push((p.display().to_string(), data::open(p, &opts)?));
        }
        Ok(Inputs {
            demos,
            sets,
            val_given: self.val.is_some(),
        })
    }
}

/// The same rollout folder given twice (say `--val` equal to a `--rollouts`)
/// would cross-validate a classifier on its own training data.
fn refuse_repeated_sets(paths: &[&Path]) -> Result<(), DataError> {
    let mut seen: Vec<(PathBuf, &Path)> = Vec::new();
    for p in paths {
        let r = atomic::resolve(p).unwrap_or_else(|_| p.to_path_buf());
        if let Some((_, first)) = seen.iter().find(|(q, _)| *q == r) {
            return Err(DataError::option(
                "--rollouts",
                format!(
                    "{} and {} are the same rollout set: every --rollouts and --val must be a different checkpoint's rollouts",
                    first.display(),
                    p.display()
                ),
            ));
        }
        seen.push((r, p));
    }
    Ok(())
}

/// The datasets of one curation, in memory.
pub struct Inputs {
    /// The demonstrations to score.
    pub demos: Dataset,
    /// (name, rollouts) per checkpoint in order; the held-out set last.
    pub sets: Vec<(String, Dataset)>,
    /// The held-out set was named as such (`--val`), so every other set
    /// trains a candidate even without cross-validation.
    pub val_given: bool,
}

impl Inputs {
    /// The rollout sets, borrowed, as the engine takes them.
    pub fn rollout_sets(&self) -> Vec<RolloutSet<'_>> {
        self.sets
            .iter()
            .map(|(name, data)| RolloutSet {
                name: name.clone(),
                data,
            })
            .collect()
    }

    /// Are the rollouts enough? (Before anything trains.)
    pub fn readiness(&self) -> Readiness {
        readiness::check(&self.rollout_sets())
    }

    /// Run Demo-SCORE ([`curate_sets`]): the last set is held out when
    /// cross-validating (or when it was given as `val`). `probe`: the base
    /// policy, for the scorers that read it.
    pub fn curate(
        &self,
        cfg: &CurateConfig,
        probe: Option<&dyn PolicyProbe>,
        progress: &(dyn Fn(Progress) + Sync),
    ) -> Result<CurateResult, DataError> {
        curate_sets(
            &self.demos,
            &self.rollout_sets(),
            self.val_given,
            cfg,
            probe,
            progress,
        )
    }

    /// Candidates the engine will train (one progress bar each).
    pub fn candidates(&self, cfg: &CurateConfig) -> usize {
        let n = self.sets.len();
        match cfg.cross_val {
            true if self.val_given || n >= 2 => n - 1,
            true => n,
            false => 1,
        }
    }

    /// The typed contents of `scores.json`, without writing anything.
    pub fn scores(&self, r: &CurateResult, cfg: &CurateConfig) -> ScoresFile {
        let summary = ScoresSummary::new(&self.demos, &self.rollout_sets(), self.val_given, r, cfg);
        ScoresFile::new(&self.demos, r, summary)
    }

    /// Write the output folder at `out` (atomically).
    pub fn write(
        &self,
        out: &Path,
        r: &CurateResult,
        cfg: &CurateConfig,
        opts: &OutputOptions,
    ) -> Result<Written, DataError> {
        write_outputs(
            out,
            &self.demos,
            &self.rollout_sets(),
            self.val_given,
            r,
            cfg,
            opts,
        )
    }
}

/// One curation of `demos` against `named` (checkpoint order, the held-out
/// set last when cross-validating or when `val_given`): Demo-SCORE, then
/// with `stability` its keep set's agreement across rollout subsamples, then
/// with another `scorer` (or `compare_scorers`) every scorer side by side and
/// the keep set the chosen one decides (`probe`, the base policy, for the
/// scorers that read it). The CLI, the Python package and the pipeline all
/// curate through this.
pub fn curate_sets(
    demos: &Dataset,
    named: &[RolloutSet],
    val_given: bool,
    cfg: &CurateConfig,
    probe: Option<&dyn PolicyProbe>,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<CurateResult, DataError> {
    let run = |sets: &[RolloutSet], cfg: &CurateConfig, progress: &(dyn Fn(Progress) + Sync)| {
        let (train, val): (&[RolloutSet], Option<&RolloutSet>) =
            if val_given || (cfg.cross_val && sets.len() >= 2) {
                (&sets[..sets.len() - 1], sets.last())
            } else {
                (sets, None)
            };
        curate(demos, train, val, cfg, progress)
    };
    let stability = |cfg: &CurateConfig, r: &CurateResult| {
        crate::stability::measure(demos, named, cfg, r, &|sets, seed| {
            let reseeded = CurateConfig {
                seed,
                ..cfg.clone()
            };
            run(sets, &reseeded, &|_| {})
        })
    };
    if crate::scorers::needed(cfg).is_empty() {
        let mut r = run(named, cfg, progress)?;
        if cfg.stability > 0 {
            r.stability = Some(stability(cfg, &r)?);
        }
        return Ok(r);
    }
    // Other scorers: Demo-SCORE thresholded at γ first, the rule for a
    // signal that is not informative applied once every scorer is in.
    let raw = CurateConfig {
        on_no_signal: OnNoSignal::Threshold,
        ..cfg.clone()
    };
    let mut r = run(named, &raw, progress)?;
    if cfg.stability > 0 {
        r.stability = Some(stability(&raw, &r)?);
    }
    let comparison = crate::scorers::compare(
        demos,
        named,
        cfg,
        &r,
        &|sets, seed| {
            let bag = CurateConfig {
                seed,
                stability: 0,
                ..raw.clone()
            };
            run(sets, &bag, &|_| {})
        },
        probe,
    )?;
    let mut comparison = comparison;
    let chunk_scores = comparison
        .get(comparison.chosen)
        .and_then(|s| s.frame_scores.clone());
    if comparison.kept_all {
        crate::engine::keep_everything(&mut r, cfg);
    } else if cfg.level == crate::config::Level::Chunk
        && comparison.chosen != crate::Scorer::DemoScore
        && chunk_scores.is_some()
    {
        // The chosen scorer's frames decide the windows, as many as
        // demo-score's γ keeps (every one where its verdict is not informative).
        let k = if r.signal.verdict == crate::signal::Verdict::Informative {
            r.kept_windows.len()
        } else {
            r.windows_total
        };
        let frames = chunk_scores.unwrap_or_default();
        let (keep, weights, windows, total) = crate::engine::top_windows(&frames, cfg.chunk_len, k);
        r.demo_keep = keep;
        r.weights = weights;
        r.kept_windows = windows;
        r.windows_total = total;
    } else if let Some(keep) = comparison.final_keep() {
        if cfg.level == crate::config::Level::Chunk && comparison.chosen != crate::Scorer::DemoScore
        {
            comparison.reason.push_str(&format!(
                "; chunk level: {} scores whole demos, not frames, so its demos are kept whole",
                comparison.chosen.name()
            ));
            // Every window of each kept demo.
            let flags: Vec<Vec<bool>> = r
                .step_scores
                .iter()
                .zip(&keep)
                .map(|(s, &k)| vec![k; s.len()])
                .collect();
            r.kept_windows = crate::engine::kept_windows(&flags, cfg.chunk_len).2;
        }
        r.weights = r
            .step_scores
            .iter()
            .zip(&keep)
            .map(|(s, &k)| vec![if k { 1.0 } else { 0.0 }; s.len()])
            .collect();
        r.demo_keep = keep;
    }
    r.scorers = Some(comparison);
    Ok(r)
}
