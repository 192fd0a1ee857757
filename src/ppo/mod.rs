//! Proximal policy optimisation over the vectorised environments.

pub mod config;
pub mod error;
pub mod gae;
pub mod loss;
pub mod normalize;
pub mod rollout;
pub mod schedule;
pub mod trainer;
pub mod update_step;

pub use error::{PpoError, PpoResult};
pub use loss::{
    normalize_advantages, ppo_loss, PpoLossConfig, PpoLossStats, PpoLossWorkspace, PpoMinibatch,
};
pub use trainer::{EvalResult, IterationMetrics, Trainer, TrainerState};
