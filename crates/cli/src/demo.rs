//! `demo-score demo`: the quick end-to-end demo on the built-in default —
//! Algorithm 1 of the paper on the fast task `gap-reach`:
//!
//! 1. collect 100 scripted demos of three strategies (`narrow` is unreliable
//!    for an imitating policy);
//! 2. train a Diffusion Policy on all of them, with 4 checkpoints;
//! 3. roll out every checkpoint;
//! 4. curate with Demo-SCORE (paper defaults);
//! 5. retrain on the kept demos; evaluate the base and the curated policy.
//!
//! Every stage writes its folder under `--out` and is skipped when it exists,
//! so an interrupted demo resumes where it stopped. (`demo-score pipeline`,
//! with configs, baselines and the report, is the general form of this.)

use std::path::{Path, PathBuf};

use clap::Args;
use demo_score_bench::rollouts::{rollouts, wilson90, SuccessRate};
use demo_score_data::{self as data, Format, ReadOptions};
use demo_score_policy::train::{
    checkpoint_path, even_checkpoints, saved_checkpoints, train, TrainRequest,
};
use demo_score_policy::PolicyConfig;
use demo_score_sim::collect;

use crate::curate::{ClassifierArg, CurateArgs, LevelArg};
use crate::exit::CliError;

const TASK: &str = "gap-reach";

#[derive(Args)]
pub struct DemoArgs {
    /// Where the stages write their outputs.
    #[arg(long, default_value = "runs/demo")]
    pub out: PathBuf,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Policy training steps (base and curated).
    #[arg(long, default_value_t = 3000)]
    pub steps: usize,
    #[arg(long, default_value_t = 60)]
    pub rollouts: usize,
    #[arg(long, default_value_t = 200)]
    pub eval_episodes: usize,
}

fn log(msg: &str) {
    eprintln!("[demo] {msg}");
}

fn train_stage(
    data_path: &Path,
    run: &Path,
    steps: usize,
    checkpoints: usize,
    seed: u64,
) -> Result<(), CliError> {
    if saved_checkpoints(run).last() == Some(&steps) {
        log(&format!("{} already trained: skipped", run.display()));
        return Ok(());
    }
    let ds = data::open(data_path, &ReadOptions::default())?;
    let req = TrainRequest {
        config: PolicyConfig::Diffusion(demo_score_policy::DiffusionConfig::cpu()),
        steps,
        checkpoints: even_checkpoints(steps, checkpoints),
        obs_keys: vec!["observation.state".into()],
        action_key: "action".into(),
        seed,
        success_flag: false,
    };
    log(&format!(
        "training a diffusion policy on {} demos for {steps} steps → {}",
        ds.episodes.len(),
        run.display()
    ));
    train(&ds, &req, run, None, tch::Device::Cpu, &mut |p| {
        if p.step % 1000 == 0 {
            log(&format!(
                "  step {}/{}  loss {:.4}  {:.0} steps/s",
                p.step, p.steps, p.loss, p.steps_per_s
            ));
        }
    })?;
    Ok(())
}

fn evaluate(run: &Path, episodes: usize, seed: u64) -> Result<SuccessRate, CliError> {
    let dir = checkpoint_path(run, None).map_err(CliError::runtime)?;
    let ds = rollouts(&dir, TASK, episodes, seed, "eval", &|_, _| {}).map_err(CliError::runtime)?;
    Ok(wilson90(
        ds.episodes
            .iter()
            .filter(|e| e.success == Some(1.0))
            .count(),
        ds.episodes.len(),
    ))
}

pub fn run(a: DemoArgs) -> Result<(), CliError> {
    let mixture: Vec<(String, usize)> = vec![
        ("wide".into(), 40),
        ("wide-loop".into(), 30),
        ("narrow".into(), 30),
    ];
    let demos_path = a.out.join("demos");
    if demos_path.exists() {
        log("demos exist: skipped collection");
    } else {
        log(&format!(
            "collecting 100 scripted demos on {TASK}: wide 40, wide-loop 30, narrow 30"
        ));
        let demos =
            collect::collect(TASK, &mixture, a.seed, &|_, _| {}).map_err(CliError::runtime)?;
        data::write_new(&demos, Format::LeRobot, &demos_path)?;
    }
    let base = a.out.join("base_policy");
    train_stage(&demos_path, &base, a.steps, 4, a.seed)?;
    let mut sets = Vec::new();
    for step in saved_checkpoints(&base) {
        let p = a.out.join(format!("rollouts_step_{step:07}"));
        if !p.exists() {
            let dir = checkpoint_path(&base, Some(step)).map_err(CliError::runtime)?;
            let ds = rollouts(
                &dir,
                TASK,
                a.rollouts,
                1_000_000 * (step as u64 + 1) + a.seed,
                &format!("step_{step}"),
                &|_, _| {},
            )
            .map_err(CliError::runtime)?;
            let ok = ds
                .episodes
                .iter()
                .filter(|e| e.success == Some(1.0))
                .count();
            log(&format!(
                "checkpoint {step}: {ok}/{} rollouts succeeded",
                ds.episodes.len()
            ));
            data::write_new(&ds, Format::LeRobot, &p)?;
        }
        sets.push(p);
    }
    let curated = a.out.join("curated");
    if !curated.join("scores.json").exists() {
        crate::curate::run(CurateArgs {
            demos: demos_path.clone(),
            rollouts: sets,
            val: None,
            out: curated.clone(),
            features: vec!["observation.state".into()],
            normalize: false,
            classifier: ClassifierArg::Step,
            hidden: vec![8, 8],
            dropout: 0.3,
            lr: 1e-4,
            weight_decay: 0.1,
            epochs: None,
            batch: 1024,
            success_weight: 4.0,
            level: LevelArg::Episode,
            chunk_len: 16,
            threshold: "gamma".into(),
            keep_fraction: None,
            traj_steps: 100,
            no_cross_val: false,
            seed: a.seed,
            threads: 0,
            success_reward: None,
            labels: Vec::new(),
            dry_run: false,
            json: false,
        })?;
    } else {
        log("curation exists: skipped");
    }
    let kept = curated.join("demos");
    if !kept.exists() {
        return Err(CliError::runtime(
            "Demo-SCORE kept no demos; see curated/scores.json",
        ));
    }
    let final_run = a.out.join("curated_policy");
    train_stage(&kept, &final_run, a.steps, 1, a.seed)?;
    log(&format!(
        "evaluating both policies on {} episodes each",
        a.eval_episodes
    ));
    let b = evaluate(&base, a.eval_episodes, 9_000_000 + a.seed)?;
    let f = evaluate(&final_run, a.eval_episodes, 9_000_000 + a.seed)?;
    let scores: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(curated.join("scores.json"))
            .map_err(|e| CliError::runtime(e.to_string()))?,
    )
    .map_err(|e| CliError::runtime(e.to_string()))?;
    println!();
    println!(
        "success on {TASK} (90% Wilson score intervals, {} episodes):",
        a.eval_episodes
    );
    println!(
        "  base policy (all demos)  {:5.1}%  [{:.1}%, {:.1}%]",
        100.0 * b.rate,
        100.0 * b.ci90_low,
        100.0 * b.ci90_high
    );
    println!(
        "  Demo-SCORE (kept demos)  {:5.1}%  [{:.1}%, {:.1}%]",
        100.0 * f.rate,
        100.0 * f.ci90_low,
        100.0 * f.ci90_high
    );
    println!("keep rate per strategy:");
    if let Some(per) = scores["summary"]["demos_per_strategy"].as_object() {
        for (name, v) in per {
            println!(
                "  {name:<10} {:3.0}%  ({} of {})",
                100.0 * v["keep_rate"].as_f64().unwrap_or(0.0),
                v["kept"],
                v["kept"].as_u64().unwrap_or(0) + v["dropped"].as_u64().unwrap_or(0)
            );
        }
    }
    std::fs::write(a.out.join("results.json"), serde_json::to_string_pretty(&serde_json::json!({"task": TASK, "base": b, "demo_score": f, "interval": "90% Wilson score"})).unwrap_or_default()).map_err(|e| CliError::runtime(e.to_string()))?;
    println!(
        "report: {} (plots: score_histogram.png, loss_curves.png); results: {}",
        curated.display(),
        a.out.join("results.json").display()
    );
    Ok(())
}
