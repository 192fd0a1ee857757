//! Replacing a file so that a reader sees either the old or the new contents, never a mix, even across a crash.

use std::fs::{self, File};
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// The scratch file next to `target` that a new version is written to first: same directory, so the final
/// rename stays on one file system and is atomic.
pub(crate) fn tmp_path(target: &Path) -> PathBuf {
    let mut name = target.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    target.with_file_name(name)
}

/// Writes `bytes` to `<target>.tmp`, syncs it, renames it over `target` and syncs the directory.
///
/// The data sync comes before the rename so that the new name can never point at unwritten blocks; the
/// directory sync makes the rename itself survive a power loss.
/// On an error the scratch file is removed again and `target` is as it was.
///
/// Every file that marks the state of a run or a sweep (`config.json`, `summary.json`, checkpoints and
/// `latest.ckpt`, `sweep.json`, job scripts, archived records, expected values) is written through this one
/// function; files that only grow (`metrics.csv`, `resumes.jsonl`, `jobs.jsonl`) are appended to and synced.
pub(crate) fn write_atomic(target: &Path, bytes: &[u8]) -> io::Result<()> {
    let tmp = tmp_path(target);
    let written = write_synced(&tmp, bytes).and_then(|()| fs::rename(&tmp, target));
    if let Err(error) = written {
        // Best effort: the error that stopped the write is the one to report.
        let _ = fs::remove_file(&tmp);
        return Err(error);
    }
    sync_dir(parent_dir(target))
}

fn write_synced(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let mut file = File::create(path)?;
    file.write_all(bytes)?;
    file.sync_all()
}

/// The directory holding `path` ("." for a bare file name).
pub(crate) fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(parent) if !parent.as_os_str().is_empty() => parent,
        _ => Path::new("."),
    }
}

/// Makes the directory's entries (creations, renames, removals) durable.
pub(crate) fn sync_dir(dir: &Path) -> io::Result<()> {
    File::open(dir)?.sync_all()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tmp_path_is_a_sibling() {
        assert_eq!(
            tmp_path(Path::new("a/b/latest.ckpt")),
            PathBuf::from("a/b/latest.ckpt.tmp")
        );
        assert_eq!(tmp_path(Path::new("x")), PathBuf::from("x.tmp"));
    }

    #[test]
    fn replaces_contents_and_leaves_no_scratch_file() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("file.json");
        write_atomic(&target, b"old").unwrap();
        write_atomic(&target, b"new").unwrap();
        assert_eq!(fs::read(&target).unwrap(), b"new");
        assert!(!tmp_path(&target).exists());
    }

    #[test]
    fn a_failed_replacement_leaves_the_old_contents_and_no_partial_file() {
        let dir = tempfile::tempdir().unwrap();
        // A non-empty directory cannot be renamed over: the write fails after the scratch file is complete.
        let target = dir.path().join("summary.json");
        fs::create_dir(&target).unwrap();
        fs::write(target.join("inside"), b"old").unwrap();
        assert!(write_atomic(&target, b"new").is_err());
        assert!(!tmp_path(&target).exists(), "the scratch file was removed");
        assert_eq!(fs::read(target.join("inside")).unwrap(), b"old");
        // A missing directory fails before anything is written.
        let nowhere = dir.path().join("absent/summary.json");
        assert!(write_atomic(&nowhere, b"new").is_err());
        assert!(!nowhere.exists() && !tmp_path(&nowhere).exists());
    }

    #[test]
    fn bare_file_names_sync_the_current_directory() {
        assert_eq!(parent_dir(Path::new("latest.ckpt")), Path::new("."));
        assert_eq!(parent_dir(Path::new("d/latest.ckpt")), Path::new("d"));
    }
}
