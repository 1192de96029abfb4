//! How much a keep set depends on which rollouts happened to be collected.
//!
//! The verdict ([`crate::signal`]) says whether the chosen classifier
//! predicts held-out rollouts' outcomes; it does not say whether the demos'
//! ranking would survive another batch of rollouts. On ALOHA insertion
//! (`docs/experiments.md`, rollouts needed) curations judged *informative*
//! on 25–75 of 100 rollouts per checkpoint kept more unreliable demos than
//! reliable ones. So `curate --stability N` runs the same curation N more
//! times, each on a seeded subsample (a `fraction` of every set's rollouts,
//! without replacement) and with its own classifier seed, and reports how
//! often each demo keeps the full curation's decision. The seed changes too
//! because a classifier without signal, chosen at an early epoch, ranks the
//! demos by its initial weights: the same seed would give the same
//! meaningless keep set on every subsample.

use std::collections::BTreeMap;

use demo_score_data::{DataError, Dataset};
use serde::{Deserialize, Serialize};

use crate::engine::{CurateResult, RolloutSet};
use crate::rng::Rng;
use crate::CurateConfig;

/// Below this mean agreement with the full curation, a keep set is called
/// unstable: more than one demo in ten changes side from one subsample of the
/// rollouts to the next.
pub const STABLE_AGREEMENT: f64 = 0.9;

/// The keep set's agreement across subsamples of the rollouts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stability {
    /// Curations on subsamples.
    pub draws: usize,
    /// Share of every rollout set each subsample keeps.
    pub fraction: f32,
    /// Mean over draws of the share of demos whose keep flag equals the full
    /// curation's.
    pub agreement: f64,
    /// The lowest agreement of any draw.
    pub min_agreement: f64,
    /// Demos whose keep flag differed from the full curation's in at least
    /// one draw.
    pub demos_changed: usize,
    /// Per demo, in order: the share of draws that kept it.
    pub keep_frequency: Vec<f64>,
    /// Per strategy label (scripted data): its keep rate in each draw.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub keep_rate_per_strategy: BTreeMap<String, Vec<f64>>,
    /// Each draw's verdict, as [`crate::signal::Verdict::name`] spells it.
    pub verdicts: Vec<String>,
    /// `agreement` ≥ [`STABLE_AGREEMENT`].
    pub stable: bool,
}

impl Stability {
    /// One line for the printout.
    pub fn line(&self) -> String {
        format!(
            "stability: over {} curations on {:.0}% of the rollouts, {:.1}% of demos keep their flag on average (lowest {:.1}%), {} demos change side at least once — {}",
            self.draws,
            100.0 * self.fraction,
            100.0 * self.agreement,
            100.0 * self.min_agreement,
            self.demos_changed,
            if self.stable {
                "stable"
            } else {
                "UNSTABLE: the keep set depends on which rollouts were collected and on the classifiers' seed; collect more rollouts per checkpoint before trusting it"
            }
        )
    }
}

/// A seeded subsample of `fraction` of `data`'s episodes (at least one),
/// in their original order.
fn subsample(data: &Dataset, fraction: f32, rng: &mut Rng) -> Dataset {
    let n = data.episodes.len();
    let k = ((fraction as f64 * n as f64).round() as usize).clamp(1, n.max(1));
    let mut order: Vec<usize> = (0..n).collect();
    rng.shuffle(&mut order);
    let mut pick = order[..k.min(n)].to_vec();
    pick.sort_unstable();
    let mut out = data.clone();
    out.episodes = pick.iter().map(|&i| data.episodes[i].clone()).collect();
    out
}

fn has_both(d: &Dataset) -> bool {
    let ok = |e: &demo_score_data::Episode| e.success.is_some_and(|y| y >= 0.5);
    d.episodes.iter().any(ok) && d.episodes.iter().any(|e| !ok(e))
}

/// `fraction` of each outcome's episodes (at least one of each), in order.
fn stratified(data: &Dataset, fraction: f32, rng: &mut Rng) -> Dataset {
    let mut pick = Vec::new();
    for outcome in [true, false] {
        let mut group: Vec<usize> = (0..data.episodes.len())
            .filter(|&e| data.episodes[e].success.is_some_and(|y| y >= 0.5) == outcome)
            .collect();
        rng.shuffle(&mut group);
        let k =
            ((fraction as f64 * group.len() as f64).round() as usize).clamp(1, group.len().max(1));
        pick.extend_from_slice(&group[..k.min(group.len())]);
    }
    pick.sort_unstable();
    let mut out = data.clone();
    out.episodes = pick.iter().map(|&i| data.episodes[i].clone()).collect();
    out
}

/// Run `curate` on `draws` subsamples of `sets`, each with its own seed, and
/// compare each keep set with `full`'s. `curate` is the same curation the
/// full result came from.
/// One curation of the given rollout sets with the given classifier seed.
pub type CurateWith<'a> = dyn Fn(&[RolloutSet], u64) -> Result<CurateResult, DataError> + 'a;

/// `curate(sets, seed)` must run that curation with classifier seed `seed`.
pub fn measure(
    demos: &Dataset,
    sets: &[RolloutSet],
    cfg: &CurateConfig,
    full: &CurateResult,
    curate: &CurateWith,
) -> Result<Stability, DataError> {
    let draws = cfg.stability;
    let n = full.demo_keep.len();
    let mut kept = vec![0usize; n];
    let mut changed = vec![false; n];
    let mut agreements = Vec::with_capacity(draws);
    let mut verdicts = Vec::with_capacity(draws);
    let mut per_strategy: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for d in 0..draws {
        // Its own stream: the draws do not move the main curation's seed.
        let mut rng = Rng::derive(cfg.seed ^ 0x5ab1_11e5, d as u64);
        let data: Vec<Dataset> = sets
            .iter()
            .map(|s| {
                let d = subsample(s.data, cfg.stability_fraction, &mut rng);
                // A set with few of one outcome can lose all of them in the
                // draw, and a classifier cannot learn or be checked on one
                // outcome: that set is drawn again by outcome (each keeping
                // the fraction, at least one). Draws that kept both outcomes
                // are as before.
                if has_both(s.data) && !has_both(&d) {
                    stratified(s.data, cfg.stability_fraction, &mut rng)
                } else {
                    d
                }
            })
            .collect();
        let sub: Vec<RolloutSet> = sets
            .iter()
            .zip(&data)
            .map(|(s, data)| RolloutSet {
                name: s.name.clone(),
                data,
            })
            .collect();
        let r = curate(&sub, cfg.seed.wrapping_add(1 + d as u64))?;
        let mut same = 0usize;
        for (i, (&a, &b)) in r.demo_keep.iter().zip(&full.demo_keep).enumerate() {
            kept[i] += a as usize;
            if a == b {
                same += 1;
            } else {
                changed[i] = true;
            }
        }
        agreements.push(same as f64 / n.max(1) as f64);
        verdicts.push(r.signal.verdict.name().to_string());
        let mut counts: BTreeMap<&str, (usize, usize)> = BTreeMap::new();
        for (ep, &k) in demos.episodes.iter().zip(&r.demo_keep) {
            if let Some(s) = &ep.strategy {
                let c = counts.entry(s.as_str()).or_default();
                c.0 += k as usize;
                c.1 += 1;
            }
        }
        for (s, (k, t)) in counts {
            per_strategy
                .entry(s.to_string())
                .or_default()
                .push(k as f64 / t as f64);
        }
    }
    let agreement = agreements.iter().sum::<f64>() / draws.max(1) as f64;
    Ok(Stability {
        draws,
        fraction: cfg.stability_fraction,
        agreement,
        min_agreement: agreements.iter().copied().fold(1.0, f64::min),
        demos_changed: changed.iter().filter(|&&c| c).count(),
        keep_frequency: kept
            .iter()
            .map(|&k| k as f64 / draws.max(1) as f64)
            .collect(),
        keep_rate_per_strategy: per_strategy,
        verdicts,
        stable: agreement >= STABLE_AGREEMENT,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use demo_score_data::{Episode, Format};

    #[test]
    fn a_subsample_keeps_the_fraction_in_order_and_is_seeded() {
        let mut d = Dataset::new(Format::LeRobot, vec![]);
        d.episodes = (0..10)
            .map(|i| Episode {
                source_index: i,
                len: 1,
                ..Default::default()
            })
            .collect();
        let ids = |d: &Dataset| -> Vec<i64> { d.episodes.iter().map(|e| e.source_index).collect() };
        let a = subsample(&d, 0.8, &mut Rng::derive(3, 0));
        let b = subsample(&d, 0.8, &mut Rng::derive(3, 0));
        let c = subsample(&d, 0.8, &mut Rng::derive(3, 1));
        assert_eq!(a.episodes.len(), 8);
        assert_eq!(ids(&a), ids(&b));
        assert_ne!(ids(&a), ids(&c));
        assert!(ids(&a).windows(2).all(|w| w[0] < w[1]));
        assert_eq!(
            subsample(&d, 0.01, &mut Rng::derive(3, 0)).episodes.len(),
            1
        );
    }

    #[test]
    fn a_draw_by_outcome_keeps_a_lone_failure() {
        let mut d = Dataset::new(Format::LeRobot, vec![]);
        d.episodes = (0..10)
            .map(|i| Episode {
                source_index: i,
                len: 1,
                success: Some(if i == 4 { 0.0 } else { 1.0 }),
                ..Default::default()
            })
            .collect();
        assert!(has_both(&d));
        // Some plain draws lose the one failure; the draw by outcome never does.
        let lost = (0..20).any(|k| !has_both(&subsample(&d, 0.8, &mut Rng::derive(1, k))));
        assert!(
            lost,
            "no plain draw lost the failure: the test shows nothing"
        );
        for k in 0..20 {
            let s = stratified(&d, 0.8, &mut Rng::derive(1, k));
            assert!(has_both(&s));
            assert_eq!(s.episodes.len(), 8, "7 of 9 successes and the failure");
        }
    }
}
