//! `scores.json`, the contract between `curate` and whatever reads its
//! output (the pipeline, the report, a user's script), as types that write
//! and read back: [`ScoresFile`] holds the run [`ScoresSummary`] and one row
//! per demo and per successful rollout.

use std::collections::BTreeMap;
use std::path::Path;

use demo_score_data::{DataError, Dataset, Location};
use serde::{Deserialize, Deserializer, Serialize};

use crate::config::CurateConfig;
use crate::coverage;
use crate::engine::{CurateResult, RolloutSet};
use crate::features::Normalizer;

/// JSON has no NaN: serde_json writes it as `null`; read `null` back as NaN.
fn f64_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Kept and dropped demos of one strategy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StrategyKeep {
    /// Demos kept.
    pub kept: usize,
    /// Demos dropped.
    pub dropped: usize,
    /// kept / (kept + dropped).
    pub keep_rate: f64,
}

/// Kept and dropped successful rollouts of one strategy label.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RolloutKeep {
    /// Rollouts kept.
    pub kept: usize,
    /// Rollouts dropped.
    pub dropped: usize,
}

/// One rollout set as given to `curate`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RolloutSetInfo {
    /// Its name (the path given).
    pub name: String,
    /// Where it was read from.
    pub path: String,
    /// Its episodes.
    pub episodes: usize,
}

/// The chosen (checkpoint, epoch).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Chosen {
    /// Index of the training rollout set (checkpoint order).
    pub checkpoint: usize,
    /// The training set's name.
    pub name: String,
    /// The chosen epoch (1-based).
    pub epoch: usize,
    /// Held-out BCE at that epoch.
    #[serde(deserialize_with = "f64_or_nan")]
    pub held_out_loss: f64,
    /// Held-out AUROC at that epoch (with `select = auc`).
    pub held_out_auc: Option<f64>,
}

/// One candidate classifier's training set and held-out result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CandidateSummary {
    /// Index of the training set (checkpoint order).
    pub checkpoint: usize,
    /// The training set's name.
    pub name: String,
    /// Rollouts it trained on.
    pub train_rollouts: usize,
    /// Successful rollouts among them.
    pub train_successes: usize,
    /// States it trained on.
    pub train_states: usize,
    /// Its chosen epoch.
    pub best_epoch: usize,
    /// Held-out BCE at that epoch.
    #[serde(deserialize_with = "f64_or_nan")]
    pub best_held_out_loss: f64,
    /// Held-out AUROC at that epoch (with `select = auc`).
    pub best_held_out_auc: Option<f64>,
    /// 1 − its held-out BCE / a constant's at the held-out success rate
    /// (every candidate shares the held-out set, so the constant is one).
    #[serde(default)]
    pub best_held_out_skill: Option<f64>,
}

/// Demos scored by extrapolation, of how many, for one strategy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExtrapolatedCount {
    /// Demos scored by extrapolation.
    pub extrapolated: usize,
    /// Demos of the strategy.
    pub of: usize,
}

/// How far the demos lie from the chosen classifier's training rollouts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CoverageSummary {
    /// The definition, for a reader of the file.
    pub what: String,
    /// Distance within which 99% of rollout frames have another rollout's frame.
    pub radius: f32,
    /// The quantile `radius` is taken at.
    pub quantile: f32,
    /// Median distance of a rollout frame to another rollout.
    pub typical_distance: f32,
    /// Per strategy: the median of its demos' `rollout_distance`.
    pub rollout_distance_per_strategy: BTreeMap<String, f32>,
    /// Demos scored by extrapolation.
    pub demos_extrapolated: usize,
    /// Per strategy: demos scored by extrapolation.
    pub demos_extrapolated_per_strategy: BTreeMap<String, ExtrapolatedCount>,
}

/// The training sets a curation writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrainingSet {
    /// `demos/`: the kept demos alone.
    Demos,
    /// `demos_plus_rollouts/`: the kept demos and the kept successful
    /// rollouts, the paper's Algorithm 1.
    DemosPlusRollouts,
}

impl TrainingSet {
    /// What to train on. The kept demos alone: adding the kept successful
    /// rollouts, as Algorithm 1 does, trained worse policies wherever
    /// curation had a signal and dropped demos, and no lighter way of adding
    /// them (fewer, down-weighted, filtered) did better on average
    /// (docs/experiments.md, "when do rollouts help").
    pub const RECOMMENDED: TrainingSet = TrainingSet::Demos;

    /// Its folder under the output.
    pub fn dir_name(self) -> &'static str {
        match self {
            TrainingSet::Demos => "demos",
            TrainingSet::DemosPlusRollouts => "demos_plus_rollouts",
        }
    }
}

/// The run summary of `scores.json` (and `curate --json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoresSummary {
    /// `demo-score VERSION`.
    pub tool: String,
    /// The demos' path.
    pub demos: String,
    /// The rollout sets, in the order given.
    pub rollouts: Vec<RolloutSetInfo>,
    /// The held-out set's name, or how the no-cross-validation split was made.
    pub validation: Option<String>,
    /// Whether the held-out set was named with `--val`.
    pub validation_given_by_flag: bool,
    /// Every option, defaults filled in.
    pub options: CurateConfig,
    /// Training epochs.
    pub epochs: usize,
    /// The seed.
    pub seed: u64,
    /// Feature keys of the classifier's input.
    pub features: Vec<String>,
    /// Total input width.
    pub input_dims: usize,
    /// The input standardisation, with `normalize`.
    pub normalizer: Option<Normalizer>,
    /// The threshold γ.
    pub gamma: f32,
    /// The chosen candidate and epoch.
    pub chosen: Chosen,
    /// Every candidate.
    pub candidates: Vec<CandidateSummary>,
    /// Demos scored.
    pub demos_total: usize,
    /// Demos kept.
    pub demos_kept: usize,
    /// Demos dropped.
    pub demos_dropped: usize,
    /// Per strategy: kept and dropped demos.
    pub demos_per_strategy: BTreeMap<String, StrategyKeep>,
    /// Successful rollouts scored.
    pub successful_rollouts: usize,
    /// Successful rollouts kept.
    pub successful_rollouts_kept: usize,
    /// Per strategy label: kept and dropped successful rollouts.
    pub successful_rollouts_per_strategy: BTreeMap<String, RolloutKeep>,
    /// Median distance to the demos of the kept successful rollouts, in
    /// units of the demos' spacing (how far from the demos the rollouts
    /// that Algorithm 1 adds lie); absent when none is kept.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kept_rollouts_distance_to_demos: Option<f32>,
    /// Chunk level: training windows in all.
    pub windows_total: usize,
    /// Chunk level: windows kept.
    pub windows_kept: usize,
    /// How far the demos lie from the rollouts.
    pub coverage: CoverageSummary,
    /// How `demos_plus_rollouts/` was written: `copy`, `common-features` or `new`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub demos_plus_rollouts_written_as: Option<String>,
    /// The output folder to train on ([`TrainingSet::RECOMMENDED`]); absent
    /// when no training set was written (a dry run, or no demo kept).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train_on: Option<TrainingSet>,
    /// The rollouts' outcomes per set and what to collect more of (absent in
    /// files written before it was checked).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub readiness: Option<crate::readiness::Readiness>,
    /// Whether the chosen classifier knows anything (absent in files written
    /// before it was measured).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub signal: Option<crate::signal::Signal>,
    /// Set when nothing was kept (no `demos/` was written).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warning: Option<String>,
    /// Every demo was kept because the deciding signal was not trusted
    /// (`on_no_signal`: *no signal* with `keep-all`, not *informative* with
    /// `keep-all-unless-informative`; `auto` with no informative scorer);
    /// γ and the scores are still the measured ones.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub kept_all_for_no_signal: bool,
    /// The keep set's agreement across subsamples of the rollouts (with
    /// `--stability N`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stability: Option<crate::stability::Stability>,
    /// Every scorer side by side, and which one decided (with `scorer` other
    /// than `demo-score`, or `compare_scorers`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scorers: Option<ScorersSummary>,
}

/// One scorer's keep set, summarised.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScorerSummary {
    /// Which scorer.
    pub scorer: crate::Scorer,
    /// Its keep rule, in words.
    pub keep_rule: String,
    /// Demos it keeps.
    pub demos_kept: usize,
    /// Per strategy: kept and dropped demos.
    pub demos_per_strategy: BTreeMap<String, StrategyKeep>,
    /// Its ranking of the held-out rollouts against their outcomes.
    pub held_out: Option<crate::scorers::HeldOutCheck>,
    /// Spearman's ρ between its demo scores and their lengths.
    pub length_spearman: Option<f64>,
    /// Share of demos on which its keep flag equals demo-score's.
    pub agreement_with_demo_score: Option<f64>,
    /// `bagged`: agreement of the even bags' keep set with the odd bags'.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub halves_agreement: Option<f64>,
}

/// The scorers compared and the choice.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScorersSummary {
    /// What was asked for (a scorer, or `auto`).
    pub asked: crate::Scorer,
    /// The scorer whose keep set `demos/` holds (with `kept_all`, the one
    /// that came closest).
    pub chosen: crate::Scorer,
    /// Every demo was kept: the deciding signal was not informative.
    pub kept_all: bool,
    /// Why, in a sentence.
    pub reason: String,
    /// Every scorer computed.
    pub scorers: Vec<ScorerSummary>,
    /// Scorers that could not run on these inputs, and why.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub skipped: Vec<(crate::Scorer, String)>,
}

impl ScorersSummary {
    /// The summary of `c` for `demos`.
    pub fn new(demos: &Dataset, c: &crate::scorers::Comparison) -> ScorersSummary {
        let ds_keep = c.get(crate::Scorer::DemoScore).map(|s| &s.keep);
        let scorers = c
            .scorers
            .iter()
            .map(|s| ScorerSummary {
                scorer: s.scorer,
                keep_rule: s.keep_rule.clone(),
                demos_kept: s.keep.iter().filter(|&&k| k).count(),
                demos_per_strategy: strategy_keep(demos, &s.keep),
                held_out: s.held_out.clone(),
                length_spearman: s.length_spearman,
                agreement_with_demo_score: ds_keep.map(|d| {
                    d.iter().zip(&s.keep).filter(|(a, b)| a == b).count() as f64
                        / d.len().max(1) as f64
                }),
                halves_agreement: s.halves_agreement,
            })
            .collect();
        ScorersSummary {
            asked: c.asked,
            chosen: c.chosen,
            kept_all: c.kept_all,
            reason: c.reason.clone(),
            scorers,
            skipped: c.skipped.clone(),
        }
    }
}

/// Kept and dropped demos per strategy label.
fn strategy_keep(demos: &Dataset, keep: &[bool]) -> BTreeMap<String, StrategyKeep> {
    per_strategy(
        demos.episodes.iter().map(|e| e.strategy.as_ref()),
        keep.iter().copied(),
    )
    .into_iter()
    .map(|(s, (k, d))| {
        (
            s,
            StrategyKeep {
                kept: k,
                dropped: d,
                keep_rate: k as f64 / (k + d).max(1) as f64,
            },
        )
    })
    .collect()
}

/// One demo's row of `scores.json` (the same columns as `scores.csv`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoRow {
    /// The demo's source episode index.
    pub episode_index: i64,
    /// Frames.
    pub length: usize,
    /// Its score (mean state probability).
    pub score: f32,
    /// Kept (score above γ)?
    pub keep: bool,
    /// Fraction of its frames outside the rollouts.
    pub outside_rollouts: f32,
    /// Median nearest-rollout distance, in units of `typical_distance`.
    pub rollout_distance: f32,
    /// Over half its frames outside: the score is extrapolation.
    pub extrapolated: bool,
    /// The scripted strategy, where known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strategy: Option<String>,
}

/// One successful rollout's score.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RolloutRow {
    /// Index into the rollout sets as given (validation set last).
    pub set: usize,
    /// Position of the episode in its set.
    pub episode: usize,
    /// Its score.
    pub score: f32,
    /// Kept (score above γ)?
    pub keep: bool,
    /// Median distance of its frames to the demos, in units of the demos'
    /// own spacing (absent in files written before it was measured).
    #[serde(default = "nan", deserialize_with = "f32_or_nan")]
    pub distance_to_demos: f32,
}

fn nan() -> f32 {
    f32::NAN
}

fn f32_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f32, D::Error> {
    Ok(Option::<f32>::deserialize(d)?.unwrap_or(f32::NAN))
}

/// A kept policy-training window: `(episode_index, start, end)`.
pub type KeptWindow = (i64, usize, usize);

/// The whole `scores.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoresFile {
    /// The run summary.
    pub summary: ScoresSummary,
    /// One row per demo.
    pub demos: Vec<DemoRow>,
    /// One row per successful rollout.
    pub successful_rollouts: Vec<RolloutRow>,
    /// Chunk level only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kept_windows: Option<Vec<KeptWindow>>,
    /// Every compared scorer's per-demo scores and keep flags (demos in the
    /// order of `demos`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scorers: Option<crate::scorers::Comparison>,
}

impl ScoresFile {
    /// Read a `scores.json`; a malformed one is bad input naming the file.
    pub fn read(path: &Path) -> Result<ScoresFile, DataError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| DataError::io(format!("reading {}", path.display()), e))?;
        serde_json::from_str(&text).map_err(|e| {
            DataError::bad(
                Location::file(path),
                format!("not a demo-score scores.json: {e}"),
            )
        })
    }

    /// The file's rows for a curation of `demos`.
    pub fn new(demos: &Dataset, r: &CurateResult, summary: ScoresSummary) -> ScoresFile {
        let extrapolated = r.coverage.extrapolated();
        let rows = demos
            .episodes
            .iter()
            .enumerate()
            .map(|(i, ep)| DemoRow {
                episode_index: ep.source_index,
                length: ep.len,
                score: r.demo_scores[i],
                keep: r.demo_keep[i],
                outside_rollouts: r.coverage.outside[i],
                rollout_distance: r.coverage.distance[i],
                extrapolated: extrapolated[i],
                strategy: ep.strategy.clone(),
            })
            .collect();
        let rollouts = r
            .rollout_scores
            .iter()
            .map(|s| RolloutRow {
                set: s.set,
                episode: s.episode,
                score: s.score,
                keep: s.keep,
                distance_to_demos: s.distance_to_demos,
            })
            .collect();
        let kept_windows = (r.windows_total > 0).then(|| {
            r.kept_windows
                .iter()
                .map(|w| (demos.episodes[w.episode].source_index, w.start, w.end))
                .collect()
        });
        ScoresFile {
            summary,
            demos: rows,
            successful_rollouts: rollouts,
            kept_windows,
            scorers: r.scorers.clone(),
        }
    }
}

fn path_of(ds: &Dataset) -> String {
    ds.source
        .as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_else(|| "<in memory>".into())
}

/// Per-strategy (kept, dropped) of `flags` over the labelled episodes.
fn per_strategy<'a>(
    labels: impl Iterator<Item = Option<&'a String>>,
    flags: impl Iterator<Item = bool>,
) -> BTreeMap<String, (usize, usize)> {
    let mut m: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    for (label, flag) in labels.zip(flags) {
        if let Some(s) = label {
            let e = m.entry(s.clone()).or_default();
            if flag {
                e.0 += 1;
            } else {
                e.1 += 1;
            }
        }
    }
    m
}

impl ScoresSummary {
    /// The summary of curation `r` of `demos` against `sets`.
    pub fn new(
        demos: &Dataset,
        sets: &[RolloutSet],
        val_given: bool,
        r: &CurateResult,
        cfg: &CurateConfig,
    ) -> ScoresSummary {
        let kept = r.demo_keep.iter().filter(|&&k| k).count();
        let chosen = &r.candidates[r.chosen];
        let strategies = || demos.episodes.iter().map(|e| e.strategy.as_ref());
        let demos_per_strategy = per_strategy(strategies(), r.demo_keep.iter().copied())
            .into_iter()
            .map(|(s, (k, d))| {
                let keep_rate = k as f64 / (k + d).max(1) as f64;
                (
                    s,
                    StrategyKeep {
                        kept: k,
                        dropped: d,
                        keep_rate,
                    },
                )
            })
            .collect();
        let successful_rollouts_per_strategy = per_strategy(
            r.rollout_scores
                .iter()
                .map(|s| sets[s.set].data.episodes[s.episode].strategy.as_ref()),
            r.rollout_scores.iter().map(|s| s.keep),
        )
        .into_iter()
        .map(|(s, (kept, dropped))| (s, RolloutKeep { kept, dropped }))
        .collect();
        let extrapolated = r.coverage.extrapolated();
        let mut distances: BTreeMap<String, Vec<f32>> = BTreeMap::new();
        for (ep, &x) in demos.episodes.iter().zip(&r.coverage.distance) {
            if let Some(s) = &ep.strategy {
                distances.entry(s.clone()).or_default().push(x);
            }
        }
        let rollout_distance_per_strategy = distances
            .into_iter()
            .map(|(s, mut v)| {
                v.sort_by(f32::total_cmp);
                (s, v[v.len() / 2])
            })
            .collect();
        let demos_extrapolated_per_strategy =
            per_strategy(strategies(), extrapolated.iter().copied())
                .into_iter()
                .map(|(s, (x, not))| {
                    (
                        s,
                        ExtrapolatedCount {
                            extrapolated: x,
                            of: x + not,
                        },
                    )
                })
                .collect();
        let rollouts_kept = r.rollout_scores.iter().filter(|s| s.keep).count();
        ScoresSummary {
            tool: format!("demo-score {}", env!("CARGO_PKG_VERSION")),
            demos: path_of(demos),
            rollouts: sets
                .iter()
                .map(|s| RolloutSetInfo {
                    name: s.name.clone(),
                    path: path_of(s.data),
                    episodes: s.data.episodes.len(),
                })
                .collect(),
            validation: if cfg.cross_val {
                sets.last().map(|s| s.name.clone())
            } else {
                Some("random 50/50 split of the single checkpoint".into())
            },
            validation_given_by_flag: val_given,
            options: cfg.clone(),
            epochs: cfg.epochs(),
            seed: cfg.seed,
            features: r.features.clone(),
            input_dims: r.input_dims,
            normalizer: r.normalizer.clone(),
            gamma: r.gamma,
            chosen: Chosen {
                checkpoint: chosen.checkpoint,
                name: chosen.name.clone(),
                epoch: chosen.best_epoch,
                held_out_loss: chosen.best_loss,
                held_out_auc: chosen.best_auc,
            },
            candidates: r
                .candidates
                .iter()
                .map(|c| CandidateSummary {
                    checkpoint: c.checkpoint,
                    name: c.name.clone(),
                    train_rollouts: c.train_rollouts,
                    train_successes: c.train_successes,
                    train_states: c.train_states,
                    best_epoch: c.best_epoch,
                    best_held_out_loss: c.best_loss,
                    best_held_out_auc: c.best_auc,
                    best_held_out_skill: (r.signal.constant_bce > 0.0)
                        .then(|| 1.0 - c.best_loss / r.signal.constant_bce),
                })
                .collect(),
            demos_total: r.demo_keep.len(),
            demos_kept: kept,
            demos_dropped: r.demo_keep.len() - kept,
            demos_per_strategy,
            successful_rollouts: r.rollout_scores.len(),
            successful_rollouts_kept: rollouts_kept,
            successful_rollouts_per_strategy,
            kept_rollouts_distance_to_demos: {
                let mut d: Vec<f32> = r
                    .rollout_scores
                    .iter()
                    .filter(|s| s.keep && s.distance_to_demos.is_finite())
                    .map(|s| s.distance_to_demos)
                    .collect();
                d.sort_by(f32::total_cmp);
                d.get(d.len() / 2).copied()
            },
            windows_total: r.windows_total,
            windows_kept: r.kept_windows.len(),
            coverage: CoverageSummary {
                what: "distances in standardised units to the nearest frame of the chosen \
                       classifier's training rollouts; `rollout_distance` is a demo's median in \
                       units of `typical_distance`, the median distance of a rollout frame to \
                       another rollout; a frame is outside beyond `radius`, the 0.99 quantile of \
                       those; a demo with over half its frames outside was scored by extrapolation"
                    .into(),
                radius: r.coverage.radius,
                quantile: coverage::QUANTILE,
                typical_distance: r.coverage.typical,
                rollout_distance_per_strategy,
                demos_extrapolated: extrapolated.iter().filter(|&&x| x).count(),
                demos_extrapolated_per_strategy,
            },
            demos_plus_rollouts_written_as: None,
            train_on: None,
            readiness: Some(crate::readiness::check(sets)),
            signal: Some(r.signal.clone()),
            warning: None,
            kept_all_for_no_signal: r.kept_all_for_no_signal,
            stability: r.stability.clone(),
            scorers: r.scorers.as_ref().map(|c| ScorersSummary::new(demos, c)),
        }
    }

    /// Kept and total demos per strategy.
    pub fn kept_per_strategy(&self) -> BTreeMap<String, (usize, usize)> {
        self.demos_per_strategy
            .iter()
            .map(|(s, k)| (s.clone(), (k.kept, k.kept + k.dropped)))
            .collect()
    }

    /// A warning when demos lie outside the chosen classifier's rollouts,
    /// naming how many per strategy: their scores are extrapolation.
    pub fn extrapolation_warning(&self) -> Option<String> {
        let c = &self.coverage;
        if c.demos_extrapolated == 0 {
            return None;
        }
        let per: Vec<String> = c
            .demos_extrapolated_per_strategy
            .iter()
            .filter(|(_, v)| v.extrapolated > 0)
            .map(|(k, v)| format!("{k} {}/{}", v.extrapolated, v.of))
            .collect();
        let per = if per.is_empty() {
            String::new()
        } else {
            format!(" ({})", per.join(", "))
        };
        Some(format!(
            "warning: {} of {} demos{per} lie mostly outside the rollouts the chosen classifier was trained on \
             (over half their frames are farther from every rollout frame than 99% of rollout frames are from another rollout); \
             their scores are extrapolation, not evidence. The policy may never have tried their strategy: \
             check the rollouts cover it (per-demo `outside_rollouts` in scores.csv)",
            c.demos_extrapolated, self.demos_total
        ))
    }
}
