//! CoordiGraph-rs: subequivariant graph policies for coordinated motion control on MuJoCo agents.
//!
//! Layers, each depending only on those before it: [`sim`] (safe MuJoCo) → [`envs`] (agents and their tasks,
//! observers) → [`graph`] (morphology graphs and their per-node features) → [`nn`] (faer layers with hand-written
//! backward passes, Adam; depends on no other module) → [`policy`] → [`ppo`] → [`run`] (one training run: config,
//! run directory, checkpoints, metrics, the training loop) → [`report`] (tables, statistics, curves and figures
//! from finished runs) → [`sweep`] (many runs, locally or on Slurm) → [`regress`] (reward regression, a sweep of
//! fixed cells against reference values) → [`cli`].
//!
//! `unsafe` is denied everywhere but in [`sim`], the one layer that calls into MuJoCo's C library.

#![deny(unsafe_code)]

pub mod cli;
pub mod envs;
pub mod error_chain;
pub mod graph;
pub mod nn;
pub mod policy;
pub mod ppo;
pub mod regress;
pub mod report;
pub mod run;
#[allow(unsafe_code)]
pub mod sim;
pub mod sweep;

/// Build facts embedded by `build.rs`.
pub mod build_info {
    /// Git commit the binary was built from ("unknown" outside a checkout).
    pub const GIT_COMMIT: &str = env!("COORDIGRAPH_GIT_COMMIT");
    /// `mjVERSION_HEADER` of the MuJoCo headers used at build time.
    pub const MUJOCO_HEADER_VERSION: &str = env!("COORDIGRAPH_MUJOCO_VERSION");
}
