//! `demo-score experiment run | status | render SPEC…`: experiments as
//! files (`experiments/*.toml`, read by `demo_score_experiment::spec`).

use std::collections::BTreeMap;
use std::path::PathBuf;

use clap::{Args, Subcommand};
use demo_score_experiment::spec::{self, ExperimentSpec};

use crate::exit::CliError;

#[derive(Args)]
pub struct ExperimentArgs {
    #[command(subcommand)]
    which: ExperimentCommand,
}

#[derive(Subcommand)]
enum ExperimentCommand {
    /// Run what the spec's records lack: every run resumes, a recorded one is skipped whole.
    Run(RunArgs),
    /// What is done, missing, running or recorded with other options, and which commit made each record.
    Status(StatusArgs),
    /// Render the specs' pages from their committed records.
    Render(RenderArgs),
}

#[derive(Args)]
struct RunArgs {
    /// The experiment spec (experiments/NAME.toml).
    spec: PathBuf,
    /// Render its pages when every unit is done.
    #[arg(long)]
    render: bool,
}

#[derive(Args)]
struct StatusArgs {
    /// Experiment specs (experiments/*.toml).
    #[arg(required = true)]
    specs: Vec<PathBuf>,
    /// Only the counts per spec, not a line per unit.
    #[arg(long)]
    short: bool,
}

#[derive(Args)]
struct RenderArgs {
    /// Experiment specs (experiments/*.toml).
    #[arg(required = true)]
    specs: Vec<PathBuf>,
    /// Write nothing: render each page in a temporary folder and fail (exit 1)
    /// if any differs from the committed one; list the pages beside them that no spec renders.
    #[arg(long)]
    check: bool,
}

impl ExperimentArgs {
    /// `run` trains policies; `status` and `render` only read records.
    pub fn runs_policies(&self) -> bool {
        match self.which {
            ExperimentCommand::Run(_) => true,
            ExperimentCommand::Status(_) | ExperimentCommand::Render(_) => false,
        }
    }
}

pub fn run(a: ExperimentArgs) -> Result<(), CliError> {
    match a.which {
        ExperimentCommand::Run(a) => run_spec(a),
        ExperimentCommand::Status(a) => status(a),
        ExperimentCommand::Render(a) => render(a),
    }
}

fn run_spec(a: RunArgs) -> Result<(), CliError> {
    let s = ExperimentSpec::read(&a.spec)?;
    spec::run(&s, &|line| eprintln!("{line}"))?;
    let units = spec::status(&s)?;
    let open = units.iter().filter(|u| u.state.word() != "done").count();
    println!(
        "experiment {}: {} of {} units done",
        s.name(),
        units.len() - open,
        units.len()
    );
    if a.render && open == 0 {
        for p in spec::render(&s, false)? {
            for f in p.files {
                println!("rendered {}", f.display());
            }
        }
    }
    Ok(())
}

fn status(a: StatusArgs) -> Result<(), CliError> {
    for path in &a.specs {
        let s = ExperimentSpec::read(path)?;
        let units = spec::status(&s)?;
        println!(
            "experiment {} ({}): {}",
            s.name(),
            path.display(),
            s.question
        );
        if let Some(r) = &s.registered {
            println!("  registered: {r}");
        }
        let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
        let mut commits: BTreeMap<String, usize> = BTreeMap::new();
        for u in &units {
            *counts.entry(u.state.word()).or_default() += 1;
            if let spec::UnitState::Done(c) = &u.state {
                *commits.entry(c.clone()).or_default() += 1;
            }
            if !a.short {
                println!("  {:<14} {:<48} {}", u.part, u.unit, u.state.describe());
            }
        }
        if units.is_empty() {
            println!(
                "  nothing to run: {} page(s) rendered by tools from committed records",
                s.pages.len()
            );
            continue;
        }
        let summary: Vec<String> = counts.iter().map(|(w, n)| format!("{n} {w}")).collect();
        let made: Vec<String> = commits.iter().map(|(c, n)| format!("{c} ×{n}")).collect();
        println!(
            "  {} units: {}{}",
            units.len(),
            summary.join(", "),
            if made.is_empty() {
                String::new()
            } else {
                format!("; made by {}", made.join(", "))
            }
        );
    }
    Ok(())
}

fn render(a: RenderArgs) -> Result<(), CliError> {
    let mut differ = Vec::new();
    let mut rendered = Vec::new();
    for path in &a.specs {
        let s = ExperimentSpec::read(path)?;
        for p in spec::render(&s, a.check)? {
            if p.pending {
                for f in &p.files {
                    println!(
                        "pending {} (its runs have no records yet: `demo-score experiment run {}`)",
                        f.display(),
                        path.display()
                    );
                }
                continue;
            }
            differ.extend(p.differs);
            rendered.extend(p.files);
        }
    }
    for f in &rendered {
        let verb = if a.check { "checked" } else { "rendered" };
        println!("{verb} {}", f.display());
    }
    if !a.check {
        return Ok(());
    }
    // The Markdown pages beside the rendered ones that no spec renders.
    let mut folders: Vec<PathBuf> = rendered
        .iter()
        .filter_map(|f| f.parent().map(PathBuf::from))
        .collect();
    folders.sort();
    folders.dedup();
    let mut others = Vec::new();
    for d in folders {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.extension().is_some_and(|x| x == "md") && !rendered.contains(&p) {
                others.push(p);
            }
        }
    }
    others.sort();
    println!(
        "{} page(s) re-rendered from committed records; {} beside them rendered by no spec{}",
        rendered.len(),
        others.len(),
        if others.is_empty() {
            String::new()
        } else {
            format!(
                ": {}",
                others
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        }
    );
    if differ.is_empty() {
        Ok(())
    } else {
        Err(CliError::runtime(format!(
            "out of sync with their records (run `demo-score experiment render SPEC` and review the diff): {}",
            differ
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )))
    }
}
