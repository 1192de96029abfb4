//! What a pipeline run measured, per method, and the tables it is written
//! as: `results.{json,csv,md}` of a run folder and of a benchmark. One writer
//! for both, through the `csv` crate (labels with commas or quotes round-trip).

use std::collections::BTreeMap;
use std::path::Path;

use demo_score_data::{atomic, DataError};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::method::Method;
use crate::rollout::SuccessRate;

/// One method's evaluation and what its policy trained on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodResult {
    /// The method.
    pub method: Method,
    /// Success over the evaluation episodes, with its 90% interval.
    pub success: SuccessRate,
    /// Training episodes the method's policy saw.
    pub train_episodes: usize,
    /// Kept demos per strategy, (kept, total) (Demo-SCORE variants), or
    /// demos with non-zero weight.
    pub demos_kept_per_strategy: BTreeMap<String, (usize, usize)>,
    /// Rollouts added to the training set.
    pub rollouts_used: usize,
    /// Training wall time, summed over the invocations that trained it.
    pub train_seconds: f64,
    /// Evaluation wall time.
    pub eval_seconds: f64,
    /// Evaluation episodes whose env worker crashed, hung or leaked: every
    /// retry with its cause, and the episodes lost after theirs (`success`
    /// is over the episodes played).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub episode_incidents: Vec<demo_score_sim::runner::Incident>,
}

/// A run folder's `results.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunResults {
    /// The task.
    pub task: String,
    /// The demos' mixture (or path).
    pub mixture: String,
    /// Always "90% Wilson score".
    pub interval: String,
    /// One row per method, in report order.
    pub results: Vec<MethodResult>,
}

impl RunResults {
    /// Read a `results.json` (bad input names the file).
    pub fn read(path: &Path) -> Result<RunResults> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::runtime(format!("{}: {e}", path.display())))?;
        serde_json::from_str(&text).map_err(|e| Error::bad(format!("{}: {e}", path.display())))
    }
}

/// One row of a results table: where it was measured and what.
#[derive(Debug, Clone, PartialEq)]
pub struct Row<'a> {
    /// `(column, value)` pairs identifying the run (mixture, seed), first.
    pub keys: Vec<(&'static str, String)>,
    /// The method's result.
    pub result: &'a MethodResult,
}

/// `strategy kept/total` pairs joined by `sep`.
pub fn kept_text(r: &MethodResult, sep: &str) -> String {
    r.demos_kept_per_strategy
        .iter()
        .map(|(k, (a, b))| format!("{k} {a}/{b}"))
        .collect::<Vec<_>>()
        .join(sep)
}

/// The CSV of `rows`: the key columns, then every measured column.
pub fn csv_table(rows: &[Row]) -> Result<String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header: Vec<&str> = rows
        .first()
        .map(|r| r.keys.iter().map(|k| k.0).collect())
        .unwrap_or_default();
    header.extend([
        "method",
        "successes",
        "episodes",
        "rate",
        "ci90_low",
        "ci90_high",
        "train_episodes",
        "kept_per_strategy",
        "rollouts_used",
        "train_seconds",
        "eval_seconds",
    ]);
    w.write_record(&header).map_err(Error::runtime)?;
    for row in rows {
        let r = row.result;
        let s = &r.success;
        let mut rec: Vec<String> = row.keys.iter().map(|k| k.1.clone()).collect();
        rec.extend([
            r.method.to_string(),
            s.successes.to_string(),
            s.episodes.to_string(),
            format!("{:.4}", s.rate),
            format!("{:.4}", s.ci90_low),
            format!("{:.4}", s.ci90_high),
            r.train_episodes.to_string(),
            kept_text(r, "; "),
            r.rollouts_used.to_string(),
            format!("{:.1}", r.train_seconds),
            format!("{:.1}", r.eval_seconds),
        ]);
        w.write_record(&rec).map_err(Error::runtime)?;
    }
    let bytes = w.into_inner().map_err(|e| Error::runtime(e.to_string()))?;
    String::from_utf8(bytes).map_err(Error::runtime)
}

/// The Markdown table of `rows`, after `heading` (a title and a paragraph).
pub fn markdown_table(heading: &str, rows: &[Row], notes: &[String]) -> String {
    let cell = |s: &str| s.replace('|', "\\|");
    let keys: Vec<&str> = rows
        .first()
        .map(|r| r.keys.iter().map(|k| k.0).collect())
        .unwrap_or_default();
    let mut md = format!("{heading}\n\n|");
    for k in &keys {
        md.push_str(&format!(" {k} |"));
    }
    md.push_str(
        " method | success | 90% CI | demos kept per strategy | rollouts used | train s |\n|",
    );
    md.push_str(&"---|".repeat(keys.len() + 6));
    md.push('\n');
    for row in rows {
        let r = row.result;
        md.push('|');
        for (_, v) in &row.keys {
            md.push_str(&format!(" {} |", cell(v)));
        }
        md.push_str(&format!(
            " {} | {:.1}% | [{:.1}, {:.1}] | {} | {} | {:.0} |\n",
            r.method,
            100.0 * r.success.rate,
            100.0 * r.success.ci90_low,
            100.0 * r.success.ci90_high,
            cell(&kept_text(r, ", ")),
            r.rollouts_used,
            r.train_seconds
        ));
    }
    for n in notes {
        md.push_str(&format!("\n**Warning:** {n}\n"));
    }
    md
}

/// Write `text` to `path` atomically.
pub fn write_text(path: &Path, text: &str) -> Result<()> {
    atomic::write_file(path, |tmp| {
        std::fs::write(tmp, text)
            .map_err(|e| DataError::io(format!("writing {}", path.display()), e))
    })?;
    Ok(())
}

/// Write `value` as pretty JSON to `path` atomically.
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(Error::runtime)?;
    write_text(path, &(text + "\n"))
}

/// Read JSON from `path` into `T` (a malformed file is bad input naming it).
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::runtime(format!("{}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| Error::bad(format!("{}: {e}", path.display())))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rollout::wilson90;

    fn result(method: Method, kept: &[(&str, (usize, usize))]) -> MethodResult {
        MethodResult {
            method,
            success: wilson90(7, 9),
            train_episodes: 10,
            demos_kept_per_strategy: kept.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
            rollouts_used: 3,
            train_seconds: 1.25,
            eval_seconds: 0.5,
            episode_incidents: Vec::new(),
        }
    }

    #[test]
    fn results_round_trip_exactly_through_json() {
        let r = RunResults {
            task: "gap-reach".into(),
            mixture: "wide=1".into(),
            interval: "90% Wilson score".into(),
            results: vec![result(Method::DemoScore, &[("wide", (1, 2))])],
        };
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("results.json");
        write_json(&p, &r).unwrap();
        assert_eq!(
            RunResults::read(&p).unwrap(),
            r,
            "floats survive the round trip bit for bit"
        );
    }

    #[test]
    fn a_strategy_label_with_a_comma_or_quote_round_trips_through_the_csv() {
        let odd = "peg, \"offset\" 2cm";
        let r = result(Method::Base, &[(odd, (3, 4))]);
        let rows = [Row {
            keys: vec![("mixture", "a,b".into()), ("seed", "0".into())],
            result: &r,
        }];
        let text = csv_table(&rows).unwrap();
        let mut rd = csv::Reader::from_reader(text.as_bytes());
        let headers = rd.headers().unwrap().clone();
        let rec = rd.records().next().unwrap().unwrap();
        let get = |k: &str| {
            rec.get(headers.iter().position(|h| h == k).unwrap())
                .unwrap()
                .to_string()
        };
        assert_eq!(get("mixture"), "a,b");
        assert_eq!(get("kept_per_strategy"), format!("{odd} 3/4"));
        assert_eq!(get("method"), "base");
        assert_eq!(rec.len(), headers.len());
        let md = markdown_table("# t", &rows, &[]);
        assert!(md.contains("| a,b | 0 | base |"), "{md}");
    }
}
