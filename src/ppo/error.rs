//! Errors of the PPO layer.

use crate::envs::EnvError;
use crate::nn::NnError;
use crate::policy::PolicyError;

#[derive(Debug, thiserror::Error)]
pub enum PpoError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error(transparent)]
    Policy(#[from] PolicyError),
    #[error(transparent)]
    Nn(#[from] NnError),
    /// Training produced a NaN or infinity; the message says where. The last good checkpoint is untouched.
    #[error("non-finite value at iteration {iteration}: {what}")]
    NonFinite { iteration: u64, what: String },
    #[error("invalid PPO settings: {0}")]
    Config(String),
    /// A saved trainer state could not be decoded or does not fit this trainer.
    #[error("trainer state: {0}")]
    State(String),
}

pub type PpoResult<T> = Result<T, PpoError>;
