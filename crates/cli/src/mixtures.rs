//! `demo-score bench --task T --mixture M[,M] --methods … --scale quick|cpu|paper
//! [--seeds S]`: the pipeline over mixtures × seeds, one run folder each (so
//! the benchmark resumes like the pipeline), aggregated into
//! `results.{md,csv,json}` beside them.
//!
//! Mixture names: a named mixture of the task (`even`, `few-unreliable`,
//! `mostly-unreliable`, `all-reliable`, `default`) or tokens joined by `_`,
//! each a strategy (or its short name) followed by a count, e.g.
//! `wide40_loop30_narrow30`; the count may follow a `-` (`off2-50`), as in
//! the paper's `center100_off2-50_off3-50`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use clap::Args;
use demo_score_data::{atomic, DataError};
use serde_json::json;

use crate::exit::CliError;
use crate::pipeline::{self, MethodResult, PipelineArgs};

#[derive(Args, Debug, Default)]
pub struct MixtureBenchArgs {
    #[arg(long, default_value = "gap-reach")]
    pub task: String,
    /// Mixtures, comma-separated (see above).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "even,few-unreliable,mostly-unreliable,all-reliable"
    )]
    pub mixture: Vec<String>,
    /// Methods (default: all).
    #[arg(long, value_delimiter = ',')]
    pub methods: Option<Vec<String>>,
    /// quick (the demo's budget), cpu, paper (C = 4, 100 rollouts per checkpoint, 256 evaluation episodes, paper presets; for GPUs).
    #[arg(long, default_value = "quick")]
    pub scale: String,
    /// Seeds per mixture (0..S).
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
    #[arg(long, default_value = "runs/bench")]
    pub out: PathBuf,
    #[arg(long, default_value = "diffusion")]
    pub policy: String,
}

/// Short names of a task's strategies and its named mixtures.
fn task_names(
    task: &str,
) -> (
    BTreeMap<&'static str, &'static str>,
    BTreeMap<&'static str, &'static str>,
) {
    match task {
        "gap-reach" => (
            BTreeMap::from([
                ("wide", "wide"),
                ("loop", "wide-loop"),
                ("narrow", "narrow"),
            ]),
            BTreeMap::from([
                ("default", "wide40_loop30_narrow30"),
                ("even", "wide50_narrow50"),
                ("few-unreliable", "wide80_narrow20"),
                ("mostly-unreliable", "wide20_narrow80"),
                ("all-reliable", "wide50_loop50"),
            ]),
        ),
        _ => (BTreeMap::new(), BTreeMap::new()),
    }
}

/// `NAME` → the pipeline's `strategy=count,...` form.
pub fn parse_mixture(task: &str, name: &str) -> Result<String, String> {
    let (short, named) = task_names(task);
    let spec = named.get(name).copied().unwrap_or(name);
    let mut out = Vec::new();
    for tok in spec.split('_').filter(|t| !t.is_empty()) {
        let digits = tok.len() - tok.trim_end_matches(|c: char| c.is_ascii_digit()).len();
        if digits == 0 {
            return Err(format!(
                "mixture {name:?}: {tok:?} has no count (e.g. wide40)"
            ));
        }
        let (head, count) = tok.split_at(tok.len() - digits);
        let head = head.strip_suffix('-').unwrap_or(head);
        let strategy = short.get(head).copied().unwrap_or(head);
        out.push(format!("{strategy}={count}"));
    }
    if out.is_empty() {
        return Err(format!("mixture {name:?} is empty"));
    }
    Ok(out.join(","))
}

/// (steps, checkpoints, rollouts per checkpoint, evaluation episodes, preset).
fn scale(s: &str) -> Result<(usize, usize, usize, usize, &'static str), String> {
    match s {
        "quick" => Ok((3000, 4, 60, 200, "cpu")),
        "cpu" => Ok((6000, 4, 100, 200, "cpu")),
        "paper" => Ok((50_000, 4, 100, 256, "paper")),
        other => Err(format!("--scale {other:?}: quick, cpu or paper")),
    }
}

pub fn run(a: &MixtureBenchArgs) -> Result<(), CliError> {
    let (steps, checkpoints, rollouts, eval, preset) =
        scale(&a.scale).map_err(CliError::bad_input)?;
    let root = a.out.join(&a.task).join(&a.scale);
    let mut rows: Vec<(String, u64, MethodResult)> = Vec::new();
    for name in &a.mixture {
        let mixture = parse_mixture(&a.task, name).map_err(CliError::bad_input)?;
        for seed in 0..a.seeds.max(1) {
            let out = root.join(name).join(format!("seed{seed}"));
            eprintln!(
                "[bench] {name} ({mixture}), seed {seed} → {}",
                out.display()
            );
            let args = PipelineArgs {
                out: out.clone(),
                task: Some(a.task.clone()),
                mixture: Some(mixture.clone()),
                policy: Some(a.policy.clone()),
                preset: Some(preset.into()),
                steps: Some(steps),
                checkpoints: Some(checkpoints),
                rollouts: Some(rollouts),
                eval_episodes: Some(eval),
                seed: Some(seed),
                methods: a.methods.clone(),
                ..Default::default()
            };
            for r in pipeline::run(&args)? {
                rows.push((name.clone(), seed, r));
            }
        }
    }
    write(&root, a, &rows)?;
    print!(
        "{}",
        std::fs::read_to_string(root.join("results.md")).unwrap_or_default()
    );
    Ok(())
}

fn write(
    root: &Path,
    a: &MixtureBenchArgs,
    rows: &[(String, u64, MethodResult)],
) -> Result<(), CliError> {
    let mut md = format!(
        "# demo-score bench — {}, scale {}\n\nSuccess rate with 90% Wilson interval per mixture × method × seed; demos kept per strategy.\n\n| mixture | seed | method | success | 90% CI | demos kept | rollouts used | train s |\n|---|---|---|---|---|---|---|---|\n",
        a.task, a.scale
    );
    let mut csv = String::from("mixture,seed,method,successes,episodes,rate,ci90_low,ci90_high,kept_per_strategy,rollouts_used,train_seconds,eval_seconds\n");
    for (m, seed, r) in rows {
        let kept = r
            .demos_kept_per_strategy
            .iter()
            .map(|(k, (a, b))| format!("{k} {a}/{b}"))
            .collect::<Vec<_>>()
            .join("; ");
        md.push_str(&format!(
            "| {m} | {seed} | {} | {:.1}% | [{:.1}, {:.1}] | {kept} | {} | {:.0} |\n",
            r.method,
            100.0 * r.success.rate,
            100.0 * r.success.ci90_low,
            100.0 * r.success.ci90_high,
            r.rollouts_used,
            r.train_seconds
        ));
        csv.push_str(&format!(
            "{m},{seed},{},{},{},{:.4},{:.4},{:.4},{kept},{},{:.1},{:.1}\n",
            r.method,
            r.success.successes,
            r.success.episodes,
            r.success.rate,
            r.success.ci90_low,
            r.success.ci90_high,
            r.rollouts_used,
            r.train_seconds,
            r.eval_seconds
        ));
    }
    let json = serde_json::to_string_pretty(&json!({
        "task": a.task, "scale": a.scale, "interval": "90% Wilson score",
        "rows": rows.iter().map(|(m, s, r)| json!({"mixture": m, "seed": s, "result": r})).collect::<Vec<_>>(),
    }))
    .map_err(|e| CliError::runtime(e.to_string()))?;
    for (name, text) in [
        ("results.md", md),
        ("results.csv", csv),
        ("results.json", json),
    ] {
        let p = root.join(name);
        atomic::write_file(&p, |tmp| {
            std::fs::write(tmp, &text)
                .map_err(|e| DataError::io(format!("writing {}", p.display()), e))
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mixture_names() {
        assert_eq!(
            parse_mixture("gap-reach", "even").unwrap(),
            "wide=50,narrow=50"
        );
        assert_eq!(
            parse_mixture("gap-reach", "wide40_loop30_narrow30").unwrap(),
            "wide=40,wide-loop=30,narrow=30"
        );
        assert_eq!(
            parse_mixture("aloha-insertion", "peg-center100_off2-50").unwrap(),
            "peg-center=100,off2=50"
        );
        assert!(parse_mixture("gap-reach", "wide_narrow").is_err());
    }
}
