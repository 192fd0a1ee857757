//! Training one run of a sweep, the unit every backend executes (`coordigraph sweep run-one DIR --index I`):
//! a finished run (it has `summary.json`) is skipped, a started one resumes from its latest checkpoint, a new
//! one starts. The run's own lock (`run_lock.rs`), taken before anything is looked at and held to the end, keeps
//! two processes from training the same run.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

use super::plan::{SweepDir, SweepPlan};
use crate::run::config::TrainConfig;
use crate::run::run_dir::CONFIG_JSON;
use crate::run::run_lock::{RunLock, RUN_LOCK};
use crate::run::train::{
    load_summary, train_new_locked, train_resume_locked, RunSummary, SUMMARY_JSON,
};

/// What `run_one` did.
#[derive(Debug, Clone, PartialEq)]
pub enum RunOutcome {
    /// The run had finished before; nothing was trained.
    AlreadyFinished(RunSummary),
    /// The run was trained to the end (from the start or from a checkpoint).
    Trained(RunSummary),
}

impl RunOutcome {
    pub fn summary(&self) -> &RunSummary {
        match self {
            RunOutcome::AlreadyFinished(summary) | RunOutcome::Trained(summary) => summary,
        }
    }
}

/// Trains run `index` of the sweep in `sweep` to the end.
pub fn run_one(sweep: &SweepDir, index: usize) -> anyhow::Result<RunOutcome> {
    let plan = SweepPlan::read_manifest(sweep.path())?;
    let run = plan.run(index)?;
    let config = plan.config(index)?;
    let dir = sweep.run_dir(run);
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let lock = RunLock::acquire(&dir)?;
    if dir.join(SUMMARY_JSON).is_file() {
        return Ok(RunOutcome::AlreadyFinished(load_summary(&dir)?));
    }
    if dir.join(CONFIG_JSON).is_file() {
        let started = TrainConfig::from_file(dir.join(CONFIG_JSON), &[])?;
        if started.config_hash() != config.config_hash() {
            bail!(
                "{} was started with another config (hash {}) than the sweep plans for it ({}); move it away to \
                 train the planned one",
                dir.display(),
                started.config_hash(),
                config.config_hash()
            );
        }
        return Ok(RunOutcome::Trained(train_resume_locked(lock)?));
    }
    clear_unstarted(&dir)?;
    Ok(RunOutcome::Trained(train_new_locked(config, lock)?))
}

/// A run directory whose creation was interrupted before `config.json` was written holds only what
/// `RunDir::create` writes first; those files are removed so the run can start (the lock file, which the caller
/// holds, stays). Anything else is refused.
fn clear_unstarted(dir: &Path) -> anyhow::Result<()> {
    if !dir.exists() {
        return Ok(());
    }
    let leftovers: [PathBuf; 4] = [
        dir.join("command.json"),
        dir.join("build.json"),
        dir.join("checkpoints"),
        dir.join(RUN_LOCK),
    ];
    for entry in std::fs::read_dir(dir).with_context(|| format!("cannot list {}", dir.display()))? {
        let path = entry?.path();
        if !leftovers.contains(&path) {
            bail!(
                "{} holds {} but no {CONFIG_JSON}: not a run this sweep started; move it away",
                dir.display(),
                path.display()
            );
        }
    }
    let checkpoints = &leftovers[2];
    if checkpoints.exists() {
        std::fs::remove_dir(checkpoints).with_context(|| {
            format!(
                "{} is not empty although the run never started",
                checkpoints.display()
            )
        })?;
    }
    for file in &leftovers[..2] {
        if file.exists() {
            std::fs::remove_file(file)
                .with_context(|| format!("cannot remove {}", file.display()))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_an_interrupted_creation_is_cleared() {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path().join("run");
        clear_unstarted(&run).unwrap();
        std::fs::create_dir_all(run.join("checkpoints")).unwrap();
        std::fs::write(run.join("command.json"), "{}").unwrap();
        let _lock = RunLock::acquire(&run).unwrap();
        clear_unstarted(&run).unwrap();
        assert!(!run.join("checkpoints").exists() && !run.join("command.json").exists());
        assert!(run.join(RUN_LOCK).is_file(), "the held lock file stays");
        std::fs::write(run.join("notes.txt"), "mine").unwrap();
        let error = clear_unstarted(&run).unwrap_err().to_string();
        assert!(error.contains("notes.txt"), "{error}");
    }

    #[test]
    fn a_run_another_process_holds_is_refused_and_left_alone() {
        let dir = tempfile::tempdir().unwrap();
        let base = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("configs/mlp/hopper.json");
        let plan = SweepPlan::from_configs("locked", &[(base, Vec::new())]).unwrap();
        plan.write_manifest(dir.path()).unwrap();
        let sweep = SweepDir::new(dir.path());
        let run = sweep.run_dir(plan.run(0).unwrap());
        std::fs::create_dir_all(&run).unwrap();
        let lock = RunLock::acquire(&run).unwrap();
        let error = format!("{:#}", run_one(&sweep, 0).unwrap_err());
        assert!(error.contains("is in use by another process"), "{error}");
        let entries: Vec<_> = std::fs::read_dir(&run)
            .unwrap()
            .map(|entry| entry.unwrap().file_name())
            .collect();
        assert_eq!(entries, [RUN_LOCK], "the refused process wrote nothing");
        drop(lock);
    }
}
