//! `report.html` for a curation of the user's own data (`curate --report`):
//! one self-contained page to read before trusting a keep set.
//!
//! In reading order: the verdict and every warning; the keep counts (per
//! strategy where labelled) and how the score relates to episode length (a
//! score that mostly tracks length is a length filter); the score histogram
//! with γ; each checkpoint's rollout success with its candidate's held-out
//! figures; the candidates' held-out loss curves; the paper's Figure 5 view
//! (step against the first principal component of the classifier's input,
//! for the first and last checkpoints' rollouts and for the demos kept vs
//! dropped); the demos ranked by score, with still frames of a LeRobot
//! dataset's first camera video where `ffmpeg` is found; the options.

use std::path::Path;

use demo_score_data::{DataError, Dataset, Format};
use demo_score_plot::html::{esc, inline_svg};
use demo_score_plot::{self as plot, BarChart, Trajectories, Trajectory};

use crate::engine::{CurateResult, RolloutSet};
use crate::summary::ScoresSummary;

/// First principal component of the rows (power iteration on the
/// covariance): (mean, unit direction).
pub fn first_pc(rows: &[f32], dims: usize) -> (Vec<f64>, Vec<f64>) {
    let n = (rows.len() / dims.max(1)).max(1);
    let mut mean = vec![0f64; dims];
    for r in rows.chunks_exact(dims) {
        for (m, &v) in mean.iter_mut().zip(r) {
            *m += v as f64 / n as f64;
        }
    }
    let mut cov = vec![0f64; dims * dims];
    for r in rows.chunks_exact(dims) {
        for i in 0..dims {
            for j in 0..dims {
                cov[i * dims + j] += (r[i] as f64 - mean[i]) * (r[j] as f64 - mean[j]);
            }
        }
    }
    let mut v = vec![1.0 / (dims as f64).sqrt(); dims];
    for _ in 0..200 {
        let mut w = vec![0f64; dims];
        for i in 0..dims {
            for j in 0..dims {
                w[i] += cov[i * dims + j] * v[j];
            }
        }
        let norm = w.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm < 1e-30 {
            break;
        }
        v = w.iter().map(|x| x / norm).collect();
    }
    (mean, v)
}

/// `(step, projection on pc)` for each frame of a row-major episode matrix.
pub fn project(rows: &[f32], pc: &(Vec<f64>, Vec<f64>)) -> Trajectory {
    let d = pc.0.len().max(1);
    rows.chunks_exact(d)
        .enumerate()
        .map(|(t, r)| {
            let p: f64 = r
                .iter()
                .zip(&pc.0)
                .zip(&pc.1)
                .map(|((&v, m), c)| (v as f64 - m) * c)
                .sum();
            (t as f64, p)
        })
        .collect()
}

/// Spearman's rank correlation of `x` and `y` (ties get their mean rank);
/// `None` for fewer than 3 pairs or a constant variable.
pub fn spearman(x: &[f64], y: &[f64]) -> Option<f64> {
    fn ranks(v: &[f64]) -> Vec<f64> {
        let mut idx: Vec<usize> = (0..v.len()).collect();
        idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
        let mut r = vec![0.0; v.len()];
        let mut i = 0;
        while i < idx.len() {
            let mut j = i + 1;
            while j < idx.len() && v[idx[j]] == v[idx[i]] {
                j += 1;
            }
            let mean = (i + j - 1) as f64 / 2.0 + 1.0;
            for &k in &idx[i..j] {
                r[k] = mean;
            }
            i = j;
        }
        r
    }
    if x.len() != y.len() || x.len() < 3 {
        return None;
    }
    let (rx, ry) = (ranks(x), ranks(y));
    let n = x.len() as f64;
    let (mx, my) = (rx.iter().sum::<f64>() / n, ry.iter().sum::<f64>() / n);
    let cov: f64 = rx.iter().zip(&ry).map(|(a, b)| (a - mx) * (b - my)).sum();
    let vx: f64 = rx.iter().map(|a| (a - mx).powi(2)).sum();
    let vy: f64 = ry.iter().map(|b| (b - my).powi(2)).sum();
    (vx > 0.0 && vy > 0.0).then(|| cov / (vx * vy).sqrt())
}

/// Wilson 90% interval of `k` successes in `n`.
fn wilson90(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.6448536269514722f64;
    let (n, p) = (n as f64, k as f64 / n as f64);
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// The classifier's input features, standardised by the demos' mean and
/// spread (so no one dimension's units dominate the projection).
struct Projection {
    keys: Vec<String>,
    scale: Vec<f64>,
    pc: (Vec<f64>, Vec<f64>),
}

impl Projection {
    fn fit(demos: &Dataset, keys: &[String]) -> Option<Projection> {
        let mut rows = Vec::new();
        let mut dims = 0;
        for e in 0..demos.episodes.len() {
            let (m, d) = demos.episode_matrix(e, keys).ok()?;
            dims = d;
            rows.extend(m);
        }
        if dims == 0 || rows.is_empty() {
            return None;
        }
        let n = (rows.len() / dims) as f64;
        let mut mean = vec![0f64; dims];
        let mut sq = vec![0f64; dims];
        for r in rows.chunks_exact(dims) {
            for j in 0..dims {
                mean[j] += r[j] as f64 / n;
                sq[j] += (r[j] as f64).powi(2) / n;
            }
        }
        let scale: Vec<f64> = (0..dims)
            .map(|j| {
                let sd = (sq[j] - mean[j] * mean[j]).max(0.0).sqrt();
                if sd > 1e-12 {
                    1.0 / sd
                } else {
                    1.0
                }
            })
            .collect();
        for r in rows.chunks_exact_mut(dims) {
            for (v, k) in r.iter_mut().zip(&scale) {
                *v = (*v as f64 * k) as f32;
            }
        }
        Some(Projection {
            keys: keys.to_vec(),
            scale,
            pc: first_pc(&rows, dims),
        })
    }

    fn episode(&self, ds: &Dataset, e: usize) -> Trajectory {
        let Ok((mut m, d)) = ds.episode_matrix(e, &self.keys) else {
            return Vec::new();
        };
        if d != self.scale.len() {
            return Vec::new();
        }
        for r in m.chunks_exact_mut(d) {
            for (v, k) in r.iter_mut().zip(&self.scale) {
                *v = (*v as f64 * k) as f32;
            }
        }
        project(&m, &self.pc)
    }
}

/// Trajectories per class (success / failure, kept / dropped).
type Classes = Vec<(String, Vec<Trajectory>)>;

fn chart_err(e: String) -> DataError {
    DataError::runtime("drawing the report", e)
}

/// Write `report.html` (and its charts under `report/`) into the output
/// folder being assembled at `dir`; `score_histogram.svg` and
/// `loss_curves.svg` must already be there.
pub fn write_report(
    dir: &Path,
    demos: &Dataset,
    sets: &[RolloutSet],
    r: &CurateResult,
    s: &ScoresSummary,
) -> Result<(), DataError> {
    let charts = dir.join("report");
    std::fs::create_dir_all(&charts)
        .map_err(|e| DataError::io(format!("creating {}", charts.display()), e))?;
    let readiness = s
        .readiness
        .clone()
        .unwrap_or_else(|| crate::readiness::check(sets));
    let held_out = s.validation.is_some();

    // Rollout success per set, with a Wilson 90% interval.
    let bars = readiness
        .sets
        .iter()
        .enumerate()
        .map(|(k, o)| {
            let n = o.episodes - o.unlabelled;
            let (lo, hi) = wilson90(o.successes, n);
            let role = if held_out && k + 1 == readiness.sets.len() {
                " (held out)"
            } else {
                ""
            };
            (
                format!("set {k}{role}"),
                o.successes as f64 / n.max(1) as f64,
                lo,
                hi,
            )
        })
        .collect();
    plot::write_bar_chart(
        &charts.join("rollout_success"),
        &BarChart {
            title: "Rollout success per checkpoint (90% interval)",
            y_label: "success rate",
            bars,
            y_range: (0.0, 1.0),
        },
    )
    .map_err(chart_err)?;

    // The paper's Figure 5 view.
    let projection = Projection::fit(demos, &r.features);
    let mut fig5 = Vec::new();
    if let Some(p) = &projection {
        let by_success = |ds: &Dataset| -> Classes {
            let (mut ok, mut fail) = (Vec::new(), Vec::new());
            for (e, ep) in ds.episodes.iter().enumerate() {
                if ep.success.is_some_and(|l| l >= 0.5) {
                    ok.push(p.episode(ds, e));
                } else {
                    fail.push(p.episode(ds, e));
                }
            }
            vec![("success".into(), ok), ("failure".into(), fail)]
        };
        let mut views: Vec<(&str, String, Classes)> = Vec::new();
        if let Some(first) = sets.first() {
            views.push((
                "fig5_first",
                format!("rollouts of {} (first)", short(&first.name)),
                by_success(first.data),
            ));
        }
        if sets.len() > 1 {
            if let Some(last) = sets.last() {
                views.push((
                    "fig5_last",
                    format!("rollouts of {} (last)", short(&last.name)),
                    by_success(last.data),
                ));
            }
        }
        let (mut kept, mut dropped) = (Vec::new(), Vec::new());
        for e in 0..demos.episodes.len() {
            if r.demo_keep[e] {
                kept.push(p.episode(demos, e));
            } else {
                dropped.push(p.episode(demos, e));
            }
        }
        views.push((
            "fig5_demos",
            "demos, kept vs dropped".into(),
            vec![("kept".into(), kept), ("dropped".into(), dropped)],
        ));
        for (stem, title, classes) in views {
            plot::write_trajectories(
                &charts.join(stem),
                &Trajectories {
                    title: &title,
                    x_label: "step",
                    y_label: "input PC1",
                    classes,
                },
            )
            .map_err(chart_err)?;
            fig5.push(stem);
        }
    }

    let html = page(dir, demos, sets, r, s, &readiness, &fig5);
    let path = dir.join("report.html");
    std::fs::write(&path, html).map_err(|e| DataError::io(format!("writing {}", path.display()), e))
}

/// A rollout set's name without its folders (paths can be long).
fn short(name: &str) -> String {
    Path::new(name)
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_else(|| name.to_string())
}

/// Demos shown with still frames at most (the highest and lowest scored
/// halves beyond it): three JPEGs each keep the page a few MB.
const STILL_DEMOS: usize = 60;

/// The `ffmpeg` to decode still frames with: `DEMO_SCORE_FFMPEG`, else the
/// first `ffmpeg` on `PATH`.
fn find_ffmpeg() -> Option<std::path::PathBuf> {
    if let Some(p) = std::env::var_os("DEMO_SCORE_FFMPEG") {
        return Some(p.into());
    }
    std::env::split_paths(&std::env::var_os("PATH")?)
        .map(|d| d.join("ffmpeg"))
        .find(|p| p.is_file())
}

/// One frame of `file` at `seconds`, as a small JPEG, decoded by ffmpeg.
fn still(ffmpeg: &Path, file: &Path, seconds: f64) -> Result<Vec<u8>, String> {
    let o = std::process::Command::new(ffmpeg)
        .args(["-v", "error", "-ss", &format!("{seconds:.4}"), "-i"])
        .arg(file)
        .args([
            "-frames:v",
            "1",
            "-vf",
            "scale=96:-2",
            "-f",
            "image2pipe",
            "-c:v",
            "mjpeg",
            "-q:v",
            "6",
            "-",
        ])
        .output()
        .map_err(|e| format!("running {}: {e}", ffmpeg.display()))?;
    if !o.status.success() || o.stdout.is_empty() {
        return Err(format!(
            "{} at {seconds:.2} s: {}",
            file.display(),
            String::from_utf8_lossy(&o.stderr).trim()
        ));
    }
    Ok(o.stdout)
}

/// Still frames per demo (at its first, middle and last frame, first video
/// feature), as `<img>` tags by demo position; and a note for the page
/// (which feature, or why there are none).
fn stills(demos: &Dataset, order: &[usize]) -> (Vec<String>, Option<String>) {
    let mut tags = vec![String::new(); demos.episodes.len()];
    let (Format::LeRobot, Some(root)) = (demos.format, &demos.source) else {
        return (tags, None);
    };
    let clips = match demo_score_data::lerobot::video::video_clips(root) {
        Ok(c) if c.is_empty() => return (tags, None),
        Ok(c) => c,
        Err(e) => {
            return (
                tags,
                Some(format!("No still frames: {}.", esc(&e.to_string()))),
            )
        }
    };
    let Some(ffmpeg) = find_ffmpeg() else {
        return (
            tags,
            Some("The demos have camera videos, but ffmpeg was not found on PATH (or DEMO_SCORE_FFMPEG), so no still frames are shown.".into()),
        );
    };
    let fps = demos.fps.unwrap_or(30.0).max(1e-6);
    let shown: Vec<usize> = if order.len() <= STILL_DEMOS {
        order.to_vec()
    } else {
        let half = STILL_DEMOS / 2;
        order[..half]
            .iter()
            .chain(&order[order.len() - half..])
            .copied()
            .collect()
    };
    let key = clips
        .values()
        .next()
        .and_then(|c| c.first())
        .map(|c| c.key.clone())
        .unwrap_or_default();
    use rayon::prelude::*;
    let results: Vec<(usize, Result<String, String>)> = shown
        .par_iter()
        .map(|&i| {
            let ep = &demos.episodes[i];
            let Some(clip) = clips.get(&ep.source_index).and_then(|c| c.first()) else {
                return (
                    i,
                    Err(format!("episode {}: no video clip", ep.source_index)),
                );
            };
            let mut html = String::new();
            for t in [0, ep.len / 2, ep.len.saturating_sub(1)] {
                match still(&ffmpeg, &clip.file, clip.from_timestamp + t as f64 / fps) {
                    Ok(jpeg) => html.push_str(&format!(
                        "<img alt=\"frame {t}\" src=\"{}\">",
                        demo_score_plot::html::data_uri("image/jpeg", &jpeg)
                    )),
                    Err(e) => return (i, Err(e)),
                }
            }
            (i, Ok(html))
        })
        .collect();
    let mut failed = Vec::new();
    for (i, r) in results {
        match r {
            Ok(h) => tags[i] = h,
            Err(e) => failed.push(e),
        }
    }
    let mut note = format!(
        "Still frames of <code>{}</code> at each demo's first, middle and last frame{}.",
        esc(&key),
        if shown.len() < order.len() {
            format!(
                " for the {} highest and {} lowest scored demos",
                STILL_DEMOS / 2,
                STILL_DEMOS / 2
            )
        } else {
            String::new()
        }
    );
    if let Some(first) = failed.first() {
        note.push_str(&format!(
            " {} demos could not be decoded (first: {}).",
            failed.len(),
            esc(first)
        ));
    }
    (tags, Some(note))
}

/// Every scorer side by side: keep counts per strategy, the held-out
/// check, ρ with length, agreement with demo-score, the choice and its
/// reason, then the demos on which the scorers disagree.
fn scorers_section(
    h: &mut String,
    demos: &Dataset,
    c: &crate::scorers::Comparison,
    cs: &crate::summary::ScorersSummary,
) {
    h.push_str("<h2>Curation signals side by side</h2>");
    h.push_str(&format!(
        "<p class=\"verdict {}\">{}</p>",
        if cs.kept_all { "weak" } else { "informative" },
        esc(&cs.reason)
    ));
    let strategies: Vec<&String> = cs
        .scorers
        .first()
        .map(|s| s.demos_per_strategy.keys().collect())
        .unwrap_or_default();
    h.push_str("<table><tr><th>scorer</th><th>kept</th>");
    for name in &strategies {
        h.push_str(&format!("<th>{}</th>", esc(name)));
    }
    h.push_str("<th>held-out AUROC [90%]</th><th>ρ with length</th><th>agrees with demo-score</th><th>keep rule</th></tr>");
    for s in &cs.scorers {
        let mark = if s.scorer == cs.chosen && !cs.kept_all {
            " (decides)"
        } else {
            ""
        };
        h.push_str(&format!(
            "<tr><td>{}{mark}</td><td>{}</td>",
            s.scorer.name(),
            s.demos_kept
        ));
        for name in &strategies {
            let rate = s
                .demos_per_strategy
                .get(*name)
                .map(|k| format!("{:.0}%", 100.0 * k.keep_rate))
                .unwrap_or_default();
            h.push_str(&format!("<td>{rate}</td>"));
        }
        let held = s
            .held_out
            .as_ref()
            .map(|x| {
                format!(
                    "{:.3} [{:.3}, {:.3}]",
                    x.auroc, x.auroc_ci90.0, x.auroc_ci90.1
                )
            })
            .unwrap_or_else(|| "–".into());
        let rho = s
            .length_spearman
            .map(|x| format!("{x:+.2}"))
            .unwrap_or_else(|| "–".into());
        let agree = s
            .agreement_with_demo_score
            .map(|x| format!("{:.0}%", 100.0 * x))
            .unwrap_or_else(|| "–".into());
        h.push_str(&format!(
            "<td>{held}</td><td>{rho}</td><td>{agree}</td><td>{}</td></tr>",
            esc(&s.keep_rule)
        ));
    }
    h.push_str("</table>");
    for (scorer, why) in &cs.skipped {
        h.push_str(&format!(
            "<p class=\"warn\">{} not run: {}</p>",
            scorer.name(),
            esc(why)
        ));
    }
    // Where they disagree: demos some signals keep and others drop.
    let signals: Vec<&crate::scorers::ScorerResult> =
        c.scorers.iter().filter(|s| !s.scorer.is_null()).collect();
    let disputed: Vec<usize> = (0..demos.episodes.len())
        .filter(|&i| {
            let kept = signals.iter().filter(|s| s.keep[i]).count();
            kept > 0 && kept < signals.len()
        })
        .collect();
    h.push_str(&format!(
        "<p>{} of {} demos are kept by some of the {} signals and dropped by others{}.</p>",
        disputed.len(),
        demos.episodes.len(),
        signals.len(),
        if disputed.len() > 40 {
            " (the first 40 below)"
        } else {
            ""
        }
    ));
    if !disputed.is_empty() {
        h.push_str("<table><tr><th>episode</th><th>strategy</th>");
        for s in &signals {
            h.push_str(&format!("<th>{}</th>", s.scorer.name()));
        }
        h.push_str("</tr>");
        for &i in disputed.iter().take(40) {
            let ep = &demos.episodes[i];
            h.push_str(&format!(
                "<tr><td>{}</td><td>{}</td>",
                ep.source_index,
                esc(ep.strategy.as_deref().unwrap_or(""))
            ));
            for s in &signals {
                h.push_str(if s.keep[i] {
                    "<td>kept</td>"
                } else {
                    "<td>–</td>"
                });
            }
            h.push_str("</tr>");
        }
        h.push_str("</table>");
    }
}

fn page(
    dir: &Path,
    demos: &Dataset,
    sets: &[RolloutSet],
    r: &CurateResult,
    s: &ScoresSummary,
    readiness: &crate::readiness::Readiness,
    fig5: &[&str],
) -> String {
    let mut h = String::new();
    h.push_str(&format!(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>demo-score curate — {d}</title>\
         <style>body{{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}}\
         table{{border-collapse:collapse;margin:1em 0}}td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}\
         th:first-child,td:first-child{{text-align:left}}.grid{{display:grid;grid-template-columns:1fr 1fr;gap:8px}}\
         svg{{max-width:100%;height:auto}}.verdict{{padding:.6em 1em;border-radius:4px;font-weight:bold}}\
         .informative{{background:#dff0d8}}.weak{{background:#fcf8e3}}.no-signal{{background:#f2dede}}\
         .warn{{color:#a94442}}tr.dropped td{{color:#888}}</style></head><body>\
         <h1>demo-score curate</h1><p>Demos <code>{d}</code> ({n} episodes, {fmt}); {k} rollout sets; \
         classifier input <code>{f}</code> ({dims} dims).</p>",
        d = esc(&s.demos),
        n = s.demos_total,
        fmt = demos.format.name(),
        k = sets.len(),
        f = esc(&s.features.join(", ")),
        dims = s.input_dims,
    ));

    // Verdict and warnings first: they say whether to read on.
    h.push_str("<h2>Can this keep set be trusted?</h2>");
    if let Some(sig) = &s.signal {
        let v = sig.verdict.name();
        h.push_str(&format!(
            "<p class=\"verdict {}\">{}</p>",
            v.replace(' ', "-"),
            esc(&sig.line())
        ));
    }
    if let Some(st) = &s.stability {
        h.push_str(&format!(
            "<p class=\"verdict {}\">{}</p>",
            if st.stable {
                "informative"
            } else {
                "no-signal"
            },
            esc(&st.line())
        ));
        if !st.keep_rate_per_strategy.is_empty() {
            h.push_str("<table><tr><th>strategy</th><th>keep rate in each subsample</th></tr>");
            for (name, rates) in &st.keep_rate_per_strategy {
                let r: Vec<String> = rates.iter().map(|x| format!("{:.0}%", 100.0 * x)).collect();
                h.push_str(&format!(
                    "<tr><td>{}</td><td>{}</td></tr>",
                    esc(name),
                    r.join(", ")
                ));
            }
            h.push_str("</table>");
        }
    }
    let mut warnings: Vec<String> = Vec::new();
    warnings.extend(s.warning.iter().cloned());
    warnings.extend(s.extrapolation_warning());
    warnings.extend(readiness.advice.iter().cloned());
    if let Some(st) = s.stability.as_ref().filter(|st| !st.stable) {
        warnings.push(st.line());
    }
    if warnings.is_empty() {
        h.push_str("<p>No warnings: every rollout set has both outcomes in useful numbers, and no demo lies mostly outside the chosen classifier's rollouts.</p>");
    } else {
        h.push_str("<ul>");
        for w in &warnings {
            h.push_str(&format!("<li class=\"warn\">{}</li>", esc(w)));
        }
        h.push_str("</ul>");
    }

    h.push_str(&format!(
        "<h2>What was kept</h2><p><b>{} of {} demos kept</b> ({}); chosen classifier: \
         <code>{}</code> at epoch {}, held-out BCE {:.4}. Successful rollouts kept: {} of {}.</p>",
        s.demos_kept,
        s.demos_total,
        match &s.scorers {
            _ if s.kept_all_for_no_signal =>
                "every demo: the deciding signal is not informative".to_string(),
            Some(c) if c.chosen != crate::Scorer::DemoScore =>
                format!("decided by {}", c.chosen.name()),
            _ => format!("score above γ = {:.4}", s.gamma),
        },
        esc(&short(&s.chosen.name)),
        s.chosen.epoch,
        s.chosen.held_out_loss,
        s.successful_rollouts_kept,
        s.successful_rollouts
    ));
    if let Some(set) = s.train_on {
        h.push_str(&format!(
            "<p><b>Train on <code>{}/</code></b>: the kept demos alone, recommended over \
             <code>{}/</code> (the paper's kept demos + kept successful rollouts, which trained \
             worse policies in our measurements, docs/experiments.md).</p>",
            set.dir_name(),
            crate::summary::TrainingSet::DemosPlusRollouts.dir_name()
        ));
    }
    if !s.demos_per_strategy.is_empty() {
        h.push_str("<table><tr><th>strategy</th><th>kept</th><th>dropped</th><th>keep rate</th><th>distance to rollouts</th></tr>");
        for (name, v) in &s.demos_per_strategy {
            let dist = s
                .coverage
                .rollout_distance_per_strategy
                .get(name)
                .map(|d| format!("{d:.2}"))
                .unwrap_or_default();
            h.push_str(&format!(
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>{:.0}%</td><td>{dist}</td></tr>",
                esc(name),
                v.kept,
                v.dropped,
                100.0 * v.keep_rate
            ));
        }
        h.push_str("</table>");
    }
    if let (Some(c), Some(cs)) = (&r.scorers, &s.scorers) {
        scorers_section(&mut h, demos, c, cs);
    }
    let lengths: Vec<f64> = demos.episodes.iter().map(|e| e.len as f64).collect();
    let scores: Vec<f64> = r.demo_scores.iter().map(|&x| x as f64).collect();
    match spearman(&scores, &lengths) {
        Some(rho) => h.push_str(&format!(
            "<p>Spearman correlation of demo score and length: <b>ρ = {rho:.2}</b>{}.</p>",
            if rho.abs() >= 0.7 {
                " — the score mostly tracks episode length; compare the keep set with simply keeping the shortest (or longest) demos"
            } else {
                ""
            }
        )),
        None => h.push_str("<p>Spearman correlation of demo score and length: undefined (every demo has the same length).</p>"),
    }

    h.push_str("<h2>Demo scores with γ</h2>");
    h.push_str(&inline_svg(&dir.join("score_histogram.svg")));

    h.push_str("<h2>Rollouts per checkpoint</h2>");
    h.push_str(&inline_svg(&dir.join("report").join("rollout_success.svg")));
    // AUROC per candidate is measured only when selecting by it.
    let with_auc = s.candidates.iter().any(|c| c.best_held_out_auc.is_some());
    h.push_str(&format!(
        "<table><tr><th>set</th><th>rollouts</th><th>successes</th><th>role</th><th>best epoch</th><th>held-out BCE</th><th>skill</th>{}</tr>",
        if with_auc { "<th>AUROC</th>" } else { "" }
    ));
    let last = readiness.sets.len().saturating_sub(1);
    for (k, o) in readiness.sets.iter().enumerate() {
        let cand = s.candidates.iter().find(|c| c.checkpoint == k);
        let role = match cand {
            Some(c) if c.checkpoint == s.chosen.checkpoint => "chosen candidate",
            Some(_) => "candidate",
            None if k == last && s.validation.is_some() => "held out",
            None => "—",
        };
        let opt = |v: Option<f64>| v.map(|x| format!("{x:.3}")).unwrap_or_default();
        h.push_str(&format!(
            "<tr><td>{} <code>{}</code></td><td>{}</td><td>{}</td><td>{role}</td><td>{}</td><td>{}</td><td>{}</td>{}</tr>",
            k,
            esc(&short(&o.name)),
            o.episodes,
            o.successes,
            cand.map(|c| c.best_epoch.to_string()).unwrap_or_default(),
            cand.map(|c| format!("{:.4}", c.best_held_out_loss)).unwrap_or_default(),
            opt(cand.and_then(|c| c.best_held_out_skill)),
            if with_auc {
                format!("<td>{}</td>", opt(cand.and_then(|c| c.best_held_out_auc)))
            } else {
                String::new()
            },
        ));
    }
    h.push_str("</table>");

    h.push_str("<h2>Held-out loss per candidate</h2>");
    h.push_str(&inline_svg(&dir.join("loss_curves.svg")));

    if !fig5.is_empty() {
        h.push_str("<h2>States over time (the paper's Figure 5 view)</h2><p>Step against the first principal component of the classifier's input, standardised by the demos' spread. Where successful and failed rollouts part, so should kept and dropped demos.</p><div class=\"grid\">");
        for stem in fig5 {
            h.push_str(&format!(
                "<div>{}</div>",
                inline_svg(&dir.join("report").join(format!("{stem}.svg")))
            ));
        }
        h.push_str("</div>");
    }
    let mut order: Vec<usize> = (0..demos.episodes.len()).collect();
    order.sort_by(|&a, &b| r.demo_scores[b].total_cmp(&r.demo_scores[a]));
    let (frames, note) = stills(demos, &order);
    let with_frames = frames.iter().any(|f| !f.is_empty());
    h.push_str("<h2>Demos ranked by score</h2>");
    if let Some(note) = note {
        h.push_str(&format!("<p>{note}</p>"));
    }
    h.push_str(
        "<table><tr><th>rank</th><th>episode</th><th>score</th><th>kept</th><th>length</th>",
    );
    let with_strategy = demos.episodes.iter().any(|e| e.strategy.is_some());
    if with_strategy {
        h.push_str("<th>strategy</th>");
    }
    h.push_str("<th>distance to rollouts</th><th>extrapolated</th>");
    if with_frames {
        h.push_str("<th>first, middle, last frame</th>");
    }
    h.push_str("</tr>");
    let extrapolated = r.coverage.extrapolated();
    for (rank, &i) in order.iter().enumerate() {
        let ep = &demos.episodes[i];
        h.push_str(&format!(
            "<tr class=\"{}\"><td>{}</td><td>{}</td><td>{:.4}</td><td>{}</td><td>{}</td>",
            if r.demo_keep[i] { "kept" } else { "dropped" },
            rank + 1,
            ep.source_index,
            r.demo_scores[i],
            if r.demo_keep[i] { "yes" } else { "no" },
            ep.len
        ));
        if with_strategy {
            h.push_str(&format!(
                "<td>{}</td>",
                esc(ep.strategy.as_deref().unwrap_or(""))
            ));
        }
        h.push_str(&format!(
            "<td>{:.2}</td><td>{}</td>",
            r.coverage.distance[i],
            if extrapolated[i] { "yes" } else { "" }
        ));
        if with_frames {
            h.push_str(&format!("<td>{}</td>", frames[i]));
        }
        h.push_str("</tr>");
    }
    h.push_str("</table>");

    let options = serde_json::to_string_pretty(&s.options).unwrap_or_default();
    h.push_str(&format!(
        "<h2>Options</h2><pre>{}</pre><p>Written by {}.</p></body></html>\n",
        esc(&options),
        esc(&s.tool)
    ));
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_pc_finds_the_long_axis() {
        // Points along (1, 1) with a little spread along (1, −1).
        let rows: Vec<f32> = (0..100)
            .flat_map(|i| {
                let t = i as f32 / 10.0;
                let s = if i % 2 == 0 { 0.1 } else { -0.1 };
                [t + s, t - s]
            })
            .collect();
        let (_, v) = first_pc(&rows, 2);
        assert!(
            (v[0].abs() - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-3
                && (v[0] - v[1]).abs() < 1e-3,
            "{v:?}"
        );
    }

    #[test]
    fn spearman_ranks() {
        let x = [1.0, 2.0, 3.0, 4.0];
        assert!((spearman(&x, &[10.0, 20.0, 30.0, 40.0]).unwrap() - 1.0).abs() < 1e-12);
        assert!((spearman(&x, &[4.0, 3.0, 2.0, 1.0]).unwrap() + 1.0).abs() < 1e-12);
        assert_eq!(spearman(&x[..2], &x[..2]), None);
        assert_eq!(spearman(&x, &[1.0, 1.0, 1.0, 1.0]), None);
        let r = spearman(&x, &[1.0, 3.0, 2.0, 4.0]).unwrap();
        assert!((r - 0.8).abs() < 1e-12, "{r}");
    }

    #[test]
    fn wilson_interval_brackets_the_rate() {
        let (lo, hi) = wilson90(30, 100);
        assert!(lo < 0.3 && hi > 0.3 && lo > 0.2 && hi < 0.4, "{lo} {hi}");
        assert_eq!(wilson90(0, 0), (0.0, 1.0));
        let (lo, hi) = wilson90(0, 20);
        assert!(lo == 0.0 && hi < 0.15, "{hi}");
    }
}
