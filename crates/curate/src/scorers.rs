//! Curation signals side by side: every scorer ranks the same demos, is
//! checked on the same held-out rollouts, and can decide the keep set.
//!
//! Demo-SCORE's classifier is one signal among several that the field uses
//! (docs/experiments.md and `shared/reference/curation-signals.md` list them):
//! bagged classifiers ([`Scorer::Bagged`]), closeness to successful rather
//! than failed rollouts (CUPID's success-similarity baseline), DemInf's
//! mutual information between state and action, and the nulls an honest
//! comparison needs (length, random). Which one finds a dataset's unreliable
//! demos is an empirical question, so the tool answers it per dataset.
//!
//! **The held-out check.** Each scorer also scores the held-out
//! checkpoint's rollouts as if they were demos, and its AUROC against their
//! outcomes (with a 90% bootstrap interval over rollouts) says whether its
//! ranking predicts success at all. Only each rollout's first
//! `prefix_frames` frames are scored, the shortest held-out rollout's length:
//! failed rollouts often run to the time limit, and a score that grows with
//! length would otherwise look predictive for that reason alone. This check
//! uses only what a user has (demos and labelled rollouts), never strategy
//! labels or an evaluation, and [`choose`] picks by it.
//!
//! **Keep rules.** `demo-score` thresholds at γ; `bagged` keeps demos that at
//! least `bag_keep_frequency` of its bags keep; the ranking scorers keep as
//! many demos as Demo-SCORE's γ does (or `keep_fraction`), so that a
//! comparison is between rankings, not between keep sizes, and every demo
//! where Demo-SCORE's own verdict is not informative (its count is then noise).

use demo_score_data::{DataError, Dataset, Location};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::{BagPool, CurateConfig, Scorer};
use crate::engine::{keep_rule, top_k, CurateResult, RolloutSet};
use crate::features::{Normalizer, StateMatrix};
use crate::lanes;
use crate::rng::Rng;
use crate::selection::auroc;
use crate::signal::{auroc_ci90, Verdict};

/// A held-out check is informative when the lower end of its AUROC interval
/// reaches this, the bar Demo-SCORE's own verdict uses.
pub const INFORMATIVE_AUROC: f64 = 0.6;

/// Reference frames per outcome for rollout similarity (strided).
const MAX_REFERENCE: usize = 12_000;
/// KSG: frames per batch, neighbour counts averaged, and passes over the demos.
const KSG_BATCH: usize = 1024;
const KSG_K: [usize; 3] = [5, 6, 7];
const KSG_REPEATS: usize = 4;

/// How well a scorer's ranking of the held-out rollouts predicts their outcomes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeldOutCheck {
    /// Held-out rollouts scored.
    pub rollouts: usize,
    /// Successes among them.
    pub successes: usize,
    /// Frames of each rollout scored (the shortest one's length).
    pub prefix_frames: usize,
    /// AUROC of the rollouts' scores against their outcomes.
    pub auroc: f64,
    /// 90% bootstrap interval over rollouts.
    pub auroc_ci90: (f64, f64),
}

impl HeldOutCheck {
    /// As a verdict: informative at a lower bound of [`INFORMATIVE_AUROC`],
    /// no signal where the interval reaches 0.5.
    pub fn verdict(&self) -> Verdict {
        if self.auroc_ci90.0 >= INFORMATIVE_AUROC {
            Verdict::Informative
        } else if self.auroc_ci90.0 <= 0.5 {
            Verdict::NoSignal
        } else {
            Verdict::Weak
        }
    }
}

/// One scorer's ranking and keep set of the demos.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScorerResult {
    /// Which scorer.
    pub scorer: Scorer,
    /// Per demo: its score, higher = better (ranks are comparable across
    /// scorers, values are not).
    pub scores: Vec<f32>,
    /// Per demo: kept by this scorer's rule.
    pub keep: Vec<bool>,
    /// The rule, in words.
    pub keep_rule: String,
    /// Its ranking of the held-out rollouts against their outcomes (absent
    /// for `length`, which the prefix makes constant).
    pub held_out: Option<HeldOutCheck>,
    /// Spearman's ρ between the demos' scores and their lengths.
    pub length_spearman: Option<f64>,
    /// `bagged`: per demo, the share of bags that kept it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keep_frequency: Option<Vec<f64>>,
    /// `bagged`: how many bags' own held-out verdict is informative.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub informative_bags: Option<usize>,
    /// `bagged`: the share of demos on which the keep set of the even bags
    /// equals that of the odd bags (two bagged curations on independent
    /// draws of the rollouts): how much the keep set depends on the draw.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub halves_agreement: Option<f64>,
    /// Per demo, per frame (scorers that score frames); not written.
    #[serde(skip)]
    pub frame_scores: Option<Vec<Vec<f32>>>,
    /// Per held-out rollout: its score (what `held_out` was measured on); not written.
    #[serde(skip)]
    pub held_scores: Option<Vec<f32>>,
}

/// Every scorer computed, and which one decided.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// What the configuration asked for (a scorer, or `auto`).
    pub asked: Scorer,
    /// The scorer whose keep set the outputs hold (with `kept_all`, the one
    /// that came closest).
    pub chosen: Scorer,
    /// Every demo was kept instead: the deciding signal was not informative.
    pub kept_all: bool,
    /// Why, in a sentence.
    pub reason: String,
    /// Every scorer computed, in [`Scorer::ALL`]'s order.
    pub scorers: Vec<ScorerResult>,
    /// Scorers compared but not computable on these inputs (say
    /// mutual-info on demos without actions), and why.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub skipped: Vec<(Scorer, String)>,
}

impl Comparison {
    /// The result of `scorer`, if it was computed.
    pub fn get(&self, scorer: Scorer) -> Option<&ScorerResult> {
        self.scorers.iter().find(|s| s.scorer == scorer)
    }

    /// The keep flags the outputs hold.
    pub fn final_keep(&self) -> Option<Vec<bool>> {
        if self.kept_all {
            return self.scorers.first().map(|s| vec![true; s.keep.len()]);
        }
        self.get(self.chosen).map(|s| s.keep.clone())
    }
}

/// What the scorers that read the base policy need from it. The policy
/// crate's probe implements it (behind `demo-score-experiment`'s adapter),
/// so that this crate needs no LibTorch and the Python extension none.
pub trait PolicyProbe {
    /// Per listed episode of `ds`, per frame: the policy's training loss.
    fn frame_losses(&self, ds: &Dataset, episodes: &[usize]) -> Result<Vec<Vec<f32>>, DataError>;
    /// Per listed episode of `ds`: the sketched gradient of its mean loss
    /// over its first `prefix` frames (all of them when `None`); every
    /// call shares one sketch.
    fn gradients(
        &self,
        ds: &Dataset,
        episodes: &[usize],
        prefix: Option<usize>,
    ) -> Result<Vec<Vec<f32>>, DataError>;
}

/// What a policy scorer says where no base policy was given.
pub const NEEDS_POLICY: &str =
    "needs the base policy's checkpoint (curate --policy DIR; the pipeline passes its own)";

/// One Demo-SCORE curation of the given rollout sets (held-out last) with
/// the given classifier seed, thresholded at γ (no `on_no_signal` applied).
pub type CurateWith<'a> = dyn Fn(&[RolloutSet], u64) -> Result<CurateResult, DataError> + 'a;

/// Which scorers a configuration needs computed (none: Demo-SCORE alone, as
/// the engine runs it).
pub fn needed(cfg: &CurateConfig) -> Vec<Scorer> {
    if cfg.compare_scorers || matches!(cfg.scorer, Scorer::Auto | Scorer::Ensemble) {
        Scorer::ALL.to_vec()
    } else if cfg.scorer == Scorer::DemoScore {
        Vec::new()
    } else {
        vec![Scorer::DemoScore, cfg.scorer]
    }
}

/// Score the demos with every scorer `cfg` needs and decide which keeps.
/// `ds` is the Demo-SCORE curation of `sets` (thresholded at γ, no
/// `on_no_signal` applied); `curate_with` runs more of them (bagging).
pub fn compare(
    demos: &Dataset,
    sets: &[RolloutSet],
    cfg: &CurateConfig,
    ds: &CurateResult,
    curate_with: &CurateWith,
    probe: Option<&dyn PolicyProbe>,
) -> Result<Comparison, DataError> {
    let held = HeldOut::of(ds, sets);
    let n = demos.episodes.len();
    let raw_keep = keep_rule(&ds.demo_scores, ds.gamma, cfg.keep_fraction);
    // The ranking scorers keep as many demos as Demo-SCORE's rule does, or
    // `keep_fraction`. A count from a γ without signal is noise (on gap-reach
    // `all-reliable` seed 4 it was 0 of 100, and rollout similarity, the
    // one informative ranking, would have kept nothing): then they keep
    // every demo.
    let informative = ds.signal.verdict == Verdict::Informative;
    let matched = if cfg.keep_fraction.is_some() || informative {
        raw_keep.iter().filter(|&&k| k).count()
    } else {
        n
    };
    let rule = if cfg.keep_fraction.is_some() {
        format!("the top {matched} of {n} demos by score (--keep-fraction)")
    } else if informative {
        format!("the top {matched} of {n} demos by score (as many as demo-score's γ keeps)")
    } else {
        format!(
            "every demo: demo-score's γ, which sets how many to keep, has no informative signal ({})",
            ds.signal.verdict.name()
        )
    };
    let lengths: Vec<f64> = demos.episodes.iter().map(|e| e.len as f64).collect();
    let ranking = |scorer: Scorer,
                   scores: Vec<f32>,
                   frames: Option<Vec<Vec<f32>>>,
                   held_scores: Option<Vec<f32>>,
                   salt: u64| ScorerResult {
        scorer,
        keep: top_k(&scores, matched),
        keep_rule: rule.clone(),
        length_spearman: spearman_f32(&scores, &lengths),
        held_out: held_scores.as_ref().map(|s| held.check(s, cfg.seed ^ salt)),
        scores,
        keep_frequency: None,
        informative_bags: None,
        halves_agreement: None,
        frame_scores: frames,
        held_scores,
    };
    let mut out: Vec<ScorerResult> = Vec::new();
    let mut skipped = Vec::new();
    for scorer in needed(cfg) {
        let r = match scorer {
            Scorer::DemoScore => {
                let h = held.prefix_means(&ds.held_out.probs);
                ScorerResult {
                    scorer,
                    scores: ds.demo_scores.clone(),
                    keep: raw_keep.clone(),
                    keep_rule: format!("score above γ = {:.4}", ds.gamma),
                    held_out: Some(held.check(&h, cfg.seed)),
                    length_spearman: spearman_f32(&ds.demo_scores, &lengths),
                    keep_frequency: None,
                    informative_bags: None,
                    halves_agreement: None,
                    frame_scores: Some(ds.step_scores.clone()),
                    held_scores: Some(h),
                }
            }
            Scorer::Bagged => bagged(demos, sets, cfg, &held, &lengths, curate_with)?,
            Scorer::RolloutSimilarity => {
                let (frames, held_frames) = rollout_similarity(demos, sets, cfg, &held)?;
                let scores = frames.iter().map(|f| mean(f)).collect();
                let h = held.prefix_means(&held_frames);
                ranking(scorer, scores, Some(frames), Some(h), 0x5117)
            }
            Scorer::MutualInfo => match mutual_info(demos, cfg, &held) {
                Ok((frames, held_frames)) => {
                    let scores = episode_means_clipped(&frames);
                    let h = held_frames.map(|f| held.prefix_means(&f));
                    ranking(scorer, scores, Some(frames), h, 0x3141)
                }
                // Compared, not asked for: the others still run.
                Err(e) if cfg.scorer != Scorer::MutualInfo => {
                    skipped.push((scorer, e.to_string()));
                    continue;
                }
                Err(e) => return Err(e),
            },
            Scorer::PolicyLoss | Scorer::GradientSimilarity => {
                let computed = match probe {
                    None => Err(DataError::bad(
                        demo_score_data::Location::file(demos.source.clone().unwrap_or_default()),
                        format!("{}: {NEEDS_POLICY}", scorer.name()),
                    )),
                    Some(p) if scorer == Scorer::PolicyLoss => {
                        policy_loss(demos, p, &held).map(|(frames, held_frames)| {
                            let scores = frames.iter().map(|f| mean(f)).collect();
                            let h = held.prefix_means(&held_frames);
                            (scores, Some(frames), h)
                        })
                    }
                    Some(p) => gradient_similarity(demos, sets, cfg, p, &held)
                        .map(|(scores, h)| (scores, None, h)),
                };
                match computed {
                    Ok((scores, frames, h)) => ranking(scorer, scores, frames, Some(h), 0x9a0d),
                    Err(e) if cfg.scorer != scorer => {
                        skipped.push((scorer, e.to_string()));
                        continue;
                    }
                    Err(e) => return Err(e),
                }
            }
            Scorer::Length => {
                let scores = demos.episodes.iter().map(|e| -(e.len as f32)).collect();
                ranking(scorer, scores, None, None, 0)
            }
            Scorer::Random => {
                let mut rng = Rng::derive(cfg.seed, 0x7a2d_0e55);
                let scores: Vec<f32> = (0..n).map(|_| rng.uniform()).collect();
                let h: Vec<f32> = (0..held.labels.len()).map(|_| rng.uniform()).collect();
                ranking(scorer, scores, None, Some(h), 0x7a2d)
            }
            Scorer::Ensemble => {
                let parts: Vec<&ScorerResult> = out
                    .iter()
                    .filter(|s| s.scorer.is_candidate() && s.scorer != Scorer::Ensemble)
                    .collect();
                let scores = rank_average(parts.iter().map(|s| s.scores.as_slice()));
                // Checked on the parts that have a held-out check (mutual
                // information has none where the rollouts carry no actions).
                let held_parts: Vec<&[f32]> = parts
                    .iter()
                    .filter_map(|s| s.held_scores.as_deref())
                    .collect();
                let h = (!held_parts.is_empty()).then(|| rank_average(held_parts.into_iter()));
                ranking(scorer, scores, None, h, 0xe45e)
            }
            Scorer::Auto => continue,
        };
        out.push(r);
    }
    let (chosen, kept_all, reason) = choose(cfg, &out, ds);
    Ok(Comparison {
        asked: cfg.scorer,
        chosen,
        kept_all,
        reason,
        scorers: out,
        skipped,
    })
}

/// The rule, written down before the evidence (docs/experiments.md,
/// 2026-12-24). `auto` takes the non-null scorer whose held-out check has
/// the highest AUROC lower bound (ties in [`Scorer::ALL`]'s order), provided
/// that bound is informative; otherwise no scorer is trusted and every demo
/// is kept. A scorer asked for by name decides, unless `on_no_signal` keeps
/// all for its signal's verdict (the nulls always decide: they are asked for
/// as controls). Returns (chosen, kept all, reason).
pub fn choose(
    cfg: &CurateConfig,
    scorers: &[ScorerResult],
    ds: &CurateResult,
) -> (Scorer, bool, String) {
    if cfg.scorer == Scorer::Auto {
        let mut best: Option<(&ScorerResult, f64)> = None;
        for s in scorers.iter().filter(|s| s.scorer.is_candidate()) {
            if let Some(h) = &s.held_out {
                if best.is_none_or(|(_, b)| h.auroc_ci90.0 > b) {
                    best = Some((s, h.auroc_ci90.0));
                }
            }
        }
        return match best {
            Some((s, l)) if l >= INFORMATIVE_AUROC => (
                s.scorer,
                false,
                format!(
                    "auto: {} ranks the held-out rollouts best (AUROC lower bound {l:.3} ≥ {INFORMATIVE_AUROC})",
                    s.scorer.name()
                ),
            ),
            Some((s, l)) => (
                s.scorer,
                true,
                format!(
                    "auto: no scorer's ranking of the held-out rollouts is informative (closest: {}, AUROC lower bound {l:.3} < {INFORMATIVE_AUROC}), so every demo is kept",
                    s.scorer.name()
                ),
            ),
            None => (
                Scorer::DemoScore,
                true,
                "auto: no scorer could be checked on held-out rollouts, so every demo is kept"
                    .into(),
            ),
        };
    }
    let asked = cfg.scorer;
    let verdict = if asked == Scorer::DemoScore {
        Some(ds.signal.verdict)
    } else {
        scorers
            .iter()
            .find(|s| s.scorer == asked)
            .and_then(|s| s.held_out.as_ref())
            .map(HeldOutCheck::verdict)
    };
    match verdict {
        Some(v) if !asked.is_null() && cfg.on_no_signal.keeps_all(v) => (
            asked,
            true,
            format!(
                "{}'s signal is {} (--on-no-signal {}), so every demo is kept",
                asked.name(),
                v.name(),
                cfg.on_no_signal.name()
            ),
        ),
        Some(v) => (
            asked,
            false,
            format!("{} decides (signal: {})", asked.name(), v.name()),
        ),
        None => (
            asked,
            false,
            format!("{} decides (asked for; no held-out check)", asked.name()),
        ),
    }
}

/// The held-out rollouts every scorer is checked on.
struct HeldOut<'a> {
    data: &'a Dataset,
    episodes: Vec<usize>,
    labels: Vec<f32>,
    /// Frames of each scored: the shortest held-out rollout's length.
    prefix: usize,
}

impl<'a> HeldOut<'a> {
    fn of(ds: &CurateResult, sets: &'a [RolloutSet]) -> HeldOut<'a> {
        let data = sets[ds.held_out.set].data;
        let prefix = ds
            .held_out
            .episodes
            .iter()
            .map(|&e| data.episodes[e].len)
            .min()
            .unwrap_or(1)
            .max(1);
        HeldOut {
            data,
            episodes: ds.held_out.episodes.clone(),
            labels: ds.held_out.labels.clone(),
            prefix,
        }
    }

    /// Each rollout's mean over its first `prefix` frames.
    fn prefix_means(&self, frames: &[Vec<f32>]) -> Vec<f32> {
        frames
            .iter()
            .map(|f| mean(&f[..self.prefix.min(f.len())]))
            .collect()
    }

    /// AUROC of per-rollout `scores` with a bootstrap interval (seeded).
    fn check(&self, scores: &[f32], seed: u64) -> HeldOutCheck {
        let n = scores.len();
        // One "state" per rollout: the bootstrap of the classifier's verdict.
        let offsets: Vec<usize> = (0..=n).collect();
        let ci = auroc_ci90(
            scores,
            &self.labels,
            &offsets,
            &mut Rng::derive(seed, 0x4e1d_0c8e),
        );
        HeldOutCheck {
            rollouts: n,
            successes: self.labels.iter().filter(|&&y| y >= 0.5).count(),
            prefix_frames: self.prefix,
            auroc: auroc(scores, &self.labels),
            auroc_ci90: ci,
        }
    }
}

/// Bagged Demo-SCORE: `bags` curations, each on a stratified half (by
/// checkpoint and outcome) of the training rollouts with its own seed, the
/// held-out set whole. Score = mean over bags of the demo's rank (ranks,
/// because each bag's classifier is calibrated differently); kept where at
/// least `bag_keep_frequency` of the bags keep it above their own γ.
fn bagged(
    demos: &Dataset,
    sets: &[RolloutSet],
    cfg: &CurateConfig,
    held: &HeldOut,
    lengths: &[f64],
    curate_with: &CurateWith,
) -> Result<ScorerResult, DataError> {
    let n = demos.episodes.len();
    let last = sets.len() - 1;
    let mut ranks = vec![0f64; n];
    let mut kept = vec![0usize; n];
    // Keep counts of the even and the odd bags, for the halves' agreement.
    let mut kept_half = [vec![0usize; n], vec![0usize; n]];
    let mut held_ranks = vec![0f64; held.labels.len()];
    // Keep counts of the informative bags alone (`bag_pool = informative`).
    let mut kept_informative = vec![0usize; n];
    let mut informative = 0usize;
    for b in 0..cfg.bags {
        let mut rng = Rng::derive(cfg.seed ^ 0xba66_ed00, b as u64);
        let halves: Vec<Dataset> = sets[..last]
            .iter()
            .map(|s| stratified_share(s.data, cfg.bag_fraction, &mut rng))
            .collect();
        let bag_sets: Vec<RolloutSet> = sets[..last]
            .iter()
            .zip(&halves)
            .map(|(s, data)| RolloutSet {
                name: s.name.clone(),
                data,
            })
            .chain(std::iter::once(RolloutSet {
                name: sets[last].name.clone(),
                data: sets[last].data,
            }))
            .collect();
        let r = curate_with(&bag_sets, cfg.seed.wrapping_add(1000 + b as u64))?;
        for (acc, r) in ranks.iter_mut().zip(normalized_ranks(&r.demo_scores)) {
            *acc += r;
        }
        let bag_informative = r.signal.verdict == Verdict::Informative;
        informative += bag_informative as usize;
        for (i, keep) in keep_rule(&r.demo_scores, r.gamma, cfg.keep_fraction)
            .into_iter()
            .enumerate()
        {
            kept[i] += keep as usize;
            kept_half[b % 2][i] += keep as usize;
            kept_informative[i] += (keep && bag_informative) as usize;
        }
        let h = held.prefix_means(&r.held_out.probs);
        for (acc, r) in held_ranks.iter_mut().zip(normalized_ranks(&h)) {
            *acc += r;
        }
    }
    let bags = cfg.bags.max(1) as f64;
    let scores: Vec<f32> = ranks.iter().map(|&r| (r / bags) as f32).collect();
    let stable = 2 * informative >= cfg.bags;
    let frequency: Vec<f64> = match cfg.bag_pool {
        BagPool::All => kept.iter().map(|&k| k as f64 / bags).collect(),
        BagPool::Informative if stable => kept_informative
            .iter()
            .map(|&k| k as f64 / informative as f64)
            .collect(),
        // Fewer than half of the bags know anything: nothing is known to drop.
        BagPool::Informative => vec![1.0; n],
    };
    let h: Vec<f32> = held_ranks.iter().map(|&r| (r / bags) as f32).collect();
    let half_keep = |half: usize| -> Vec<bool> {
        let size = (cfg.bags + 1 - half) / 2;
        kept_half[half]
            .iter()
            .map(|&k| k as f64 / size.max(1) as f64 >= cfg.bag_keep_frequency as f64 - 1e-9)
            .collect()
    };
    let (even, odd) = (half_keep(0), half_keep(1));
    let halves_agreement =
        even.iter().zip(&odd).filter(|(a, b)| a == b).count() as f64 / n.max(1) as f64;
    Ok(ScorerResult {
        scorer: Scorer::Bagged,
        keep: frequency
            .iter()
            .map(|&f| f >= cfg.bag_keep_frequency as f64 - 1e-9)
            .collect(),
        keep_rule: match cfg.bag_pool {
            BagPool::All => format!(
                "kept by at least {:.0}% of {} bags (each: score above its own γ)",
                100.0 * cfg.bag_keep_frequency,
                cfg.bags
            ),
            BagPool::Informative if stable => format!(
                "kept by at least {:.0}% of the {informative} of {} bags whose own signal is informative (each: score above its own γ)",
                100.0 * cfg.bag_keep_frequency,
                cfg.bags
            ),
            BagPool::Informative => format!(
                "every demo: only {informative} of {} bags have an informative signal (fewer than half)",
                cfg.bags
            ),
        },
        informative_bags: Some(informative),
        length_spearman: spearman_f32(&scores, lengths),
        held_out: Some(held.check(&h, cfg.seed ^ 0xba66)),
        scores,
        keep_frequency: Some(frequency),
        halves_agreement: Some(halves_agreement),
        frame_scores: None,
        held_scores: Some(h),
    })
}

/// Policy loss: per frame, minus the base policy's training loss (higher =
/// fitted better). Returns (per demo, per held-out rollout) frame scores.
#[allow(clippy::type_complexity)]
fn policy_loss(
    demos: &Dataset,
    probe: &dyn PolicyProbe,
    held: &HeldOut,
) -> Result<(Vec<Vec<f32>>, Vec<Vec<f32>>), DataError> {
    let negate = |v: Vec<Vec<f32>>| -> Vec<Vec<f32>> {
        v.into_iter()
            .map(|f| f.into_iter().map(|x| -x).collect())
            .collect()
    };
    let all: Vec<usize> = (0..demos.episodes.len()).collect();
    let frames = negate(probe.frame_losses(demos, &all)?);
    let held_frames = negate(probe.frame_losses(held.data, &held.episodes)?);
    Ok((frames, held_frames))
}

/// Gradient similarity: with Φ the demos' sketched gradients (n × d) and
/// Δ the mean gradient of the successful training rollouts minus that of
/// the failed ones, a demo scores φᵢᵀ (ΦᵀΦ/n + λ·s·I)⁻¹ Δ, where s is the
/// mean of ΦᵀΦ/n's diagonal: higher = a step on this demo lowers the loss
/// of what succeeded more than of what failed. Returns (per demo, per
/// held-out rollout on its first `prefix` frames) scores.
fn gradient_similarity(
    demos: &Dataset,
    sets: &[RolloutSet],
    cfg: &CurateConfig,
    probe: &dyn PolicyProbe,
    held: &HeldOut,
) -> Result<(Vec<f32>, Vec<f32>), DataError> {
    let all: Vec<usize> = (0..demos.episodes.len()).collect();
    let phi = probe.gradients(demos, &all, None)?;
    let d = phi.first().map_or(0, Vec::len);
    let (mut succ, mut fail) = (vec![0f64; d], vec![0f64; d]);
    let (mut ns, mut nf) = (0usize, 0usize);
    for s in sets.iter().filter(|s| !std::ptr::eq(s.data, held.data)) {
        let eps: Vec<usize> = (0..s.data.episodes.len()).collect();
        for (e, g) in eps.iter().zip(probe.gradients(s.data, &eps, None)?) {
            let ok = s.data.episodes[*e].success.is_some_and(|y| y >= 0.5);
            let (acc, count) = if ok {
                (&mut succ, &mut ns)
            } else {
                (&mut fail, &mut nf)
            };
            for (a, x) in acc.iter_mut().zip(&g) {
                *a += *x as f64;
            }
            *count += 1;
        }
    }
    if ns == 0 || nf == 0 || d == 0 {
        return Err(DataError::bad(
            demo_score_data::Location::file(demos.source.clone().unwrap_or_default()),
            format!(
                "gradient-similarity needs successful and failed training rollouts ({ns} successes, {nf} failures)"
            ),
        ));
    }
    let delta: Vec<f64> = succ
        .iter()
        .zip(&fail)
        .map(|(s, f)| s / ns as f64 - f / nf as f64)
        .collect();
    // H = ΦᵀΦ/n + λ·s·I, solved by Cholesky (d is a few hundred).
    let n = phi.len() as f64;
    let mut h = vec![0f64; d * d];
    for g in &phi {
        for i in 0..d {
            let gi = g[i] as f64;
            if gi == 0.0 {
                continue;
            }
            let row = &mut h[i * d..(i + 1) * d];
            for (j, r) in row.iter_mut().enumerate().take(i + 1) {
                *r += gi * g[j] as f64;
            }
        }
    }
    let scale = (0..d).map(|i| h[i * d + i]).sum::<f64>() / (n * d as f64);
    let ridge = cfg.gradient_ridge * scale;
    for i in 0..d {
        for j in 0..=i {
            h[i * d + j] /= n;
        }
        h[i * d + i] += ridge;
    }
    let v = cholesky_solve(&mut h, d, &delta).ok_or_else(|| {
        DataError::runtime(
            "gradient-similarity",
            "the demos' gradient covariance is singular: give --gradient-ridge above 0",
        )
    })?;
    let dot =
        |g: &[f32]| -> f32 { g.iter().zip(&v).map(|(a, b)| *a as f64 * b).sum::<f64>() as f32 };
    let scores = phi.iter().map(|g| dot(g)).collect();
    let held_phi = probe.gradients(held.data, &held.episodes, Some(held.prefix))?;
    let h_scores = held_phi.iter().map(|g| dot(g)).collect();
    Ok((scores, h_scores))
}

/// Solve A x = b for symmetric positive definite A (lower triangle given,
/// row-major d × d; overwritten by its Cholesky factor). `None` if A is not
/// positive definite.
fn cholesky_solve(a: &mut [f64], d: usize, b: &[f64]) -> Option<Vec<f64>> {
    for j in 0..d {
        let mut diag = a[j * d + j];
        for k in 0..j {
            diag -= a[j * d + k] * a[j * d + k];
        }
        if diag <= 0.0 || !diag.is_finite() {
            return None;
        }
        let l = diag.sqrt();
        a[j * d + j] = l;
        for i in j + 1..d {
            let mut s = a[i * d + j];
            for k in 0..j {
                s -= a[i * d + k] * a[j * d + k];
            }
            a[i * d + j] = s / l;
        }
    }
    let mut y = b.to_vec();
    for i in 0..d {
        for k in 0..i {
            y[i] -= a[i * d + k] * y[k];
        }
        y[i] /= a[i * d + i];
    }
    for i in (0..d).rev() {
        for k in i + 1..d {
            y[i] -= a[k * d + i] * y[k];
        }
        y[i] /= a[i * d + i];
    }
    Some(y)
}

/// `fraction` of `data`'s successes and of its failures (rounded up, so
/// both outcomes stay; 0.5 = half), seeded, in their original order.
fn stratified_share(data: &Dataset, fraction: f32, rng: &mut Rng) -> Dataset {
    let mut pick = Vec::new();
    for outcome in [true, false] {
        let mut group: Vec<usize> = (0..data.episodes.len())
            .filter(|&e| data.episodes[e].success.is_some_and(|s| s >= 0.5) == outcome)
            .collect();
        rng.shuffle(&mut group);
        let take = ((group.len() as f64 * fraction as f64).ceil() as usize).min(group.len());
        pick.extend_from_slice(&group[..take]);
    }
    pick.sort_unstable();
    let mut out = data.clone();
    out.episodes = pick.iter().map(|&e| data.episodes[e].clone()).collect();
    out
}

/// The classifier's features of `ds` (the demos' keys or the rollouts').
fn features_of(ds: &Dataset, keys: &[String]) -> Result<StateMatrix, DataError> {
    StateMatrix::from_dataset(ds, keys)
}

/// Rollout similarity: per frame, the distance to the nearest failed
/// rollout frame minus the distance to the nearest successful one, in the
/// classifier's features standardised on the training rollouts (positive =
/// closer to what succeeded). Returns (per demo, per held-out rollout) frame scores.
#[allow(clippy::type_complexity)]
fn rollout_similarity(
    demos: &Dataset,
    sets: &[RolloutSet],
    cfg: &CurateConfig,
    held: &HeldOut,
) -> Result<(Vec<Vec<f32>>, Vec<Vec<f32>>), DataError> {
    let demo_keys = cfg.demo_keys(demos);
    let set_keys = cfg.rollout_keys(demos);
    let mut demo_m = features_of(demos, &demo_keys)?;
    let held_set = sets
        .iter()
        .position(|s| std::ptr::eq(s.data, held.data))
        .unwrap_or(sets.len() - 1);
    let mut reference: Vec<(StateMatrix, Vec<bool>, Vec<bool>)> = Vec::new();
    for (k, s) in sets.iter().enumerate() {
        let m = features_of(s.data, &set_keys)?;
        // Training frames: every episode of a training set; of the held-out
        // set (the no-cross-validation split), the other half.
        let use_ep: Vec<bool> = (0..s.data.episodes.len())
            .map(|e| k != held_set || !held.episodes.contains(&e))
            .collect();
        let ok: Vec<bool> = s
            .data
            .episodes
            .iter()
            .map(|e| e.success.is_some_and(|y| y >= 0.5))
            .collect();
        reference.push((m, use_ep, ok));
    }
    let dims = demo_m.dims;
    let norm = Normalizer::fit(
        dims,
        reference
            .iter()
            .enumerate()
            .filter(|(k, _)| *k != held_set || reference.len() == 1)
            .map(|(_, r)| &r.0),
    );
    norm.apply(&mut demo_m);
    let mut succ: Vec<f32> = Vec::new();
    let mut fail: Vec<f32> = Vec::new();
    for (m, use_ep, ok) in &mut reference {
        norm.apply(m);
        for e in 0..m.episodes() {
            if use_ep[e] {
                let dst = if ok[e] { &mut succ } else { &mut fail };
                dst.extend_from_slice(m.episode(e));
            }
        }
    }
    if succ.is_empty() || fail.is_empty() {
        return Err(DataError::bad(
            Location::file(held.data.origin()),
            "rollout-similarity needs training rollouts of both outcomes",
        ));
    }
    let refs = |rows: &[f32]| {
        let frames = rows.len() / dims.max(1);
        let stride = frames.div_ceil(MAX_REFERENCE).max(1);
        let picked: Vec<f32> = (0..frames)
            .step_by(stride)
            .flat_map(|f| rows[f * dims..(f + 1) * dims].iter().copied())
            .collect();
        let eps: Vec<usize> = (0..picked.len() / dims.max(1)).collect();
        lanes::Neighbours::new(&picked, dims, &eps)
    };
    let (succ_n, fail_n) = (refs(&succ), refs(&fail));
    let score_rows = |rows: &[f32]| -> Vec<f32> {
        let frames = rows.len() / dims.max(1);
        let skip = vec![None; frames];
        let (mut ds, mut df) = (vec![0f32; frames], vec![0f32; frames]);
        lanes::nearest_sq(&succ_n, rows, &skip, &mut ds);
        lanes::nearest_sq(&fail_n, rows, &skip, &mut df);
        ds.iter()
            .zip(&df)
            .map(|(&s, &f)| f.sqrt() - s.sqrt())
            .collect()
    };
    let demo_frames: Vec<Vec<f32>> = (0..demo_m.episodes())
        .into_par_iter()
        .map(|e| score_rows(demo_m.episode(e)))
        .collect();
    let held_m = &reference[held_set].0;
    let held_frames: Vec<Vec<f32>> = held
        .episodes
        .par_iter()
        .map(|&e| {
            let rows = held_m.episode(e);
            score_rows(&rows[..held.prefix.min(held_m.episode_len(e)) * dims])
        })
        .collect();
    Ok((demo_frames, held_frames))
}

/// The action key of a dataset's format.
fn action_key(ds: &Dataset) -> &'static str {
    match ds.format {
        demo_score_data::Format::Robomimic => "actions",
        _ => demo_score_data::keys::ACTION,
    }
}

/// DemInf's quality estimate (Hejna et al. 2025), on standardised raw
/// features instead of its VAE latents: per demo frame, the KSG estimate of
/// its contribution to I(state; action), −[ψ(n_s + 1) + ψ(n_a + 1)] with
/// n_s, n_a the frames inside its k-th joint neighbour's distance, in random
/// batches of the demo frames, averaged over k ∈ {5, 6, 7} and passes.
/// Held-out rollout frames are scored the same way against batches of demo
/// frames (None when the rollouts carry no actions).
#[allow(clippy::type_complexity)]
fn mutual_info(
    demos: &Dataset,
    cfg: &CurateConfig,
    held: &HeldOut,
) -> Result<(Vec<Vec<f32>>, Option<Vec<Vec<f32>>>), DataError> {
    let state_keys = cfg.demo_keys(demos);
    let action = vec![action_key(demos).to_string()];
    let mut s = features_of(demos, &state_keys)?;
    let mut a = features_of(demos, &action).map_err(|e| {
        DataError::bad(
            Location::file(demos.origin()).field(action[0].clone()),
            format!("mutual-info scores state against action, and the demos' actions cannot be read: {e}"),
        )
    })?;
    let sn = Normalizer::fit(s.dims, [&s]);
    let an = Normalizer::fit(a.dims, [&a]);
    sn.apply(&mut s);
    an.apply(&mut a);
    let frames = s.frames();
    let mut total = vec![0f64; frames];
    let mut count = vec![0u32; frames];
    let mut rng = Rng::derive(cfg.seed, 0xde3f_0001);
    for _ in 0..KSG_REPEATS {
        let mut order: Vec<usize> = (0..frames).collect();
        rng.shuffle(&mut order);
        let batches: Vec<&[usize]> = batches_of(&order);
        let scored: Vec<Vec<(usize, f64)>> = batches
            .par_iter()
            .map(|b| {
                b.iter()
                    .map(|&i| (i, ksg_point(row(&s, i), row(&a, i), b, &s, &a, Some(i))))
                    .collect()
            })
            .collect();
        for (i, v) in scored.into_iter().flatten() {
            total[i] += v;
            count[i] += 1;
        }
    }
    let per_frame: Vec<f32> = total
        .iter()
        .zip(&count)
        .map(|(&t, &c)| (t / c.max(1) as f64) as f32)
        .collect();
    let demo_frames: Vec<Vec<f32>> = s
        .offsets
        .windows(2)
        .map(|w| per_frame[w[0]..w[1]].to_vec())
        .collect();
    // Held-out rollouts: their own state and action keys.
    let set_keys = cfg.rollout_keys(demos);
    let held_frames = match (
        features_of(held.data, &set_keys),
        features_of(held.data, &[action_key(held.data).to_string()]),
    ) {
        (Ok(mut hs), Ok(mut ha)) if hs.dims == s.dims && ha.dims == a.dims => {
            sn.apply(&mut hs);
            an.apply(&mut ha);
            let mut rng = Rng::derive(cfg.seed, 0xde3f_0002);
            let per_rollout: Vec<(std::ops::Range<usize>, Vec<usize>)> = held
                .episodes
                .iter()
                .map(|&e| {
                    let len = held.prefix.min(hs.episode_len(e));
                    let batch = (0..(KSG_BATCH - 1).min(frames))
                        .map(|_| rng.below(frames))
                        .collect();
                    (hs.offsets[e]..hs.offsets[e] + len, batch)
                })
                .collect();
            Some(
                per_rollout
                    .par_iter()
                    .map(|(rows, batch)| {
                        rows.clone()
                            .map(|r| {
                                ksg_point(row(&hs, r), row(&ha, r), batch, &s, &a, None) as f32
                            })
                            .collect()
                    })
                    .collect(),
            )
        }
        _ => None,
    };
    Ok((demo_frames, held_frames))
}

/// `order` in batches of [`KSG_BATCH`], the remainder folded into the last.
fn batches_of(order: &[usize]) -> Vec<&[usize]> {
    let n = order.len();
    let full = (n / KSG_BATCH).max(1);
    (0..full)
        .map(|b| {
            let end = if b + 1 == full {
                n
            } else {
                (b + 1) * KSG_BATCH
            };
            &order[b * KSG_BATCH..end]
        })
        .collect()
}

fn row(m: &StateMatrix, i: usize) -> &[f32] {
    &m.values[i * m.dims..(i + 1) * m.dims]
}

fn dist(x: &[f32], y: &[f32]) -> f32 {
    x.iter()
        .zip(y)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f32>()
        .sqrt()
}

/// One point's KSG term against the frames `batch` of (`s`, `a`), skipping
/// frame `own` (the point itself, when it is one of them).
fn ksg_point(
    sq: &[f32],
    aq: &[f32],
    batch: &[usize],
    s: &StateMatrix,
    a: &StateMatrix,
    own: Option<usize>,
) -> f64 {
    let mut ds = Vec::with_capacity(batch.len());
    let mut da = Vec::with_capacity(batch.len());
    for &j in batch {
        if Some(j) == own {
            continue;
        }
        ds.push(dist(sq, row(s, j)));
        da.push(dist(aq, row(a, j)));
    }
    let mut joint: Vec<f32> = ds.iter().zip(&da).map(|(&x, &y)| x.max(y)).collect();
    let mut total = 0f64;
    let mut used = 0;
    for k in KSG_K {
        if joint.len() < k {
            continue;
        }
        let (_, eps, _) = joint.select_nth_unstable_by(k - 1, f32::total_cmp);
        let eps = *eps;
        let ns = ds.iter().filter(|&&d| d < eps).count();
        let na = da.iter().filter(|&&d| d < eps).count();
        total -= digamma(ns as f64 + 1.0) + digamma(na as f64 + 1.0);
        used += 1;
    }
    total / used.max(1) as f64
}

/// ψ(x) for x ≥ 1: recurrence up to 10, then the asymptotic series (error below 1e-10).
fn digamma(mut x: f64) -> f64 {
    let mut r = 0.0;
    while x < 10.0 {
        r -= 1.0 / x;
        x += 1.0;
    }
    let f = 1.0 / (x * x);
    r + x.ln() - 0.5 / x - f * (1.0 / 12.0 - f * (1.0 / 120.0 - f * (1.0 / 252.0)))
}

/// DemInf's per-episode aggregate: frame scores clipped to their 1st–99th
/// percentiles over all demo frames, then averaged per episode.
fn episode_means_clipped(frames: &[Vec<f32>]) -> Vec<f32> {
    let mut all: Vec<f32> = frames.iter().flatten().copied().collect();
    if all.is_empty() {
        return vec![0.0; frames.len()];
    }
    all.sort_by(f32::total_cmp);
    let q = |p: f64| all[((all.len() - 1) as f64 * p).round() as usize];
    let (lo, hi) = (q(0.01), q(0.99));
    frames
        .iter()
        .map(|f| mean(&f.iter().map(|x| x.clamp(lo, hi)).collect::<Vec<_>>()))
        .collect()
}

fn mean(v: &[f32]) -> f32 {
    (v.iter().map(|&x| x as f64).sum::<f64>() / v.len().max(1) as f64) as f32
}

/// Ranks scaled to [0, 1] (ties share their mean rank).
fn normalized_ranks(scores: &[f32]) -> Vec<f64> {
    let n = scores.len();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]));
    let mut r = vec![0.0; n];
    let mut i = 0;
    while i < n {
        let mut j = i + 1;
        while j < n && scores[order[j]] == scores[order[i]] {
            j += 1;
        }
        let mean = (i + j - 1) as f64 / 2.0;
        for &k in &order[i..j] {
            r[k] = if n > 1 { mean / (n - 1) as f64 } else { 0.5 };
        }
        i = j;
    }
    r
}

/// The mean of each part's normalised ranks.
fn rank_average<'a>(parts: impl Iterator<Item = &'a [f32]>) -> Vec<f32> {
    let mut acc: Vec<f64> = Vec::new();
    let mut count = 0usize;
    for p in parts {
        if acc.is_empty() {
            acc = vec![0.0; p.len()];
        }
        for (a, r) in acc.iter_mut().zip(normalized_ranks(p)) {
            *a += r;
        }
        count += 1;
    }
    acc.iter()
        .map(|&a| (a / count.max(1) as f64) as f32)
        .collect()
}

fn spearman_f32(scores: &[f32], lengths: &[f64]) -> Option<f64> {
    let s: Vec<f64> = scores.iter().map(|&x| x as f64).collect();
    crate::report::spearman(&s, lengths)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn digamma_matches_known_values() {
        // ψ(1) = −γ_Euler, ψ(n + 1) = ψ(n) + 1/n.
        assert!((digamma(1.0) + 0.577_215_664_901_532_9).abs() < 1e-10);
        assert!((digamma(5.0) - (digamma(4.0) + 0.25)).abs() < 1e-12);
        assert!((digamma(100.0) - 4.600_161_852_738_087).abs() < 1e-10);
    }

    #[test]
    fn ranks_and_top_k() {
        assert_eq!(normalized_ranks(&[3.0, 1.0, 2.0]), vec![1.0, 0.0, 0.5]);
        assert_eq!(normalized_ranks(&[1.0, 1.0]), vec![0.5, 0.5]);
        assert_eq!(
            top_k(&[0.1, 0.9, 0.5, 0.9], 2),
            vec![false, true, false, true]
        );
        let avg = rank_average([&[1.0f32, 2.0, 3.0][..], &[3.0, 2.0, 1.0][..]].into_iter());
        assert_eq!(avg, vec![0.5, 0.5, 0.5]);
    }

    #[test]
    fn ksg_sees_dependence() {
        // Frames whose action is a function of state carry more information
        // per frame than frames whose action is noise.
        let mut rng = Rng::derive(1, 2);
        let n = 400;
        let mut s = StateMatrix {
            dims: 1,
            values: vec![],
            offsets: vec![0, n],
        };
        let mut a = StateMatrix {
            dims: 1,
            values: vec![],
            offsets: vec![0, n],
        };
        for i in 0..n {
            let x = rng.normal();
            s.values.push(x);
            a.values.push(if i < n / 2 { x } else { rng.normal() });
        }
        let batch: Vec<usize> = (0..n).collect();
        let score = |i: usize| ksg_point(row(&s, i), row(&a, i), &batch, &s, &a, Some(i));
        let dependent: f64 = (0..n / 2).map(score).sum::<f64>() / (n / 2) as f64;
        let noise: f64 = (n / 2..n).map(score).sum::<f64>() / (n / 2) as f64;
        assert!(dependent > noise + 0.2, "{dependent} vs {noise}");
    }
}
