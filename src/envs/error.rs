//! Errors of the environment layer.

use std::path::PathBuf;

use crate::sim::SimError;

/// What can go wrong when building or stepping an environment.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error("unknown environment {name:?}; known: {known}")]
    UnknownEnv { name: String, known: String },
    #[error("action has {got} entries, {env} takes {expected}")]
    ActionLength {
        env: String,
        expected: usize,
        got: usize,
    },
    #[error("action entry {index} is {value}: actions must be finite")]
    NonFiniteAction { index: usize, value: f64 },
    #[error("observation buffer has {got} entries, {env} writes {expected}")]
    ObservationLength {
        env: String,
        expected: usize,
        got: usize,
    },
    #[error("invalid config for {env}: {message}")]
    Config { env: String, message: String },
    #[error("{env}: {message}")]
    Model { env: String, message: String },
    /// An observer (see `envs::observer`) that does not fit the environment it was given.
    #[error("{env}: {observer}: {message}")]
    Observer {
        env: String,
        observer: String,
        message: String,
    },
    #[error("{env}: no healthy initial state after {attempts} draws")]
    ResetFailed { env: String, attempts: usize },
    /// A file the environment layer writes (a generated model) could not be written; `action` says what was
    /// attempted ("write", ...). The I/O error is the source, so `{:#}` appends it once.
    #[error("cannot {action} {}", path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
}

pub type EnvResult<T> = Result<T, EnvError>;
