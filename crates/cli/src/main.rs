//! `demo-score`: the command-line front end. Argument parsing, progress and
//! printing only; the work lives in the library crates.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};

mod args;
mod bench_cmds;
mod cameras;
mod curate;
mod demo;
mod exit;
mod experiment_cmds;
mod inspect;
mod perf_cmds;
mod pipeline;
mod policy_cmds;
mod sim_cmds;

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
    /// Write an ALOHA-insertion dataset (any format) with camera images (ALOHA, LeRobot or robomimic layout).
    Cameras(sim_cmds::CamerasArgs),
    /// How much of the peg and socket a camera sees in an ALOHA-insertion dataset, per strategy and phase.
    Occlusion(sim_cmds::OcclusionArgs),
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
    /// Does curation help? The pipeline over mixtures × seeds × methods with the controls, and its pages.
    Bench(bench_cmds::BenchArgs),
    /// Speed and memory, beside a reference: I/O, curation, policies, the simulator, evaluation.
    Perf(perf_cmds::PerfArgs),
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
            | Command::Bench(_)
            | Command::Perf(_) => true,
            Command::Experiment(a) => a.runs_policies(),
            Command::Inspect(_)
            | Command::Curate(_)
            | Command::Tasks(_)
            | Command::Collect(_)
            | Command::Cameras(_)
            | Command::Occlusion(_) => false,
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
///   once each about 2.2× their solo time instead of 16×; `perf policy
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
        Command::Occlusion(a) => sim_cmds::occlusion(a),
        Command::Experiment(a) => experiment_cmds::run(a),
        Command::Bench(b) => bench_cmds::run(b),
        Command::Perf(p) => perf_cmds::run(p),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.code())
        }
    }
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
        assert!(runs(&["perf", "policy"]));
        // The old name of a speed benchmark still parses (hidden from help).
        assert!(runs(&["bench", "policy"]));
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
