//! `demo-score pipeline` and `demo-score bench` (mixtures): flags into a
//! [`PipelineConfig`] or [`BenchConfig`], progress lines, the closing summary.
//! The stages themselves are `demo_score_experiment`'s.

use std::path::{Path, PathBuf};

use clap::Args;
use demo_score_experiment::bench::{self, BenchConfig, ScaleName};
use demo_score_experiment::{Method, MethodResult, Pipeline, PipelineConfig, Retrain, Stage};
use demo_score_policy::PolicyConfig;

use crate::exit::CliError;

/// Flags of `pipeline`; each overrides the same field of `--config`.
#[derive(Args, Debug, Default)]
#[command(allow_negative_numbers = true)]
pub struct PipelineArgs {
    /// TOML file with any of the fields below (flags override it); `[curate]`
    /// holds curate's options, e.g. `epochs = 3000`.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The run folder (never one of the inputs).
    #[arg(long)]
    pub out: PathBuf,
    /// Print the stage graph as JSON (stages, inputs, outputs, resources) and exit.
    #[arg(long)]
    pub plan: bool,
    /// Run only this node of the graph (its id from --plan), as a cluster
    /// executor's task does: its upstream nodes must be done.
    #[arg(long, conflicts_with = "plan")]
    pub node: Option<String>,
    /// Redo these stages and everything downstream of them.
    #[arg(long, value_enum, value_delimiter = ',')]
    pub force: Vec<Stage>,
    /// Simulated task: a built-in one (gap-reach, aloha-insertion) or your
    /// own Python environment, gym:ID or python:MODULE:FACTORY (with --demos).
    #[arg(long, visible_alias = "env")]
    pub task: Option<String>,
    /// For a Python environment: a JSON file saying how to read it (as for
    /// `eval --env-config`); replaces the config's `[env]` table.
    #[arg(long)]
    pub env_config: Option<PathBuf>,
    /// Existing demos (any format) instead of collecting --mixture.
    #[arg(long)]
    pub demos: Option<PathBuf>,
    /// Scripted demos to collect: NAME=COUNT,...
    #[arg(long)]
    pub mixture: Option<String>,
    /// Policy class: diffusion or act.
    #[arg(long)]
    pub policy: Option<String>,
    /// The class's preset: cpu, resmlp (diffusion) or paper.
    #[arg(long)]
    pub preset: Option<String>,
    /// A policy config as JSON, replacing --policy/--preset.
    #[arg(long)]
    pub policy_config: Option<PathBuf>,
    /// Training steps of the base and every retrained policy.
    #[arg(long)]
    pub steps: Option<usize>,
    /// Evenly spaced base checkpoints to roll out (at least 2).
    #[arg(long)]
    pub checkpoints: Option<usize>,
    /// Rollouts per checkpoint.
    #[arg(long)]
    pub rollouts: Option<usize>,
    /// Evaluation episodes per method.
    #[arg(long)]
    pub eval_episodes: Option<usize>,
    /// Seeds every stage.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Methods to compare, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',')]
    pub methods: Option<Vec<Method>>,
    /// How retrained policies start: scratch (the paper) or finetune.
    #[arg(long, value_enum)]
    pub retrain: Option<Retrain>,
    /// One `curate` flag for every Demo-SCORE variant (repeat), e.g.
    /// --curate-arg=--select=auc; replaces a `[curate]` table.
    #[arg(long = "curate-arg", allow_hyphen_values = true)]
    pub curate: Option<Vec<String>>,
    /// LibTorch threads for training (capped at the core count).
    #[arg(long, value_parser = crate::args::threads)]
    pub threads: Option<usize>,
    /// Policy input feature keys, comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub obs: Option<Vec<String>>,
    /// Override the preset's batch size.
    #[arg(long)]
    pub batch: Option<usize>,
    /// Override the preset's learning rate.
    #[arg(long)]
    pub lr: Option<f64>,
    /// Override the preset's warm-up steps.
    #[arg(long)]
    pub warmup_steps: Option<usize>,
}

/// A policy config from a JSON file (bad input names the file).
pub fn read_policy_config(path: &Path) -> Result<PolicyConfig, CliError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::bad_input(format!("{}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| CliError::bad_input(format!("{}: {e}", path.display())))
}

impl PipelineArgs {
    /// The run's config: `--config`, then each flag given.
    pub fn resolve(&self) -> Result<PipelineConfig, CliError> {
        let mut c = match &self.config {
            Some(p) => PipelineConfig::from_toml_file(p)?,
            None => PipelineConfig::default(),
        };
        macro_rules! over {
            ($($f:ident),*) => { $( if let Some(v) = &self.$f { c.$f = v.clone(); } )* };
        }
        over!(
            obs,
            task,
            mixture,
            policy,
            preset,
            steps,
            checkpoints,
            rollouts,
            eval_episodes,
            seed,
            methods,
            retrain,
            threads
        );
        if self.demos.is_some() {
            c.demos = self.demos.clone();
        }
        if let Some(flags) = &self.curate {
            if c.curate != demo_score_curate::CurateConfig::default() {
                return Err(CliError::bad_input(
                    "--curate-arg replaces the config's [curate] table: give one or the other",
                ));
            }
            c.curate = crate::curate::config_from_flags(flags)?;
        }
        if let Some(p) = &self.policy_config {
            c.policy_config = Some(read_policy_config(p)?);
        }
        if let Some(p) = &self.env_config {
            c.env = Some(
                demo_score_sim::python_env::EnvConfig::from_json_file(p)
                    .map_err(CliError::bad_input)?,
            );
        }
        if let Some(pc) = &c.policy_config {
            c.policy = pc.name().into();
            c.preset = "custom".into();
        }
        for (dst, src) in [
            (&mut c.batch, self.batch),
            (&mut c.warmup_steps, self.warmup_steps),
        ] {
            if src.is_some() {
                *dst = src;
            }
        }
        if self.lr.is_some() {
            c.lr = self.lr;
        }
        c.validate()?;
        Ok(c)
    }

    fn config_files(&self) -> Vec<(String, PathBuf)> {
        let mut v = Vec::new();
        v.extend(
            self.config
                .iter()
                .map(|p| ("--config".to_string(), p.clone())),
        );
        v.extend(
            self.policy_config
                .iter()
                .map(|p| ("--policy-config".to_string(), p.clone())),
        );
        v.extend(
            self.env_config
                .iter()
                .map(|p| ("--env-config".to_string(), p.clone())),
        );
        v
    }

    /// The pipeline these flags describe.
    pub fn pipeline(&self) -> Result<Pipeline, CliError> {
        Ok(Pipeline {
            config: self.resolve()?,
            out: self.out.clone(),
            force: self.force.clone(),
            config_files: self.config_files(),
        })
    }
}

/// One progress line of a pipeline run, on stderr.
pub fn log(line: &str) {
    eprintln!("[pipeline] {line}");
}

/// `demo-score pipeline`.
pub fn run(a: &PipelineArgs) -> Result<(), CliError> {
    let p = a.pipeline()?;
    if a.plan {
        let graph = p.plan();
        println!(
            "{}",
            serde_json::to_string_pretty(&graph).map_err(|e| CliError::runtime(e.to_string()))?
        );
        return Ok(());
    }
    if let Some(id) = &a.node {
        if let Some(results) = p.run_node(id, &log)? {
            print_summary(&a.out, &results);
        }
        return Ok(());
    }
    let results = p.run(&log)?;
    print_summary(&a.out, &results);
    Ok(())
}

/// The closing lines of `pipeline` and `demo`: success per method, keep rates, where things are.
pub fn print_summary(out: &Path, results: &[MethodResult]) {
    let Some(first) = results.first() else {
        return;
    };
    println!();
    println!(
        "success (90% Wilson score intervals, {} evaluation episodes each):",
        first.success.episodes
    );
    for r in results {
        println!(
            "  {:<18} {:5.1}%  [{:.1}%, {:.1}%]{}",
            r.method.name(),
            100.0 * r.success.rate,
            100.0 * r.success.ci90_low,
            100.0 * r.success.ci90_high,
            if r.method == Method::RECOMMENDED {
                "  <- recommended: the kept demos alone"
            } else {
                ""
            }
        );
    }
    // One block per curation (demo-score and demo-score-demos share one).
    let mut shown = std::collections::BTreeSet::new();
    for r in results.iter().filter(|r| r.method.curates()) {
        if !shown.insert(r.method.curation()) {
            continue;
        }
        println!("keep rate per strategy ({}):", r.method);
        for (s, (k, n)) in &r.demos_kept_per_strategy {
            println!(
                "  {s:<10} {:3.0}%  ({k} of {n})",
                100.0 * *k as f64 / (*n).max(1) as f64
            );
        }
    }
    println!(
        "report: {}; results: {}",
        out.join("report.html").display(),
        out.join("results.md").display()
    );
}

/// `demo-score bench` without a subcommand: the pipeline over mixtures × seeds.
#[derive(Args, Debug)]
pub struct MixtureBenchArgs {
    /// The simulated task: a built-in one, or your own Python environment
    /// (gym:ID, python:MODULE:FACTORY; with --demos).
    #[arg(long, default_value = "gap-reach", visible_alias = "env")]
    pub task: String,
    /// For a Python environment: a JSON file saying how to read it (as for `eval --env-config`).
    #[arg(long)]
    pub env_config: Option<PathBuf>,
    /// How retrained policies start: finetune (from the base's last
    /// checkpoint, for a third of the steps, beside `all-demos` fine-tuned
    /// the same way: the default since the ALOHA evidence of 2026-12-25,
    /// docs/experiments.md) or scratch (the paper's).
    #[arg(long, value_enum, default_value_t = Retrain::Finetune)]
    pub retrain: Retrain,
    /// Training steps of every retrained policy (default: a third of the
    /// base's with finetune, all of them with scratch).
    #[arg(long, value_name = "K")]
    pub retrain_steps: Option<usize>,
    /// Training steps of the base policy, and of every retrained one unless
    /// --retrain-steps (default: the scale's): to measure a shorter schedule.
    #[arg(long, value_name = "K")]
    pub steps: Option<usize>,
    /// Your own demo datasets, comma-separated, instead of --mixture: each is
    /// benchmarked like a mixture, its runs named by its folder.
    #[arg(long, value_delimiter = ',', conflicts_with = "mixture")]
    pub demos: Vec<PathBuf>,
    /// Policy (and curation) input feature keys, comma-separated (default: the task's).
    #[arg(long, value_delimiter = ',')]
    pub obs: Vec<String>,
    /// Mixtures, comma-separated: a named one (even, few-unreliable,
    /// mostly-unreliable, all-reliable, default; ALOHA adds paper) or counts
    /// such as wide40_loop30_narrow30 or center100_off2-50_off3-50.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "even,few-unreliable,mostly-unreliable,all-reliable"
    )]
    pub mixture: Vec<String>,
    /// Methods (default: all, with `all-demos` when fine-tuning).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub methods: Option<Vec<Method>>,
    /// quick (the demo's budget), cpu, paper (C = 4, 100 rollouts per checkpoint, 256 evaluation episodes, paper presets; for GPUs).
    #[arg(long, value_enum, default_value = "quick")]
    pub scale: ScaleName,
    /// Seeds per mixture (0..S).
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
    /// Root folder: runs go to OUT/TASK/SCALE/MIXTURE/seedS.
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
    /// Print every run's stage graph as JSON (for a cluster executor) and exit.
    #[arg(long, conflicts_with_all = ["node", "aggregate_only"])]
    pub plan: bool,
    /// With --node: the run, MIXTURE/seedS (from --plan).
    #[arg(long, requires = "node")]
    pub run: Option<String>,
    /// Run only this node of --run's graph (a cluster executor's task).
    #[arg(long, requires = "run", conflicts_with = "aggregate_only")]
    pub node: Option<String>,
    /// Only write the aggregate tables from the runs' results on disk.
    #[arg(long)]
    pub aggregate_only: bool,
}

/// `demo-score bench --task … --mixture …`.
pub fn bench(a: &MixtureBenchArgs) -> Result<(), CliError> {
    let mut config_files = Vec::new();
    let policy_config = match &a.policy_config {
        Some(p) => {
            // Before reading it: an --out that contains it is refused first.
            demo_score_data::atomic::refuse_overlap("--out", &a.out, &[("--policy-config", p)])?;
            config_files.push(("--policy-config".to_string(), p.clone()));
            Some(read_policy_config(p)?)
        }
        None => None,
    };
    let env = match &a.env_config {
        Some(p) => {
            demo_score_data::atomic::refuse_overlap("--out", &a.out, &[("--env-config", p)])?;
            config_files.push(("--env-config".to_string(), p.clone()));
            Some(
                demo_score_sim::python_env::EnvConfig::from_json_file(p)
                    .map_err(CliError::bad_input)?,
            )
        }
        None => None,
    };
    // Fine-tuned methods train for a third of the base's steps, so the
    // curated sets are compared with every demo fine-tuned the same way.
    let fine_tuned = a.retrain == Retrain::Finetune;
    let methods = a.methods.clone().or_else(|| {
        fine_tuned.then(|| {
            let mut m = Method::defaults();
            m.push(Method::AllDemos);
            m
        })
    });
    let base_steps = a
        .steps
        .unwrap_or_else(|| bench::scale(&a.task, a.scale).steps);
    let retrain_steps = a
        .retrain_steps
        .or_else(|| fine_tuned.then(|| base_steps.div_ceil(3)));
    let b = BenchConfig {
        task: a.task.clone(),
        mixtures: a.mixture.clone(),
        methods,
        scale: a.scale,
        seeds: a.seeds,
        out: a.out.clone(),
        policy: a.policy.clone(),
        policy_config,
        curate: crate::curate::config_from_flags(&a.curate)?,
        curate_note: a.curate.join(" "),
        retrain: a.retrain,
        retrain_steps,
        steps: a.steps,
        stages_from: None,
        config_files,
        demos: a.demos.clone(),
        env,
        obs: a.obs.clone(),
    };
    if a.plan {
        let plan = bench::plan(&b)?;
        println!(
            "{}",
            serde_json::to_string_pretty(&plan).map_err(|e| CliError::runtime(e.to_string()))?
        );
        return Ok(());
    }
    if let (Some(run), Some(id)) = (&a.run, &a.node) {
        return Ok(bench::run_node(&b, run, id, &log)?);
    }
    let md = if a.aggregate_only {
        bench::aggregate(&b)?
    } else {
        bench::run(&b, &|line| eprintln!("{line}"))?
    };
    print!("{md}");
    print!("{}", bench::stage_breakdown(&b)?);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_policy_config_table_replaces_policy_and_preset() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.toml");
        std::fs::write(
            &path,
            r#"
task = "gap-reach"
policy = "act"

[policy_config]
policy = "diffusion"
obs_horizon = 2
pred_horizon = 8
action_horizon = 4
train_timesteps = 50
inference_steps = 5
prediction = "sample"
ema_power = 0.75
ema_max = 0.9999

[policy_config.denoiser]
kind = "res_mlp"
width = 32
blocks = 1
expansion = 2
timestep_embedding = 16

[policy_config.optim]
lr = 1e-3
weight_decay = 1e-6
beta1 = 0.95
beta2 = 0.999
warmup_steps = 5
cosine = true
batch = 16
"#,
        )
        .unwrap();
        let args = PipelineArgs {
            config: Some(path),
            ..Default::default()
        };
        let c = args.resolve().unwrap();
        assert_eq!(
            (c.policy.as_str(), c.preset.as_str()),
            ("diffusion", "custom")
        );
        let ctx_cfg = c.policy_config.clone().unwrap();
        assert_eq!(ctx_cfg.pred_horizon(), 8);

        // A JSON file given as a flag; a bad one names the file.
        let json = dir.path().join("p.json");
        std::fs::write(&json, serde_json::to_string(&ctx_cfg).unwrap()).unwrap();
        let c2 = PipelineArgs {
            policy_config: Some(json.clone()),
            ..Default::default()
        }
        .resolve()
        .unwrap();
        assert_eq!(c2.policy_config, Some(ctx_cfg));
        std::fs::write(&json, "{\"policy\": \"transformer\"}").unwrap();
        let err = PipelineArgs {
            policy_config: Some(json),
            ..Default::default()
        }
        .resolve()
        .unwrap_err();
        assert!(format!("{err}").contains("p.json"), "{err}");
    }

    #[test]
    fn curate_flags_become_the_curate_config_and_conflict_with_a_table() {
        let flags: Vec<String> = ["--select", "auc", "--epochs", "7", "--lr=-1"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let err = PipelineArgs {
            curate: Some(flags[..].to_vec()),
            ..Default::default()
        }
        .resolve()
        .unwrap_err();
        assert!(err.to_string().contains("--lr"), "{err}");
        let c = PipelineArgs {
            curate: Some(flags[..4].to_vec()),
            ..Default::default()
        }
        .resolve()
        .unwrap();
        assert_eq!(c.curate.epochs, Some(7));
        assert_eq!(c.curate.select, demo_score_curate::Selection::Auc);

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.toml");
        std::fs::write(&path, "[curate]\nepochs = 3\n").unwrap();
        let err = PipelineArgs {
            config: Some(path),
            curate: Some(flags[..2].to_vec()),
            ..Default::default()
        }
        .resolve()
        .unwrap_err();
        assert!(err.to_string().contains("[curate]"), "{err}");
    }
}
