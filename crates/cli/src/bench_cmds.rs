//! `demo-score bench …`: the benchmarks that print their figures (io,
//! curate, sim, policy, eval), `bench render`, and with no subcommand the
//! curation benchmark over mixtures × seeds (`pipeline::bench`).

use std::path::PathBuf;

use clap::{Args, Subcommand};

use crate::exit::CliError;
use crate::{curate, policy_cmds};

/// `demo-score bench`'s subcommand, or the mixture benchmark.
pub fn run(b: BenchArgs) -> Result<(), CliError> {
    match b.which {
        Some(BenchCommand::Io(a)) => bench_io(a),
        Some(BenchCommand::Curate(a)) => bench_curate(a),
        Some(BenchCommand::Sim(a)) => bench_sim(a),
        Some(BenchCommand::Policy(a)) => bench_policy(a),
        Some(BenchCommand::Eval(a)) => bench_eval(a),
        Some(BenchCommand::Render(a)) => bench_render(a),
        None => crate::pipeline::bench(&b.mixtures),
    }
}

/// With no subcommand: the pipeline over mixtures × methods × seeds.
#[derive(Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct BenchArgs {
    #[command(subcommand)]
    which: Option<BenchCommand>,
    #[command(flatten)]
    mixtures: crate::pipeline::MixtureBenchArgs,
}

#[derive(Subcommand)]
enum BenchCommand {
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
    /// Render a curation benchmark's results (over seeds, keep rates, score vs length) as Markdown and HTML.
    Render(RenderArgs),
}

#[derive(Args)]
struct RenderArgs {
    /// The benchmark folder holding results.json (OUT/TASK/SCALE, e.g. runs/bench/gap-reach/quick).
    #[arg(long)]
    root: PathBuf,
    /// The Markdown page to write (e.g. docs/results/aloha-insertion-cpu.md).
    #[arg(long)]
    out: PathBuf,
    /// Also write a self-contained HTML report with the charts here.
    #[arg(long)]
    html: Option<PathBuf>,
}

fn bench_render(a: RenderArgs) -> Result<(), CliError> {
    let mut command = format!(
        "demo-score bench render --root {} --out {}",
        a.root.display(),
        a.out.display()
    );
    if let Some(h) = &a.html {
        command.push_str(&format!(" --html {}", h.display()));
    }
    let inputs = [("--root", a.root.as_path())];
    demo_score_data::atomic::refuse_overlap("--out", &a.out, &inputs)?;
    if let Some(h) = &a.html {
        demo_score_data::atomic::refuse_overlap("--html", h, &inputs)?;
    }
    demo_score_experiment::render::render(&a.root, &a.out, a.html.as_deref(), &command)?;
    println!(
        "rendered {} from {}",
        a.out.display(),
        a.root.join("results.json").display()
    );
    Ok(())
}

#[derive(Args)]
struct PolicyBenchArgs {
    /// Networks to measure (diffusion-mlp-cpu, diffusion-unet-paper, act-cpu, act-paper).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "diffusion-mlp-cpu,diffusion-unet-paper,act-cpu,act-paper"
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

fn bench_policy(a: PolicyBenchArgs) -> Result<(), CliError> {
    use demo_score_bench::{policy_bench as pb, python};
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
            eprintln!("[bench policy] {line}")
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
        &|line| eprintln!("[bench policy] {line}"),
    )
    .map_err(CliError::runtime)?;
    let threads = a.threads;
    print_report(a.json, &rows, |r: &Vec<pb::Row>| {
        pb::format_report(r, threads)
    })
}

#[derive(Args)]
struct IoBenchArgs {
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
struct CurateBenchArgs {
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
struct EvalBenchArgs {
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
struct SimBenchArgs {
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

fn bench_eval(a: EvalBenchArgs) -> Result<(), CliError> {
    use demo_score_bench::eval_bench as eb;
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
        eprintln!("[bench eval] {line}")
    })
    .map_err(CliError::bad_input)?;
    print_report(a.json, &rows, |r: &Vec<eb::EvalBenchRow>| {
        eb::format_report(&cfg, r)
    })
}

fn bench_sim(a: SimBenchArgs) -> Result<(), CliError> {
    if let Some(env) = &a.env {
        use demo_score_bench::sim_bench;
        policy_cmds::env_config(env, a.env_config.as_deref())?;
        let r = sim_bench::bridge(env, a.steps).map_err(CliError::bad_input)?;
        return print_report(a.json, &r, sim_bench::format_bridge);
    }
    let r = demo_score_bench::sim_bench::run(&a.task, a.episodes, &a.noise)
        .map_err(CliError::bad_input)?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&r).map_err(|e| CliError::runtime(e.to_string()))?
        );
    } else {
        print!("{}", demo_score_bench::sim_bench::format_report(&r));
    }
    Ok(())
}

fn bench_curate(a: CurateBenchArgs) -> Result<(), CliError> {
    use demo_score_bench::curate_bench as cb;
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
            eprintln!("[bench curate --scale] {line}")
        })
        .map_err(|e| CliError::runtime(e.to_string()))?;
        return print_report(a.json, &rows, |r: &Vec<cb::ScaleRow>| cb::format_scale(r));
    }
    let tmp = tempfile::tempdir()
        .map_err(|e| CliError::runtime(format!("creating a temporary folder: {e}")))?;
    let report = cb::run(&cfg, tmp.path(), &mut |line| {
        eprintln!("[bench curate] {line}")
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

fn bench_io(a: IoBenchArgs) -> Result<(), CliError> {
    use demo_score_bench::io;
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
    let report = io::run(&cfg, &work, &mut |line| eprintln!("[bench io] {line}"))
        .map_err(|e| CliError::runtime(e.to_string()))?;
    print_report(a.json, &report, io::format_report)
}
