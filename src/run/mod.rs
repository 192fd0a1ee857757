//! One training run, from config to finished record: the training config and its `--set` overrides, the run
//! directory and its lock, checkpoints, metrics (CSV + MCAP), progress, the training loop with resume and
//! evaluation, a run's returns per target heading (`headings.json`), `act` (one forward pass on a given state), `watch` (a policy's episodes, for `render`)
//! and `reproduce` (a record trained again from its config and compared with it).
//! Files that mark a run's state are written through `atomic_file`.
//!
//! This layer sits above `ppo` and may use every layer below it. It knows nothing of the layers that use it:
//! `report` (tables and figures from finished runs), `sweep` (many runs), `regress` and the CLI.

pub mod act;
pub(crate) mod atomic_file;
pub mod checkpoint;
pub mod config;
pub mod headings;
pub mod metrics;
pub mod overrides;
pub mod progress;
pub mod reproduce;
pub mod run_dir;
pub mod run_lock;
pub mod train;
pub mod watch;

pub use act::{act_on_state, ActOutput, InitialState};
pub use checkpoint::{Checkpoint, CheckpointError, CheckpointHeader, FormatError};
pub use config::{ConfigError, EnvSection, RunSettings, TrainConfig};
pub use headings::{HeadingReturns, HeadingsRecord, HEADINGS_JSON};
pub use metrics::{MetricRow, MetricsError, MetricsLogger, RunMetadata};
pub use overrides::{apply_override, apply_overrides, OverrideError};
pub use progress::{Progress, ProgressUpdate};
pub use reproduce::{compare_metrics, reproduce, MetricsComparison, Reproduction};
pub use run_dir::{
    BuildRecord, CommandRecord, LoadedCheckpoint, Resume, RunDir, RunDirError, RunLocation,
};
pub use run_lock::RunLock;
pub use train::{evaluate_run, evaluate_run_headings, train_new, train_resume, RunSummary};
pub use watch::{watch_run, EpisodeWatcher, WatchedEpisode};
