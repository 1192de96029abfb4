//! The `curate` output folder (DESIGN.md §4.2), written atomically: scores,
//! per-frame scores and weights, the filtered datasets, and plots.

use std::collections::BTreeMap;
use std::path::Path;

use crate::config::CurateConfig;
use crate::engine::{CurateResult, RolloutSet};
use crate::summary::{ScoresFile, ScoresSummary};
use demo_score_data::table::{write_parquet, Column};
use demo_score_data::{self as data, atomic, DataError, Dataset, Format};
use demo_score_plot::{write_histogram, write_line_chart, Histogram, LineChart};

/// How much of the output folder to write.
pub struct OutputOptions {
    /// Write only the scores (scores.json, scores.csv, step_scores.parquet).
    pub dry_run: bool,
    /// Also write `report.html` (with its charts; see [`crate::report`]).
    pub report: bool,
}

/// What was written, for the caller to print.
pub struct Written {
    /// The run summary recorded in scores.json.
    pub summary: ScoresSummary,
}

fn write_text(path: &Path, text: &str) -> Result<(), DataError> {
    std::fs::write(path, text).map_err(|e| DataError::io(format!("writing {}", path.display()), e))
}

/// Demos + successful rollouts in one dataset: a full-fidelity copy when the
/// sources share format and features, else a new dataset in the demos'
/// format of the numeric features they have in common, each rollout feature
/// renamed to the demos' key it pairs with (`rollout_features` ↔
/// `features`). Returns how it was written.
fn write_combined(
    demos: &Dataset,
    parts: &[(&Dataset, Vec<usize>)],
    out: &Path,
    cfg: &CurateConfig,
) -> Result<&'static str, DataError> {
    let (demo_keys, set_keys) = (cfg.demo_keys(demos), cfg.rollout_keys(demos));
    let same_names = demo_keys == set_keys;
    if same_names && parts.iter().all(|(d, _)| d.format == demos.format) {
        let refs: Vec<(&Dataset, &[usize])> =
            parts.iter().map(|(d, s)| (*d, s.as_slice())).collect();
        match data::write_subset(&refs, out) {
            Ok(()) => return Ok("copy"),
            Err(e) if !e.is_bad_input() => return Err(e),
            Err(_) => {}
        }
    }
    // A rollout feature's name in the demos: the classifier's pairing
    // (`rollout_features` ↔ `features`), else the formats' conventions
    // (LeRobot `action` is robomimic `actions`, and so on).
    let rename = |k: &str, from: Format| -> String {
        match set_keys.iter().position(|s| s == k) {
            Some(i) if !same_names => demo_keys[i].clone(),
            _ => data::keys::from_lerobot(&data::keys::to_lerobot(k, from), demos.format),
        }
    };
    let is_demos = |d: &Dataset| std::ptr::eq(d, demos);
    let common: Vec<_> = demos
        .features
        .iter()
        .filter(|f| {
            parts.iter().all(|(d, _)| {
                is_demos(d)
                    || d.features
                        .iter()
                        .any(|g| rename(&g.key, d.format) == f.key && g.dims == f.dims)
            })
        })
        .cloned()
        .collect();
    let mut ds = Dataset::new(demos.format, common.clone());
    ds.fps = demos.fps;
    ds.attrs = demos.attrs.clone();
    for (d, sel) in parts {
        for &i in sel {
            let mut ep = d.episodes[i].clone();
            if !is_demos(d) {
                ep.features = std::mem::take(&mut ep.features)
                    .into_iter()
                    .map(|(k, v)| (rename(&k, d.format), v))
                    .collect();
            }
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
    let mut summary = ScoresSummary::new(demos, sets, val_given, r, cfg);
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
        write_scores_csv(&tmp.join("scores.csv"), demos, r)?;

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
                summary.warning = Some(
                    "no demo scored above the threshold; demos/ and demos_plus_rollouts/ were not written"
                        .into(),
                );
            } else {
                let dir = tmp.join("demos");
                std::fs::create_dir_all(&dir).map_err(|e| {
                    DataError::io(format!("creating {}", out.join("demos").display()), e)
                })?;
                if demos.source.is_some() {
                    data::write_subset(&[(demos, &kept)], &dataset_target(&dir, demos))?;
                    if demos.format == Format::LeRobot {
                        write_lerobot_scores(&dir, demos, &kept, r, cfg)?;
                    }
                } else {
                    let mut ds = demos.clone();
                    ds.episodes = kept.iter().map(|&i| demos.episodes[i].clone()).collect();
                    data::write_new(&ds, demos.format, &dataset_target(&dir, demos))?;
                }
                if demos.format == Format::Robomimic && demos.source.is_some() {
                    let masked = tmp.join("masked");
                    std::fs::create_dir_all(&masked).map_err(|e| {
                        DataError::io(format!("creating {}", out.join("masked").display()), e)
                    })?;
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
                std::fs::create_dir_all(&dir).map_err(|e| {
                    DataError::io(
                        format!("creating {}", out.join("demos_plus_rollouts").display()),
                        e,
                    )
                })?;
                let all_from_disk = parts.iter().all(|(d, _)| d.source.is_some());
                let mode = if all_from_disk {
                    write_combined(demos, &parts, &dataset_target(&dir, demos), cfg)?
                } else {
                    let mut ds = demos.clone();
                    ds.episodes = parts
                        .iter()
                        .flat_map(|(d, sel)| sel.iter().map(|&i| d.episodes[i].clone()))
                        .collect();
                    data::write_new(&ds, demos.format, &dataset_target(&dir, demos))?;
                    "new"
                };
                summary.demos_plus_rollouts_written_as = Some(mode.into());
                summary.train_on = Some(crate::summary::TrainingSet::RECOMMENDED);
            }
            write_loss_curves_csv(&tmp.join("loss_curves.csv"), r, None)?;
            if r.signal.constant_bce > 0.0 {
                write_loss_curves_csv(
                    &tmp.join("skill_curves.csv"),
                    r,
                    Some(r.signal.constant_bce),
                )?;
            }
        }
        if !opts.dry_run || opts.report {
            write_plots(tmp, demos, r).map_err(|e| DataError::runtime("drawing plots", e))?;
        }
        if opts.report {
            crate::report::write_report(tmp, demos, sets, r, &summary)?;
        }
        let text = serde_json::to_string_pretty(&ScoresFile::new(demos, r, summary.clone()))
            .map_err(|e| DataError::runtime("serialising scores.json", e))?;
        write_text(&tmp.join("scores.json"), &(text + "\n"))
    })?;
    Ok(Written { summary })
}

/// `scores/demo_score.parquet` inside a curated LeRobot copy: one row per
/// frame of the copy, keyed as the copy numbers them (`index`,
/// `episode_index`, `frame_index`) and by the source episode, with the step
/// and episode scores and the keep flag; the file's metadata names the
/// format, the copy's totals, γ and the options. A LeRobot user joins it to
/// the dataset by `index` without reading `scores.json`.
fn write_lerobot_scores(
    dir: &Path,
    demos: &Dataset,
    kept: &[usize],
    r: &CurateResult,
    cfg: &CurateConfig,
) -> Result<(), DataError> {
    let (mut index, mut episode, mut frame, mut source) = (vec![], vec![], vec![], vec![]);
    let (mut step, mut score, mut keep) = (vec![], vec![], vec![]);
    for (k, &i) in kept.iter().enumerate() {
        for t in 0..demos.episodes[i].len {
            index.push(index.len() as i64);
            episode.push(k as i64);
            frame.push(t as i64);
            source.push(demos.episodes[i].source_index);
            step.push(r.step_scores[i][t]);
            score.push(r.demo_scores[i]);
            keep.push(r.weights[i][t] > 0.0);
        }
    }
    let meta = serde_json::json!({
        "format": "demo-score per-frame scores, version 1",
        "source": demos.source.as_ref().map(|p| p.display().to_string()),
        "total_episodes": kept.len(),
        "total_frames": index.len(),
        "gamma": r.gamma,
        "options": cfg,
    });
    let folder = dir.join("scores");
    std::fs::create_dir_all(&folder)
        .map_err(|e| DataError::io(format!("creating {}", folder.display()), e))?;
    data::table::write_parquet_with_metadata(
        &folder.join("demo_score.parquet"),
        vec![
            ("index", Column::Int64(index)),
            ("episode_index", Column::Int64(episode)),
            ("frame_index", Column::Int64(frame)),
            ("source_episode_index", Column::Int64(source)),
            ("step_score", Column::Float32(step)),
            ("episode_score", Column::Float32(score)),
            ("keep", Column::Bool(keep)),
        ],
        &[("demo_score", meta.to_string())],
    )
}

fn csv_err(path: &Path) -> impl Fn(csv::Error) -> DataError + '_ {
    move |e| DataError::runtime(format!("writing {}", path.display()), e)
}

/// `scores.csv`: one row per demo; a strategy label with a comma or a quote
/// is quoted as CSV requires.
fn write_scores_csv(path: &Path, demos: &Dataset, r: &CurateResult) -> Result<(), DataError> {
    let err = csv_err(path);
    let mut w = csv::Writer::from_path(path).map_err(&err)?;
    let with_strategy = demos.episodes.iter().any(|e| e.strategy.is_some());
    let mut header = vec!["episode_index", "length", "score", "keep"];
    if with_strategy {
        header.push("strategy");
    }
    header.extend(["outside_rollouts", "rollout_distance", "extrapolated"]);
    // Every compared scorer's score and keep flag, beside Demo-SCORE's `score`.
    let compared: Vec<&crate::scorers::ScorerResult> = r
        .scorers
        .iter()
        .flat_map(|c| c.scorers.iter())
        .filter(|s| s.scorer != crate::Scorer::DemoScore)
        .collect();
    let names: Vec<String> = compared
        .iter()
        .flat_map(|s| {
            let n = s.scorer.name().replace('-', "_");
            [format!("{n}_score"), format!("{n}_keep")]
        })
        .collect();
    let mut header: Vec<&str> = header;
    header.extend(names.iter().map(String::as_str));
    w.write_record(&header).map_err(&err)?;
    let extrapolated = r.coverage.extrapolated();
    for (i, ep) in demos.episodes.iter().enumerate() {
        let mut row = vec![
            ep.source_index.to_string(),
            ep.len.to_string(),
            r.demo_scores[i].to_string(),
            r.demo_keep[i].to_string(),
        ];
        if with_strategy {
            row.push(ep.strategy.clone().unwrap_or_default());
        }
        row.extend([
            r.coverage.outside[i].to_string(),
            r.coverage.distance[i].to_string(),
            extrapolated[i].to_string(),
        ]);
        for s in &compared {
            row.push(s.scores[i].to_string());
            row.push(s.keep[i].to_string());
        }
        w.write_record(&row).map_err(&err)?;
    }
    w.flush()
        .map_err(|e| DataError::io(format!("writing {}", path.display()), e))
}

/// `loss_curves.csv`: held-out loss per epoch (rows) and candidate
/// (columns); with `constant`, `skill_curves.csv`: 1 − loss / the held-out
/// BCE of a constant at the held-out success rate (0 = no better than it).
fn write_loss_curves_csv(
    path: &Path,
    r: &CurateResult,
    constant: Option<f64>,
) -> Result<(), DataError> {
    let err = csv_err(path);
    let mut w = csv::Writer::from_path(path).map_err(&err)?;
    let mut header = vec!["epoch".to_string()];
    header.extend(r.candidates.iter().map(|c| c.name.clone()));
    w.write_record(&header).map_err(&err)?;
    let epochs = r
        .candidates
        .iter()
        .map(|c| c.curve.len())
        .max()
        .unwrap_or(0);
    for e in 0..epochs {
        let mut row = vec![(e + 1).to_string()];
        row.extend(r.candidates.iter().map(|c| {
            c.curve
                .get(e)
                .map(|v| match constant {
                    Some(k) => (1.0 - v / k).to_string(),
                    None => v.to_string(),
                })
                .unwrap_or_default()
        }));
        w.write_record(&row).map_err(&err)?;
    }
    w.flush()
        .map_err(|e| DataError::io(format!("writing {}", path.display()), e))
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
