//! A finished run's record: the small files that say what was run and what it produced, without its
//! checkpoints, so it can be kept in version control. `table` and `plot` read a record as they read the run;
//! the record's `command.json` and `config.json` retrain it.
//!
//! Archiving never overwrites: a record already in place is left alone when its files are byte-identical to
//! the run's and refused, naming the file, when they differ. `summary.json` is written last, so a record cut
//! short by a crash reads as unfinished, and archiving again completes it.

use std::fs;
use std::path::{Path, PathBuf};

use crate::run::atomic_file::write_atomic;
use crate::run::headings::HEADINGS_JSON;
use crate::run::metrics::{METRICS_CSV, TIMING_CSV};
use crate::run::run_dir::{BUILD_JSON, COMMAND_JSON, CONFIG_JSON, RESUMES_JSONL};
use crate::run::train::SUMMARY_JSON;

/// The files of a record and whether every finished run has them, in the order they are written.
const RECORD_FILES: [(&str, Presence); 8] = [
    (CONFIG_JSON, Presence::Required),
    (COMMAND_JSON, Presence::Required),
    (BUILD_JSON, Presence::Required),
    (RESUMES_JSONL, Presence::IfResumed),
    (METRICS_CSV, Presence::Required),
    (TIMING_CSV, Presence::Required),
    (HEADINGS_JSON, Presence::IfEvaluated),
    (SUMMARY_JSON, Presence::Required),
];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Presence {
    Required,
    /// Only a run that was resumed at least once has it.
    IfResumed,
    /// Only a run evaluated with `eval --headings --save` has it; archiving again after that evaluation adds it
    /// to an earlier record.
    IfEvaluated,
}

/// What archiving one run did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Archived {
    /// The record was written (or completed) at this path.
    Written(PathBuf),
    /// An identical record was already at this path.
    Unchanged(PathBuf),
}

/// Why a run could not be archived.
#[derive(Debug, thiserror::Error)]
pub enum ArchiveError {
    #[error("{} is not a finished run ({} is missing)", run.display(), run.join(missing).display())]
    Unfinished { run: PathBuf, missing: &'static str },
    #[error("{} has no directory name to give its record", run.display())]
    Unnamed { run: PathBuf },
    #[error(
        "{} differs from {}: a different run was archived under this name; move the record away or archive \
         into another directory",
        record.display(), run.display()
    )]
    Differs { record: PathBuf, run: PathBuf },
    #[error("cannot {action} {}", path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
}

fn io_error(action: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> ArchiveError {
    let path = path.to_path_buf();
    move |source| ArchiveError::Io {
        action,
        path,
        source,
    }
}

/// Writes the record of the finished run `run` to `into/<run's directory name>/`.
pub fn archive_run(run: &Path, into: &Path) -> Result<Archived, ArchiveError> {
    let name = run.file_name().ok_or_else(|| ArchiveError::Unnamed {
        run: run.to_path_buf(),
    })?;
    let record = into.join(name);
    // Everything is read and compared before anything is written, so a refusal leaves no partial record.
    let mut missing_in_record = Vec::new();
    for (file, presence) in RECORD_FILES {
        let source = run.join(file);
        let bytes = match fs::read(&source) {
            Ok(bytes) => bytes,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => match presence {
                Presence::Required => {
                    return Err(ArchiveError::Unfinished {
                        run: run.to_path_buf(),
                        missing: file,
                    })
                }
                Presence::IfResumed | Presence::IfEvaluated => continue,
            },
            Err(e) => return Err(io_error("read", &source)(e)),
        };
        let target = record.join(file);
        match fs::read(&target) {
            Ok(existing) if existing == bytes => {}
            Ok(_) => {
                return Err(ArchiveError::Differs {
                    record: target,
                    run: source,
                })
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                missing_in_record.push((target, bytes))
            }
            Err(e) => return Err(io_error("read", &target)(e)),
        }
    }
    if missing_in_record.is_empty() {
        return Ok(Archived::Unchanged(record));
    }
    fs::create_dir_all(&record).map_err(io_error("create", &record))?;
    for (target, bytes) in missing_in_record {
        write_atomic(&target, &bytes).map_err(io_error("write", &target))?;
    }
    Ok(Archived::Written(record))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A finished run's files with `tag` in each, so two runs differ in every file.
    fn fake_run(parent: &Path, name: &str, tag: &str) -> PathBuf {
        let run = parent.join(name);
        fs::create_dir_all(run.join("checkpoints")).unwrap();
        for (file, presence) in RECORD_FILES {
            if presence == Presence::Required {
                fs::write(run.join(file), format!("{file} of {tag}")).unwrap();
            }
        }
        fs::write(run.join("checkpoints/latest.ckpt"), "weights").unwrap();
        fs::write(run.join("metrics.mcap"), "mcap").unwrap();
        run
    }

    fn listing(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    #[test]
    fn copies_the_record_files_only_and_is_idempotent() {
        let tmp = tempfile::tempdir().unwrap();
        let run = fake_run(tmp.path(), "hopper-mlp-s0", "a");
        fs::write(run.join(RESUMES_JSONL), "one resume").unwrap();
        let into = tmp.path().join("results");
        let record = into.join("hopper-mlp-s0");
        assert_eq!(
            archive_run(&run, &into).unwrap(),
            Archived::Written(record.clone())
        );
        assert_eq!(
            listing(&record),
            [
                "build.json",
                "command.json",
                "config.json",
                "metrics.csv",
                "resumes.jsonl",
                "summary.json",
                "timing.csv"
            ]
        );
        assert_eq!(
            fs::read_to_string(record.join(SUMMARY_JSON)).unwrap(),
            "summary.json of a"
        );
        assert_eq!(
            archive_run(&run, &into).unwrap(),
            Archived::Unchanged(record)
        );
    }

    #[test]
    fn refuses_an_unfinished_run_and_writes_nothing() {
        let tmp = tempfile::tempdir().unwrap();
        let run = fake_run(tmp.path(), "run", "a");
        fs::remove_file(run.join(SUMMARY_JSON)).unwrap();
        let into = tmp.path().join("results");
        let err = archive_run(&run, &into).unwrap_err();
        assert!(
            matches!(
                err,
                ArchiveError::Unfinished {
                    missing: SUMMARY_JSON,
                    ..
                }
            ),
            "{err}"
        );
        assert!(err.to_string().contains("summary.json is missing"), "{err}");
        assert!(!into.exists());
    }

    #[test]
    fn refuses_to_overwrite_a_different_record_naming_the_file() {
        let tmp = tempfile::tempdir().unwrap();
        let first = fake_run(&tmp.path().join("machine1"), "run", "a");
        let second = fake_run(&tmp.path().join("machine2"), "run", "b");
        let into = tmp.path().join("results");
        archive_run(&first, &into).unwrap();
        let err = archive_run(&second, &into).unwrap_err();
        let message = err.to_string();
        assert!(
            message.contains(&into.join("run").join(CONFIG_JSON).display().to_string()),
            "{message}"
        );
        assert_eq!(
            fs::read_to_string(into.join("run").join(SUMMARY_JSON)).unwrap(),
            "summary.json of a"
        );
    }

    #[test]
    fn adds_a_heading_evaluation_made_after_the_first_archive() {
        let tmp = tempfile::tempdir().unwrap();
        let run = fake_run(tmp.path(), "run", "a");
        let into = tmp.path().join("results");
        archive_run(&run, &into).unwrap();
        let record = into.join("run");
        assert!(!record.join(HEADINGS_JSON).exists());
        fs::write(run.join(HEADINGS_JSON), "headings of a").unwrap();
        assert_eq!(
            archive_run(&run, &into).unwrap(),
            Archived::Written(record.clone())
        );
        assert_eq!(
            fs::read_to_string(record.join(HEADINGS_JSON)).unwrap(),
            "headings of a"
        );
        // A later evaluation with other results is a different record.
        fs::write(run.join(HEADINGS_JSON), "headings of b").unwrap();
        assert!(matches!(
            archive_run(&run, &into),
            Err(ArchiveError::Differs { .. })
        ));
    }

    #[test]
    fn completes_a_record_cut_short() {
        let tmp = tempfile::tempdir().unwrap();
        let run = fake_run(tmp.path(), "run", "a");
        let into = tmp.path().join("results");
        archive_run(&run, &into).unwrap();
        let record = into.join("run");
        fs::remove_file(record.join(SUMMARY_JSON)).unwrap();
        fs::remove_file(record.join(TIMING_CSV)).unwrap();
        assert_eq!(
            archive_run(&run, &into).unwrap(),
            Archived::Written(record.clone())
        );
        assert_eq!(
            fs::read_to_string(record.join(TIMING_CSV)).unwrap(),
            "timing.csv of a"
        );
    }
}
