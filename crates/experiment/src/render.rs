//! Figures from results files, never typed by hand: a benchmark's
//! `results.json` (and its runs' `run.json`) rendered as a Markdown page for
//! `docs/` and a self-contained HTML report — success per method over seeds
//! with intervals, keep rate per strategy, how Demo-SCORE's scores track
//! episode length, and what adding the kept rollouts to the kept demos costs.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use demo_score_curate::ScoresFile;
use demo_score_data::{atomic, DataError};
use demo_score_plot as plot;

use crate::aggregate::MethodAggregate;
use crate::bench::BenchResults;
use crate::error::{Error, Result};
use crate::method::Method;
use crate::pipeline::RunRecord;
use crate::report::{esc, inline_svg};
use crate::results::read_json;

/// What [`render`] read, for the page.
struct Inputs {
    bench: BenchResults,
    /// (mixture, seed) → Spearman ρ of `demo-score`'s scores with length.
    rho: BTreeMap<(String, u64), f64>,
    /// (mixture, seed) → the standard curation's kept successful rollouts,
    /// from its `scores.json` where the run folder still holds it.
    kept_rollouts: BTreeMap<(String, u64), KeptRollouts>,
    /// The binary commit each run's `run.json` records → how many runs.
    commits: BTreeMap<String, usize>,
    /// How many runs' `run.json` were read (a run completed by a later
    /// binary counts under two commits).
    runs_recorded: usize,
}

/// A curation's kept successful rollouts: what the rollout-adding methods
/// add to the kept demos, and how far they lie from the demos.
struct KeptRollouts {
    kept: usize,
    successful: usize,
    /// Median distance of the kept ones' states to the demos', in units of
    /// the demos' own spacing (coverage reversed).
    distance_to_demos: Option<f32>,
}

/// The methods that train on the kept demos plus (some of) the kept
/// successful rollouts, in the columns' order: the paper's recipe first.
const ROLLOUT_ADDING: [(Method, &str); 4] = [
    (Method::DemoScore, "+ all (the paper's)"),
    (Method::DemoScoreLastRollouts, "+ last checkpoint's"),
    (Method::DemoScoreLightRollouts, "+ at weight 0.25"),
    (Method::DemoScoreStrictRollouts, "+ above the demos' median"),
];

fn read(root: &Path) -> Result<Inputs> {
    let bench: BenchResults = read_json(&root.join("results.json"))?;
    let mut rho = BTreeMap::new();
    let mut commits = BTreeMap::new();
    let mut runs_recorded = 0;
    let mut kept_rollouts = BTreeMap::new();
    let runs: std::collections::BTreeSet<(&str, u64)> = bench
        .rows
        .iter()
        .map(|r| (r.mixture.as_str(), r.seed))
        .collect();
    for (mixture, seed) in runs {
        let dir = root.join(mixture).join(format!("seed{seed}"));
        let key = (mixture.to_string(), seed);
        let scores = dir
            .join("curate")
            .join(crate::method::Curation::Standard.dir_name())
            .join("scores.json");
        if let Ok(f) = ScoresFile::read(&scores) {
            kept_rollouts.insert(
                key.clone(),
                KeptRollouts {
                    kept: f.summary.successful_rollouts_kept,
                    successful: f.summary.successful_rollouts,
                    distance_to_demos: f.summary.kept_rollouts_distance_to_demos,
                },
            );
        }
        let Ok(rec) = read_json::<RunRecord>(&dir.join("run.json")) else {
            continue;
        };
        if let Some(Some(v)) = rec.score_length_correlation.get("demo-score") {
            rho.insert(key, *v);
        }
        // A run completed by a later binary counts under each commit.
        let commit = rec
            .versions
            .commit
            .unwrap_or_else(|| NOT_RECORDED.to_string());
        let mut made_by: BTreeSet<String> = rec
            .versions
            .earlier_commits
            .into_iter()
            .map(|c| {
                if c == "not recorded" {
                    NOT_RECORDED.to_string()
                } else {
                    c
                }
            })
            .collect();
        made_by.insert(commit);
        runs_recorded += 1;
        for c in made_by {
            *commits.entry(c).or_insert(0) += 1;
        }
    }
    Ok(Inputs {
        bench,
        rho,
        kept_rollouts,
        commits,
        runs_recorded,
    })
}

/// What the page says of runs whose `run.json` has no commit.
const NOT_RECORDED: &str = "not recorded (built before 6f7c3af)";

/// "Runs by binary commit: 75fc23d (4)", from the runs' `run.json`.
fn commits_text(commits: &BTreeMap<String, usize>, runs: usize) -> String {
    if commits.is_empty() {
        return "No run's `run.json` was found.".to_string();
    }
    let parts: Vec<String> = commits
        .iter()
        .map(|(c, n)| format!("{c}: {n} run{}", if *n == 1 { "" } else { "s" }))
        .collect();
    let counted: usize = commits.values().sum();
    format!(
        "Runs by the binary's commit (from `run.json`{}): {}.",
        if counted > runs {
            "; a run completed by a later binary counts under each of its commits"
        } else {
            ""
        },
        parts.join("; ")
    )
}

/// The page's section on what adding the kept successful rollouts to the
/// kept demos costs, per run and per mixture (the evidence issue's "when do
/// rollouts help"); empty unless the bench has the kept demos alone and at
/// least one method that adds rollouts to them.
fn rollouts_section(inp: &Inputs) -> String {
    let b = &inp.bench;
    let has = |m: Method| b.rows.iter().any(|r| r.result.method == m);
    let cols: Vec<(Method, &str)> = ROLLOUT_ADDING
        .into_iter()
        .filter(|(m, _)| has(*m))
        .collect();
    if !has(Method::DemoScoreDemos) || cols.is_empty() {
        return String::new();
    }
    let mut rate: BTreeMap<(&str, u64, Method), f64> = BTreeMap::new();
    for r in &b.rows {
        rate.insert(
            (r.mixture.as_str(), r.seed, r.result.method),
            r.result.success.rate,
        );
    }
    let mut md = String::from(
        "\n## What adding the kept rollouts costs\n\nSuccess of the kept demos alone (`demo-score-demos`) and, for each way of adding the standard curation's kept successful rollouts to them, its success and in brackets the difference in points against the kept demos alone. *Rollouts kept*: kept of the successful rollouts; *distance*: the median over them of their states' median distance to the nearest demo state, in units of the demos' own spacing (1 = as close as a demo's states lie to the other demos'; coverage reversed). Both from the run's `curate/demo-score/scores.json` (— where the run folder does not hold it).\n\n",
    );
    md.push_str("| mixture | seed | rollouts kept | distance | demos alone |");
    for (_, label) in &cols {
        md.push_str(&format!(" {label} |"));
    }
    md.push_str("\n|---|---|---|---|---|");
    md.push_str(&"---|".repeat(cols.len()));
    md.push('\n');
    let mut seeds: BTreeMap<&str, Vec<u64>> = BTreeMap::new();
    for (m, s, method) in rate.keys() {
        if *method == Method::DemoScoreDemos {
            seeds.entry(m).or_default().push(*s);
        }
    }
    let cell = |with: Option<f64>, alone: f64| match with {
        Some(w) => format!(" {:.1}% ({:+.1}) |", 100.0 * w, 100.0 * (w - alone)),
        None => " — |".to_string(),
    };
    for (m, ss) in &seeds {
        // Per-mixture means over the seeds that have both figures.
        let mut sums = vec![(0.0, 0.0, 0usize); cols.len()];
        let mut alone_sum = 0.0;
        for &s in ss {
            let alone = rate[&(*m, s, Method::DemoScoreDemos)];
            alone_sum += alone;
            let (kept, dist) = match inp.kept_rollouts.get(&(m.to_string(), s)) {
                Some(k) => (
                    format!("{} of {}", k.kept, k.successful),
                    k.distance_to_demos
                        .map_or("—".into(), |d| format!("{d:.2}")),
                ),
                None => ("—".into(), "—".into()),
            };
            md.push_str(&format!(
                "| {m} | {s} | {kept} | {dist} | {:.1}% |",
                100.0 * alone
            ));
            for (i, (method, _)) in cols.iter().enumerate() {
                let with = rate.get(&(*m, s, *method)).copied();
                if let Some(w) = with {
                    sums[i].0 += w;
                    sums[i].1 += w - alone;
                    sums[i].2 += 1;
                }
                md.push_str(&cell(with, alone));
            }
            md.push('\n');
        }
        if ss.len() > 1 {
            md.push_str(&format!(
                "| {m} | mean of {} | | | {:.1}% |",
                ss.len(),
                100.0 * alone_sum / ss.len() as f64
            ));
            for (w, d, n) in &sums {
                if *n == 0 {
                    md.push_str(" — |");
                } else {
                    md.push_str(&format!(
                        " {:.1}% ({:+.1}, {n} seeds) |",
                        100.0 * w / *n as f64,
                        100.0 * d / *n as f64
                    ));
                }
            }
            md.push('\n');
        }
    }
    md
}

/// Kept / total demos per strategy, summed over seeds, per (mixture, method).
fn keep_rates(b: &BenchResults) -> BTreeMap<(String, Method), BTreeMap<String, (usize, usize)>> {
    let mut out: BTreeMap<(String, Method), BTreeMap<String, (usize, usize)>> = BTreeMap::new();
    for r in &b.rows {
        let e = out.entry((r.mixture.clone(), r.result.method)).or_default();
        for (s, (k, n)) in &r.result.demos_kept_per_strategy {
            let c = e.entry(s.clone()).or_default();
            c.0 += k;
            c.1 += n;
        }
    }
    out
}

fn markdown(root: &Path, inp: &Inputs, command: &str) -> String {
    let b = &inp.bench;
    let mut md = format!(
        "# {} at the `{}` scale: results over seeds\n\nRendered by `{command}` from `{}` — do not edit by hand.{} {}\n\n",
        b.task,
        b.scale.name(),
        root.join("results.json").display(),
        if b.curation.is_empty() {
            String::new()
        } else {
            format!(" Curation: `{}`.", b.curation)
        },
        commits_text(&inp.commits, inp.runs_recorded)
    );
    if b.rows
        .iter()
        .any(|r| r.result.method == Method::RECOMMENDED)
    {
        md.push_str(&format!("{}\n\n", Method::recommended_note()));
    }
    md.push_str(&crate::aggregate::markdown(&b.over_seeds));
    md.push_str("\n## Demos kept per strategy (summed over seeds)\n\n| mixture | method | kept / total per strategy |\n|---|---|---|\n");
    for ((m, method), per) in keep_rates(b) {
        if !method.selects_demos() {
            continue;
        }
        let cells: Vec<String> = per
            .iter()
            .map(|(s, (k, n))| {
                format!(
                    "{s} {k}/{n} ({:.0}%)",
                    100.0 * *k as f64 / (*n).max(1) as f64
                )
            })
            .collect();
        md.push_str(&format!("| {m} | {method} | {} |\n", cells.join(", ")));
    }
    md.push_str("\n## Do Demo-SCORE's scores track episode length?\n\nSpearman ρ between each demo's score and its length (`demo-score` curation), per seed.\n\n| mixture | ρ per seed | mean |\n|---|---|---|\n");
    let mut by_mix: BTreeMap<&str, Vec<(u64, f64)>> = BTreeMap::new();
    for ((m, s), r) in &inp.rho {
        by_mix.entry(m.as_str()).or_default().push((*s, *r));
    }
    for (m, v) in by_mix {
        let mean = v.iter().map(|x| x.1).sum::<f64>() / v.len() as f64;
        let per: Vec<String> = v.iter().map(|(s, r)| format!("seed {s}: {r:.2}")).collect();
        md.push_str(&format!("| {m} | {} | {mean:.2} |\n", per.join(", ")));
    }
    md.push_str(&rollouts_section(inp));
    md
}

/// Render the bench at `root` (`OUT/TASK/SCALE`) into `md_out` and, when
/// given, a self-contained `html_out`; `command` is recorded on the page.
pub fn render(root: &Path, md_out: &Path, html_out: Option<&Path>, command: &str) -> Result<()> {
    let inp = read(root)?;
    let md = markdown(root, &inp, command);
    crate::results::write_text(md_out, &md)?;
    let Some(html_out) = html_out else {
        return Ok(());
    };
    let mut by_mix: BTreeMap<&str, Vec<&MethodAggregate>> = BTreeMap::new();
    for a in &inp.bench.over_seeds {
        by_mix.entry(a.mixture.as_str()).or_default().push(a);
    }
    let mut html = format!(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>demo-score — {t} over seeds</title>\
         <style>body{{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}}svg{{max-width:100%;height:auto}}\
         pre{{white-space:pre-wrap;background:#f6f6f6;padding:1em}}</style></head><body><h1>{t}, {s} scale: success over seeds</h1>\
         <p>Mean success over training seeds with 90% bootstrap intervals over seeds and evaluation episodes. Rendered by <code>{c}</code>. {k}</p>",
        k = esc(&commits_text(&inp.commits, inp.runs_recorded)),
        t = esc(&inp.bench.task),
        s = inp.bench.scale.name(),
        c = esc(command)
    );
    let keeps = keep_rates(&inp.bench);
    let tmp = tempfile_dir(html_out)?;
    for (m, aggs) in by_mix {
        let stem = tmp.join(format!(
            "success_{}",
            m.replace(|c: char| !c.is_ascii_alphanumeric(), "_")
        ));
        plot::write_bar_chart(
            &stem,
            &plot::BarChart {
                title: &format!(
                    "{m}: success over {} seed(s)",
                    aggs.first().map(|a| a.seeds.len()).unwrap_or(0)
                ),
                y_label: "success rate",
                bars: aggs
                    .iter()
                    .map(|a| (a.method.to_string(), a.mean, a.ci90.0, a.ci90.1))
                    .collect(),
                y_range: (0.0, 1.0),
            },
        )
        .map_err(Error::runtime)?;
        html.push_str(&format!("<h2>{}</h2>", esc(m)));
        html.push_str(&inline_svg(&stem.with_extension("svg")));
        // Keep rate per strategy of each method that selects demos, summed
        // over seeds: a table (a chart of method × strategy bars is unreadable).
        let rows: Vec<String> = keeps
            .iter()
            .filter(|((mix, method), _)| mix == m && method.selects_demos())
            .map(|((_, method), per)| {
                let cells: String = per
                    .iter()
                    .map(|(strategy, (k, n))| {
                        format!(
                            "{} {k}/{n} ({:.0}%)",
                            esc(strategy),
                            100.0 * *k as f64 / (*n).max(1) as f64
                        )
                    })
                    .collect::<Vec<_>>()
                    .join(", ");
                format!("<tr><td>{method}</td><td>{cells}</td></tr>")
            })
            .collect();
        if !rows.is_empty() {
            html.push_str(&format!(
                "<h3>Demos kept per strategy (all seeds)</h3><table border=\"1\" cellpadding=\"4\" style=\"border-collapse:collapse\"><tr><th>method</th><th>kept / total per strategy</th></tr>{}</table>",
                rows.concat()
            ));
        }
    }
    let _ = std::fs::remove_dir_all(&tmp);
    html.push_str(&format!(
        "<h2>Tables</h2><pre>{}</pre></body></html>\n",
        esc(&md)
    ));
    atomic::write_file(html_out, |t| {
        std::fs::write(t, &html)
            .map_err(|e| DataError::io(format!("writing {}", html_out.display()), e))
    })?;
    Ok(())
}

/// A scratch folder beside `out` for the charts before they are inlined.
fn tempfile_dir(out: &Path) -> Result<std::path::PathBuf> {
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let dir = parent.join(format!(".render-charts-{}", std::process::id()));
    std::fs::create_dir_all(&dir)
        .map_err(|e| Error::runtime(format!("creating {}: {e}", dir.display())))?;
    Ok(dir)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::{BenchRow, ScaleName};
    use crate::results::{write_json, MethodResult};
    use crate::rollout::wilson90;

    #[test]
    fn a_bench_renders_from_its_results_file() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("gap-reach/quick");
        std::fs::create_dir_all(&root).unwrap();
        let row = |seed: u64, method: Method, ok: usize, kept: usize| BenchRow {
            mixture: "even".into(),
            seed,
            result: MethodResult {
                method,
                success: wilson90(ok, 10),
                train_episodes: 10,
                demos_kept_per_strategy: [("narrow".to_string(), (kept, 5))].into(),
                rollouts_used: 0,
                train_seconds: 1.0,
                eval_seconds: 1.0,
                episode_incidents: Vec::new(),
            },
        };
        let rows = vec![
            row(0, Method::Base, 3, 5),
            row(0, Method::DemoScoreDemos, 8, 1),
            row(0, Method::DemoScore, 6, 1),
            row(1, Method::Base, 5, 5),
            row(1, Method::DemoScoreDemos, 9, 0),
            row(1, Method::DemoScore, 7, 0),
        ];
        let over_seeds = crate::aggregate::aggregate(&root, &rows, &[]);
        let bench = BenchResults {
            task: "gap-reach".into(),
            scale: ScaleName::Quick,
            interval: "90% Wilson score".into(),
            curation: String::new(),
            rows,
            over_seeds,
        };
        write_json(&root.join("results.json"), &bench).unwrap();
        let md = dir.path().join("page.md");
        let html = dir.path().join("page.html");
        render(&root, &md, Some(&html), "demo-score bench render").unwrap();
        let text = std::fs::read_to_string(&md).unwrap();
        assert!(
            text.contains("| even | demo-score-demos | 2 | 85.0% |"),
            "{text}"
        );
        assert!(
            text.contains("| even | demo-score-demos | narrow 1/10 (10%) |"),
            "{text}"
        );
        // What the kept rollouts cost, per seed and on average (this run
        // folder holds no scores.json, so no rollout counts or distances).
        assert!(
            text.contains("| even | 0 | — | — | 80.0% | 60.0% (-20.0) |"),
            "{text}"
        );
        assert!(
            text.contains("| even | mean of 2 | | | 85.0% | 65.0% (-20.0, 2 seeds) |"),
            "{text}"
        );
        assert!(!text.contains("above the demos' median |"), "{text}");
        let page = std::fs::read_to_string(&html).unwrap();
        assert!(page.contains("<svg") && page.contains("Rendered by"));
        assert_eq!(
            page.matches("<svg").count(),
            1,
            "a success chart per mixture"
        );
        assert!(
            page.contains("<td>demo-score-demos</td><td>narrow 1/10 (10%)</td>"),
            "{page}"
        );
        let left: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(left.len(), 3, "no scratch left: {left:?}");
        assert!(text.contains("No run's `run.json` was found."), "{text}");
    }

    #[test]
    fn the_page_names_the_commits_its_runs_were_made_with() {
        let c: BTreeMap<String, usize> =
            [("75fc23d".to_string(), 4), (NOT_RECORDED.to_string(), 1)].into();
        assert_eq!(
            commits_text(&c, 5),
            "Runs by the binary's commit (from `run.json`): 75fc23d: 4 runs; not recorded (built before 6f7c3af): 1 run."
        );
        // The oracle added to one of the 4 by a later binary.
        let c: BTreeMap<String, usize> =
            [("75fc23d".to_string(), 4), ("9a1b2c3".to_string(), 1)].into();
        assert_eq!(
            commits_text(&c, 4),
            "Runs by the binary's commit (from `run.json`; a run completed by a later binary counts under each of its commits): 75fc23d: 4 runs; 9a1b2c3: 1 run."
        );
    }
}
