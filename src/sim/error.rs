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
    /// Two states of different models where one model is needed (`what` names the operation).
    #[error("{what}: the states belong to different models")]
    DifferentModels { what: &'static str },
    /// MuJoCo could not allocate.
    #[error("MuJoCo could not allocate {0}")]
    Alloc(&'static str),
}

pub type SimResult<T> = Result<T, SimError>;

/// Everything that can go wrong when rendering a model offscreen.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// No OSMesa library could be loaded: `hint` says what to install.
    #[error("cannot load an OpenGL library ({reason}); {hint}")]
    NoOpenGl { reason: String, hint: &'static str },
    /// A library loaded but would not make or bind a context.
    #[error("cannot make an OpenGL context: {message}")]
    Context { message: String },
    /// A frame size outside what the renderer supports.
    #[error("frame size {width}×{height} is invalid: width and height must be between 1 and {max} pixels")]
    Size { width: u32, height: u32, max: u32 },
    /// A camera name that the model does not define.
    #[error("model has no camera named {name:?}; its cameras: {}", if known.is_empty() { "none".to_string() } else { known.join(", ") })]
    UnknownCamera { name: String, known: Vec<String> },
    /// The default tracking camera needs a body to follow.
    #[error("model has no body for the tracking camera to follow")]
    NoBody,
    /// A state of another model than the one the renderer was made for.
    #[error("cannot render a state of another model than the renderer's (make a renderer for that model)")]
    ModelMismatch,
    #[error(transparent)]
    Sim(#[from] SimError),
}

pub type RenderResult<T> = Result<T, RenderError>;
