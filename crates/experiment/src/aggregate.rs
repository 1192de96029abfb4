//! Results over seeds: each method's mean success across training seeds
//! with a 90% interval that includes seed-to-seed variation (a bootstrap over
//! seeds, then over each seed's evaluation episodes), every seed's figure,
//! and a paired comparison against `base` on the shared evaluation episodes.
//!
//! One seed's Wilson interval only covers the evaluation's sampling; a base
//! policy can move tens of points between two training seeds, so no claim
//! rests on one seed.

use std::collections::BTreeMap;
use std::path::Path;

use demo_score_data::rng::Xoshiro256pp;
use serde::{Deserialize, Serialize};

use crate::bench::BenchRow;
use crate::method::Method;
use crate::pipeline::EvalRecord;
use crate::results::read_json;

/// Bootstrap resamples.
const RESAMPLES: usize = 2000;

/// One seed's figure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeedFigure {
    /// The seed.
    pub seed: u64,
    /// Its success rate.
    pub rate: f64,
    /// Its evaluation episodes.
    pub episodes: usize,
}

/// A method against `base` on the same evaluation episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairedDiff {
    /// Mean over seeds of (method − base) success, in rate units.
    pub mean: f64,
    /// 90% bootstrap interval of `mean` (over seeds, then paired episodes).
    pub ci90: (f64, f64),
    /// Seeds where the method beat base.
    pub seeds_better: usize,
    /// Seeds where base beat the method.
    pub seeds_worse: usize,
    /// Seeds compared (those with per-episode outcomes for both).
    pub seeds: usize,
}

/// One method on one mixture, over its seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodAggregate {
    /// The mixture.
    pub mixture: String,
    /// The method.
    pub method: Method,
    /// Every seed's figure.
    pub seeds: Vec<SeedFigure>,
    /// Mean success over seeds.
    pub mean: f64,
    /// 90% bootstrap interval of `mean` over seeds and episodes.
    pub ci90: (f64, f64),
    /// Against base, where both have per-episode outcomes.
    pub vs_base: Option<PairedDiff>,
    /// Against `all-demos` (every demo, retrained as this method was), where
    /// the mixture has it: the fair reference of a fine-tuned set, which
    /// trains more steps than base.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vs_all_demos: Option<PairedDiff>,
}

fn quantiles(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.05), at(0.95))
}

/// The outcomes of each seed's evaluation: the recorded per-episode ones, or
/// (records from before they were kept) `successes` of `episodes` unordered.
fn outcomes(run: &Path, r: &BenchRow) -> (Vec<bool>, bool) {
    let rec: Option<EvalRecord> =
        read_json(&run.join("eval").join(format!("{}.json", r.result.method))).ok();
    match rec {
        // Lost episodes (their env worker crashed, hung or leaked past its
        // retries) are false in `outcomes` and outside `success`; they pair
        // as failures, the same seed lost or not.
        Some(e)
            if e.outcomes.len()
                == r.result.success.episodes
                    + e.incidents.iter().filter(|i| !i.retried).count() =>
        {
            (e.outcomes, true)
        }
        _ => {
            let s = &r.result.success;
            ((0..s.episodes).map(|i| i < s.successes).collect(), false)
        }
    }
}

fn mean(v: &[bool]) -> f64 {
    v.iter().filter(|&&x| x).count() as f64 / v.len().max(1) as f64
}

/// Per seed: the evaluation's outcomes, and whether they are the recorded
/// per-episode ones (so they pair with another method's).
type SeedOutcomes = BTreeMap<u64, (Vec<bool>, bool)>;

/// Aggregate `rows` (mixture × seed × method) of the bench at `root`.
///
/// The per-episode outcomes come from each run's `eval/<method>.json`. Where
/// they are gone (a new machine, for runs whose evaluation records were not
/// kept in git), a figure of `earlier` (the aggregate written before, which
/// had them) is kept for a (mixture, method) whose seeds' figures, and
/// base's, are unchanged: the paired comparison is not lost, and a changed
/// run is never covered by an old figure.
pub fn aggregate(
    root: &Path,
    rows: &[BenchRow],
    earlier: &[MethodAggregate],
) -> Vec<MethodAggregate> {
    let mut by: BTreeMap<(String, Method), SeedOutcomes> = BTreeMap::new();
    for r in rows {
        let run = root.join(&r.mixture).join(format!("seed{}", r.seed));
        by.entry((r.mixture.clone(), r.result.method))
            .or_default()
            .insert(r.seed, outcomes(&run, r));
    }
    let mut out = Vec::new();
    let recorded = |key: &(String, Method)| {
        by.get(key)
            .is_some_and(|seeds| seeds.values().all(|(_, rec)| *rec))
    };
    let figures_of = |seeds: &SeedOutcomes| -> Vec<SeedFigure> {
        seeds
            .iter()
            .map(|(s, (o, _))| SeedFigure {
                seed: *s,
                rate: mean(o),
                episodes: o.len(),
            })
            .collect()
    };
    let earlier_figure = |mixture: &str, method: Method| {
        earlier
            .iter()
            .find(|e| e.mixture == mixture && e.method == method)
    };
    for ((mixture, method), seeds) in &by {
        let base_key = (mixture.clone(), Method::Base);
        if !recorded(&(mixture.clone(), *method)) || !recorded(&base_key) {
            let unchanged = |m: Method, s: &SeedOutcomes| {
                earlier_figure(mixture, m).is_some_and(|e| e.seeds == figures_of(s))
            };
            let base_unchanged = by
                .get(&base_key)
                .is_some_and(|b| unchanged(Method::Base, b));
            if let Some(e) = earlier_figure(mixture, *method)
                .filter(|_| unchanged(*method, seeds) && base_unchanged)
            {
                out.push(e.clone());
                continue;
            }
        }
        let mut rng = Xoshiro256pp::new(0xA66_2E6A7E);
        let list: Vec<(&u64, &(Vec<bool>, bool))> = seeds.iter().collect();
        let figures = figures_of(seeds);
        let m = figures.iter().map(|f| f.rate).sum::<f64>() / figures.len().max(1) as f64;
        let boot: Vec<f64> = (0..RESAMPLES)
            .map(|_| {
                let mut total = 0.0;
                for _ in 0..list.len() {
                    let (_, (o, _)) = list[rng.below(list.len())];
                    let hits = (0..o.len()).filter(|_| o[rng.below(o.len())]).count();
                    total += hits as f64 / o.len().max(1) as f64;
                }
                total / list.len() as f64
            })
            .collect();
        let vs_base = (*method != Method::Base)
            .then(|| by.get(&(mixture.clone(), Method::Base)))
            .flatten()
            .and_then(|base| paired(seeds, base, &mut rng));
        // Drawn after the figures above, so that they are unchanged where
        // a mixture has no `all-demos`.
        let vs_all_demos = (!matches!(*method, Method::Base | Method::AllDemos))
            .then(|| by.get(&(mixture.clone(), Method::AllDemos)))
            .flatten()
            .and_then(|all| paired(seeds, all, &mut rng));
        out.push(MethodAggregate {
            mixture: mixture.clone(),
            method: *method,
            seeds: figures,
            mean: m,
            ci90: quantiles(boot),
            vs_base,
            vs_all_demos,
        });
    }
    out
}

fn paired(
    method: &SeedOutcomes,
    base: &SeedOutcomes,
    rng: &mut Xoshiro256pp,
) -> Option<PairedDiff> {
    let pairs: Vec<(&Vec<bool>, &Vec<bool>)> = method
        .iter()
        .filter_map(|(s, (o, ok))| {
            let (b, bok) = base.get(s)?;
            (*ok && *bok && o.len() == b.len() && !o.is_empty()).then_some((o, b))
        })
        .collect();
    if pairs.is_empty() {
        return None;
    }
    let diff = |o: &[bool], b: &[bool]| mean(o) - mean(b);
    let m = pairs.iter().map(|(o, b)| diff(o, b)).sum::<f64>() / pairs.len() as f64;
    let boot: Vec<f64> = (0..RESAMPLES)
        .map(|_| {
            let mut total = 0.0;
            for _ in 0..pairs.len() {
                let (o, b) = pairs[rng.below(pairs.len())];
                let n = o.len();
                let d: i64 = (0..n)
                    .map(|_| {
                        let j = rng.below(n);
                        o[j] as i64 - b[j] as i64
                    })
                    .sum();
                total += d as f64 / n as f64;
            }
            total / pairs.len() as f64
        })
        .collect();
    Some(PairedDiff {
        mean: m,
        ci90: quantiles(boot),
        seeds_better: pairs.iter().filter(|(o, b)| diff(o, b) > 0.0).count(),
        seeds_worse: pairs.iter().filter(|(o, b)| diff(o, b) < 0.0).count(),
        seeds: pairs.len(),
    })
}

/// The aggregate as a Markdown table.
pub fn markdown(aggs: &[MethodAggregate]) -> String {
    let mut md = String::from(
        "## Over seeds\n\nMean success over training seeds, 90% bootstrap interval over seeds and evaluation episodes; Δ vs base paired on the same evaluation episodes.\n\n| mixture | method | seeds | mean success | 90% CI | per seed | Δ vs base [90% CI] | seeds better / worse |\n|---|---|---|---|---|---|---|---|\n",
    );
    for a in aggs {
        let per: Vec<String> = a
            .seeds
            .iter()
            .map(|s| format!("{:.1}", 100.0 * s.rate))
            .collect();
        let (delta, tally) = match &a.vs_base {
            Some(d) => (
                format!(
                    "{:+.1} [{:+.1}, {:+.1}]",
                    100.0 * d.mean,
                    100.0 * d.ci90.0,
                    100.0 * d.ci90.1
                ),
                format!("{} / {} of {}", d.seeds_better, d.seeds_worse, d.seeds),
            ),
            None => ("—".into(), "—".into()),
        };
        md.push_str(&format!(
            "| {} | {} | {} | {:.1}% | [{:.1}, {:.1}] | {} | {delta} | {tally} |\n",
            a.mixture,
            a.method,
            a.seeds.len(),
            100.0 * a.mean,
            100.0 * a.ci90.0,
            100.0 * a.ci90.1,
            per.join(", ")
        ));
    }
    if aggs.iter().any(|a| a.vs_all_demos.is_some()) {
        md.push_str("\nAgainst `all-demos` (every demo, retrained as each method was: with fine-tuning, the set a curated one is compared with, since each fine-tuned set trains more steps than base), paired on the same evaluation episodes.\n\n| mixture | method | Δ vs all-demos [90% CI] | seeds better / worse |\n|---|---|---|---|\n");
        for a in aggs {
            if let Some(d) = &a.vs_all_demos {
                md.push_str(&format!(
                    "| {} | {} | {:+.1} [{:+.1}, {:+.1}] | {} / {} of {} |\n",
                    a.mixture,
                    a.method,
                    100.0 * d.mean,
                    100.0 * d.ci90.0,
                    100.0 * d.ci90.1,
                    d.seeds_better,
                    d.seeds_worse,
                    d.seeds
                ));
            }
        }
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::MethodResult;
    use crate::rollout::wilson90;

    fn row(mixture: &str, seed: u64, method: Method, outcomes: &[bool], root: &Path) -> BenchRow {
        let ok = outcomes.iter().filter(|&&o| o).count();
        let run = root.join(mixture).join(format!("seed{seed}")).join("eval");
        std::fs::create_dir_all(&run).unwrap();
        let rec = EvalRecord {
            method,
            success: wilson90(ok, outcomes.len()),
            seconds: 1.0,
            interval: "90% Wilson score".into(),
            outcomes: outcomes.to_vec(),
            incidents: Vec::new(),
        };
        crate::results::write_json(&run.join(format!("{method}.json")), &rec).unwrap();
        BenchRow {
            mixture: mixture.into(),
            seed,
            result: MethodResult {
                method,
                success: rec.success,
                train_episodes: 1,
                demos_kept_per_strategy: Default::default(),
                rollouts_used: 0,
                train_seconds: 1.0,
                eval_seconds: 1.0,
                episode_incidents: Vec::new(),
            },
        }
    }

    #[test]
    fn seeds_widen_the_interval_and_pairs_compare_episode_by_episode() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path();
        let alt = |n: usize, every: usize| (0..n).map(|i| i % every == 0).collect::<Vec<_>>();
        let mut rows = Vec::new();
        // Base: 50% on seed 0, 25% on seed 1. The method: the same episodes
        // as base plus more, so it never loses an episode base won.
        rows.push(row("m", 0, Method::Base, &alt(40, 2), root));
        rows.push(row("m", 1, Method::Base, &alt(40, 4), root));
        rows.push(row("m", 0, Method::DemoScore, &[true; 40], root));
        let mut s1 = alt(40, 4);
        s1[1] = true;
        s1[2] = true;
        rows.push(row("m", 1, Method::DemoScore, &s1, root));
        let aggs = aggregate(root, &rows, &[]);
        let base = aggs.iter().find(|a| a.method == Method::Base).unwrap();
        assert!((base.mean - 0.375).abs() < 1e-12);
        assert!(
            base.ci90.0 < 0.3 && base.ci90.1 > 0.45,
            "seed variation is in the interval: {:?}",
            base.ci90
        );
        let ds = aggs.iter().find(|a| a.method == Method::DemoScore).unwrap();
        let d = ds.vs_base.as_ref().unwrap();
        assert!((d.mean - (0.5 + 0.05) / 2.0).abs() < 1e-12, "{d:?}");
        assert_eq!((d.seeds_better, d.seeds_worse, d.seeds), (2, 0, 2));
        assert!(
            d.ci90.0 >= 0.0,
            "paired differences are never negative here: {d:?}"
        );
        assert!(base.vs_base.is_none());
        let md = markdown(&aggs);
        assert!(md.contains("| m | demo-score | 2 |"), "{md}");
        assert!(
            aggs.iter().all(|a| a.vs_all_demos.is_none()) && !md.contains("all-demos"),
            "no all-demos, no comparison with it: {md}"
        );

        // With `all-demos` in the mixture each other retrained method is
        // paired with it too (not base, not all-demos itself), and the
        // figures against base are the same as without it.
        let mut with_all = rows.clone();
        with_all.push(row("m", 0, Method::AllDemos, &alt(40, 1), root));
        with_all.push(row("m", 1, Method::AllDemos, &alt(40, 2), root));
        let aggs2 = aggregate(root, &with_all, &[]);
        let ds2 = aggs2
            .iter()
            .find(|a| a.method == Method::DemoScore)
            .unwrap();
        let d2 = ds2.vs_all_demos.as_ref().unwrap();
        // Seed 0: 40 of 40 against 40 of 40; seed 1: 12 of 40 against 20.
        assert!((d2.mean + 0.1).abs() < 1e-12, "{d2:?}");
        assert_eq!(ds2.vs_base, ds.vs_base);
        assert!(aggs2
            .iter()
            .filter(|a| matches!(a.method, Method::Base | Method::AllDemos))
            .all(|a| a.vs_all_demos.is_none()));
        assert!(markdown(&aggs2).contains("| m | demo-score | -10.0 ["));

        // The evaluation records gone (a new machine): the earlier figures
        // stand while every seed's figure is the same, and not after a change.
        std::fs::remove_dir_all(root.join("m")).unwrap();
        let lost = aggregate(root, &rows, &[]);
        let without = lost.iter().find(|a| a.method == Method::DemoScore).unwrap();
        assert!(without.vs_base.is_none(), "no outcomes, no pairs");
        assert_eq!(aggregate(root, &rows, &aggs), aggs);
        let mut changed = rows.clone();
        changed[3].result.success = crate::rollout::wilson90(11, 40);
        let again = aggregate(root, &changed, &aggs);
        let ds = again
            .iter()
            .find(|a| a.method == Method::DemoScore)
            .unwrap();
        assert!(
            ds.vs_base.is_none(),
            "a changed seed is not covered by the old figure"
        );
        assert_eq!(
            again.iter().find(|a| a.method == Method::Base),
            aggs.iter().find(|a| a.method == Method::Base)
        );
    }
}
