//! Training-run infrastructure: the training config, run directories, checkpoints, metrics and progress.
//!
//! This layer sits above `ppo` and may use every layer below it; only the CLI uses it.

pub mod act;
pub mod archive;
mod atomic_file;
pub mod checkpoint;
pub mod comparison;
pub mod config;
pub mod curves;
pub mod metrics;
pub mod overrides;
pub mod paper;
pub mod plot;
pub mod progress;
pub mod regress;
pub mod run_dir;
pub mod run_lock;
pub mod stats;
pub mod sweep;
pub mod table;
pub mod train;
pub mod watch;

pub use act::{act_on_state, ActOutput, InitialState};
pub use checkpoint::{Checkpoint, CheckpointError, CheckpointHeader, FormatError};
pub use config::{ConfigError, EnvSection, RunSettings, TrainConfig};
pub use metrics::{MetricRow, MetricsError, MetricsLogger, RunMetadata};
pub use overrides::{apply_override, apply_overrides, OverrideError};
pub use progress::{Progress, ProgressUpdate};
pub use run_dir::{
    BuildRecord, CommandRecord, LoadedCheckpoint, Resume, RunDir, RunDirError, RunLocation,
};
pub use run_lock::RunLock;
pub use train::{evaluate_run, evaluate_run_headings, train_new, train_resume, RunSummary};
pub use watch::{watch_run, EpisodeWatcher, WatchedEpisode};
