//! `demo-score bench`: the curation benchmark over mixtures × seeds
//! (`pipeline::bench`: does curation help, against base and the controls),
//! and `bench render`, its pages. The speed benchmarks are `perf`'s
//! (`bench io|curate|sim|policy|eval` still run them, hidden from help).

use std::path::PathBuf;

use clap::{Args, Subcommand};

use crate::exit::CliError;
use crate::perf_cmds::{
    bench_curate, bench_eval, bench_io, bench_policy, bench_sim, CurateBenchArgs, EvalBenchArgs,
    IoBenchArgs, PolicyBenchArgs, SimBenchArgs,
};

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
    /// `perf io` (the name before speed and success benchmarks had their own).
    #[command(hide = true)]
    Io(IoBenchArgs),
    /// `perf curate`.
    #[command(hide = true)]
    Curate(CurateBenchArgs),
    /// `perf sim`.
    #[command(hide = true)]
    Sim(SimBenchArgs),
    /// `perf policy`.
    #[command(hide = true)]
    Policy(PolicyBenchArgs),
    /// `perf eval`.
    #[command(hide = true)]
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
