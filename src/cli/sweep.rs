//! `coordigraph sweep`: start or resume a sweep (locally or on Slurm), and `sweep status|best|run-one`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::{Args, Subcommand, ValueEnum};

use crate::sweep::{
    available_cores, best_settings, check_core_budget, collect_status, default_jobs, render_best,
    render_status, run_local, run_one, slurm, RunOutcome, SlurmView, SweepDir, SweepFile,
    SweepPlan, TaskStatus,
};

#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct SweepArgs {
    #[command(subcommand)]
    command: Option<SweepCommand>,
    #[command(flatten)]
    start: StartArgs,
}

#[derive(Debug, Args)]
struct StartArgs {
    /// Sweep file (JSON), e.g. configs/sweeps/example.json.
    #[arg(long, required = true)]
    config: Option<PathBuf>,
    /// Sweep directory (default: runs/sweeps/<sweep name>); rerunning into it resumes the sweep.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Runs trained at once by the local backend (default: cores / run.threads).
    #[arg(long)]
    jobs: Option<usize>,
    #[arg(long, value_enum, default_value = "local")]
    backend: Backend,
    /// Print the runs (local) or the job script (slurm) without training or submitting anything.
    #[arg(long)]
    dry_run: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Backend {
    Local,
    Slurm,
}

#[derive(Debug, Subcommand)]
enum SweepCommand {
    /// Per-run progress of a sweep (and Slurm's state of its tasks, when submitted).
    Status {
        /// Sweep directory (the one `sweep --config` trained into)
        dir: PathBuf,
    },
    /// The best settings per agent and model, by the criterion it prints.
    Best {
        /// Sweep directory (the one `sweep --config` trained into)
        dir: PathBuf,
        /// Print the result as JSON
        #[arg(long)]
        json: bool,
    },
    /// Train one run of a sweep (what each local worker and Slurm task runs).
    RunOne {
        /// Sweep directory (the one `sweep --config` trained into)
        dir: PathBuf,
        /// The run's index in the sweep's plan
        #[arg(long)]
        index: usize,
    },
}

pub fn run(args: SweepArgs) -> anyhow::Result<()> {
    match args.command {
        Some(SweepCommand::Status { dir }) => status(&dir),
        Some(SweepCommand::Best { dir, json }) => best(&dir, json),
        Some(SweepCommand::RunOne { dir, index }) => {
            let outcome = run_one(&SweepDir::new(&dir), index)?;
            let summary = outcome.summary();
            let what = match outcome {
                RunOutcome::AlreadyFinished(_) => "already finished",
                RunOutcome::Trained(_) => "finished",
            };
            println!(
                "{}: {what}, average reward {:.1} ± {:.1}",
                summary.run_dir.display(),
                summary.final_return_mean,
                summary.final_return_std
            );
            Ok(())
        }
        None => start(args.start),
    }
}

fn start(args: StartArgs) -> anyhow::Result<()> {
    let path = args
        .config
        .expect("clap requires --config without a subcommand");
    let file = SweepFile::load(&path)?;
    let plan = SweepPlan::from_file(&file)?;
    let dir = args
        .out
        .unwrap_or_else(|| PathBuf::from("runs/sweeps").join(&plan.name));
    match args.backend {
        Backend::Local => {
            let cores = available_cores();
            let jobs = args
                .jobs
                .unwrap_or_else(|| default_jobs(plan.max_threads(), cores));
            check_core_budget(jobs, plan.max_threads(), cores)?;
            if args.dry_run {
                print_plan(&plan, &dir);
                println!(
                    "would train with {jobs} job(s) × {} thread(s) on {cores} cores",
                    plan.max_threads()
                );
                return Ok(());
            }
            plan.write_manifest(&dir)?;
            let sweep = SweepDir::new(&dir);
            let exe = std::env::current_exe().context("cannot find the coordigraph binary")?;
            let reports = run_local(&sweep, &plan, &exe, jobs)?;
            println!();
            print!("{}", render_best(&best_settings(&sweep, &plan)?));
            let failed: Vec<&str> = reports
                .iter()
                .filter(|r| matches!(r.status, TaskStatus::Failed { .. }))
                .map(|r| r.name.as_str())
                .collect();
            if !failed.is_empty() {
                bail!(
                    "{} of {} runs failed: {} (rerun the same command to resume; logs in {})",
                    failed.len(),
                    reports.len(),
                    failed.join(", "),
                    dir.join("logs").display()
                );
            }
            Ok(())
        }
        Backend::Slurm => {
            if args.jobs.is_some() {
                bail!("--jobs is for the local backend; limit a Slurm array with slurm.max_parallel in the sweep file");
            }
            let dir = std::path::absolute(&dir)
                .with_context(|| format!("cannot make {} absolute", dir.display()))?;
            let sweep = SweepDir::new(&dir);
            let exe = std::env::current_exe().context("cannot find the coordigraph binary")?;
            let workdir = std::env::current_dir().context("no working directory")?;
            if args.dry_run {
                let all: Vec<usize> = plan.runs.iter().map(|r| r.index).collect();
                print!(
                    "{}",
                    slurm::render_script(&sweep, &plan, &all, &exe, &workdir)?
                );
                return Ok(());
            }
            plan.write_manifest(&dir)?;
            submit(&sweep, &plan, &exe, &workdir)
        }
    }
}

/// Submits the runs that are neither finished nor queued or running in Slurm already.
fn submit(sweep: &SweepDir, plan: &SweepPlan, exe: &Path, workdir: &Path) -> anyhow::Result<()> {
    let view = SlurmView::query(sweep)?.unwrap_or_default();
    let statuses = collect_status(sweep, plan, Some(&view));
    let mut active = 0;
    let mut todo = Vec::new();
    for status in &statuses {
        if status.state == crate::sweep::RunState::Finished {
            continue;
        }
        if view.is_active(status.run.index) {
            active += 1;
        } else {
            todo.push(status.run.index);
        }
    }
    if todo.is_empty() {
        println!(
            "sweep {}: nothing to submit ({} runs, {active} queued or running in Slurm, the rest finished)",
            plan.name,
            plan.runs.len()
        );
        return Ok(());
    }
    let record = slurm::submit(sweep, plan, &todo, exe, workdir)?;
    println!(
        "sweep {}: submitted job {} ({} tasks; {active} runs already queued or running, {} finished); script {}",
        plan.name,
        record.job_id,
        todo.len(),
        plan.runs.len() - todo.len() - active,
        record.script.display()
    );
    println!(
        "follow it with: coordigraph sweep status {}",
        sweep.path().display()
    );
    Ok(())
}

fn print_plan(plan: &SweepPlan, dir: &Path) {
    println!(
        "sweep {}: {} runs into {}",
        plan.name,
        plan.runs.len(),
        dir.display()
    );
    for run in &plan.runs {
        println!(
            "{:>5}  {}  ({} steps, {} thread(s))",
            run.index, run.name, run.total_steps, run.threads
        );
    }
}

fn status(dir: &Path) -> anyhow::Result<()> {
    let sweep = SweepDir::new(dir);
    let plan = SweepPlan::read_manifest(dir)?;
    let view = SlurmView::query(&sweep)?;
    let statuses = collect_status(&sweep, &plan, view.as_ref());
    print!("{}", render_status(&plan, &statuses, view.as_ref()));
    Ok(())
}

fn best(dir: &Path, json: bool) -> anyhow::Result<()> {
    let sweep = SweepDir::new(dir);
    let plan = SweepPlan::read_manifest(dir)?;
    let agents = best_settings(&sweep, &plan)?;
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "criterion": crate::sweep::CRITERION,
                "agents": agents,
            }))
            .expect("results serialise")
        );
    } else {
        print!("{}", render_best(&agents));
    }
    Ok(())
}
