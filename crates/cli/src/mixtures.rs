//! `demo-score bench --task T --mixture M[,M] --methods … --scale quick|cpu|paper
//! [--seeds S]`: the pipeline over mixtures × seeds, one run folder each (so
//! the benchmark resumes like the pipeline), aggregated into
//! `results.{md,csv,json}` beside them.
//!
//! Mixture names: a named mixture of the task (`even`, `few-unreliable`,
//! `mostly-unreliable`, `all-reliable`, `default`; ALOHA adds `paper`) or tokens joined by `_`,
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
    /// diffusion or act (default: the scale's; diffusion with the `resmlp` preset on ALOHA).
    #[arg(long)]
    pub policy: Option<String>,
    /// A policy config as JSON, replacing the scale's policy and preset.
    #[arg(long, conflicts_with = "policy")]
    pub policy_config: Option<PathBuf>,
    /// One extra `curate` flag for every Demo-SCORE variant (repeat), e.g.
    /// --curate-arg=--select=auc. A run folder's curation is not redone when
    /// this changes: give such a bench its own --out.
    #[arg(long = "curate-arg", allow_hyphen_values = true)]
    pub curate: Vec<String>,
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
        // Each mixture keeps 100 reliable demos where it can, so a curation
        // that drops the unreliable ones is left with as much good data as
        // a policy trained on `peg-center` alone. The unreliable strategy of
        // the two-strategy mixtures is `steep-wrist`, the least reliable one
        // for both policies (100 demos of one strategy, README): the `cpu`
        // scale's Diffusion Policy succeeds 90% on `peg-center`, 43% on
        // `peg-offset-3cm` and 28% on `steep-wrist`; ACT `cpu` 42%, 24%
        // and 14%. Mixed 100/100 with `peg-center`, `steep-wrist` costs the
        // Diffusion Policy 30 points, `peg-offset-3cm` only 10.
        demo_score_sim::aloha::NAME => (
            BTreeMap::from([
                ("center", "peg-center"),
                ("off2", "peg-offset-2cm"),
                ("off3", "peg-offset-3cm"),
                ("steep", "steep-wrist"),
                ("high", "high-meet"),
            ]),
            BTreeMap::from([
                ("default", "center100_off2-50_off3-50"),
                ("paper", "center100_off2-50_off3-50"),
                ("even", "center100_steep100"),
                ("few-unreliable", "center100_steep25"),
                ("mostly-unreliable", "center25_steep100"),
                ("all-reliable", "center100_high100"),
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

/// A benchmark scale's budgets for one task.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Scale {
    policy: &'static str,
    preset: &'static str,
    steps: usize,
    checkpoints: usize,
    rollouts: usize,
    eval_episodes: usize,
}

/// `cpu` is sized so one mixture × all methods fits 90 min on 2 cores. On
/// ALOHA that is Diffusion Policy with the residual-MLP x₀ denoiser
/// (`resmlp`) for 20k steps, about 7 min a policy: it succeeds 90% on
/// `peg-center` alone where ACT `cpu` succeeds 42%, and it samples one
/// strategy per chunk where ACT blends them (which is what Demo-SCORE's
/// rollouts need to show the unreliable strategy failing).
fn scale(task: &str, s: &str) -> Result<Scale, String> {
    let aloha = task == demo_score_sim::aloha::NAME;
    let (policy, preset, steps, checkpoints, rollouts, eval_episodes) = match (s, aloha) {
        ("quick", false) => ("diffusion", "cpu", 3000, 4, 60, 200),
        ("cpu", false) => ("diffusion", "cpu", 6000, 4, 100, 200),
        ("quick", true) => ("diffusion", "resmlp", 10_000, 4, 50, 50),
        ("cpu", true) => ("diffusion", "resmlp", 20_000, 4, 100, 200),
        ("paper", false) => ("diffusion", "paper", 50_000, 4, 100, 256),
        ("paper", true) => ("diffusion", "paper", 50_000, 4, 100, 256),
        (other, _) => return Err(format!("--scale {other:?}: quick, cpu or paper")),
    };
    Ok(Scale {
        policy,
        preset,
        steps,
        checkpoints,
        rollouts,
        eval_episodes,
    })
}

pub fn run(a: &MixtureBenchArgs) -> Result<(), CliError> {
    let sc = scale(&a.task, &a.scale).map_err(CliError::bad_input)?;
    let policy = a.policy.clone().unwrap_or_else(|| sc.policy.into());
    // Another policy class than the scale's gets its own preset of the scale.
    let preset = match (policy == sc.policy, a.scale.as_str()) {
        (true, _) => sc.preset,
        (false, "paper") => "paper",
        (false, _) => "cpu",
    };
    if let Some(p) = &a.policy_config {
        demo_score_data::atomic::refuse_overlap("--out", &a.out, &[("--policy-config", p)])?;
    }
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
                policy: Some(policy.clone()),
                preset: Some(preset.into()),
                policy_config: a.policy_config.clone(),
                steps: Some(sc.steps),
                checkpoints: Some(sc.checkpoints),
                rollouts: Some(sc.rollouts),
                eval_episodes: Some(sc.eval_episodes),
                seed: Some(seed),
                methods: a.methods.clone(),
                curate: (!a.curate.is_empty()).then(|| a.curate.clone()),
                ..Default::default()
            };
            for r in pipeline::run(&args)? {
                rows.push((name.clone(), seed, r));
            }
        }
    }
    let ran: Vec<(String, u64)> = rows.iter().map(|(m, s, _)| (m.clone(), *s)).collect();
    rows.extend(earlier_rows(&root, &ran)?);
    rows.sort_by(|a, b| (&a.0, a.1).cmp(&(&b.0, b.1)));
    write(&root, a, &rows)?;
    print!(
        "{}",
        std::fs::read_to_string(root.join("results.md")).unwrap_or_default()
    );
    Ok(())
}

/// Results of mixture × seed folders under `root` that this invocation did
/// not run (earlier invocations'), so that the aggregate covers every
/// mixture benchmarked at this scale, not only the latest.
fn earlier_rows(
    root: &Path,
    ran: &[(String, u64)],
) -> Result<Vec<(String, u64, MethodResult)>, CliError> {
    let mut out = Vec::new();
    let Ok(mixtures) = std::fs::read_dir(root) else {
        return Ok(out);
    };
    for m in mixtures.flatten() {
        let name = m.file_name().to_string_lossy().to_string();
        let Ok(seeds) = std::fs::read_dir(m.path()) else {
            continue;
        };
        for s in seeds.flatten() {
            let seed_name = s.file_name().to_string_lossy().to_string();
            let Some(seed) = seed_name
                .strip_prefix("seed")
                .and_then(|x| x.parse::<u64>().ok())
            else {
                continue;
            };
            let path = s.path().join("results.json");
            if ran.contains(&(name.clone(), seed)) || !path.is_file() {
                continue;
            }
            let results = pipeline::read_results(&path)?;
            out.extend(results.into_iter().map(|r| (name.clone(), seed, r)));
        }
    }
    Ok(out)
}

fn write(
    root: &Path,
    a: &MixtureBenchArgs,
    rows: &[(String, u64, MethodResult)],
) -> Result<(), CliError> {
    let curation = if a.curate.is_empty() {
        String::new()
    } else {
        format!(" Curation flags: `{}`.", a.curate.join(" "))
    };
    let mut md = format!(
        "# demo-score bench — {}, scale {}\n\nSuccess rate with 90% Wilson interval per mixture × method × seed; demos kept per strategy.{curation}\n\n| mixture | seed | method | success | 90% CI | demos kept | rollouts used | train s |\n|---|---|---|---|---|---|---|---|\n",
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
        "task": a.task, "scale": a.scale, "interval": "90% Wilson score", "curate_args": a.curate,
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
    fn the_aggregate_keeps_mixtures_of_earlier_invocations() {
        let root = tempfile::tempdir().unwrap();
        let result = |method: &str, successes: usize| MethodResult {
            method: method.into(),
            success: crate::pipeline::SuccessRateJson {
                successes,
                episodes: 10,
                rate: successes as f64 / 10.0,
                ci90_low: 0.0,
                ci90_high: 1.0,
            },
            train_episodes: 10,
            demos_kept_per_strategy: Default::default(),
            rollouts_used: 0,
            train_seconds: 1.0,
            eval_seconds: 1.0,
        };
        for (mixture, seed, rate) in [("even", 0, 3), ("few-unreliable", 1, 7)] {
            let dir = root.path().join(mixture).join(format!("seed{seed}"));
            std::fs::create_dir_all(&dir).unwrap();
            let v = json!({"results": [result("base", rate), result("demo-score", rate + 1)]});
            std::fs::write(dir.join("results.json"), v.to_string()).unwrap();
        }
        // A folder without results (a run still going) is skipped.
        std::fs::create_dir_all(root.path().join("paper/seed0")).unwrap();
        let rows = earlier_rows(root.path(), &[("even".into(), 0)]).unwrap();
        let got: Vec<(String, u64, String, usize)> = rows
            .into_iter()
            .map(|(m, s, r)| (m, s, r.method, r.success.successes))
            .collect();
        assert_eq!(
            got,
            vec![
                ("few-unreliable".into(), 1, "base".into(), 7),
                ("few-unreliable".into(), 1, "demo-score".into(), 8),
            ],
            "this invocation's (even, 0) is not read back; the earlier one is"
        );
    }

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
            "peg-center=100,peg-offset-2cm=50"
        );
        assert!(parse_mixture("gap-reach", "wide_narrow").is_err());
        assert_eq!(
            parse_mixture("aloha-insertion", "paper").unwrap(),
            "peg-center=100,peg-offset-2cm=50,peg-offset-3cm=50"
        );
        assert_eq!(
            parse_mixture("aloha-insertion", "few-unreliable").unwrap(),
            "peg-center=100,steep-wrist=25"
        );
    }

    #[test]
    fn scales_per_task() {
        let aloha = scale("aloha-insertion", "cpu").unwrap();
        assert_eq!(
            (aloha.policy, aloha.preset, aloha.steps),
            ("diffusion", "resmlp", 20_000)
        );
        assert_eq!(scale("gap-reach", "quick").unwrap().policy, "diffusion");
        assert!(scale("gap-reach", "huge").is_err());
    }
}
