//! Environments: the paper's agents with their original task definitions, and a parallel vectorised wrapper.

pub mod centipede;
pub mod config;
pub mod core;
pub mod direction;
mod error;
pub mod gym;
pub mod models;
pub mod obs_groups;
pub mod observer;
pub mod registry;
mod spec;
pub mod task;
pub mod vec_env;

pub use error::{EnvError, EnvResult};
pub use obs_groups::{GroupKind, ObsGroups, ObsGroupsError};
pub use observer::{ObservedEnv, Observer};
pub use registry::{centipede_legs, make_env, EnvMaker, PAPER_ENVS};
pub use spec::{env_rng, Env, EnvRng, EnvSnapshot, EnvSpec, RewardTerms, StepInfo, Transition};
pub use vec_env::{thread_pool, EpisodeStats, SlotSnapshot, VecEnv, VecEnvSnapshot};
