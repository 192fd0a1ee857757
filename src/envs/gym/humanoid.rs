//! Humanoid: walk forward without falling. Observation and healthy range as gym -v2 / gymnasium v4.
//!
//! The contact cost is off by default (`contact_cost_weight: 0`), as in gymnasium's v4 and as every -v2 run under
//! mujoco-py ≥ 2.0 experienced it (cfrc_ext was never filled, so the cost was zero). Setting it to 5e-7 gives the
//! -v2 definition as written, computed from real contact forces.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::envs::core::{healthy_outcome, MujocoCore, Noise};
use crate::envs::error::EnvResult;
use crate::envs::models::load_model;
use crate::envs::spec::{EnvRng, RewardTerms};
use crate::envs::task::{Task, TaskEnv};
use crate::sim::Data;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HumanoidConfig {
    pub forward_reward_weight: f64,
    pub ctrl_cost_weight: f64,
    /// Weight of ‖cfrc_ext‖²; 0 as in v4, 5e-7 for the written -v2 reward.
    pub contact_cost_weight: f64,
    /// Upper bound of the contact cost.
    pub contact_cost_max: f64,
    pub healthy_reward: f64,
    pub terminate_when_unhealthy: bool,
    /// Healthy while the root height `qpos[2]` is strictly inside this range.
    pub healthy_z_range: [f64; 2],
    /// Uniform noise half-width on initial qpos and qvel.
    pub reset_noise_scale: f64,
    pub max_episode_steps: usize,
    /// Load this MJCF file instead of the built-in model.
    pub model: Option<PathBuf>,
}

impl Default for HumanoidConfig {
    fn default() -> Self {
        HumanoidConfig {
            forward_reward_weight: 1.25,
            ctrl_cost_weight: 0.1,
            contact_cost_weight: 0.0,
            contact_cost_max: 10.0,
            healthy_reward: 5.0,
            terminate_when_unhealthy: true,
            healthy_z_range: [1.0, 2.0],
            reset_noise_scale: 1e-2,
            max_episode_steps: 1000,
            model: None,
        }
    }
}

pub struct HumanoidTask {
    config: HumanoidConfig,
    /// Body masses and their sum, for the centre of mass.
    body_mass: Vec<f64>,
    total_mass: f64,
}

pub type Humanoid = TaskEnv<HumanoidTask>;

pub fn humanoid(config: HumanoidConfig) -> EnvResult<Humanoid> {
    let name = "humanoid";
    let (model, source) = load_model(name, "humanoid.xml", config.model.as_deref())?;
    let nbody = model.nbody();
    let obs_dim = (model.nq() - 2) + model.nv() + 10 * nbody + 6 * nbody + model.nv() + 6 * nbody;
    let body_mass = model.body_mass().to_vec();
    let total_mass = body_mass.iter().sum();
    let core = MujocoCore::new(name, model, source, 5, obs_dim, config.max_episode_steps)?;
    Ok(TaskEnv::from_parts(
        core,
        HumanoidTask {
            config,
            body_mass,
            total_mass,
        },
    ))
}

impl Task for HumanoidTask {
    fn observe(&self, data: &Data, obs: &mut [f64]) {
        let qpos = &data.qpos()[2..];
        let parts = [
            qpos,
            data.qvel(),
            data.cinert(),
            data.cvel(),
            data.qfrc_actuator(),
            data.cfrc_ext(),
        ];
        let mut offset = 0;
        for part in parts {
            obs[offset..offset + part.len()].copy_from_slice(part);
            offset += part.len();
        }
    }

    fn reset(&mut self, core: &mut MujocoCore, rng: &mut EnvRng) -> EnvResult<()> {
        let scale = self.config.reset_noise_scale;
        core.reset_noisy(rng, scale, Noise::Uniform(scale))
    }

    /// x of the whole body's centre of mass (body COMs `xipos` weighted by mass).
    fn progress_x(&self, data: &Data) -> f64 {
        let xipos = data.xipos();
        let moment: f64 = self
            .body_mass
            .iter()
            .enumerate()
            .map(|(b, m)| m * xipos[3 * b])
            .sum();
        moment / self.total_mass
    }

    fn outcome(&self, core: &MujocoCore, x_velocity: f64) -> (RewardTerms, bool) {
        let c = &self.config;
        let z = core.data.qpos()[2];
        let healthy = c.healthy_z_range[0] < z && z < c.healthy_z_range[1];
        let contact: f64 = core.data.cfrc_ext().iter().map(|f| f * f).sum();
        let (alive, terminated) =
            healthy_outcome(healthy, c.terminate_when_unhealthy, c.healthy_reward);
        let terms = RewardTerms {
            forward: c.forward_reward_weight * x_velocity,
            alive,
            ctrl_cost: c.ctrl_cost_weight * core.action_sq_norm(),
            contact_cost: (c.contact_cost_weight * contact).min(c.contact_cost_max),
        };
        (terms, terminated)
    }
}
