//! `demo-score demo`: the quick end-to-end demo on the built-in default.
//!
//! On the fast built-in task (`gap-reach`): collect scripted demos of three
//! strategies (two reliable, one not), roll out four "checkpoints", curate
//! with the paper's defaults, and print the keep rate per strategy.
//!
//! The checkpoints are, for now, a stand-in for a policy trained on all demos:
//! each rollout follows a strategy drawn in proportion to the demos, executed
//! with imitation-like action noise that shrinks from checkpoint to checkpoint
//! (see `demo_score_sim::collect::stand_in_rollouts`). With the policy crate,
//! this becomes the real train → roll out → curate → retrain loop.

use std::path::PathBuf;

use clap::Args;
use demo_score_data::{self as data, Format};
use demo_score_sim::collect;

use crate::curate::{ClassifierArg, CurateArgs, LevelArg};
use crate::exit::CliError;

const TASK: &str = "gap-reach";

#[derive(Args)]
pub struct DemoArgs {
    /// Where to put the generated datasets and the curation output.
    #[arg(long, default_value = "runs/demo")]
    pub out: PathBuf,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn run(a: DemoArgs) -> Result<(), CliError> {
    let mixture: Vec<(String, usize)> = vec![
        ("wide".into(), 40),
        ("wide-loop".into(), 30),
        ("narrow".into(), 30),
    ];
    let data_dir = a.out.join("data");
    eprintln!("[demo] collecting 100 scripted demos on {TASK}: wide 40, wide-loop 30, narrow 30");
    let demos = collect::collect(TASK, &mixture, a.seed, &|_, _| {}).map_err(CliError::runtime)?;
    let demos_path = data_dir.join("demos");
    data::write_new(&demos, Format::LeRobot, &demos_path)?;
    let mut rollouts = Vec::new();
    for (c, noise) in [0.45f32, 0.38, 0.32, 0.28].into_iter().enumerate() {
        let name = format!("checkpoint_{c}");
        let ds = collect::stand_in_rollouts(
            TASK,
            &mixture,
            noise,
            60,
            a.seed * 100 + c as u64 + 1,
            &name,
        )
        .map_err(CliError::runtime)?;
        let ok = ds
            .episodes
            .iter()
            .filter(|e| e.success == Some(1.0))
            .count();
        eprintln!(
            "[demo] {name} (stand-in policy, action noise σ = {noise}): {ok}/{} rollouts succeeded",
            ds.episodes.len()
        );
        let p = data_dir.join(format!("rollouts_{name}"));
        data::write_new(&ds, Format::LeRobot, &p)?;
        rollouts.push(p);
    }
    let out = a.out.join("curated");
    crate::curate::run(CurateArgs {
        demos: demos_path,
        rollouts,
        val: None,
        out: out.clone(),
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
    println!("expected: 'narrow' (unreliable under imitation error) mostly dropped, 'wide' and 'wide-loop' kept");
    println!(
        "plots: {} and {}",
        out.join("score_histogram.png").display(),
        out.join("loss_curves.png").display()
    );
    Ok(())
}
