//! The pipeline's report: `report.html` (self-contained: every chart inlined
//! as SVG) and the same charts as PNG/SVG under `plots/`.
//!
//! Charts: success rate per method with 90% intervals; keep rate per strategy;
//! Demo-SCORE's score histograms with γ; and the paper's Figure 5 view — step
//! against the first principal component of the state, for rollouts of the
//! first and last checkpoints (successful vs failed), for the demos (kept vs
//! dropped) and for the curated policy's evaluation rollouts.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use demo_score_curate::ScoresFile;
use demo_score_data::keys::STATE;
use demo_score_data::{self as data, atomic, DataError, Dataset, ReadOptions};
use demo_score_plot as plot;
pub(crate) use plot::html::{esc, inline_svg};

use crate::config::PipelineConfig;
use crate::error::Result;
use crate::method::Method;
use crate::results::MethodResult;

pub use demo_score_curate::report::first_pc;

fn project(ds: &Dataset, e: usize, pc: &(Vec<f64>, Vec<f64>)) -> Vec<(f64, f64)> {
    match ds.episodes[e].feature(STATE) {
        Some(x) => demo_score_curate::report::project(x, pc),
        None => Vec::new(),
    }
}

fn by_success(ds: &Dataset, pc: &(Vec<f64>, Vec<f64>)) -> Vec<(String, Vec<plot::Trajectory>)> {
    let mut ok = Vec::new();
    let mut fail = Vec::new();
    for e in 0..ds.episodes.len() {
        let t = project(ds, e, pc);
        if ds.episodes[e].success == Some(1.0) {
            ok.push(t);
        } else {
            fail.push(t);
        }
    }
    vec![("success".into(), ok), ("failure".into(), fail)]
}

/// Write `plots/` and `report.html` into the run folder `out`.
pub fn write(
    out: &Path,
    demos: &Dataset,
    sets: &[(PathBuf, &Dataset)],
    curated: &BTreeMap<Method, PathBuf>,
    results: &[MethodResult],
    cfg: &PipelineConfig,
) -> Result<()> {
    let plots = out.join("plots");
    let rt = |e: String| DataError::runtime("drawing the report", e);
    let dims = demos.feature_spec(STATE).map(|f| f.dims).unwrap_or(0);
    let demo_rows: Vec<f32> = demos
        .episodes
        .iter()
        .filter_map(|e| e.feature(STATE))
        .flatten()
        .copied()
        .collect();
    let pc = first_pc(&demo_rows, dims.max(1));
    // Which demo-score variant the Figure 5 view shows.
    let variant = [
        Method::DemoScore,
        Method::DemoScoreChunk,
        Method::DemoScoreTraj,
        Method::DemoScoreNoCv,
    ]
    .into_iter()
    .find(|v| curated.contains_key(v));
    let keep: Option<Vec<bool>> = variant.and_then(|v| {
        let s = ScoresFile::read(&curated[&v].join("scores.json")).ok()?;
        Some(s.demos.iter().map(|r| r.keep).collect())
    });
    let final_rollouts = variant
        .map(|v| out.join("eval").join(v.name()))
        .filter(|p| p.exists())
        .and_then(|p| data::open(&p, &ReadOptions::default()).ok());

    atomic::write_dir(&plots, |tmp| {
        plot::write_bar_chart(
            &tmp.join("success"),
            &plot::BarChart {
                title: &format!("success on {} (90% Wilson intervals)", cfg.task),
                y_label: "success rate",
                bars: results
                    .iter()
                    .map(|r| {
                        (
                            r.method.to_string(),
                            r.success.rate,
                            r.success.ci90_low,
                            r.success.ci90_high,
                        )
                    })
                    .collect(),
                y_range: (0.0, 1.0),
            },
        )
        .map_err(rt)?;
        if dims > 0 {
            if let (Some((_, first)), Some((_, last))) = (sets.first(), sets.last()) {
                for (name, ds, title) in [
                    ("fig5_early", first, "rollouts, first checkpoint"),
                    ("fig5_late", last, "rollouts, last checkpoint"),
                ] {
                    plot::write_trajectories(
                        &tmp.join(name),
                        &plot::Trajectories {
                            title,
                            x_label: "step",
                            y_label: "state PC1",
                            classes: by_success(ds, &pc),
                        },
                    )
                    .map_err(rt)?;
                }
            }
            if let Some(keep) = &keep {
                let mut kept = Vec::new();
                let mut dropped = Vec::new();
                for (e, k) in keep.iter().enumerate().take(demos.episodes.len()) {
                    if *k {
                        kept.push(project(demos, e, &pc));
                    } else {
                        dropped.push(project(demos, e, &pc));
                    }
                }
                plot::write_trajectories(
                    &tmp.join("fig5_demos"),
                    &plot::Trajectories {
                        title: "demos, kept vs dropped by Demo-SCORE",
                        x_label: "step",
                        y_label: "state PC1",
                        classes: vec![("kept".into(), kept), ("dropped".into(), dropped)],
                    },
                )
                .map_err(rt)?;
            }
            if let Some(ds) = &final_rollouts {
                plot::write_trajectories(
                    &tmp.join("fig5_final"),
                    &plot::Trajectories {
                        title: "curated policy, evaluation rollouts",
                        x_label: "step",
                        y_label: "state PC1",
                        classes: by_success(ds, &pc),
                    },
                )
                .map_err(rt)?;
            }
        }
        Ok(())
    })?;

    let mut html = String::new();
    html.push_str(&format!(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>demo-score report — {task}</title>\
         <style>body{{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}}\
         table{{border-collapse:collapse;margin:1em 0}}td,th{{border:1px solid #bbb;padding:4px 8px;text-align:right}}\
         th:first-child,td:first-child{{text-align:left}}.grid{{display:grid;grid-template-columns:1fr 1fr;gap:8px}}\
         svg{{max-width:100%;height:auto}}</style></head><body>\
         <h1>demo-score — {task}</h1><p>Mixture <code>{mix}</code>; {policy} ({preset}) policy, {steps} steps, \
         {c} checkpoints × {m} rollouts, {n} evaluation episodes per method (the same seeds for every method), seed {seed}.</p>",
        task = esc(&cfg.task),
        mix = esc(cfg.demos.as_ref().map(|p| p.display().to_string()).unwrap_or_else(|| cfg.mixture.clone()).as_str()),
        policy = esc(&cfg.policy),
        preset = esc(&cfg.preset),
        steps = cfg.steps,
        c = cfg.checkpoints,
        m = cfg.rollouts,
        n = cfg.eval_episodes,
        seed = cfg.seed
    ));
    html.push_str("<h2>Success rate per method</h2>");
    html.push_str(&inline_svg(&plots.join("success.svg")));
    html.push_str("<table><tr><th>method</th><th>success</th><th>90% CI</th><th>training episodes</th><th>rollouts used</th></tr>");
    for r in results {
        html.push_str(&format!(
            "<tr><td>{}</td><td>{:.1}%</td><td>[{:.1}, {:.1}]</td><td>{}</td><td>{}</td></tr>",
            esc(r.method.name()),
            100.0 * r.success.rate,
            100.0 * r.success.ci90_low,
            100.0 * r.success.ci90_high,
            r.train_episodes,
            r.rollouts_used
        ));
    }
    html.push_str("</table><h2>Demos kept per strategy</h2><table><tr><th>method</th><th>strategy</th><th>kept</th><th>keep rate</th></tr>");
    // Methods that train on every demo keep them all: nothing to show.
    for r in results.iter().filter(|r| r.method.selects_demos()) {
        for (s, (k, n)) in &r.demos_kept_per_strategy {
            html.push_str(&format!(
                "<tr><td>{}</td><td>{}</td><td>{k} of {n}</td><td>{:.0}%</td></tr>",
                esc(r.method.name()),
                esc(s),
                100.0 * *k as f64 / (*n).max(1) as f64
            ));
        }
    }
    html.push_str("</table>");
    if !curated.is_empty() {
        html.push_str("<h2>Demo scores with γ</h2>");
        let mut seen = std::collections::BTreeSet::new();
        for (v, dir) in curated {
            if !seen.insert(dir.clone()) {
                continue;
            }
            html.push_str(&format!("<h3>{}</h3>", esc(v.name())));
            html.push_str(&inline_svg(&dir.join("score_histogram.svg")));
            html.push_str(&coverage_note(dir));
        }
    }
    html.push_str("<h2>States over time (the paper's Figure 5 view)</h2><p>Step against the first principal component of <code>observation.state</code> (fitted on the demos).</p><div class=\"grid\">");
    for f in ["fig5_early", "fig5_late", "fig5_demos", "fig5_final"] {
        let p = plots.join(format!("{f}.svg"));
        if p.exists() {
            html.push_str(&format!("<div>{}</div>", inline_svg(&p)));
        }
    }
    html.push_str("</div></body></html>\n");
    let path = out.join("report.html");
    atomic::write_file(&path, |tmp| {
        std::fs::write(tmp, &html)
            .map_err(|e| DataError::io(format!("writing {}", path.display()), e))
    })?;
    Ok(())
}

/// One paragraph on how far the demos lie from the chosen classifier's
/// rollouts (from the variant's scores.json), or nothing when absent.
fn coverage_note(curate_dir: &Path) -> String {
    let Ok(s) = ScoresFile::read(&curate_dir.join("scores.json")) else {
        return String::new();
    };
    let c = &s.summary.coverage;
    if c.rollout_distance_per_strategy.is_empty() {
        return String::new();
    }
    let parts: Vec<String> = c
        .rollout_distance_per_strategy
        .iter()
        .map(|(k, d)| format!("{} {d:.2}", esc(k)))
        .collect();
    let n = c.demos_extrapolated;
    let signal = s
        .summary
        .signal
        .as_ref()
        .map(|g| {
            format!(
                "<p><b>Classifier signal: {}.</b> {}</p>",
                g.verdict.name(),
                esc(&g.line())
            )
        })
        .unwrap_or_default();
    signal
        + &format!(
            "<p>Median distance of each strategy's demos to the chosen classifier's rollouts \
         (1 = as far as a rollout is from the other rollouts): {}. {}</p>",
            parts.join(", "),
            if n == 0 {
                "No demo lies mostly outside them.".to_string()
            } else {
                format!("<b>{n} demos lie mostly outside them: their scores are extrapolation.</b>")
            }
        )
}
