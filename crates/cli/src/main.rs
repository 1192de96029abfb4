//! `demo-score`: the command-line front end. Argument parsing, progress and
//! printing only; the work lives in the library crates.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};

mod args;
mod cameras;
mod curate;
mod demo;
mod exit;
mod experiment_cmds;
mod inspect;
mod pipeline;
mod policy_cmds;
mod sim_cmds;

use exit::CliError;

#[derive(Parser)]
#[command(
    name = "demo-score",
    version,
    about = "Curate robot demonstration datasets from the robot's own experience (Demo-SCORE)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Describe a dataset: format, version, episodes, frames, features, lengths, labels.
    Inspect(InspectArgs),
    /// Score demos with classifiers trained on labelled rollouts, and filter them.
    Curate(Box<curate::CurateArgs>),
    /// List the simulated tasks and their scripted strategies.
    Tasks(sim_cmds::TasksArgs),
    /// Collect scripted demonstrations with strategy labels.
    Collect(sim_cmds::CollectArgs),
    /// Write an ALOHA-insertion dataset (any format) as an ALOHA folder with camera images.
    Cameras(sim_cmds::CamerasArgs),
    /// Train a behaviour-cloning policy with checkpoints.
    Train(policy_cmds::TrainArgs),
    /// Roll out a checkpoint and write a labelled rollout dataset (LeRobot, or ALOHA with camera images).
    Rollout(policy_cmds::RolloutArgs),
    /// Success rate of a checkpoint with a 90% confidence interval.
    Eval(policy_cmds::EvalArgs),
    /// Algorithm 1 end to end with the baselines: train, roll out, curate, retrain, evaluate, report.
    Pipeline(Box<pipeline::PipelineArgs>),
    /// Each episode's mean training loss under a checkpoint (the loss-weighting baseline's input).
    Losses(policy_cmds::LossesArgs),
    /// The quick end-to-end demo on the built-in default.
    Demo(demo::DemoArgs),
    /// Benchmarks that print their figures.
    Bench(BenchArgs),
    /// Experiments as files (experiments/*.toml): run what is missing, show where they stand, render their pages.
    Experiment(experiment_cmds::ExperimentArgs),
}

impl Command {
    /// Does it train or run a policy (and so need LibTorch's environment:
    /// the kernel pins and the short OpenMP spin)? Exhaustive, so that a
    /// new command must decide: `experiment run` once went without the pins.
    fn runs_policies(&self) -> bool {
        match self {
            Command::Train(_)
            | Command::Rollout(_)
            | Command::Eval(_)
            | Command::Losses(_)
            | Command::Pipeline(_)
            | Command::Demo(_)
            | Command::Bench(_) => true,
            Command::Experiment(a) => a.runs_policies(),
            Command::Inspect(_)
            | Command::Curate(_)
            | Command::Tasks(_)
            | Command::Collect(_)
            | Command::Cameras(_) => false,
        }
    }
}

#[derive(Args)]
struct InspectArgs {
    /// A LeRobot folder, a robomimic .hdf5 file or an ALOHA folder of episode_{i}.hdf5.
    path: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Label episodes successful when their final reward is at least this value.
    #[arg(long, value_name = "R")]
    success_reward: Option<f32>,
    /// CSV sidecar with `episode_index,success` labels.
    #[arg(long, value_name = "CSV")]
    labels: Option<PathBuf>,
}

/// With no subcommand: the pipeline over mixtures × methods × seeds.
#[derive(Args)]
#[command(args_conflicts_with_subcommands = true)]
struct BenchArgs {
    #[command(subcommand)]
    which: Option<BenchCommand>,
    #[command(flatten)]
    mixtures: pipeline::MixtureBenchArgs,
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
    /// The Markdown page to write (e.g. docs/results/gap-reach-quick.md).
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

/// With `DEMO_SCORE_EXIT_WITH_PARENT=1` (set by the Ray executor for its
/// stage processes), exit as soon as the parent process dies: a killed
/// cluster worker must not leave its stage running beside the retry.
fn exit_with_parent() {
    if std::env::var_os("DEMO_SCORE_EXIT_WITH_PARENT").is_none_or(|v| v != "1") {
        return;
    }
    let parent = std::os::unix::process::parent_id();
    std::thread::spawn(move || loop {
        std::thread::sleep(std::time::Duration::from_millis(200));
        if std::os::unix::process::parent_id() != parent {
            eprintln!("demo-score: the parent process {parent} died; exiting");
            std::process::exit(1);
        }
    });
}

/// The environment LibTorch must find when it starts, set by running this
/// binary again with it (exec; ~0.15 s, only for the commands that run
/// LibTorch), where the user has not set it:
///
/// - a short OpenMP spin. LibTorch's OpenMP threads spin for about 300,000
///   iterations before they sleep (libgomp's default, read when it is
///   loaded, before `main`), so a training starves anything else on the
///   same cores: a second training or a build makes it, and itself, many
///   times slower. `GOMP_SPINCOUNT=3000`: 14% slower alone, two trainings at
///   once each about 2.2× their solo time instead of 16×; `bench policy
///   --contention` measures it. Numerics are unchanged: only how idle
///   threads wait.
/// - the kernel pins of [`demo_score_experiment::machine::kernel_pins`]:
///   the same seed trains the same policy on every AVX2 x86-64 machine,
///   not another draw per instruction set. `DEMO_SCORE_NATIVE_KERNELS=1`
///   opts out.
fn restart_with_libtorch_env() {
    use std::os::unix::process::CommandExt;
    let is_set = |k: &str| std::env::var_os(k).is_some();
    let mut env: Vec<(&str, &str)> = Vec::new();
    if !is_set("GOMP_SPINCOUNT") && !is_set("OMP_WAIT_POLICY") {
        env.push(("GOMP_SPINCOUNT", "3000"));
    }
    let machine = demo_score_experiment::machine::Machine::this();
    env.extend(demo_score_experiment::machine::kernel_pins(
        &machine, is_set,
    ));
    if env.is_empty() {
        return;
    }
    let Ok(exe) = std::env::current_exe() else {
        return;
    };
    let err = std::process::Command::new(exe)
        .args(std::env::args_os().skip(1))
        .envs(env.iter().copied())
        .exec();
    // Only reached when exec failed: carry on with LibTorch's defaults.
    eprintln!("demo-score: could not restart with LibTorch's environment ({err}); continuing");
}

fn main() -> ExitCode {
    // A corrupt file that makes a dependency panic is caught by the reader
    // and reported as bad input; its panic message would only confuse.
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        // `demo-score tasks | head`: the reader closed the pipe, which ends
        // the output as Unix tools end it (status 141, SIGPIPE's), not with
        // a panic. Only stdout's printing: a write to a dead worker's pipe
        // stays an error the caller reports.
        let message = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .unwrap_or("");
        if message.starts_with("failed printing to stdout") && message.contains("Broken pipe") {
            std::process::exit(141);
        }
        if !demo_score_data::panic_is_quiet() {
            default_hook(info);
        }
    }));
    let cli = Cli::parse();
    // Only the commands that train or run policies pay the restart.
    if cli.command.runs_policies() {
        restart_with_libtorch_env();
    }
    exit_with_parent();
    let result = match cli.command {
        Command::Inspect(a) => inspect::run(&a.path, a.json, a.success_reward, a.labels),
        Command::Curate(a) => curate::run(*a),
        Command::Demo(a) => demo::run(a),
        Command::Tasks(a) => sim_cmds::tasks(a),
        Command::Train(a) => policy_cmds::train_cmd(a),
        Command::Rollout(a) => policy_cmds::rollout_cmd(a),
        Command::Eval(a) => policy_cmds::eval_cmd(a),
        Command::Losses(a) => policy_cmds::losses_cmd(a),
        Command::Pipeline(a) => pipeline::run(&a),
        Command::Collect(a) => sim_cmds::collect(a),
        Command::Cameras(a) => sim_cmds::cameras(a),
        Command::Experiment(a) => experiment_cmds::run(a),
        Command::Bench(b) => match b.which {
            Some(BenchCommand::Io(a)) => bench_io(a),
            Some(BenchCommand::Curate(a)) => bench_curate(a),
            Some(BenchCommand::Sim(a)) => bench_sim(a),
            Some(BenchCommand::Policy(a)) => bench_policy(a),
            Some(BenchCommand::Eval(a)) => bench_eval(a),
            Some(BenchCommand::Render(a)) => bench_render(a),
            None => pipeline::bench(&b.mixtures),
        },
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.code())
        }
    }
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

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// The commands that train or run policies restart with the kernel
    /// pins; those that only read records or datasets do not.
    #[test]
    fn policy_commands_get_libtorchs_environment() {
        use clap::Parser;
        let runs = |args: &[&str]| {
            super::Cli::try_parse_from(std::iter::once("demo-score").chain(args.iter().copied()))
                .unwrap()
                .command
                .runs_policies()
        };
        assert!(runs(&["experiment", "run", "x.toml"]));
        assert!(runs(&["bench", "--task", "gap-reach"]));
        assert!(runs(&["demo"]));
        assert!(!runs(&["experiment", "status", "x.toml"]));
        assert!(!runs(&["experiment", "render", "--check", "x.toml"]));
        assert!(!runs(&["tasks"]));
    }

    /// Every flag of every command says what it does in `--help`.
    #[test]
    fn every_flag_has_a_help_line() {
        fn walk(cmd: &clap::Command, path: &str, missing: &mut Vec<String>) {
            for arg in cmd.get_arguments() {
                let id = arg.get_id().as_str();
                if arg.is_hide_set() || id == "help" || id == "version" {
                    continue;
                }
                if arg.get_help().is_none() && arg.get_long_help().is_none() {
                    missing.push(format!("{path} --{}", arg.get_long().unwrap_or(id)));
                }
            }
            for sub in cmd.get_subcommands() {
                walk(sub, &format!("{path} {}", sub.get_name()), missing);
            }
        }
        let mut missing = Vec::new();
        walk(&super::Cli::command(), "demo-score", &mut missing);
        assert!(
            missing.is_empty(),
            "flags without help:\n{}",
            missing.join("\n")
        );
    }
}
