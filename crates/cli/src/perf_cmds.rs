//! `demo-score perf …`: the performance benchmarks, each printing its
//! figures beside a reference (pyarrow, PyTorch, one call per episode). They
//! measure speed and memory; whether curation helps is `demo-score bench`'s.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use crate::exit::CliError;
use crate::{curate, policy_cmds};

/// `demo-score perf`'s subcommand.
pub fn run(p: PerfArgs) -> Result<(), CliError> {
    match p.which {
        PerfCommand::Io(a) => bench_io(a),
        PerfCommand::Curate(a) => bench_curate(a),
        PerfCommand::Sim(a) => bench_sim(a),
        PerfCommand::Policy(a) => bench_policy(a),
        PerfCommand::Eval(a) => bench_eval(a),
    }
}

/// Which benchmark.
#[derive(Args)]
pub struct PerfArgs {
    #[command(subcommand)]
    which: PerfCommand,
}

#[derive(Subcommand)]
enum PerfCommand {
    /// Read and filter-and-write a synthetic LeRobot v3.0 dataset, beside pyarrow.
    Io(IoBenchArgs),
    /// Curation at the paper's scale, beside a PyTorch CPU reference.
    Curate(CurateBenchArgs),
    /// Environment steps/s and per-strategy success rates (scripted and with action noise).
    Sim(SimBenchArgs),
    /// Policy training steps/s, peak memory and inference latency, beside PyTorch.
    Policy(PolicyBenchArgs),
    /// Evaluation episodes/s with batched inference, beside one call per episode and step.
    Eval(EvalBenchArgs),
}

#[derive(Args)]
pub(crate) struct PolicyBenchArgs {
    /// Networks to measure (diffusion-mlp-cpu, diffusion-resmlp-cpu: what the ALOHA and Square benches train, diffusion-unet-paper, act-cpu, act-paper; and, when named, the camera-seeing diffusion-resmlp-cpu-vision and act-cpu-vision on random 48×64 frames).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "diffusion-mlp-cpu,diffusion-resmlp-cpu,diffusion-unet-paper,act-cpu,act-paper"
    )]
    networks: Vec<String>,
    /// Timed training steps per network (default 200; 8 for the paper presets).
    #[arg(long)]
    steps: Option<usize>,
    /// Alternate ours and the reference this many times; report each one's best run.
    #[arg(long, default_value_t = 2)]
    repeats: usize,
    /// LibTorch threads for ours and the reference.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Skip the PyTorch reference.
    #[arg(long)]
    no_reference: bool,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Instead: train --contention-network alone and two at once under each
    /// OpenMP wait policy (LibTorch's spin, demo-score's short spin, passive).
    #[arg(long)]
    contention: bool,
    /// The network of --contention.
    #[arg(long, default_value = "diffusion-mlp-cpu")]
    contention_network: String,
    /// Internal: measure one network in this process and print JSON.
    #[arg(long, hide = true)]
    one: Option<String>,
    #[arg(long, hide = true, default_value_t = 3)]
    warmup: usize,
    #[arg(long, hide = true, default_value_t = 20)]
    infer: usize,
}

pub(crate) fn bench_policy(a: PolicyBenchArgs) -> Result<(), CliError> {
    use demo_score_perf::{policy_bench as pb, python};
    tch::set_num_threads(a.threads as i32);
    if let Some(name) = &a.one {
        let steps = a.steps.unwrap_or_else(|| pb::default_steps(name));
        let m = pb::measure(name, steps, a.warmup, a.infer).map_err(CliError::bad_input)?;
        println!(
            "{}",
            serde_json::to_string(&m).map_err(|e| CliError::runtime(e.to_string()))?
        );
        return Ok(());
    }
    let exe = std::env::current_exe()
        .map_err(|e| CliError::runtime(format!("locating this executable: {e}")))?;
    if a.contention {
        let steps = a.steps.unwrap_or(1000);
        let rows = pb::contention(&exe, &a.contention_network, steps, a.threads, &|line| {
            eprintln!("[perf policy] {line}")
        })
        .map_err(CliError::runtime)?;
        let (network, threads) = (a.contention_network.clone(), a.threads);
        return print_report(a.json, &rows, |r: &Vec<pb::ContentionRow>| {
            pb::format_contention(r, &network, threads)
        });
    }
    let py = python::torch_interpreter();
    let rows = pb::run(
        &exe,
        &a.networks,
        a.steps,
        a.repeats,
        a.threads,
        (!a.no_reference).then_some(py.as_path()),
        &python::tools_dir(),
        &|line| eprintln!("[perf policy] {line}"),
    )
    .map_err(CliError::runtime)?;
    let threads = a.threads;
    print_report(a.json, &rows, |r: &Vec<pb::Row>| {
        pb::format_report(r, threads)
    })
}

#[derive(Args)]
pub(crate) struct IoBenchArgs {
    /// Episodes of the synthetic dataset.
    #[arg(long, default_value_t = 1000)]
    episodes: usize,
    /// Frames per episode.
    #[arg(long, default_value_t = 400)]
    frames: usize,
    /// Width of observation.state.
    #[arg(long, default_value_t = 14)]
    state_dims: usize,
    /// Width of action.
    #[arg(long, default_value_t = 14)]
    action_dims: usize,
    /// Skip the pyarrow reference.
    #[arg(long)]
    no_pyarrow: bool,
    /// Keep the generated datasets here instead of a temporary folder.
    #[arg(long)]
    work_dir: Option<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub(crate) struct CurateBenchArgs {
    /// Rollouts per checkpoint (4 checkpoints).
    #[arg(long, default_value_t = 100)]
    rollouts_per_checkpoint: usize,
    /// Demos (60% reliable, 40% unreliable).
    #[arg(long, default_value_t = 100)]
    demos: usize,
    /// Time and peak memory at three sizes (each in its own process), up to
    /// 2,000 demos and 4 × 500 rollouts.
    #[arg(long)]
    scale: bool,
    /// States per rollout.
    #[arg(long, default_value_t = 400)]
    steps: usize,
    /// State width.
    #[arg(long, default_value_t = 14)]
    dims: usize,
    /// Classifier training epochs.
    #[arg(long, default_value_t = 3000)]
    epochs: usize,
    /// Epochs the PyTorch reference runs; its time is scaled to --epochs.
    #[arg(long, default_value_t = 300)]
    reference_epochs: usize,
    /// Worker threads for ours and the reference.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Skip the PyTorch reference.
    #[arg(long)]
    no_reference: bool,
    /// The classifier's kernels.
    #[arg(long, value_enum, default_value_t = curate::KernelArg::Lanes)]
    kernel: curate::KernelArg,
    /// Curations timed; the median is reported.
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    /// Skip the per-state reference kernels' run (and the check that it agrees).
    #[arg(long)]
    no_compare: bool,
    /// Skip timing the trajectory classifier.
    #[arg(long)]
    no_trajectory: bool,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub(crate) struct EvalBenchArgs {
    /// Simulated task.
    #[arg(long, default_value = "aloha-insertion")]
    task: String,
    /// Policy class.
    #[arg(long, default_value = "diffusion")]
    policy: String,
    /// Its preset.
    #[arg(long, default_value = "resmlp")]
    preset: String,
    /// Episodes per mode.
    #[arg(long, default_value_t = 40)]
    episodes: usize,
    /// Training steps for the checkpoint evaluated.
    #[arg(long, default_value_t = 200)]
    train_steps: usize,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub(crate) struct SimBenchArgs {
    /// Simulated task.
    #[arg(long, default_value = "gap-reach")]
    task: String,
    /// Episodes per (strategy, noise) cell.
    #[arg(long, default_value_t = 500)]
    episodes: usize,
    /// Action noise levels σ.
    #[arg(long, value_delimiter = ',', default_value = "0,0.1,0.2,0.3")]
    noise: Vec<f32>,
    /// Instead: a Python environment's steps/s through the bridge beside its
    /// own loop in Python (`gym:ID` or `python:MODULE:FACTORY`).
    #[arg(long)]
    env: Option<String>,
    /// With --env: steps timed on each side.
    #[arg(long, default_value_t = 5000)]
    steps: usize,
    /// With --env: how to read it (a JSON file, as for `eval --env-config`).
    #[arg(long)]
    env_config: Option<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

pub(crate) fn bench_eval(a: EvalBenchArgs) -> Result<(), CliError> {
    use demo_score_perf::eval_bench as eb;
    let cfg = eb::EvalBenchConfig {
        task: a.task,
        policy: a.policy,
        preset: a.preset,
        episodes: a.episodes,
        train_steps: a.train_steps,
        ..Default::default()
    };
    let tmp = tempfile::tempdir()
        .map_err(|e| CliError::runtime(format!("creating a temporary folder: {e}")))?;
    let rows = eb::run(&cfg, tmp.path(), &mut |line| {
        eprintln!("[perf eval] {line}")
    })
    .map_err(CliError::bad_input)?;
    print_report(a.json, &rows, |r: &Vec<eb::EvalBenchRow>| {
        eb::format_report(&cfg, r)
    })
}

pub(crate) fn bench_sim(a: SimBenchArgs) -> Result<(), CliError> {
    if let Some(env) = &a.env {
        use demo_score_perf::sim_bench;
        policy_cmds::env_config(env, a.env_config.as_deref())?;
        let r = sim_bench::bridge(env, a.steps).map_err(CliError::bad_input)?;
        return print_report(a.json, &r, sim_bench::format_bridge);
    }
    let r = demo_score_perf::sim_bench::run(&a.task, a.episodes, &a.noise)
        .map_err(CliError::bad_input)?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&r).map_err(|e| CliError::runtime(e.to_string()))?
        );
    } else {
        print!("{}", demo_score_perf::sim_bench::format_report(&r));
    }
    Ok(())
}

pub(crate) fn bench_curate(a: CurateBenchArgs) -> Result<(), CliError> {
    use demo_score_perf::curate_bench as cb;
    let cfg = cb::CurateBenchConfig {
        rollouts_per_checkpoint: a.rollouts_per_checkpoint,
        demos: a.demos,
        checkpoints: 4,
        steps: a.steps,
        dims: a.dims,
        epochs: a.epochs,
        reference_epochs: a.reference_epochs,
        threads: a.threads,
        with_reference: !a.no_reference,
        kernel: a.kernel.kernel(),
        repeats: a.repeats,
        compare_per_state: !a.no_compare,
        trajectory: !a.no_trajectory,
    };
    if a.scale {
        let exe = std::env::current_exe()
            .map_err(|e| CliError::runtime(format!("locating this executable: {e}")))?;
        let rows = cb::scale(&exe, &cfg, &mut |line| {
            eprintln!("[perf curate --scale] {line}")
        })
        .map_err(|e| CliError::runtime(e.to_string()))?;
        return print_report(a.json, &rows, |r: &Vec<cb::ScaleRow>| cb::format_scale(r));
    }
    let tmp = tempfile::tempdir()
        .map_err(|e| CliError::runtime(format!("creating a temporary folder: {e}")))?;
    let report = cb::run(&cfg, tmp.path(), &mut |line| {
        eprintln!("[perf curate] {line}")
    })
    .map_err(|e| CliError::runtime(e.to_string()))?;
    print_report(a.json, &report, cb::format_report)
}

/// A benchmark report as JSON (`--json`) or as its table.
fn print_report<R: serde::Serialize>(
    json: bool,
    report: &R,
    table: impl Fn(&R) -> String,
) -> Result<(), CliError> {
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(report).map_err(|e| CliError::runtime(e.to_string()))?
        );
    } else {
        print!("{}", table(report));
    }
    Ok(())
}

pub(crate) fn bench_io(a: IoBenchArgs) -> Result<(), CliError> {
    use demo_score_perf::io;
    let cfg = io::IoBenchConfig {
        episodes: a.episodes,
        frames: a.frames,
        state_dims: a.state_dims,
        action_dims: a.action_dims,
        seed: 0,
        with_pyarrow: !a.no_pyarrow,
    };
    let tmp;
    let work = match a.work_dir {
        Some(d) => d,
        None => {
            tmp = tempfile::tempdir()
                .map_err(|e| CliError::runtime(format!("creating a temporary folder: {e}")))?;
            tmp.path().to_path_buf()
        }
    };
    let report = io::run(&cfg, &work, &mut |line| eprintln!("[perf io] {line}"))
        .map_err(|e| CliError::runtime(e.to_string()))?;
    print_report(a.json, &report, io::format_report)
}
