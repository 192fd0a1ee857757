//! A policy's self-description: what a checkpoint records so that it loads only into the same architecture.
//!
//! It lives apart from the checkpoint record (`checkpoint.rs`), which reads and writes it, and from the
//! [`Policy`](super::Policy) trait, which returns it, so that neither of those two modules imports the other.

use serde::{Deserialize, Serialize};

use super::error::{PolicyError, PolicyResult};

/// Everything needed to rebuild a policy of the same architecture: its kind, its architecture config and its
/// input and action dimensions, plus the log σ it was initialised with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicySpec {
    /// Short name of the architecture ("mlp", ...), as in [`PolicyConfig::kind`](super::PolicyConfig::kind).
    pub kind: String,
    /// The architecture's own config, serialised.
    pub config: serde_json::Value,
    /// Width of the per-sample input features.
    pub input_dim: usize,
    /// Action dimension.
    pub action_dim: usize,
    /// Initial log σ. Not part of the architecture: a checkpoint loads into a policy initialised differently.
    pub init_log_std: f64,
}

impl PolicySpec {
    /// The spec of a policy of `kind` with architecture settings `config`.
    pub fn new<C: Serialize>(
        kind: &str,
        config: &C,
        input_dim: usize,
        action_dim: usize,
        init_log_std: f64,
    ) -> PolicySpec {
        PolicySpec {
            kind: kind.to_string(),
            config: serde_json::to_value(config).expect("a policy config serialises to JSON"),
            input_dim,
            action_dim,
            init_log_std,
        }
    }

    /// The architecture settings of a spec that must be of `kind`; errors name the kind found or the bad key.
    pub fn config_of<C: serde::de::DeserializeOwned>(&self, kind: &str) -> PolicyResult<C> {
        if self.kind != kind {
            return Err(PolicyError::BadSpec(format!(
                "expected kind `{kind}`, got `{}`",
                self.kind
            )));
        }
        serde_json::from_value(self.config.clone())
            .map_err(|e| PolicyError::BadSpec(format!("{kind} config: {e}")))
    }

    /// True when parameters of `other` mean the same thing in `self`: same kind, config and dimensions.
    pub fn same_architecture(&self, other: &PolicySpec) -> bool {
        self.kind == other.kind
            && self.config == other.config
            && self.input_dim == other.input_dim
            && self.action_dim == other.action_dim
    }

    /// One line for messages: `mlp (input 11, actions 3) {"activation":"tanh",...}`.
    pub fn describe(&self) -> String {
        format!(
            "{} (input {}, actions {}) {}",
            self.kind, self.input_dim, self.action_dim, self.config
        )
    }

    /// Errors with [`PolicyError::ArchitectureMismatch`] unless `found` (from a checkpoint) fits `self`.
    pub fn check_compatible(&self, found: &PolicySpec) -> PolicyResult<()> {
        if self.same_architecture(found) {
            Ok(())
        } else {
            Err(PolicyError::ArchitectureMismatch {
                expected: self.describe(),
                found: found.describe(),
            })
        }
    }

    /// Errors unless a checkpoint with spec `found`, made on another agent, loads into a policy with this spec:
    /// same kind and architecture settings; input width and action count may differ (the parameter layouts
    /// are compared when the parameters load).
    pub fn check_transferable(&self, found: &PolicySpec) -> PolicyResult<()> {
        if self.kind == found.kind && self.config == found.config {
            Ok(())
        } else {
            Err(PolicyError::ArchitectureMismatch {
                expected: self.describe(),
                found: found.describe(),
            })
        }
    }
}
