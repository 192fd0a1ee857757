//! The lock that gives a run directory to one process at a time.
//!
//! Every process that writes to a run (`train`, `train --resume`, a sweep's `run-one`) holds an exclusive advisory
//! lock (`flock`, through `fs4`) on `<run>/run.lock` for its whole life. A second one is refused at once with
//! [`RunDirError::InUse`], before it has touched anything, so the live run is undisturbed. The kernel drops the
//! lock when the holder exits, however it exits, so a crashed run never stays locked; the empty file stays.
//! Readers (evaluation, `run.init_from`, tables) take no lock: every file that marks state is replaced atomically
//! (see `atomic_file`), so they see either the old or the new version.

use std::fs::{File, OpenOptions};
use std::path::{Path, PathBuf};

use super::run_dir::RunDirError;

/// The lock file's name inside a run directory.
pub const RUN_LOCK: &str = "run.lock";

/// The exclusive lock on a run directory, released when dropped (or when the process ends).
#[derive(Debug)]
pub struct RunLock {
    dir: PathBuf,
    _file: File,
}

impl RunLock {
    /// Locks the run in `dir`, which must exist, or fails at once if another process holds it.
    pub fn acquire(dir: &Path) -> Result<RunLock, RunDirError> {
        let path = dir.join(RUN_LOCK);
        let file = OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .map_err(|source| RunDirError::Io {
                action: "open the lock",
                path: path.clone(),
                source,
            })?;
        match fs4::FileExt::try_lock(&file) {
            Ok(()) => Ok(RunLock {
                dir: dir.to_path_buf(),
                _file: file,
            }),
            Err(fs4::TryLockError::WouldBlock) => Err(RunDirError::InUse { path: dir.into() }),
            Err(fs4::TryLockError::Error(source)) => Err(RunDirError::Io {
                action: "lock",
                path,
                source,
            }),
        }
    }

    /// The run directory this lock holds.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

/// Whether a process holds the lock of the run in `dir` right now (it is being trained).
pub fn is_locked(dir: &Path) -> bool {
    match File::open(dir.join(RUN_LOCK)) {
        Ok(file) => matches!(
            fs4::FileExt::try_lock_shared(&file),
            Err(fs4::TryLockError::WouldBlock)
        ),
        Err(_) => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lock_is_exclusive_and_released_on_drop() {
        let dir = tempfile::tempdir().unwrap();
        assert!(!is_locked(dir.path()));
        let lock = RunLock::acquire(dir.path()).unwrap();
        assert_eq!(lock.dir(), dir.path());
        assert!(is_locked(dir.path()));
        let error = RunLock::acquire(dir.path()).unwrap_err();
        assert!(matches!(error, RunDirError::InUse { .. }), "{error}");
        assert!(
            error.to_string().contains("is in use by another process"),
            "{error}"
        );
        drop(lock);
        assert!(!is_locked(dir.path()));
        RunLock::acquire(dir.path()).unwrap();
    }

    #[test]
    fn a_missing_directory_is_an_error_naming_the_lock_file() {
        let dir = tempfile::tempdir().unwrap();
        let error = RunLock::acquire(&dir.path().join("absent")).unwrap_err();
        assert!(matches!(error, RunDirError::Io { .. }), "{error}");
        assert!(error.to_string().contains("absent/run.lock"), "{error}");
    }
}
