//! The page of curation signals side by side (`docs/results/scorers.md`),
//! from a sweep's committed `scores.json` records: per mixture and scorer,
//! the keep set's precision and recall against the oracle set (the demos of
//! the task's reliable strategies), the held-out check, ρ with length, the
//! keep sets' agreement across rollout draws and what `auto` chose; then the
//! pre-registered rule's first half (docs/experiments.md, 2026-12-24).
//!
//! Strategy labels are evidence only: no scorer reads them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use demo_score_curate::summary::ScoresFile;

use crate::error::{Error, Result};

/// The strategies `demo-score tasks` marks reliable (the oracle's demos).
fn reliable(task: &str) -> &'static [&'static str] {
    match task {
        "gap-reach" => &["wide", "wide-loop"],
        "aloha-insertion" => &["peg-center", "high-meet"],
        _ => &[],
    }
}

const ORDER: [&str; 12] = [
    "demo-score",
    "bagged",
    "bagged π ≥ 0.7",
    "bagged π ≥ 0.9",
    "rollout-similarity",
    "mutual-info",
    "policy-loss",
    "gradient-similarity",
    "ensemble",
    "auto",
    "length",
    "random",
];

/// One sweep record: `OUT/TASK/SCALE/MIXTURE/seedS/sweep/NAME/scores.json`.
struct Unit {
    task: String,
    scale: String,
    mixture: String,
    seed: u64,
    file: ScoresFile,
}

/// (precision, recall, held-out AUROC, its lower bound, ρ, demo AUROC, agreement)
type Cell = [f64; 7];

/// Per-unit figures the rule's count needs.
struct UnitFigures {
    key: (String, String, String),
    seed: u64,
    verdict: String,
    kept_all: bool,
    chosen: String,
    quality: BTreeMap<String, (f64, f64)>,
    reproduced: Option<bool>,
    random_expected: f64,
}

fn units(out: &Path, sweep: &str) -> Result<Vec<Unit>> {
    let mut found = Vec::new();
    for (task, scale, mixture, seed, dir) in crate::spec::seed_dirs(out) {
        let p = dir.join("sweep").join(sweep).join("scores.json");
        if p.is_file() {
            found.push(Unit {
                task,
                scale,
                mixture,
                seed,
                file: ScoresFile::read(&p)?,
            });
        }
    }
    // As the records sort by path: task, scale, mixture, then "seed10" < "seed2".
    found.sort_by(|a, b| {
        (&a.task, &a.scale, &a.mixture, format!("seed{}", a.seed)).cmp(&(
            &b.task,
            &b.scale,
            &b.mixture,
            format!("seed{}", b.seed),
        ))
    });
    Ok(found)
}

fn quality(keep: &[bool], strategies: &[Option<String>], good: &[&str]) -> (f64, f64) {
    let is_good = |s: &Option<String>| s.as_deref().is_some_and(|s| good.contains(&s));
    let kept: Vec<&Option<String>> = keep
        .iter()
        .zip(strategies)
        .filter(|(k, _)| **k)
        .map(|(_, s)| s)
        .collect();
    let hits = kept.iter().filter(|s| is_good(s)).count();
    let total = strategies.iter().filter(|s| is_good(s)).count();
    let precision = if kept.is_empty() {
        f64::NAN
    } else {
        hits as f64 / kept.len() as f64
    };
    let recall = if total == 0 {
        f64::NAN
    } else {
        hits as f64 / total as f64
    };
    (precision, recall)
}

/// AUROC of the demo scores for reliable against unreliable demos (ties half).
fn demo_auroc(scores: &[f32], strategies: &[Option<String>], good: &[&str]) -> f64 {
    let is_good = |s: &Option<String>| s.as_deref().is_some_and(|s| good.contains(&s));
    let pos: Vec<f32> = scores
        .iter()
        .zip(strategies)
        .filter(|(_, s)| is_good(s))
        .map(|(x, _)| *x)
        .collect();
    let neg: Vec<f32> = scores
        .iter()
        .zip(strategies)
        .filter(|(_, s)| !is_good(s))
        .map(|(x, _)| *x)
        .collect();
    if pos.is_empty() || neg.is_empty() {
        return f64::NAN;
    }
    let mut wins = 0.0;
    for p in &pos {
        for q in &neg {
            wins += if p > q {
                1.0
            } else if p == q {
                0.5
            } else {
                0.0
            };
        }
    }
    wins / (pos.len() * neg.len()) as f64
}

fn mean(xs: impl IntoIterator<Item = f64>) -> f64 {
    let v: Vec<f64> = xs.into_iter().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

fn pct(x: f64) -> String {
    if x.is_nan() {
        "–".into()
    } else {
        format!("{:.0}", 100.0 * x)
    }
}

fn fixed(x: f64, digits: usize) -> String {
    if x.is_nan() {
        "–".into()
    } else {
        format!("{x:.digits$}")
    }
}

/// The rollout successes per checkpoint step of a committed run of the same
/// unit in another experiment's records under `evidence` (the first by
/// path), which says whether the retrained inputs reproduced.
fn recorded_rollouts(evidence: &Path, own: &Path, u: &Unit) -> Option<BTreeMap<usize, usize>> {
    let mut records: Vec<PathBuf> = Vec::new();
    crate::spec::walk_files(evidence, &mut |p: &Path| {
        // A sweep of the recorded runs themselves (out = the evidence root)
        // compares with the run.json beside it; a separate experiment's own
        // run.json files are retrained ones and never its reference.
        let shared = evidence == own;
        if p.file_name().is_some_and(|n| n == "run.json") && (shared || !p.starts_with(own)) {
            let dir = p.parent().unwrap_or(p);
            let tail: Vec<String> = dir
                .components()
                .rev()
                .take(4)
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect();
            if tail.len() == 4
                && tail[0] == format!("seed{}", u.seed)
                && tail[1] == u.mixture
                && tail[2] == u.scale
                && tail[3] == u.task
            {
                records.push(p.to_path_buf());
            }
        }
    });
    records.sort();
    let first = records.first()?;
    let record = crate::pipeline::read_record(first).ok()??;
    Some(
        record
            .rollouts_per_checkpoint
            .iter()
            .map(|c| (c.step, c.successes))
            .collect(),
    )
}

fn reproduced(f: &ScoresFile, steps: &BTreeMap<usize, usize>) -> bool {
    let Some(readiness) = &f.summary.readiness else {
        return false;
    };
    readiness.sets.iter().all(|s| {
        let step = s
            .name
            .trim_end_matches('/')
            .rsplit_once("step_")
            .and_then(|(_, n)| n.parse::<usize>().ok());
        step.is_some_and(|st| steps.get(&st) == Some(&s.successes))
    })
}

/// Whether any unit of `sweep` under `out` has its record.
pub fn has_records(out: &Path, sweep: &str) -> bool {
    crate::spec::seed_dirs(out)
        .into_iter()
        .any(|(.., dir)| dir.join("sweep").join(sweep).join("scores.json").is_file())
}

/// The page, rendered from the `sweep` records under `out`; `command` is
/// named on it.
pub fn markdown(out: &Path, sweep: &str, command: &str) -> Result<String> {
    let evidence = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => out,
    };
    let mut rows: BTreeMap<(String, String, String), BTreeMap<String, Vec<Cell>>> = BTreeMap::new();
    let mut per_unit: Vec<UnitFigures> = Vec::new();
    let found = units(out, sweep)?;
    if found.is_empty() {
        return Err(Error::bad(format!(
            "{}: no records of sweep {sweep:?} (…/seedS/sweep/{sweep}/scores.json)",
            out.display()
        )));
    }
    for u in &found {
        let good = reliable(&u.task);
        let f = &u.file;
        let strategies: Vec<Option<String>> = f.demos.iter().map(|d| d.strategy.clone()).collect();
        let missing = |what: &str| {
            Error::bad(format!(
                "{}/{}/{}/seed{}: the record has no {what} (curate it with compare_scorers)",
                u.task, u.scale, u.mixture, u.seed
            ))
        };
        let comp = f.scorers.as_ref().ok_or_else(|| missing("scorers"))?;
        let summary = f
            .summary
            .scorers
            .as_ref()
            .ok_or_else(|| missing("summary.scorers"))?;
        let verdict = f
            .summary
            .signal
            .as_ref()
            .and_then(|s| serde_json::to_value(s.verdict).ok())
            .and_then(|v| v.as_str().map(String::from))
            .ok_or_else(|| missing("signal"))?;
        let key = (u.task.clone(), u.scale.clone(), u.mixture.clone());
        let rec = recorded_rollouts(evidence, out, u);
        let mut fig = UnitFigures {
            key: key.clone(),
            seed: u.seed,
            verdict,
            kept_all: summary.kept_all,
            chosen: summary.chosen.name().to_string(),
            quality: BTreeMap::new(),
            reproduced: rec.as_ref().map(|r| reproduced(f, r)),
            random_expected: 0.0,
        };
        let cells = rows.entry(key).or_default();
        for s in &comp.scorers {
            let (p, r) = quality(&s.keep, &strategies, good);
            let check = summary
                .scorers
                .iter()
                .find(|c| c.scorer == s.scorer)
                .and_then(|c| c.held_out.as_ref());
            let agree = match s.scorer.name() {
                "demo-score" => f
                    .summary
                    .stability
                    .as_ref()
                    .map(|st| st.agreement)
                    .unwrap_or(f64::NAN),
                "bagged" => s.halves_agreement.unwrap_or(f64::NAN),
                _ => f64::NAN,
            };
            cells.entry(s.scorer.name().into()).or_default().push([
                p,
                r,
                check.map(|h| h.auroc).unwrap_or(f64::NAN),
                check.map(|h| h.auroc_ci90.0).unwrap_or(f64::NAN),
                s.length_spearman.unwrap_or(f64::NAN),
                demo_auroc(&s.scores, &strategies, good),
                agree,
            ]);
            if let Some(freq) = s.keep_frequency.as_ref().filter(|f| !f.is_empty()) {
                if s.scorer.name() == "bagged" {
                    // The keep rule is an experiment: other frequencies, post hoc.
                    for pi in [0.7, 0.9] {
                        let keep: Vec<bool> = freq.iter().map(|x| *x >= pi - 1e-9).collect();
                        let (pp, rr) = quality(&keep, &strategies, good);
                        let name = format!("bagged π ≥ {pi}");
                        cells.entry(name.clone()).or_default().push([
                            pp,
                            rr,
                            f64::NAN,
                            f64::NAN,
                            f64::NAN,
                            f64::NAN,
                            f64::NAN,
                        ]);
                        fig.quality.insert(name, (pp, rr));
                    }
                }
            }
            fig.quality.insert(s.scorer.name().into(), (p, r));
        }
        // auto's keep set is what the outputs hold: the demo rows' keep flags.
        let keep: Vec<bool> = f.demos.iter().map(|d| d.keep).collect();
        let (p, r) = quality(&keep, &strategies, good);
        cells.entry("auto".into()).or_default().push([
            p,
            r,
            f64::NAN,
            f64::NAN,
            f64::NAN,
            f64::NAN,
            f64::NAN,
        ]);
        fig.quality.insert("auto".into(), (p, r));
        let is_good = |s: &Option<String>| s.as_deref().is_some_and(|s| good.contains(&s));
        fig.random_expected = strategies.iter().filter(|s| is_good(s)).count() as f64
            / strategies.len().max(1) as f64;
        per_unit.push(fig);
    }

    let mut out_lines: Vec<String> = vec![
        "# Curation signals side by side".into(),
        String::new(),
        format!("Rendered by `{command}` from the committed curation"),
        "records (the plan and the rule: docs/experiments.md, 2026-12-24).".into(),
        "Precision and recall of each keep set against the oracle set (the demos of the task's".into(),
        "reliable strategies), means over seeds; held-out: AUROC of the scorer's ranking of the".into(),
        "held-out checkpoint's rollouts (first frames only), mean and mean lower bound of its 90%".into(),
        "interval; ρ: Spearman with episode length; demos ranked: AUROC of the demo scores for the".into(),
        "reliable strategies' demos against the others (strategy labels: evidence only, never read by".into(),
        "a scorer). The ranking scorers keep as many demos as demo-score's γ; `auto` is the keep set".into(),
        "the outputs hold. Agreement across rollout draws: demo-score's `--stability 4` (80% subsamples,".into(),
        "own seeds), bagged's even bags against its odd bags (disjoint draws of halves). Nothing here".into(),
        "was retrained.".into(),
        String::new(),
    ];
    for (key, by_scorer) in &rows {
        let (task, scale, mixture) = key;
        let n = by_scorer.get("demo-score").map(Vec::len).unwrap_or(0);
        let seeds = if n == 1 { "seed" } else { "seeds" };
        out_lines.push(format!("## {task} `{scale}` `{mixture}` ({n} {seeds})"));
        out_lines.push(String::new());
        out_lines.push("| scorer | demos ranked (AUROC, reliable vs not) | precision | recall | held-out AUROC | lower bound | ρ with length | keep sets agree across rollout draws |".into());
        out_lines.push("|---|---|---|---|---|---|---|---|".into());
        for name in ORDER {
            let Some(cells) = by_scorer.get(name).filter(|c| !c.is_empty()) else {
                continue;
            };
            let m: Vec<f64> = (0..7).map(|i| mean(cells.iter().map(|c| c[i]))).collect();
            let rho = if m[4].is_nan() {
                "–".into()
            } else {
                format!("{:+.2}", m[4])
            };
            let agree = if m[6].is_nan() {
                "–".into()
            } else {
                format!("{:.1}%", 100.0 * m[6])
            };
            out_lines.push(format!(
                "| {name} | {} | {}% | {}% | {} | {} | {rho} | {agree} |",
                fixed(m[5], 3),
                pct(m[0]),
                pct(m[1]),
                fixed(m[2], 3),
                fixed(m[3], 3),
            ));
        }
        let share = mean(
            per_unit
                .iter()
                .filter(|u| &u.key == key)
                .map(|u| u.random_expected),
        );
        out_lines.push(format!(
            "| (random, expected) | 0.500 | {}% | | | | | |",
            pct(share)
        ));
        out_lines.push(String::new());
        let choices: Vec<String> = per_unit
            .iter()
            .filter(|u| &u.key == key)
            .map(|u| {
                format!(
                    "seed {} ({}): {}",
                    u.seed,
                    u.verdict,
                    if u.kept_all {
                        "every demo"
                    } else {
                        u.chosen.as_str()
                    }
                )
            })
            .collect();
        out_lines.push(format!("Per seed, `auto`'s choice: {}", choices.join("; ")));
        out_lines.push(String::new());
    }

    let checked: Vec<&UnitFigures> = per_unit.iter().filter(|u| u.reproduced.is_some()).collect();
    let same = checked
        .iter()
        .filter(|u| u.reproduced == Some(true))
        .count();
    let differing: Vec<String> = checked
        .iter()
        .filter(|u| u.reproduced != Some(true))
        .map(|u| format!("{} seed {}", u.key.2, u.seed))
        .collect();
    out_lines.push("## Inputs".into());
    out_lines.push(String::new());
    out_lines.push(format!(
        "The base policies and rollouts were trained again for these records. {} of {} units have a committed earlier run of the same mixture and seed; on {same} of them every rollout set's success count equals the recorded one{}.",
        checked.len(),
        per_unit.len(),
        if differing.is_empty() {
            String::new()
        } else {
            format!(" (differing: {})", differing.join(", "))
        }
    ));
    out_lines.push(String::new());
    let informative: Vec<&UnitFigures> = per_unit
        .iter()
        .filter(|u| u.verdict == "informative")
        .collect();
    out_lines.push("## The rule's first half".into());
    out_lines.push(String::new());
    out_lines.push(format!(
        "Units where demo-score's verdict is informative: {} of {}. Per scorer: on how many of them its precision is above demo-score's, and its mean recall minus demo-score's (the default changes only at two thirds or more, and at most 10 points less recall, before any retraining).",
        informative.len(),
        per_unit.len()
    ));
    out_lines.push(String::new());
    out_lines.push("| scorer | precision above demo-score's | recall − demo-score's |".into());
    out_lines.push("|---|---|---|".into());
    // Only the scorers the records hold (an older sweep has no policy scorers).
    let present = |name: &str| per_unit.iter().any(|u| u.quality.contains_key(name));
    for name in ORDER[1..].iter().filter(|n| present(n)) {
        let mut above = 0;
        let mut diffs = Vec::new();
        for u in &informative {
            let (Some((p, r)), Some((p0, r0))) =
                (u.quality.get(*name), u.quality.get("demo-score"))
            else {
                continue;
            };
            if !p.is_nan() && !p0.is_nan() && *p > p0 + 1e-9 {
                above += 1;
            }
            diffs.push(r - r0);
        }
        let diff = mean(diffs);
        let diff = if diff.is_nan() {
            "–".to_string()
        } else {
            format!("{:+.1} points", 100.0 * diff)
        };
        out_lines.push(format!(
            "| {name} | {above} of {} | {diff} |",
            informative.len()
        ));
    }
    Ok(out_lines.join("\n") + "\n")
}
