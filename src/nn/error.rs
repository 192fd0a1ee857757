//! Errors of the nn layer: checkpoint decoding and numerical health.
//!
//! Shape mistakes in forward/backward calls are programming errors and panic instead (like faer's own asserts).

/// Result alias for the nn layer.
pub type NnResult<T> = Result<T, NnError>;

/// What can go wrong when loading a checkpoint or checking a buffer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NnError {
    /// The bytes do not start with the record's magic: not an nn checkpoint, or a different kind of record.
    #[error("not a {expected} record (bad magic bytes)")]
    BadMagic {
        /// The kind of record that was expected.
        expected: &'static str,
    },
    /// The record's format version is not one this build reads.
    #[error("unsupported {what} format version {found} (this build reads {supported})")]
    UnsupportedVersion {
        /// The kind of record.
        what: &'static str,
        /// Version found in the bytes.
        found: u32,
        /// Version this build reads.
        supported: u32,
    },
    /// The bytes end in the middle of a record.
    #[error("checkpoint truncated while reading {what}")]
    Truncated {
        /// The field being read.
        what: &'static str,
    },
    /// Bytes are left after the record ends.
    #[error("{count} unexpected trailing bytes after the checkpoint record")]
    TrailingBytes {
        /// How many bytes were left.
        count: usize,
    },
    /// The record holds a different precision than the buffer it is loaded into.
    #[error("checkpoint holds {found} values but the model uses {expected}")]
    DtypeMismatch {
        /// The model's scalar type.
        expected: String,
        /// The checkpoint's scalar type.
        found: String,
    },
    /// The record lists a different number of parameters than the model.
    #[error("checkpoint has {found} parameters but the model has {expected}")]
    EntryCountMismatch {
        /// Parameters in the model.
        expected: usize,
        /// Parameters in the checkpoint.
        found: usize,
    },
    /// One parameter's name or shape differs between the record and the model.
    #[error("parameter #{index} differs: model has {expected}, checkpoint has {found}")]
    EntryMismatch {
        /// Position in the layout.
        index: usize,
        /// `name [rows×cols]` in the model.
        expected: String,
        /// `name [rows×cols]` in the checkpoint.
        found: String,
    },
    /// The record is internally inconsistent (e.g. a name that is not UTF-8, or sizes that do not add up).
    #[error("corrupt checkpoint: {0}")]
    Corrupt(String),
    /// A parameter, gradient or optimiser value is NaN or infinite.
    #[error("non-finite {kind} {value} in `{name}` at ({row}, {col}) (flat index {index})")]
    NonFinite {
        /// What the buffer holds ("parameter", "gradient", ...).
        kind: &'static str,
        /// Name of the parameter in the layout.
        name: String,
        /// Row inside that parameter.
        row: usize,
        /// Column inside that parameter.
        col: usize,
        /// Index in the flat buffer.
        index: usize,
        /// The offending value.
        value: f64,
    },
}
