//! Proximal policy optimisation over the vectorised environments.

pub mod config;
pub mod loss;

pub use loss::{
    normalize_advantages, ppo_loss, PpoLossConfig, PpoLossStats, PpoLossWorkspace, PpoMinibatch,
};
