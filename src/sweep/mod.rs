//! Sweeps: many training runs from one sweep file (a grid or a random sample over config keys, times seeds),
//! run locally in parallel within the core budget or as a Slurm job array, resumable, with per-run status and the
//! best settings per agent. See `plan.rs` for the directory layout.
//!
//! This layer starts each run through `run` and ranks finished ones with `report`'s statistics (`sweep best`);
//! neither knows of it. `regress` and the CLI use it.

pub mod best;
pub mod local;
pub mod plan;
pub mod run_one;
pub mod slurm;
pub mod spec;
pub mod status;

use std::path::{Path, PathBuf};

use anyhow::Context;

pub use best::{best_settings, render_best, AgentBest, SettingResult, CRITERION};
pub use local::{
    available_cores, check_core_budget, default_jobs, run_local, TaskReport, TaskStatus,
};
pub use plan::{PlannedRun, SweepDir, SweepPlan, SWEEP_JSON};
pub use run_one::{run_one, RunOutcome};
pub use slurm::{JobRecord, SlurmView};
pub use spec::{SlurmSettings, SweepFile, SweepSpec};
pub use status::{collect_status, render_status, RunState, RunStatus};

use crate::run::run_dir::CONFIG_JSON;
use crate::run::train::SUMMARY_JSON;

/// Run directories from command-line arguments: a run directory (it has `summary.json`) is one run; a sweep
/// directory (it has `sweep.json`) stands for its finished runs; a directory of runs or records (such as
/// `runs/evidence` or an `archive --into` directory) stands for its finished subdirectories, in name order. Any
/// other path is taken as one run, so reading it names what is missing. Returns the directories and a note per
/// sweep or directory with unfinished runs left out.
pub fn expand_run_dirs(args: &[PathBuf]) -> anyhow::Result<(Vec<PathBuf>, Vec<String>)> {
    let mut dirs = Vec::new();
    let mut notes = Vec::new();
    for arg in args {
        let (finished, unfinished) = if arg.join(SUMMARY_JSON).is_file() {
            (vec![arg.clone()], 0)
        } else if arg.join(SWEEP_JSON).is_file() {
            let sweep = SweepDir::new(arg);
            let plan = SweepPlan::read_manifest(arg)?;
            let (finished, unfinished): (Vec<_>, Vec<_>) = plan
                .runs
                .iter()
                .map(|run| sweep.run_dir(run))
                .partition(|dir| dir.join(SUMMARY_JSON).is_file());
            (finished, unfinished.len())
        } else {
            match runs_under(arg)? {
                Some(runs) => runs,
                None => (vec![arg.clone()], 0),
            }
        };
        if unfinished > 0 {
            notes.push(format!(
                "{}: {unfinished} of {} runs not finished, left out",
                arg.display(),
                unfinished + finished.len()
            ));
        }
        dirs.extend(finished);
    }
    Ok((dirs, notes))
}

/// The finished runs directly under `dir` (subdirectories with `summary.json`, sorted) and how many started runs
/// (with `config.json` only) are not finished; `None` when `dir` is not a directory with a finished run in it.
fn runs_under(dir: &Path) -> anyhow::Result<Option<(Vec<PathBuf>, usize)>> {
    if !dir.is_dir() {
        return Ok(None);
    }
    let entries = std::fs::read_dir(dir)
        .with_context(|| format!("cannot list the runs in {}", dir.display()))?;
    let mut finished = Vec::new();
    let mut unfinished = 0;
    for entry in entries {
        let path = entry
            .with_context(|| format!("cannot list the runs in {}", dir.display()))?
            .path();
        if path.join(SUMMARY_JSON).is_file() {
            finished.push(path);
        } else if path.join(CONFIG_JSON).is_file() {
            unfinished += 1;
        }
    }
    if finished.is_empty() {
        return Ok(None);
    }
    finished.sort();
    Ok(Some((finished, unfinished)))
}
