//! `coordigraph sweep status DIR`: each run's progress from its directory (iterations and steps from
//! `metrics.csv`, finished when `summary.json` exists, training while a process holds its lock) and, for a
//! submitted sweep, Slurm's state of its task.

use std::fmt::Write as _;

use super::plan::{PlannedRun, SweepDir, SweepPlan};
use super::slurm::SlurmView;
use crate::run::metrics::{read_metrics_csv, METRICS_CSV};
use crate::run::run_dir::CONFIG_JSON;
use crate::run::run_lock::is_locked;
use crate::run::train::{load_summary, SUMMARY_JSON};

/// Where a run stands, from its directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunState {
    NotStarted,
    /// A process holds the run's lock.
    Training,
    /// Started, not finished, and nobody is training it: the next `sweep` resumes it.
    Stopped,
    Finished,
}

impl RunState {
    pub fn label(self) -> &'static str {
        match self {
            RunState::NotStarted => "not started",
            RunState::Training => "training",
            RunState::Stopped => "stopped",
            RunState::Finished => "finished",
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct RunStatus {
    pub run: PlannedRun,
    pub state: RunState,
    /// Iterations and environment steps logged so far.
    pub iterations: u64,
    pub steps: u64,
    /// The finished run's average reward.
    pub final_return: Option<f64>,
    /// Slurm's state of the run's newest task, when the sweep was submitted and Slurm knows it.
    pub slurm: Option<String>,
    /// A problem reading the run's files.
    pub problem: Option<String>,
}

/// The status of every run of the sweep in `sweep`.
pub fn collect_status(
    sweep: &SweepDir,
    plan: &SweepPlan,
    slurm: Option<&SlurmView>,
) -> Vec<RunStatus> {
    plan.runs
        .iter()
        .map(|run| {
            let dir = sweep.run_dir(run);
            let mut status = RunStatus {
                run: run.clone(),
                state: RunState::NotStarted,
                iterations: 0,
                steps: 0,
                final_return: None,
                slurm: slurm.and_then(|view| view.states.get(&run.index).cloned()),
                problem: None,
            };
            if dir.join(METRICS_CSV).is_file() {
                match read_metrics_csv(dir.join(METRICS_CSV)) {
                    Ok(rows) => {
                        if let Some(last) = rows.last() {
                            (status.iterations, status.steps) = (last.iteration, last.global_step);
                        }
                    }
                    Err(error) => status.problem = Some(format!("{error:#}")),
                }
            }
            status.state = if dir.join(SUMMARY_JSON).is_file() {
                match load_summary(&dir) {
                    Ok(summary) => status.final_return = Some(summary.final_return_mean),
                    Err(error) => status.problem = Some(format!("{error:#}")),
                }
                RunState::Finished
            } else if is_locked(&dir) {
                RunState::Training
            } else if dir.join(CONFIG_JSON).is_file() {
                RunState::Stopped
            } else {
                RunState::NotStarted
            };
            status
        })
        .collect()
}

/// The status table, with a count per state on top and Slurm's notes below.
pub fn render_status(
    plan: &SweepPlan,
    statuses: &[RunStatus],
    slurm: Option<&SlurmView>,
) -> String {
    let count = |state: RunState| statuses.iter().filter(|s| s.state == state).count();
    let mut out = format!(
        "sweep {}: {} runs: {} finished, {} training, {} stopped, {} not started\n",
        plan.name,
        statuses.len(),
        count(RunState::Finished),
        count(RunState::Training),
        count(RunState::Stopped),
        count(RunState::NotStarted)
    );
    if let Some(view) = slurm {
        let ids: Vec<&str> = view.jobs.iter().map(|j| j.job_id.as_str()).collect();
        let _ = writeln!(out, "slurm jobs: {}", ids.join(", "));
    }
    let width = statuses
        .iter()
        .map(|s| s.run.name.len())
        .max()
        .unwrap_or(3)
        .max(3);
    let _ = write!(
        out,
        "{:>5}  {:<width$}  {:>11}  {:>19}  {:<11}  {:>10}",
        "index", "run", "iterations", "steps", "state", "reward"
    );
    if slurm.is_some() {
        out.push_str("  slurm");
    }
    out.push('\n');
    for s in statuses {
        let _ = write!(
            out,
            "{:>5}  {:<width$}  {:>11}  {:>19}  {:<11}  {:>10}",
            s.run.index,
            s.run.name,
            format!("{}/{}", s.iterations, s.run.total_iterations),
            format!("{}/{}", s.steps, s.run.total_steps),
            s.state.label(),
            s.final_return.map_or("-".into(), |r| format!("{r:.1}")),
        );
        if slurm.is_some() {
            let _ = write!(out, "  {}", s.slurm.as_deref().unwrap_or("-"));
        }
        out.push('\n');
        if let Some(problem) = &s.problem {
            let _ = writeln!(out, "       {}: {problem}", s.run.name);
        }
    }
    for note in slurm.iter().flat_map(|v| &v.notes) {
        let _ = writeln!(out, "note: {note}");
    }
    out
}
