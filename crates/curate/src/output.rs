//! The `curate` output folder (DESIGN.md §4.2), written atomically: scores,
//! per-frame scores and weights, the filtered datasets, and plots.

use std::collections::BTreeMap;
use std::path::Path;

use demo_score_data::table::{write_parquet, Column};
use demo_score_data::{self as data, atomic, DataError, Dataset, Format};
use demo_score_plot::{write_histogram, write_line_chart, Histogram, LineChart};
use serde_json::{json, Value};

use crate::config::CurateConfig;
use crate::coverage;
use crate::engine::{CurateResult, RolloutSet};

pub struct OutputOptions {
    /// Write only the scores (scores.json, scores.csv, step_scores.parquet).
    pub dry_run: bool,
}

/// What was written, for the CLI to print.
pub struct Written {
    pub summary: Value,
}

fn counts_by_strategy(ds: &Dataset, keep: &[bool]) -> Value {
    let mut m: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    for (ep, &k) in ds.episodes.iter().zip(keep) {
        if let Some(s) = &ep.strategy {
            let e = m.entry(s.clone()).or_default();
            if k {
                e.0 += 1;
            } else {
                e.1 += 1;
            }
        }
    }
    Value::Object(
        m.into_iter()
            .map(|(s, (k, d))| {
                (
                    s,
                    json!({"kept": k, "dropped": d, "keep_rate": k as f64 / (k + d).max(1) as f64}),
                )
            })
            .collect(),
    )
}

fn path_of(ds: &Dataset) -> String {
    ds.source
        .as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_else(|| "<in memory>".into())
}

/// The run summary recorded in scores.json (and printed by `--json`).
pub fn summary(
    demos: &Dataset,
    sets: &[RolloutSet],
    val_given: bool,
    r: &CurateResult,
    cfg: &CurateConfig,
) -> Value {
    let kept = r.demo_keep.iter().filter(|&&k| k).count();
    let chosen = &r.candidates[r.chosen];
    let rollouts_kept = r.rollout_scores.iter().filter(|s| s.keep).count();
    let mut rollout_strategies: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    for s in &r.rollout_scores {
        if let Some(name) = &sets[s.set].data.episodes[s.episode].strategy {
            let e = rollout_strategies.entry(name.clone()).or_default();
            if s.keep {
                e.0 += 1;
            } else {
                e.1 += 1;
            }
        }
    }
    let extrapolated = r.coverage.extrapolated();
    json!({
        "tool": format!("demo-score {}", env!("CARGO_PKG_VERSION")),
        "demos": path_of(demos),
        "rollouts": sets.iter().map(|s| json!({"name": s.name, "path": path_of(s.data), "episodes": s.data.episodes.len()})).collect::<Vec<_>>(),
        "validation": if cfg.cross_val { json!(sets.last().map(|s| s.name.clone())) } else { json!("random 50/50 split of the single checkpoint") },
        "validation_given_by_flag": val_given,
        "options": cfg,
        "epochs": cfg.epochs(),
        "seed": cfg.seed,
        "features": r.features,
        "input_dims": r.input_dims,
        "normalizer": r.normalizer,
        "gamma": r.gamma,
        "chosen": {"checkpoint": chosen.checkpoint, "name": chosen.name, "epoch": chosen.best_epoch, "held_out_loss": chosen.best_loss, "held_out_auc": chosen.best_auc},
        "candidates": r.candidates.iter().map(|c| json!({
            "checkpoint": c.checkpoint, "name": c.name, "train_rollouts": c.train_rollouts,
            "train_successes": c.train_successes, "train_states": c.train_states,
            "best_epoch": c.best_epoch, "best_held_out_loss": c.best_loss, "best_held_out_auc": c.best_auc,
        })).collect::<Vec<_>>(),
        "demos_total": r.demo_keep.len(),
        "demos_kept": kept,
        "demos_dropped": r.demo_keep.len() - kept,
        "demos_per_strategy": counts_by_strategy(demos, &r.demo_keep),
        "successful_rollouts": r.rollout_scores.len(),
        "successful_rollouts_kept": rollouts_kept,
        "successful_rollouts_per_strategy": Value::Object(rollout_strategies.into_iter().map(|(s, (k, d))| (s, json!({"kept": k, "dropped": d}))).collect()),
        "windows_total": r.windows_total,
        "windows_kept": r.kept_windows.len(),
        "coverage": {
            "what": "distances in standardised units to the nearest frame of the chosen classifier's training rollouts; `rollout_distance` is a demo's median in units of `typical_distance`, the median distance of a rollout frame to another rollout; a frame is outside beyond `radius`, the 0.99 quantile of those; a demo with over half its frames outside was scored by extrapolation",
            "radius": r.coverage.radius,
            "quantile": coverage::QUANTILE,
            "typical_distance": r.coverage.typical,
            "rollout_distance_per_strategy": distance_by_strategy(demos, &r.coverage.distance),
            "demos_extrapolated": extrapolated.iter().filter(|&&x| x).count(),
            "demos_extrapolated_per_strategy": extrapolated_by_strategy(demos, &extrapolated),
        },
    })
}

/// Per strategy: median of the demos' `rollout_distance`.
fn distance_by_strategy(ds: &Dataset, distance: &[f32]) -> Value {
    let mut m: BTreeMap<String, Vec<f32>> = BTreeMap::new();
    for (ep, &x) in ds.episodes.iter().zip(distance) {
        if let Some(s) = &ep.strategy {
            m.entry(s.clone()).or_default().push(x);
        }
    }
    Value::Object(
        m.into_iter()
            .map(|(s, mut v)| {
                v.sort_by(f32::total_cmp);
                (s, json!(v[v.len() / 2]))
            })
            .collect(),
    )
}

/// Per strategy: how many demos were scored by extrapolation, of how many.
fn extrapolated_by_strategy(ds: &Dataset, flags: &[bool]) -> Value {
    let mut m: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    for (ep, &x) in ds.episodes.iter().zip(flags) {
        if let Some(s) = &ep.strategy {
            let e = m.entry(s.clone()).or_default();
            e.0 += x as usize;
            e.1 += 1;
        }
    }
    Value::Object(
        m.into_iter()
            .map(|(s, (x, n))| (s, json!({"extrapolated": x, "of": n})))
            .collect(),
    )
}

fn scores_json(demos: &Dataset, r: &CurateResult, summary: &Value) -> Value {
    let extrapolated = r.coverage.extrapolated();
    let rows: Vec<Value> = demos
        .episodes
        .iter()
        .enumerate()
        .map(|(i, ep)| {
            let mut row = json!({
                "episode_index": ep.source_index, "length": ep.len,
                "score": r.demo_scores[i], "keep": r.demo_keep[i],
                "outside_rollouts": r.coverage.outside[i],
                "rollout_distance": r.coverage.distance[i],
                "extrapolated": extrapolated[i],
            });
            if let Some(s) = &ep.strategy {
                row["strategy"] = json!(s);
            }
            row
        })
        .collect();
    let rollouts: Vec<Value> = r
        .rollout_scores
        .iter()
        .map(|s| json!({"set": s.set, "episode": s.episode, "score": s.score, "keep": s.keep}))
        .collect();
    let mut v = json!({"summary": summary, "demos": rows, "successful_rollouts": rollouts});
    if r.windows_total > 0 {
        v["kept_windows"] = json!(r
            .kept_windows
            .iter()
            .map(|w| json!([demos.episodes[w.episode].source_index, w.start, w.end]))
            .collect::<Vec<_>>());
    }
    v
}

fn write_text(path: &Path, text: &str) -> Result<(), DataError> {
    std::fs::write(path, text).map_err(|e| DataError::io(format!("writing {}", path.display()), e))
}

/// Demos + successful rollouts in one dataset: a full-fidelity copy when the
/// sources share format and features, else a new dataset of the numeric
/// features they have in common. Returns how it was written.
fn write_combined(
    demos: &Dataset,
    parts: &[(&Dataset, Vec<usize>)],
    out: &Path,
) -> Result<&'static str, DataError> {
    let refs: Vec<(&Dataset, &[usize])> = parts.iter().map(|(d, s)| (*d, s.as_slice())).collect();
    match data::write_subset(&refs, out) {
        Ok(()) => return Ok("copy"),
        Err(e) if !e.is_bad_input() => return Err(e),
        Err(_) => {}
    }
    let common: Vec<_> = demos
        .features
        .iter()
        .filter(|f| {
            parts
                .iter()
                .all(|(d, _)| d.feature_spec(&f.key).is_some_and(|g| g.dims == f.dims))
        })
        .cloned()
        .collect();
    let mut ds = Dataset::new(demos.format, common.clone());
    ds.fps = demos.fps;
    ds.attrs = demos.attrs.clone();
    for (d, sel) in parts {
        for &i in sel {
            let mut ep = d.episodes[i].clone();
            ep.features
                .retain(|k, _| common.iter().any(|f| &f.key == k));
            ds.episodes.push(ep);
        }
    }
    data::write_new(&ds, demos.format, out)?;
    Ok("common-features")
}

fn dataset_target(dir: &Path, ds: &Dataset) -> std::path::PathBuf {
    match (ds.format, &ds.source) {
        (Format::Robomimic, Some(src)) => {
            dir.join(src.file_name().unwrap_or_else(|| "demos.hdf5".as_ref()))
        }
        (Format::Robomimic, None) => dir.join("demos.hdf5"),
        _ => dir.to_path_buf(),
    }
}

/// Write the whole output folder at `out` (atomically).
pub fn write_outputs(
    out: &Path,
    demos: &Dataset,
    sets: &[RolloutSet],
    val_given: bool,
    r: &CurateResult,
    cfg: &CurateConfig,
    opts: &OutputOptions,
) -> Result<Written, DataError> {
    let mut summary = summary(demos, sets, val_given, r, cfg);
    atomic::write_dir(out, |tmp| {
        // Per-frame tables. `index` is the global frame index of the input.
        let (mut ep_col, mut frame_col, mut index_col, mut score_col, mut weight_col) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut index = 0i64;
        for (i, ep) in demos.episodes.iter().enumerate() {
            for t in 0..ep.len {
                ep_col.push(ep.source_index);
                frame_col.push(t as i64);
                index_col.push(index);
                score_col.push(r.step_scores[i][t]);
                weight_col.push(r.weights[i][t]);
                index += 1;
            }
        }
        write_parquet(
            &tmp.join("step_scores.parquet"),
            vec![
                ("episode_index", Column::Int64(ep_col)),
                ("frame_index", Column::Int64(frame_col)),
                ("index", Column::Int64(index_col.clone())),
                ("score", Column::Float32(score_col)),
            ],
        )?;

        // The contract's columns first (DESIGN.md §4.2), then coverage.
        let extrapolated = r.coverage.extrapolated();
        let mut csv = String::from("episode_index,length,score,keep");
        let with_strategy = demos.episodes.iter().any(|e| e.strategy.is_some());
        if with_strategy {
            csv += ",strategy";
        }
        csv += ",outside_rollouts,rollout_distance,extrapolated\n";
        for (i, ep) in demos.episodes.iter().enumerate() {
            csv += &format!(
                "{},{},{},{}",
                ep.source_index, ep.len, r.demo_scores[i], r.demo_keep[i]
            );
            if with_strategy {
                csv += &format!(",{}", ep.strategy.as_deref().unwrap_or(""));
            }
            csv += &format!(
                ",{},{},{}\n",
                r.coverage.outside[i], r.coverage.distance[i], extrapolated[i]
            );
        }
        write_text(&tmp.join("scores.csv"), &csv)?;

        if !opts.dry_run {
            write_parquet(
                &tmp.join("weights.parquet"),
                vec![
                    ("index", Column::Int64(index_col)),
                    ("weight", Column::Float32(weight_col)),
                ],
            )?;
            let kept: Vec<usize> = (0..demos.episodes.len())
                .filter(|&i| r.demo_keep[i])
                .collect();
            if kept.is_empty() {
                summary["warning"] = json!("no demo scored above the threshold; demos/ and demos_plus_rollouts/ were not written");
            } else {
                let dir = tmp.join("demos");
                std::fs::create_dir_all(&dir).map_err(|e| DataError::io("creating demos/", e))?;
                if demos.source.is_some() {
                    data::write_subset(&[(demos, &kept)], &dataset_target(&dir, demos))?;
                } else {
                    let mut ds = demos.clone();
                    ds.episodes = kept.iter().map(|&i| demos.episodes[i].clone()).collect();
                    data::write_new(&ds, demos.format, &dataset_target(&dir, demos))?;
                }
                if demos.format == Format::Robomimic && demos.source.is_some() {
                    let masked = tmp.join("masked");
                    std::fs::create_dir_all(&masked)
                        .map_err(|e| DataError::io("creating masked/", e))?;
                    data::write_robomimic_mask(
                        demos,
                        &kept,
                        data::robomimic::MASK_KEY,
                        &dataset_target(&masked, demos),
                    )?;
                }
                let mut parts: Vec<(&Dataset, Vec<usize>)> = vec![(demos, kept)];
                for (si, s) in sets.iter().enumerate() {
                    let sel: Vec<usize> = r
                        .rollout_scores
                        .iter()
                        .filter(|x| x.set == si && x.keep)
                        .map(|x| x.episode)
                        .collect();
                    if !sel.is_empty() {
                        parts.push((s.data, sel));
                    }
                }
                let dir = tmp.join("demos_plus_rollouts");
                std::fs::create_dir_all(&dir)
                    .map_err(|e| DataError::io("creating demos_plus_rollouts/", e))?;
                let all_from_disk = parts.iter().all(|(d, _)| d.source.is_some());
                let mode = if all_from_disk {
                    write_combined(demos, &parts, &dataset_target(&dir, demos))?
                } else {
                    let mut ds = demos.clone();
                    ds.episodes = parts
                        .iter()
                        .flat_map(|(d, sel)| sel.iter().map(|&i| d.episodes[i].clone()))
                        .collect();
                    data::write_new(&ds, demos.format, &dataset_target(&dir, demos))?;
                    "new"
                };
                summary["demos_plus_rollouts_written_as"] = json!(mode);
            }
            write_plots(tmp, demos, r).map_err(|e| DataError::runtime("drawing plots", e))?;
            let mut curves = String::from("epoch");
            for c in &r.candidates {
                curves += &format!(",{}", c.name.replace(',', ";"));
            }
            curves += "\n";
            let epochs = r
                .candidates
                .iter()
                .map(|c| c.curve.len())
                .max()
                .unwrap_or(0);
            for e in 0..epochs {
                curves += &(e + 1).to_string();
                for c in &r.candidates {
                    curves += &format!(
                        ",{}",
                        c.curve.get(e).map(|v| v.to_string()).unwrap_or_default()
                    );
                }
                curves += "\n";
            }
            write_text(&tmp.join("loss_curves.csv"), &curves)?;
        }
        let text = serde_json::to_string_pretty(&scores_json(demos, r, &summary))
            .map_err(|e| DataError::runtime("serialising scores.json", e))?;
        write_text(&tmp.join("scores.json"), &(text + "\n"))
    })?;
    Ok(Written { summary })
}

fn write_plots(dir: &Path, demos: &Dataset, r: &CurateResult) -> Result<(), String> {
    let mut groups: BTreeMap<String, Vec<f32>> = BTreeMap::new();
    for (ep, &s) in demos.episodes.iter().zip(&r.demo_scores) {
        groups
            .entry(ep.strategy.clone().unwrap_or_else(|| "demos".into()))
            .or_default()
            .push(s);
    }
    let lo = r.demo_scores.iter().copied().fold(r.gamma, f32::min);
    let hi = r.demo_scores.iter().copied().fold(r.gamma, f32::max);
    let pad = ((hi - lo) * 0.05).max(1e-3);
    write_histogram(
        &dir.join("score_histogram"),
        &Histogram {
            title: "Demo scores",
            x_label: "mean success probability",
            groups: groups.into_iter().collect(),
            bins: 30,
            range: (lo - pad, hi + pad),
            vline: Some((format!("γ = {:.3}", r.gamma), r.gamma)),
        },
    )?;
    let series = r
        .candidates
        .iter()
        .map(|c| {
            (
                format!("{} (best epoch {})", c.name, c.best_epoch),
                c.curve
                    .iter()
                    .enumerate()
                    .map(|(e, &l)| ((e + 1) as f64, l))
                    .collect(),
            )
        })
        .collect();
    let marks = r
        .candidates
        .iter()
        .map(|c| ((c.best_epoch) as f64, c.best_loss))
        .collect();
    let title = match r.windows_total {
        0 => "Held-out BCE per candidate",
        _ => "Held-out BCE per candidate (chunk level)",
    };
    write_line_chart(
        &dir.join("loss_curves"),
        &LineChart {
            title,
            x_label: "epoch",
            y_label: "held-out BCE",
            series,
            marks,
        },
    )?;
    Ok(())
}
