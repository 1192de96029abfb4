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

use std::path::PathBuf;

use clap::Args;
use demo_score_experiment::{Method, Pipeline, PipelineConfig};

use crate::exit::CliError;

#[derive(Args)]
#[command(allow_negative_numbers = true)]
pub struct DemoArgs {
    /// Where the stages write their outputs.
    #[arg(long, default_value = "runs/demo")]
    pub out: PathBuf,
    /// Seeds every stage.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Policy training steps (base and curated).
    #[arg(long, default_value_t = 3000)]
    pub steps: usize,
    /// Rollouts per checkpoint.
    #[arg(long, default_value_t = 60)]
    pub rollouts: usize,
    /// Evaluation episodes per method.
    #[arg(long, default_value_t = 200)]
    pub eval_episodes: usize,
    /// Methods to compare (default: the base policy, Demo-SCORE, and Demo-SCORE without the
    /// rollouts; `all` for every baseline).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "base,demo-score,demo-score-demos"
    )]
    pub methods: Vec<String>,
}

pub fn run(a: DemoArgs) -> Result<(), CliError> {
    let methods = if a.methods.iter().any(|m| m == "all") {
        Method::ALL.to_vec()
    } else {
        a.methods
            .iter()
            .map(|m| {
                Method::parse(m).ok_or_else(|| {
                    CliError::bad_input(format!(
                        "--methods: unknown method {m:?}; one of {} or all",
                        Method::ALL.map(|m| m.name()).join(", ")
                    ))
                })
            })
            .collect::<Result<_, _>>()?
    };
    let config = PipelineConfig {
        task: "gap-reach".into(),
        mixture: "wide=40,wide-loop=30,narrow=30".into(),
        steps: a.steps,
        checkpoints: 4,
        rollouts: a.rollouts,
        eval_episodes: a.eval_episodes,
        seed: a.seed,
        methods,
        // Its early checkpoints have few successes (3–17 of 60): four
        // curations on subsamples (a second each here) say whether the keep
        // set depends on which rollouts were drawn, instead of advising more.
        curate: demo_score_curate::CurateConfig {
            stability: 4,
            ..Default::default()
        },
        ..Default::default()
    };
    eprintln!(
        "[demo] Algorithm 1 on gap-reach: 100 scripted demos (wide 40, wide-loop 30, narrow 30) → \
         Diffusion Policy with 4 checkpoints → rollouts → Demo-SCORE → retrain → evaluate"
    );
    let p = Pipeline {
        config,
        out: a.out.clone(),
        force: vec![],
        config_files: vec![],
    };
    let results = p.run(&crate::pipeline::log)?;
    crate::pipeline::print_summary(&a.out, &results);
    Ok(())
}
