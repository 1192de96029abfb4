//! `demo-score demo`: the quick end-to-end demo on the built-in default.
//!
//! Until the simulator and policies land, the built-in default is the
//! synthetic ground truth of `demo_score_curate::synthetic`: demos of three
//! strategies (two reliable, one not), rollouts of four checkpoints of a policy
//! trained on them, written as LeRobot datasets, then curated with the paper's
//! defaults. It prints the keep rate per strategy and where everything is.

use std::path::PathBuf;

use clap::Args;
use demo_score_curate::synthetic::{generate, Strategy, SyntheticConfig};
use demo_score_data::{self as data, Format};

use crate::curate::{ClassifierArg, CurateArgs, LevelArg};
use crate::exit::CliError;

#[derive(Args)]
pub struct DemoArgs {
    /// Where to put the generated datasets and the curation output.
    #[arg(long, default_value = "runs/demo")]
    pub out: PathBuf,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn run(a: DemoArgs) -> Result<(), CliError> {
    let cfg = SyntheticConfig {
        strategies: vec![
            Strategy {
                name: "steady".into(),
                demos: 40,
                success_rate: 0.9,
            },
            Strategy {
                name: "risky".into(),
                demos: 30,
                success_rate: 0.15,
            },
            Strategy {
                name: "wide".into(),
                demos: 30,
                success_rate: 0.85,
            },
        ],
        state_dims: 6,
        episode_len: 60,
        checkpoints: 4,
        rollouts_per_checkpoint: 50,
        seed: a.seed,
    };
    eprintln!(
        "[demo] generating {} demos and {} × {} labelled rollouts (synthetic ground truth)",
        100, cfg.checkpoints, cfg.rollouts_per_checkpoint
    );
    let (demos, sets) = generate(&cfg);
    let data_dir = a.out.join("data");
    let demos_path = data_dir.join("demos");
    data::write_new(&demos, Format::LeRobot, &demos_path)?;
    let mut rollouts = Vec::new();
    for (c, s) in sets.iter().enumerate() {
        let p = data_dir.join(format!("rollouts_checkpoint_{c}"));
        data::write_new(s, Format::LeRobot, &p)?;
        let ok = s.episodes.iter().filter(|e| e.success == Some(1.0)).count();
        eprintln!(
            "[demo] checkpoint {c}: {ok}/{} rollouts succeeded",
            s.episodes.len()
        );
        rollouts.push(p);
    }
    let out = a.out.join("curated");
    crate::curate::run(CurateArgs {
        demos: demos_path,
        rollouts,
        val: None,
        out: out.clone(),
        features: Vec::new(),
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
    println!("expected: 'risky' mostly dropped, 'steady' and 'wide' mostly kept");
    println!(
        "plots: {} and {}",
        out.join("score_histogram.png").display(),
        out.join("loss_curves.png").display()
    );
    Ok(())
}
