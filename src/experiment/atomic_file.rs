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
pub(crate) fn write_atomic(target: &Path, bytes: &[u8]) -> io::Result<()> {
    let tmp = tmp_path(target);
    let mut file = File::create(&tmp)?;
    file.write_all(bytes)?;
    file.sync_all()?;
    drop(file);
    fs::rename(&tmp, target)?;
    sync_dir(parent_dir(target))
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
    fn bare_file_names_sync_the_current_directory() {
        assert_eq!(parent_dir(Path::new("latest.ckpt")), Path::new("."));
        assert_eq!(parent_dir(Path::new("d/latest.ckpt")), Path::new("d"));
    }
}
