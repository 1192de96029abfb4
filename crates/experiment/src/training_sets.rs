//! Building each method's training set from the demos, the rollouts and a
//! curation: dataset combination, the loss-weighting baseline's weights,
//! chunk-level frame weights, and the keep counts the results report.

use std::collections::BTreeMap;

use demo_score_curate::summary::KeptWindow;
use demo_score_data::Dataset;

use crate::error::{Error, Result};

/// `parts` combined into one dataset of the numeric features they all have
/// (same key, same width), episodes renumbered from 0 in order.
pub fn combine(parts: &[&Dataset]) -> Result<Dataset> {
    let first = parts
        .first()
        .ok_or_else(|| Error::runtime("nothing to combine"))?;
    let features: Vec<_> = first
        .features
        .iter()
        .filter(|f| {
            parts
                .iter()
                .all(|p| p.feature_spec(&f.key).map(|g| g.dims) == Some(f.dims))
        })
        .cloned()
        .collect();
    let mut out = Dataset::new(first.format, features.clone());
    out.fps = first.fps;
    for (index, ep) in parts.iter().flat_map(|p| &p.episodes).enumerate() {
        let mut e = ep.clone();
        e.features
            .retain(|k, _| features.iter().any(|f| &f.key == k));
        e.source_index = index as i64;
        out.episodes.push(e);
    }
    Ok(out)
}

/// The episodes of `d` that succeeded.
pub fn successes(d: &Dataset) -> Dataset {
    let mut s = d.clone();
    s.episodes.retain(|e| e.success == Some(1.0));
    s
}

/// Loss weighting (DESIGN §5): w = 1 / mean loss per demo, normalised
/// (w − min) / std; all 1 when every demo has the same loss.
pub fn loss_weights(losses: &[f64]) -> Vec<f32> {
    let w: Vec<f64> = losses.iter().map(|l| 1.0 / l.max(1e-12)).collect();
    let n = w.len().max(1) as f64;
    let mean = w.iter().sum::<f64>() / n;
    let std = (w.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
    let min = w.iter().cloned().fold(f64::INFINITY, f64::min);
    w.iter()
        .map(|x| {
            if std > 0.0 {
                ((x - min) / std) as f32
            } else {
                1.0
            }
        })
        .collect()
}

/// Per strategy (unlabelled demos count as `demos`): (demos with positive
/// weight, demos); every demo counts as kept without weights.
pub fn kept_per_strategy(
    ds: &Dataset,
    weights: Option<&[f32]>,
) -> BTreeMap<String, (usize, usize)> {
    let mut m: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    for (i, e) in ds.episodes.iter().enumerate() {
        let s = m
            .entry(e.strategy.clone().unwrap_or_else(|| "demos".into()))
            .or_default();
        s.1 += 1;
        if weights.map(|w| w[i] > 0.0).unwrap_or(true) {
            s.0 += 1;
        }
    }
    m
}

/// Chunk level: per demo, per frame, 1 where a kept training window starts.
pub fn window_weights(demos: &Dataset, kept: &[KeptWindow]) -> Vec<Vec<f32>> {
    let mut frames: Vec<Vec<f32>> = demos.episodes.iter().map(|e| vec![0.0; e.len]).collect();
    let by_index: BTreeMap<i64, usize> = demos
        .episodes
        .iter()
        .enumerate()
        .map(|(i, e)| (e.source_index, i))
        .collect();
    for &(ep, start, _) in kept {
        if let Some(f) = by_index.get(&ep).and_then(|&i| frames[i].get_mut(start)) {
            *f = 1.0;
        }
    }
    frames
}

/// Chunk level: kept windows per strategy, `(kept, windows)`, labelled
/// `STRATEGY (windows)`.
pub fn kept_windows_per_strategy(
    demos: &Dataset,
    frames: &[Vec<f32>],
) -> BTreeMap<String, (usize, usize)> {
    let mut per: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    for (e, f) in demos.episodes.iter().zip(frames) {
        let s = per
            .entry(format!(
                "{} (windows)",
                e.strategy.as_deref().unwrap_or("demos")
            ))
            .or_default();
        s.0 += f.iter().filter(|&&w| w > 0.0).count();
        s.1 += f.len();
    }
    per
}

/// The demos at `picks` (positions), as a dataset of their own.
pub fn subset(ds: &Dataset, picks: &[usize]) -> Dataset {
    let mut out = ds.clone();
    out.episodes = picks.iter().map(|&i| ds.episodes[i].clone()).collect();
    out
}

/// Control: `k` demos drawn uniformly without replacement with `seed`
/// (positions, ascending).
pub fn random_picks(ds: &Dataset, k: usize, seed: u64) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..ds.episodes.len()).collect();
    demo_score_data::rng::Xoshiro256pp::derive(seed, 0xC0_17_A0_1D).shuffle(&mut idx);
    idx.truncate(k);
    idx.sort_unstable();
    idx
}

/// Control: the `k` shortest demos (ties in source order; positions, ascending).
pub fn shortest_picks(ds: &Dataset, k: usize) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..ds.episodes.len()).collect();
    idx.sort_by_key(|&i| (ds.episodes[i].len, i));
    idx.truncate(k);
    idx.sort_unstable();
    idx
}

/// Oracle: the demos whose strategy label is in `reliable` (positions);
/// an error when a demo has no strategy label.
pub fn reliable_picks(ds: &Dataset, reliable: &[&str]) -> Result<Vec<usize>> {
    let mut out = Vec::new();
    for (i, e) in ds.episodes.iter().enumerate() {
        let s = e.strategy.as_deref().ok_or_else(|| {
            Error::bad(format!(
                "the oracle needs every demo's strategy label (scripted demos); episode {} has none",
                e.source_index
            ))
        })?;
        if reliable.contains(&s) {
            out.push(i);
        }
    }
    if out.is_empty() {
        return Err(Error::bad(format!(
            "the oracle found no demo of a reliable strategy ({})",
            reliable.join(", ")
        )));
    }
    Ok(out)
}

/// 1 for picked positions, 0 for the rest: keep counts of a subset.
pub fn pick_weights(n: usize, picks: &[usize]) -> Vec<f32> {
    let mut w = vec![0.0; n];
    for &i in picks {
        w[i] = 1.0;
    }
    w
}

pub use demo_score_curate::report::spearman;

#[cfg(test)]
mod tests {
    use super::*;
    use demo_score_data::{Episode, FeatureSpec, Format};

    fn dataset(
        features: &[(&str, usize)],
        episodes: &[(usize, Option<&str>, Option<f32>)],
    ) -> Dataset {
        let mut ds = Dataset::new(
            Format::LeRobot,
            features
                .iter()
                .map(|(k, d)| FeatureSpec::new(*k, *d))
                .collect(),
        );
        for (i, &(len, strategy, success)) in episodes.iter().enumerate() {
            let mut e = Episode {
                source_index: 100 + i as i64,
                len,
                ..Default::default()
            };
            for (k, d) in features {
                e.features.insert(k.to_string(), vec![i as f32; len * d]);
            }
            e.strategy = strategy.map(String::from);
            e.success = success;
            ds.episodes.push(e);
        }
        ds
    }

    #[test]
    fn combination_keeps_the_shared_features_and_renumbers() {
        let a = dataset(
            &[("s", 2), ("v", 1)],
            &[(3, Some("wide"), None), (2, None, None)],
        );
        let b = dataset(&[("s", 2), ("v", 3)], &[(4, None, Some(1.0))]);
        let c = combine(&[&a, &b]).unwrap();
        assert_eq!(
            c.features
                .iter()
                .map(|f| f.key.as_str())
                .collect::<Vec<_>>(),
            ["s"]
        );
        assert_eq!(
            c.episodes
                .iter()
                .map(|e| e.source_index)
                .collect::<Vec<_>>(),
            [0, 1, 2]
        );
        assert!(c.episodes.iter().all(|e| e.features.len() == 1));
        assert_eq!(c.episodes[2].len, 4);
        assert!(combine(&[]).is_err());
    }

    #[test]
    fn loss_weights_favour_low_loss_demos_and_are_flat_when_all_equal() {
        let w = loss_weights(&[0.5, 1.0, 2.0]);
        assert_eq!(w[2], 0.0, "the highest loss gets weight 0");
        assert!(w[0] > w[1] && w[1] > w[2], "{w:?}");
        // (2 − 0.5) / std(2, 1, 0.5) = 1.5 / 0.6236.
        assert!((w[0] - 2.405).abs() < 1e-3, "{w:?}");
        assert_eq!(loss_weights(&[0.3, 0.3]), vec![1.0, 1.0]);
    }

    #[test]
    fn keep_counts_per_strategy_and_per_window() {
        let d = dataset(
            &[("s", 1)],
            &[
                (3, Some("wide"), None),
                (3, Some("wide"), None),
                (2, Some("narrow"), None),
                (2, None, None),
            ],
        );
        let all = kept_per_strategy(&d, None);
        assert_eq!(all["wide"], (2, 2));
        assert_eq!(all["demos"], (1, 1));
        let w = kept_per_strategy(&d, Some(&[1.0, 0.0, 0.5, 0.0]));
        assert_eq!(
            (w["wide"], w["narrow"], w["demos"]),
            ((1, 2), (1, 1), (0, 1))
        );

        let frames = window_weights(
            &d,
            &[
                (100, 0, 2),
                (100, 2, 3),
                (102, 1, 2),
                (999, 0, 1),
                (101, 7, 8),
            ],
        );
        assert_eq!(frames[0], vec![1.0, 0.0, 1.0]);
        assert_eq!(
            frames[1],
            vec![0.0; 3],
            "a window past the episode's end is ignored"
        );
        assert_eq!(frames[2], vec![0.0, 1.0]);
        let per = kept_windows_per_strategy(&d, &frames);
        assert_eq!(per["wide (windows)"], (2, 6));
        assert_eq!(per["narrow (windows)"], (1, 2));
    }

    #[test]
    fn successes_filter_labels() {
        let d = dataset(
            &[("s", 1)],
            &[(1, None, Some(1.0)), (1, None, Some(0.0)), (1, None, None)],
        );
        assert_eq!(successes(&d).episodes.len(), 1);
    }

    #[test]
    fn controls_pick_as_many_demos_as_asked() {
        let d = dataset(
            &[("s", 1)],
            &[
                (5, Some("wide"), None),
                (2, Some("narrow"), None),
                (9, Some("wide"), None),
                (2, Some("loop"), None),
                (4, Some("narrow"), None),
            ],
        );
        let r = random_picks(&d, 3, 7);
        assert_eq!(r.len(), 3);
        assert_eq!(r, random_picks(&d, 3, 7), "same seed, same draw");
        assert!(r.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(shortest_picks(&d, 3), vec![1, 3, 4]);
        assert_eq!(
            reliable_picks(&d, &["wide", "loop"]).unwrap(),
            vec![0, 2, 3]
        );
        assert!(reliable_picks(&d, &["none"]).is_err());
        assert_eq!(pick_weights(5, &[1, 3]), vec![0.0, 1.0, 0.0, 1.0, 0.0]);
        assert_eq!(
            subset(&d, &[2, 4])
                .episodes
                .iter()
                .map(|e| e.len)
                .collect::<Vec<_>>(),
            [9, 4]
        );
        let mut unlabelled = d.clone();
        unlabelled.episodes[0].strategy = None;
        assert!(reliable_picks(&unlabelled, &["wide"])
            .unwrap_err()
            .is_bad_input());
    }
}
