//! `demo-score inspect`.

use std::path::{Path, PathBuf};

use demo_score_data::{self as data, ReadOptions, Summary};

use crate::exit::CliError;

pub fn run(
    path: &Path,
    json: bool,
    success_reward: Option<f32>,
    labels: Option<PathBuf>,
) -> Result<(), CliError> {
    let ds = data::open(
        path,
        &ReadOptions {
            success_reward,
            labels_csv: labels,
        },
    )?;
    let summary = data::summarize(&ds);
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&summary).map_err(|e| CliError::runtime(e.to_string()))?
        );
    } else {
        print!("{}", table(&summary));
    }
    Ok(())
}

fn table(s: &Summary) -> String {
    let mut out = String::new();
    out += &format!("path       {}\n", s.path);
    out += &format!(
        "format     {}{}\n",
        s.format,
        s.version
            .as_ref()
            .map(|v| format!(" {v}"))
            .unwrap_or_default()
    );
    out += &format!("episodes   {}\n", s.episodes);
    out += &format!("frames     {}\n", s.frames);
    if let Some(fps) = s.fps {
        out += &format!("fps        {fps}\n");
    }
    out += &format!(
        "length     min {}  median {}  max {}\n",
        s.length.min, s.length.median, s.length.max
    );
    let l = &s.labels;
    out += &format!(
        "labels     success {}  failure {}  soft {}  unlabelled {}\n",
        l.success, l.failure, l.soft, l.unlabelled
    );
    if !s.strategies.is_empty() {
        let parts: Vec<String> = s
            .strategies
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect();
        out += &format!("strategies {}\n", parts.join("  "));
    }
    out += "features\n";
    let width = s.features.iter().map(|f| f.key.len()).max().unwrap_or(0);
    for f in &s.features {
        let shape: Vec<String> = f.shape.iter().map(|d| d.to_string()).collect();
        out += &format!(
            "  {:<width$}  {:<8} [{}]{}\n",
            f.key,
            f.dtype,
            shape.join(", "),
            if f.numeric {
                ""
            } else {
                "  (carried, not loaded)"
            }
        );
    }
    out
}
