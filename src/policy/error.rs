//! Errors of the policy layer: invalid architectures and checkpoints that do not fit the policy.
//!
//! Shape mistakes in forward/backward calls are programming errors and panic instead, as in [`crate::nn`].

use crate::nn::NnError;

/// Result alias for the policy layer.
pub type PolicyResult<T> = Result<T, PolicyError>;

/// What can go wrong when building a policy or loading its parameters.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolicyError {
    /// The architecture settings or dimensions are unusable (the message names the offending key).
    #[error("invalid policy: {0}")]
    InvalidConfig(String),
    /// A policy description could not be decoded or names another kind of policy.
    #[error("invalid policy description: {0}")]
    BadSpec(String),
    /// A checkpoint was written by a policy of a different architecture.
    #[error("checkpoint holds a policy of a different architecture: this policy is {expected}, the checkpoint's is {found}")]
    ArchitectureMismatch {
        /// One-line description of the policy being loaded into.
        expected: String,
        /// One-line description of the policy in the checkpoint.
        found: String,
    },
    /// The checkpoint bytes themselves are malformed or hold a different parameter manifest or precision.
    #[error("policy checkpoint")]
    Checkpoint(#[from] NnError),
}
