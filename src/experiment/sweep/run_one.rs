//! Training one run of a sweep, the unit every backend executes (`coordigraph sweep run-one DIR --index I`):
//! a finished run (it has `summary.json`) is skipped, a started one resumes from its latest checkpoint, a new
//! one starts. An exclusive lock on `<sweep>/locks/<run>.lock` keeps two processes from training the same run.

use std::fs::File;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

use super::plan::{SweepDir, SweepPlan};
use crate::experiment::config::TrainConfig;
use crate::experiment::run_dir::{RunLocation, CONFIG_JSON};
use crate::experiment::table::load_summary;
use crate::experiment::train::{train_new, train_resume, RunSummary, SUMMARY_JSON};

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
    let _lock = RunLock::acquire(&sweep.lock_path(run))?;
    let dir = sweep.run_dir(run);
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
        return Ok(RunOutcome::Trained(train_resume(&dir)?));
    }
    clear_unstarted(&dir)?;
    Ok(RunOutcome::Trained(train_new(
        config,
        &RunLocation::Exact(dir),
    )?))
}

/// Whether a process holds the run's lock right now (it is being trained).
pub fn is_locked(lock_path: &Path) -> bool {
    match File::open(lock_path) {
        Ok(file) => match fs4::FileExt::try_lock_shared(&file) {
            Ok(()) => false,
            Err(fs4::TryLockError::WouldBlock) => true,
            Err(fs4::TryLockError::Error(_)) => false,
        },
        Err(_) => false,
    }
}

/// An exclusive advisory lock, released when dropped (or when the process dies).
struct RunLock {
    _file: File,
}

impl RunLock {
    fn acquire(path: &Path) -> anyhow::Result<RunLock> {
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("cannot create {}", parent.display()))?;
        }
        let file =
            File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        match fs4::FileExt::try_lock(&file) {
            Ok(()) => Ok(RunLock { _file: file }),
            Err(fs4::TryLockError::WouldBlock) => bail!(
                "another process is training this run (it holds {}); wait for it or stop it",
                path.display()
            ),
            Err(fs4::TryLockError::Error(error)) => {
                Err(error).with_context(|| format!("cannot lock {}", path.display()))
            }
        }
    }
}

/// A run directory whose creation was interrupted before `config.json` was written holds only what
/// `RunDir::create` writes first; those files are removed so the run can start. Anything else is refused.
fn clear_unstarted(dir: &Path) -> anyhow::Result<()> {
    if !dir.exists() {
        return Ok(());
    }
    let leftovers: [PathBuf; 3] = [
        dir.join("command.json"),
        dir.join("build.json"),
        dir.join("checkpoints"),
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
    fn a_lock_is_exclusive_and_released_on_drop() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("locks/a.lock");
        assert!(!is_locked(&path));
        let lock = RunLock::acquire(&path).unwrap();
        assert!(is_locked(&path));
        let error = RunLock::acquire(&path).err().unwrap().to_string();
        assert!(
            error.contains("another process is training this run"),
            "{error}"
        );
        drop(lock);
        assert!(!is_locked(&path));
        RunLock::acquire(&path).unwrap();
    }

    #[test]
    fn only_an_interrupted_creation_is_cleared() {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path().join("run");
        clear_unstarted(&run).unwrap();
        std::fs::create_dir_all(run.join("checkpoints")).unwrap();
        std::fs::write(run.join("command.json"), "{}").unwrap();
        clear_unstarted(&run).unwrap();
        assert!(!run.join("checkpoints").exists() && !run.join("command.json").exists());
        std::fs::write(run.join("notes.txt"), "mine").unwrap();
        let error = clear_unstarted(&run).unwrap_err().to_string();
        assert!(error.contains("notes.txt"), "{error}");
    }
}
