//! Sweeps: many training runs from one sweep file (a grid or a random sample over config keys, times seeds),
//! run locally in parallel within the core budget or as a Slurm job array, resumable, with per-run status and the
//! best settings per agent. See `plan.rs` for the directory layout.

pub mod best;
pub mod local;
pub mod plan;
pub mod run_one;
pub mod slurm;
pub mod spec;
pub mod status;

use std::path::PathBuf;

pub use best::{best_settings, render_best, AgentBest, SettingResult, CRITERION};
pub use local::{
    available_cores, check_core_budget, default_jobs, run_local, TaskReport, TaskStatus,
};
pub use plan::{PlannedRun, SweepDir, SweepPlan, SWEEP_JSON};
pub use run_one::{run_one, RunOutcome};
pub use slurm::{JobRecord, SlurmView};
pub use spec::{SlurmSettings, SweepFile, SweepSpec};
pub use status::{collect_status, render_status, RunState, RunStatus};

use crate::experiment::train::SUMMARY_JSON;

/// Run directories from command-line arguments: a sweep directory (it has `sweep.json`) stands for its finished
/// runs; any other directory is taken as one run. Returns the directories and a note per sweep with unfinished
/// runs left out.
pub fn expand_run_dirs(args: &[PathBuf]) -> anyhow::Result<(Vec<PathBuf>, Vec<String>)> {
    let mut dirs = Vec::new();
    let mut notes = Vec::new();
    for arg in args {
        if !arg.join(SWEEP_JSON).is_file() {
            dirs.push(arg.clone());
            continue;
        }
        let sweep = SweepDir::new(arg);
        let plan = SweepPlan::read_manifest(arg)?;
        let (finished, unfinished): (Vec<_>, Vec<_>) = plan
            .runs
            .iter()
            .map(|run| sweep.run_dir(run))
            .partition(|dir| dir.join(SUMMARY_JSON).is_file());
        if !unfinished.is_empty() {
            notes.push(format!(
                "sweep {}: {} of {} runs not finished, left out",
                arg.display(),
                unfinished.len(),
                plan.runs.len()
            ));
        }
        dirs.extend(finished);
    }
    Ok((dirs, notes))
}
