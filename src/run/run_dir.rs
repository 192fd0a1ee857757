//! A run's directory: what was run, with what, and everything it produced.
//!
//! ```text
//! <run>/run.lock             locked by the process training the run (see run_lock.rs)
//! <run>/config.json          resolved TrainConfig
//! <run>/command.json         argv, working directory, start time
//! <run>/build.json           git commit, MuJoCo versions, crate version, threads, platform
//! <run>/resumes.jsonl        one line per resume: its command and build
//! <run>/metrics.csv          one row per logged iteration (deterministic for a seed)
//! <run>/timing.csv           wall-clock time of each row
//! <run>/metrics.mcap         the same metrics for Foxglove
//! <run>/checkpoints/latest.ckpt
//! <run>/checkpoints/iter-<N>.ckpt   the last `run.keep_checkpoints` of them
//! <run>/summary.json         the result, once the run has finished
//! ```
//!
//! A [`RunDir`] that may write holds the run's [`RunLock`] for as long as it lives; every file that marks state
//! is replaced atomically (`atomic_file::write_atomic`), and `resumes.jsonl` is only ever appended to.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use chrono::{DateTime, Local};
use serde::{Deserialize, Serialize};

use super::atomic_file::{sync_dir, write_atomic};
use super::checkpoint::{Checkpoint, CheckpointError};
use super::config::{ConfigError, TrainConfig};
use super::metrics::{RunMetadata, METRICS_CSV};
use super::run_lock::RunLock;
use crate::build_info;
use crate::error_chain::ErrorChain;
use crate::sim;

pub const CONFIG_JSON: &str = "config.json";
pub const COMMAND_JSON: &str = "command.json";
pub const BUILD_JSON: &str = "build.json";
pub const RESUMES_JSONL: &str = "resumes.jsonl";
/// The result file of a finished run.
pub const SUMMARY_JSON: &str = "summary.json";
const CHECKPOINTS: &str = "checkpoints";
const LATEST: &str = "latest.ckpt";

/// Where to put a new run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RunLocation {
    /// A new directory named after the run (see [`RunDir::default_name`]) inside this one, e.g. `runs/`.
    Under(PathBuf),
    /// Exactly this directory (`--out DIR`); it may exist if it holds no run yet.
    Exact(PathBuf),
}

/// How the run was started.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CommandRecord {
    pub argv: Vec<String>,
    pub cwd: PathBuf,
    /// RFC 3339 local time.
    pub start_time: String,
}

impl CommandRecord {
    /// This process's command line, working directory and the current time.
    pub fn current() -> CommandRecord {
        CommandRecord {
            argv: std::env::args().collect(),
            cwd: std::env::current_dir().unwrap_or_default(),
            start_time: Local::now().to_rfc3339(),
        }
    }
}

/// What the run was built with and runs on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct BuildRecord {
    pub git_commit: String,
    pub crate_version: String,
    /// `mjVERSION_HEADER` of the headers compiled against.
    pub mujoco_header_version: String,
    /// `mj_versionString()` of the library loaded at run time.
    pub mujoco_library_version: String,
    /// Worker threads the run uses (`run.threads` resolved).
    pub threads: usize,
    pub os: String,
    pub arch: String,
}

impl BuildRecord {
    /// This binary's build facts and the loaded MuJoCo, for a run using `threads` threads.
    pub fn current(threads: usize) -> BuildRecord {
        BuildRecord {
            git_commit: build_info::GIT_COMMIT.to_string(),
            crate_version: env!("CARGO_PKG_VERSION").to_string(),
            mujoco_header_version: build_info::MUJOCO_HEADER_VERSION.to_string(),
            mujoco_library_version: sim::library_version_string(),
            threads,
            os: std::env::consts::OS.to_string(),
            arch: std::env::consts::ARCH.to_string(),
        }
    }
}

/// Why a run directory could not be created, resumed or read.
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    #[error("{} already holds a run (it has {found}); resume it or choose another --out", path.display())]
    AlreadyHoldsRun { path: PathBuf, found: &'static str },
    #[error(
        "the run in {} is in use by another process (it holds {}); wait for that process to finish or stop it",
        path.display(), path.join(super::run_lock::RUN_LOCK).display()
    )]
    InUse { path: PathBuf },
    #[error("{} holds no run: {CONFIG_JSON} is missing", path.display())]
    NotARun { path: PathBuf },
    #[error("cannot read the run in {}", path.display())]
    Config { path: PathBuf, source: ConfigError },
    #[error(
        "the run in {} does not match its checkpoint: {} was written under config hash {found}, but {CONFIG_JSON} hashes to \
         {expected} (was {CONFIG_JSON} edited?)",
        run.display(), checkpoint.display()
    )]
    ConfigMismatch {
        run: PathBuf,
        checkpoint: PathBuf,
        expected: String,
        found: String,
    },
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error("cannot {action} {}", path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
}

fn io_error(action: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> RunDirError {
    let path = path.to_path_buf();
    move |source| RunDirError::Io {
        action,
        path,
        source,
    }
}

/// A checkpoint read back, and the file it came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LoadedCheckpoint {
    pub path: PathBuf,
    pub checkpoint: Checkpoint,
}

/// A run reopened to continue training.
#[derive(Debug)]
pub struct Resume {
    pub run_dir: RunDir,
    pub config: TrainConfig,
    /// The newest valid checkpoint; `None` when the run stopped before its first one (start over).
    pub checkpoint: Option<LoadedCheckpoint>,
    /// Checkpoints that were skipped and why, for the user to see.
    pub warnings: Vec<String>,
}

/// An open run directory. One made by [`RunDir::create`] or [`RunDir::open_for_resume`] holds the run's lock
/// (shared by its clones) until the last clone is dropped; one from [`RunDir::inspect`] only reads.
#[derive(Debug, Clone)]
pub struct RunDir {
    root: PathBuf,
    keep_checkpoints: usize,
    lock: Option<Arc<RunLock>>,
}

/// Two `RunDir`s are equal when they are the same directory with the same settings, locked or not.
impl PartialEq for RunDir {
    fn eq(&self, other: &RunDir) -> bool {
        self.root == other.root && self.keep_checkpoints == other.keep_checkpoints
    }
}

impl Eq for RunDir {}

impl RunDir {
    /// `<name>-<env>-<policy kind>-s<seed>-<YYYYmmdd-HHMMSS>`, without `<name>-` when the config has none.
    pub fn default_name(config: &TrainConfig, started: &DateTime<Local>) -> String {
        let mut parts = Vec::new();
        if let Some(name) = config.name.as_deref().filter(|name| !name.is_empty()) {
            parts.push(file_name_safe(name));
        }
        parts.push(file_name_safe(&config.env.name));
        parts.push(config.policy.kind().to_string());
        parts.push(format!("s{}", config.run.seed));
        parts.push(started.format("%Y%m%d-%H%M%S").to_string());
        parts.join("-")
    }

    /// Creates the run directory, locks it and writes `config.json`, `command.json` and `build.json` into it.
    pub fn create(
        location: &RunLocation,
        config: &TrainConfig,
        command: &CommandRecord,
        build: &BuildRecord,
    ) -> Result<RunDir, RunDirError> {
        let root = match location {
            RunLocation::Under(parent) => parent.join(Self::default_name(config, &Local::now())),
            RunLocation::Exact(dir) => dir.clone(),
        };
        if let Some(found) = run_marker(&root) {
            if super::run_lock::is_locked(&root) {
                return Err(RunDirError::InUse { path: root });
            }
            return Err(RunDirError::AlreadyHoldsRun { path: root, found });
        }
        fs::create_dir_all(&root).map_err(io_error("create", &root))?;
        Self::create_locked(RunLock::acquire(&root)?, config, command, build)
    }

    /// [`RunDir::create`] in the directory `lock` holds (a sweep takes the lock before it looks at the run).
    pub fn create_locked(
        lock: RunLock,
        config: &TrainConfig,
        command: &CommandRecord,
        build: &BuildRecord,
    ) -> Result<RunDir, RunDirError> {
        let root = lock.dir().to_path_buf();
        // Checked again under the lock: another process may have started a run here in the meantime.
        if let Some(found) = run_marker(&root) {
            return Err(RunDirError::AlreadyHoldsRun { path: root, found });
        }
        let run = RunDir {
            keep_checkpoints: config.run.keep_checkpoints,
            root,
            lock: Some(Arc::new(lock)),
        };
        let checkpoints = run.checkpoints_dir();
        fs::create_dir_all(&checkpoints).map_err(io_error("create", &checkpoints))?;
        run.write_json(COMMAND_JSON, command)?;
        run.write_json(BUILD_JSON, build)?;
        // config.json last: it is what marks the directory as a run, so it is there only once the rest is.
        run.write_file(CONFIG_JSON, config.to_json_pretty().as_bytes())?;
        Ok(run)
    }

    /// Reopens a run to continue it: locks it (refused while another process trains it), reads its config back
    /// and finds the newest checkpoint that loads, falling back to older ones (with a warning) when newer ones
    /// are corrupt.
    pub fn open_for_resume(dir: impl AsRef<Path>) -> Result<Resume, RunDirError> {
        let root = dir.as_ref();
        if !root.join(CONFIG_JSON).is_file() {
            return Err(RunDirError::NotARun { path: root.into() });
        }
        Self::resume_locked(RunLock::acquire(root)?)
    }

    /// [`RunDir::open_for_resume`] of the directory `lock` holds.
    pub fn resume_locked(lock: RunLock) -> Result<Resume, RunDirError> {
        let mut resume = Self::inspect(lock.dir())?;
        resume.run_dir.lock = Some(Arc::new(lock));
        Ok(resume)
    }

    /// Reads a run as [`RunDir::open_for_resume`] does, without locking it: for evaluating a run or
    /// initialising another from it, which works while it trains. The returned `RunDir` must not be written to.
    pub fn inspect(dir: impl AsRef<Path>) -> Result<Resume, RunDirError> {
        let root = dir.as_ref().to_path_buf();
        let config_path = root.join(CONFIG_JSON);
        if !config_path.is_file() {
            return Err(RunDirError::NotARun { path: root });
        }
        let config =
            TrainConfig::from_file(&config_path, &[]).map_err(|source| RunDirError::Config {
                path: root.clone(),
                source,
            })?;
        let run_dir = RunDir {
            keep_checkpoints: config.run.keep_checkpoints,
            root,
            lock: None,
        };
        let mut warnings = Vec::new();
        let checkpoint = run_dir.newest_valid_checkpoint(&mut warnings)?;
        if let Some(loaded) = &checkpoint {
            let expected = config.config_hash();
            if loaded.checkpoint.header.config_hash != expected {
                return Err(RunDirError::ConfigMismatch {
                    run: run_dir.root.clone(),
                    checkpoint: loaded.path.clone(),
                    expected,
                    found: loaded.checkpoint.header.config_hash.clone(),
                });
            }
        }
        Ok(Resume {
            run_dir,
            config,
            checkpoint,
            warnings,
        })
    }

    pub fn path(&self) -> &Path {
        &self.root
    }

    /// Whether this `RunDir` holds the run's lock (it was created or opened for resuming).
    pub fn is_locked(&self) -> bool {
        self.lock.is_some()
    }

    /// Writes `summary.json` (atomically: a reader sees no summary or the whole one).
    pub fn write_summary<T: Serialize>(&self, summary: &T) -> Result<(), RunDirError> {
        self.write_json(SUMMARY_JSON, summary)
    }

    pub fn config_path(&self) -> PathBuf {
        self.root.join(CONFIG_JSON)
    }

    pub fn checkpoints_dir(&self) -> PathBuf {
        self.root.join(CHECKPOINTS)
    }

    pub fn latest_checkpoint_path(&self) -> PathBuf {
        self.checkpoints_dir().join(LATEST)
    }

    /// `checkpoints/iter-<N>.ckpt`.
    pub fn iteration_checkpoint_path(&self, iteration: u64) -> PathBuf {
        self.checkpoints_dir()
            .join(format!("iter-{iteration}.ckpt"))
    }

    /// The texts of `config.json` and `build.json`, which the metrics file embeds.
    pub fn metadata(&self) -> Result<RunMetadata, RunDirError> {
        let read = |name: &str| {
            let path = self.root.join(name);
            fs::read_to_string(&path).map_err(io_error("read", &path))
        };
        Ok(RunMetadata {
            config_json: read(CONFIG_JSON)?,
            build_json: read(BUILD_JSON)?,
        })
    }

    /// Appends a line to `resumes.jsonl`, so the record of a run shows every process that worked on it.
    pub fn record_resume(
        &self,
        command: &CommandRecord,
        build: &BuildRecord,
        from_iteration: Option<u64>,
    ) -> Result<(), RunDirError> {
        let line = serde_json::json!({
            "from_iteration": from_iteration,
            "command": command,
            "build": build,
        });
        let path = self.root.join(RESUMES_JSONL);
        let mut file = fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io_error("open", &path))?;
        writeln!(file, "{line}")
            .and_then(|()| file.sync_all())
            .map_err(io_error("write", &path))
    }

    /// Writes `iter-<N>.ckpt` and `latest.ckpt` (each atomically), then deletes numbered checkpoints beyond the
    /// newest `keep_checkpoints`. Returns the numbered file's path.
    ///
    /// The numbered file is written first so that a crash in between leaves the newer state findable.
    pub fn save_checkpoint(&self, checkpoint: &Checkpoint) -> Result<PathBuf, RunDirError> {
        let numbered = self.iteration_checkpoint_path(checkpoint.header.iteration);
        checkpoint.save_atomic(&numbered)?;
        checkpoint.save_atomic(self.latest_checkpoint_path())?;
        self.prune_checkpoints()?;
        Ok(numbered)
    }

    /// Numbered checkpoints present, newest first.
    pub fn iteration_checkpoints(&self) -> Result<Vec<(u64, PathBuf)>, RunDirError> {
        let dir = self.checkpoints_dir();
        let entries = match fs::read_dir(&dir) {
            Ok(entries) => entries,
            Err(error) if error.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(error) => return Err(io_error("list", &dir)(error)),
        };
        let mut found = Vec::new();
        for entry in entries {
            let entry = entry.map_err(io_error("list", &dir))?;
            let name = entry.file_name();
            let iteration = name
                .to_str()
                .and_then(|name| name.strip_prefix("iter-"))
                .and_then(|rest| rest.strip_suffix(".ckpt"))
                .and_then(|digits| digits.parse::<u64>().ok());
            if let Some(iteration) = iteration {
                found.push((iteration, entry.path()));
            }
        }
        found.sort_by_key(|(iteration, _)| std::cmp::Reverse(*iteration));
        Ok(found)
    }

    fn prune_checkpoints(&self) -> Result<(), RunDirError> {
        let found = self.iteration_checkpoints()?;
        if found.len() <= self.keep_checkpoints {
            return Ok(());
        }
        for (_, path) in &found[self.keep_checkpoints..] {
            fs::remove_file(path).map_err(io_error("remove", path))?;
        }
        let dir = self.checkpoints_dir();
        sync_dir(&dir).map_err(io_error("sync", &dir))
    }

    /// `latest.ckpt` unless a numbered checkpoint is newer than it or it is unreadable; unreadable files are
    /// skipped with a warning each.
    fn newest_valid_checkpoint(
        &self,
        warnings: &mut Vec<String>,
    ) -> Result<Option<LoadedCheckpoint>, RunDirError> {
        let latest_path = self.latest_checkpoint_path();
        let latest = match Checkpoint::load(&latest_path) {
            Ok(checkpoint) => Some(LoadedCheckpoint {
                path: latest_path,
                checkpoint,
            }),
            Err(CheckpointError::NotFound { .. }) => None,
            Err(error) => {
                warnings.push(format!("skipping unreadable {}", ErrorChain(&error)));
                None
            }
        };
        for (iteration, path) in self.iteration_checkpoints()? {
            if let Some(latest) = &latest {
                if latest.checkpoint.header.iteration >= iteration {
                    break;
                }
            }
            match Checkpoint::load(&path) {
                Ok(checkpoint) => {
                    if latest.is_some() {
                        warnings.push(format!(
                            "{} is newer than {LATEST}; resuming from it",
                            path.display()
                        ));
                    } else if !warnings.is_empty() {
                        warnings.push(format!("falling back to {}", path.display()));
                    }
                    return Ok(Some(LoadedCheckpoint { path, checkpoint }));
                }
                Err(error) => warnings.push(format!("skipping unreadable {}", ErrorChain(&error))),
            }
        }
        Ok(latest)
    }

    fn write_json<T: Serialize>(&self, name: &str, value: &T) -> Result<(), RunDirError> {
        let mut text = serde_json::to_string_pretty(value).expect("records always serialise");
        text.push('\n');
        self.write_file(name, text.as_bytes())
    }

    fn write_file(&self, name: &str, bytes: &[u8]) -> Result<(), RunDirError> {
        let path = self.root.join(name);
        write_atomic(&path, bytes).map_err(io_error("write", &path))
    }
}

/// What makes `dir` an existing run, if anything.
fn run_marker(dir: &Path) -> Option<&'static str> {
    [CONFIG_JSON, METRICS_CSV, CHECKPOINTS]
        .into_iter()
        .find(|name| dir.join(name).exists())
}

/// Keeps names usable as one path component on every platform.
fn file_name_safe(text: &str) -> String {
    text.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '+') {
                c
            } else {
                '_'
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use chrono::TimeZone;
    use serde_json::json;

    fn config(value: serde_json::Value) -> TrainConfig {
        TrainConfig::from_value(value, &[]).unwrap()
    }

    fn hopper() -> TrainConfig {
        config(json!({"env": {"name": "hopper"}, "run": {"seed": 3}}))
    }

    fn command() -> CommandRecord {
        CommandRecord {
            argv: vec!["coordigraph".into(), "train".into()],
            cwd: PathBuf::from("/work"),
            start_time: "2024-05-06T07:08:09+00:00".into(),
        }
    }

    fn create(location: &RunLocation, config: &TrainConfig) -> Result<RunDir, RunDirError> {
        RunDir::create(location, config, &command(), &BuildRecord::current(2))
    }

    fn checkpoint(config: &TrainConfig, iteration: u64) -> Checkpoint {
        let mut checkpoint = Checkpoint::new(iteration, iteration * 2048, config.config_hash());
        checkpoint.insert("policy", vec![iteration as u8; 16]);
        checkpoint
    }

    #[test]
    fn default_names_follow_the_pattern() {
        let started = Local.with_ymd_and_hms(2024, 5, 6, 7, 8, 9).unwrap();
        assert_eq!(
            RunDir::default_name(&hopper(), &started),
            "hopper-mlp-s3-20240506-070809"
        );
        let named = config(json!({"name": "long run/1", "env": {"name": "centipede_six"}}));
        assert_eq!(
            RunDir::default_name(&named, &started),
            "long_run_1-centipede_six-mlp-s0-20240506-070809"
        );
    }

    #[test]
    fn create_writes_the_records() {
        let parent = tempfile::tempdir().unwrap();
        let run = create(&RunLocation::Under(parent.path().into()), &hopper()).unwrap();
        assert!(run.path().starts_with(parent.path()));
        let name = run.path().file_name().unwrap().to_str().unwrap();
        assert!(name.starts_with("hopper-mlp-s3-"), "{name}");

        let written = TrainConfig::from_file(run.config_path(), &[]).unwrap();
        assert_eq!(written, hopper());
        let command: CommandRecord =
            serde_json::from_str(&fs::read_to_string(run.path().join(COMMAND_JSON)).unwrap())
                .unwrap();
        assert_eq!(command.argv, ["coordigraph", "train"]);
        let build: BuildRecord =
            serde_json::from_str(&fs::read_to_string(run.path().join(BUILD_JSON)).unwrap())
                .unwrap();
        assert_eq!(build.threads, 2);
        assert_eq!(build.mujoco_library_version, sim::library_version_string());
        assert_eq!(build.crate_version, env!("CARGO_PKG_VERSION"));
        assert!(run.checkpoints_dir().is_dir());

        let metadata = run.metadata().unwrap();
        assert_eq!(metadata.config_json, hopper().to_json_pretty());
        assert!(metadata.build_json.contains("git_commit"));
    }

    #[test]
    fn an_existing_run_is_never_overwritten() {
        let dir = tempfile::tempdir().unwrap();
        let out = RunLocation::Exact(dir.path().join("out"));
        // An empty existing directory is fine.
        fs::create_dir(dir.path().join("out")).unwrap();
        create(&out, &hopper()).unwrap();
        let error = create(&out, &hopper()).unwrap_err();
        assert!(matches!(
            error,
            RunDirError::AlreadyHoldsRun {
                found: CONFIG_JSON,
                ..
            }
        ));
        assert!(error.to_string().contains("already holds a run"));

        let partial = dir.path().join("partial");
        fs::create_dir_all(partial.join(CHECKPOINTS)).unwrap();
        let error = create(&RunLocation::Exact(partial), &hopper()).unwrap_err();
        assert!(matches!(
            error,
            RunDirError::AlreadyHoldsRun {
                found: CHECKPOINTS,
                ..
            }
        ));
    }

    #[test]
    fn only_the_newest_numbered_checkpoints_are_kept() {
        let dir = tempfile::tempdir().unwrap();
        let config = hopper();
        let run = create(&RunLocation::Exact(dir.path().join("run")), &config).unwrap();
        for iteration in [10, 20, 30, 40, 50] {
            let path = run
                .save_checkpoint(&checkpoint(&config, iteration))
                .unwrap();
            assert_eq!(path, run.iteration_checkpoint_path(iteration));
        }
        let kept: Vec<u64> = run
            .iteration_checkpoints()
            .unwrap()
            .into_iter()
            .map(|(n, _)| n)
            .collect();
        assert_eq!(kept, [50, 40, 30]);
        let latest = Checkpoint::load(run.latest_checkpoint_path()).unwrap();
        assert_eq!(latest, checkpoint(&config, 50));

        let few = config.clone();
        let mut few_run = create(&RunLocation::Exact(dir.path().join("few")), &few).unwrap();
        few_run.keep_checkpoints = 0;
        few_run.save_checkpoint(&checkpoint(&few, 1)).unwrap();
        assert!(few_run.iteration_checkpoints().unwrap().is_empty());
        assert!(few_run.latest_checkpoint_path().is_file());
    }

    #[test]
    fn resume_reads_the_config_and_the_latest_checkpoint() {
        let dir = tempfile::tempdir().unwrap();
        let config = hopper();
        let run = create(&RunLocation::Exact(dir.path().join("run")), &config).unwrap();

        let fresh = RunDir::inspect(run.path()).unwrap();
        assert_eq!(fresh.config, config);
        assert_eq!(fresh.checkpoint, None);

        run.save_checkpoint(&checkpoint(&config, 10)).unwrap();
        run.save_checkpoint(&checkpoint(&config, 20)).unwrap();
        let resume = RunDir::inspect(run.path()).unwrap();
        assert!(!resume.run_dir.is_locked());
        let loaded = resume.checkpoint.unwrap();
        assert_eq!(loaded.path, run.latest_checkpoint_path());
        assert_eq!(loaded.checkpoint.header.iteration, 20);
        assert!(resume.warnings.is_empty(), "{:?}", resume.warnings);
        assert_eq!(resume.run_dir, run);

        run.record_resume(&command(), &BuildRecord::current(1), Some(20))
            .unwrap();
        run.record_resume(&command(), &BuildRecord::current(1), None)
            .unwrap();
        let lines = fs::read_to_string(run.path().join(RESUMES_JSONL)).unwrap();
        let first: serde_json::Value = serde_json::from_str(lines.lines().next().unwrap()).unwrap();
        assert_eq!(first["from_iteration"], json!(20));
        assert_eq!(lines.lines().count(), 2);
    }

    #[test]
    fn a_corrupt_latest_checkpoint_falls_back_with_a_warning() {
        let dir = tempfile::tempdir().unwrap();
        let config = hopper();
        let run = create(&RunLocation::Exact(dir.path().join("run")), &config).unwrap();
        for iteration in [10, 20, 30] {
            run.save_checkpoint(&checkpoint(&config, iteration))
                .unwrap();
        }
        // A torn latest.ckpt and a bit flip in the newest numbered one: iteration 20 is the newest good state.
        let latest = fs::read(run.latest_checkpoint_path()).unwrap();
        fs::write(run.latest_checkpoint_path(), &latest[..latest.len() - 5]).unwrap();
        let mut newest = fs::read(run.iteration_checkpoint_path(30)).unwrap();
        let last = newest.len() - 1;
        newest[last] ^= 1;
        fs::write(run.iteration_checkpoint_path(30), newest).unwrap();

        let path = run.path().to_path_buf();
        drop(run);
        let resume = RunDir::open_for_resume(&path).unwrap();
        assert!(resume.run_dir.is_locked());
        let run = resume.run_dir.clone();
        let loaded = resume.checkpoint.unwrap();
        assert_eq!(loaded.checkpoint.header.iteration, 20);
        assert_eq!(loaded.path, run.iteration_checkpoint_path(20));
        let warnings = resume.warnings.join("\n");
        assert!(warnings.contains("latest.ckpt: truncated"), "{warnings}");
        assert!(
            warnings.contains("iter-30.ckpt: CRC mismatch in section \"policy\""),
            "{warnings}"
        );
        assert!(warnings.contains("falling back to"), "{warnings}");
    }

    #[test]
    fn a_numbered_checkpoint_newer_than_latest_wins() {
        let dir = tempfile::tempdir().unwrap();
        let config = hopper();
        let run = create(&RunLocation::Exact(dir.path().join("run")), &config).unwrap();
        run.save_checkpoint(&checkpoint(&config, 10)).unwrap();
        // As if the process died between writing iter-20.ckpt and latest.ckpt.
        checkpoint(&config, 20)
            .save_atomic(run.iteration_checkpoint_path(20))
            .unwrap();
        let resume = RunDir::inspect(run.path()).unwrap();
        assert_eq!(resume.checkpoint.unwrap().checkpoint.header.iteration, 20);
        assert!(resume.warnings[0].contains("newer than latest.ckpt"));
    }

    #[test]
    fn resume_refuses_a_missing_or_corrupt_config_and_a_foreign_checkpoint() {
        let dir = tempfile::tempdir().unwrap();
        let error = RunDir::open_for_resume(dir.path()).unwrap_err();
        assert!(matches!(error, RunDirError::NotARun { .. }), "{error}");
        assert!(error.to_string().contains("config.json is missing"));

        let config = hopper();
        let run = create(&RunLocation::Exact(dir.path().join("run")), &config).unwrap();
        run.save_checkpoint(&checkpoint(&config, 10)).unwrap();
        let path = run.path().to_path_buf();
        drop(run); // releases the lock, as the end of the training process does
        let run = path;
        let config_path = run.join(CONFIG_JSON);
        let mut edited = config.clone();
        edited.ppo.gamma = 0.9;
        fs::write(&config_path, edited.to_json_pretty()).unwrap();
        let error = RunDir::open_for_resume(&run).unwrap_err();
        assert!(
            matches!(error, RunDirError::ConfigMismatch { .. }),
            "{error}"
        );

        fs::write(&config_path, "{\"env\": {").unwrap();
        let error = RunDir::open_for_resume(&run).unwrap_err();
        assert!(matches!(error, RunDirError::Config { .. }), "{error}");
        let message = ErrorChain(&error).to_string();
        assert!(message.starts_with("cannot read the run in "), "{message}");
        assert!(message.contains("not valid JSON"), "{message}");
    }

    #[test]
    fn a_live_run_is_refused_to_a_second_writer_and_freed_with_its_last_handle() {
        let dir = tempfile::tempdir().unwrap();
        let out = RunLocation::Exact(dir.path().join("run"));
        let run = create(&out, &hopper()).unwrap();
        assert!(run.is_locked());
        let path = run.path().to_path_buf();
        for error in [
            RunDir::open_for_resume(&path).unwrap_err(),
            create(&out, &hopper()).unwrap_err(),
        ] {
            assert!(matches!(error, RunDirError::InUse { .. }), "{error}");
            let message = error.to_string();
            assert!(
                message.contains("is in use by another process"),
                "{message}"
            );
            assert!(message.contains("run.lock"), "{message}");
        }
        // Readers are not refused, and the refused writers changed nothing.
        assert_eq!(RunDir::inspect(&path).unwrap().config, hopper());
        assert!(!path.join(RESUMES_JSONL).exists());
        let clone = run.clone();
        drop(run);
        assert!(
            RunDir::open_for_resume(&path).is_err(),
            "a clone still holds the lock"
        );
        drop(clone);
        let resume = RunDir::open_for_resume(&path).unwrap();
        assert!(resume.run_dir.is_locked());
        // A finished run that nobody holds is not "in use": it already holds a run.
        drop(resume);
        let error = create(&out, &hopper()).unwrap_err();
        assert!(
            matches!(error, RunDirError::AlreadyHoldsRun { .. }),
            "{error}"
        );
    }

    #[test]
    fn the_summary_is_written_whole() {
        let dir = tempfile::tempdir().unwrap();
        let run = create(&RunLocation::Exact(dir.path().join("run")), &hopper()).unwrap();
        run.write_summary(&json!({"final_return_mean": 1.5}))
            .unwrap();
        let text = fs::read_to_string(run.path().join(SUMMARY_JSON)).unwrap();
        assert_eq!(text, "{\n  \"final_return_mean\": 1.5\n}\n");
        let leftovers: Vec<_> = fs::read_dir(run.path())
            .unwrap()
            .map(|entry| entry.unwrap().file_name().into_string().unwrap())
            .filter(|name| name.ends_with(".tmp"))
            .collect();
        assert!(leftovers.is_empty(), "{leftovers:?}");
    }
}
