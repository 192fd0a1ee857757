//! Errors of the safe MuJoCo layer.

use std::path::PathBuf;

/// Everything that can go wrong when loading or driving a MuJoCo model.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The MJCF file does not exist or cannot be read. The I/O error is the source (not repeated in the message):
    /// `{:#}` appends it after ": ".
    #[error("cannot read MJCF file {}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// MuJoCo's XML parser or compiler rejected the model; `message` is MuJoCo's own text.
    #[error("MuJoCo could not load {origin}: {message}")]
    Load { origin: String, message: String },
    /// The library found at run time is not the version the bindings were generated for.
    #[error("MuJoCo library version {library} does not match the headers' version {header} (need 2.2.2)")]
    Version { library: i32, header: i32 },
    /// A buffer handed to the simulator has the wrong length.
    #[error("{what} has length {got}, the model needs {expected}")]
    Shape {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    /// A name that the model does not define.
    #[error("model has no {kind} named {name:?}")]
    UnknownName { kind: &'static str, name: String },
    /// MuJoCo could not allocate.
    #[error("MuJoCo could not allocate {0}")]
    Alloc(&'static str),
}

pub type SimResult<T> = Result<T, SimError>;
