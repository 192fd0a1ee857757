//! Hopper and Walker2d (gym -v2 / gymnasium v4): planar walkers rewarded for forward speed while healthy.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::envs::core::{healthy_outcome, write_clipped, MujocoCore, Noise};
use crate::envs::error::EnvResult;
use crate::envs::models::load_model;
use crate::envs::spec::{EnvRng, RewardTerms};
use crate::envs::task::{Task, TaskEnv};
use crate::sim::Data;

/// Task settings of a planar walker; `hopper()` and `walker2d()` give the original values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanarConfig {
    pub forward_reward_weight: f64,
    pub ctrl_cost_weight: f64,
    pub healthy_reward: f64,
    pub terminate_when_unhealthy: bool,
    /// Healthy while `healthy_z_min < qpos[1]` and, if set, `qpos[1] < healthy_z_max`.
    pub healthy_z_min: f64,
    pub healthy_z_max: Option<f64>,
    /// Healthy while the torso angle `qpos[2]` is strictly inside this range.
    pub healthy_angle_range: [f64; 2],
    /// If set, healthy only while every entry of `(qpos, qvel)[2..]` is strictly inside this range.
    pub healthy_state_range: Option<[f64; 2]>,
    /// Uniform noise half-width on initial qpos and qvel.
    pub reset_noise_scale: f64,
    /// Velocities in the observation are clipped to ± this value.
    pub obs_velocity_clip: f64,
    pub max_episode_steps: usize,
    /// Load this MJCF file instead of the built-in model.
    pub model: Option<PathBuf>,
}

impl PlanarConfig {
    pub fn hopper() -> PlanarConfig {
        PlanarConfig {
            forward_reward_weight: 1.0,
            ctrl_cost_weight: 1e-3,
            healthy_reward: 1.0,
            terminate_when_unhealthy: true,
            healthy_z_min: 0.7,
            healthy_z_max: None,
            healthy_angle_range: [-0.2, 0.2],
            healthy_state_range: Some([-100.0, 100.0]),
            reset_noise_scale: 5e-3,
            obs_velocity_clip: 10.0,
            max_episode_steps: 1000,
            model: None,
        }
    }

    pub fn walker2d() -> PlanarConfig {
        PlanarConfig {
            healthy_z_min: 0.8,
            healthy_z_max: Some(2.0),
            healthy_angle_range: [-1.0, 1.0],
            healthy_state_range: None,
            ..PlanarConfig::hopper()
        }
    }
}

/// A planar walker: the root has slide x, slide z and hinge y joints; everything else is actuated.
pub struct PlanarTask {
    config: PlanarConfig,
}

/// Hopper or Walker2d.
pub type PlanarWalker = TaskEnv<PlanarTask>;

/// Builds Hopper.
pub fn hopper(config: PlanarConfig) -> EnvResult<PlanarWalker> {
    planar("hopper", "hopper.xml", config)
}

/// Builds Walker2d.
pub fn walker2d(config: PlanarConfig) -> EnvResult<PlanarWalker> {
    planar("walker2d", "walker2d.xml", config)
}

fn planar(name: &str, builtin: &str, config: PlanarConfig) -> EnvResult<PlanarWalker> {
    let (model, source) = load_model(name, builtin, config.model.as_deref())?;
    let obs_dim = model.nq() - 1 + model.nv();
    let core = MujocoCore::new(name, model, source, 4, obs_dim, config.max_episode_steps)?;
    Ok(TaskEnv::from_parts(core, PlanarTask { config }))
}

impl PlanarTask {
    fn is_healthy(&self, data: &Data) -> bool {
        let c = &self.config;
        let (qpos, qvel) = (data.qpos(), data.qvel());
        let (z, angle) = (qpos[1], qpos[2]);
        let z_ok = c.healthy_z_min < z && c.healthy_z_max.is_none_or(|max| z < max);
        let angle_ok = c.healthy_angle_range[0] < angle && angle < c.healthy_angle_range[1];
        let state_ok = c
            .healthy_state_range
            .is_none_or(|[lo, hi]| qpos[2..].iter().chain(qvel).all(|&s| lo < s && s < hi));
        z_ok && angle_ok && state_ok
    }
}

impl Task for PlanarTask {
    fn observe(&self, data: &Data, obs: &mut [f64]) {
        let (qpos, qvel) = (data.qpos(), data.qvel());
        let (positions, velocities) = obs.split_at_mut(qpos.len() - 1);
        positions.copy_from_slice(&qpos[1..]);
        write_clipped(velocities, qvel, self.config.obs_velocity_clip);
    }

    fn reset(&mut self, core: &mut MujocoCore, rng: &mut EnvRng) -> EnvResult<()> {
        let scale = self.config.reset_noise_scale;
        core.reset_noisy(rng, scale, Noise::Uniform(scale))
    }

    fn progress_point(&self, data: &Data) -> [f64; 2] {
        [data.qpos()[0], 0.0]
    }

    fn outcome(&self, core: &MujocoCore, x_velocity: f64) -> (RewardTerms, bool) {
        let c = &self.config;
        let healthy = self.is_healthy(&core.data);
        let (alive, terminated) =
            healthy_outcome(healthy, c.terminate_when_unhealthy, c.healthy_reward);
        let terms = RewardTerms {
            forward: c.forward_reward_weight * x_velocity,
            alive,
            ctrl_cost: c.ctrl_cost_weight * core.action_sq_norm(),
            contact_cost: 0.0,
        };
        (terms, terminated)
    }
}
