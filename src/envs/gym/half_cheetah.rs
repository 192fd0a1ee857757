//! HalfCheetah (gym -v2 / gymnasium v4): run forward; never terminates.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::envs::core::{MujocoCore, Noise};
use crate::envs::error::EnvResult;
use crate::envs::models::load_model;
use crate::envs::spec::{EnvRng, RewardTerms};
use crate::envs::task::{Task, TaskEnv};
use crate::sim::Data;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HalfCheetahConfig {
    pub forward_reward_weight: f64,
    pub ctrl_cost_weight: f64,
    /// Uniform noise half-width on initial qpos; initial qvel gets this scale times N(0, 1).
    pub reset_noise_scale: f64,
    pub max_episode_steps: usize,
    /// Load this MJCF file instead of the built-in model.
    pub model: Option<PathBuf>,
}

impl Default for HalfCheetahConfig {
    fn default() -> Self {
        HalfCheetahConfig {
            forward_reward_weight: 1.0,
            ctrl_cost_weight: 0.1,
            reset_noise_scale: 0.1,
            max_episode_steps: 1000,
            model: None,
        }
    }
}

pub struct HalfCheetahTask {
    config: HalfCheetahConfig,
}

pub type HalfCheetah = TaskEnv<HalfCheetahTask>;

pub fn half_cheetah(config: HalfCheetahConfig) -> EnvResult<HalfCheetah> {
    let name = "half_cheetah";
    let (model, source) = load_model(name, "half_cheetah.xml", config.model.as_deref())?;
    let obs_dim = model.nq() - 1 + model.nv();
    let core = MujocoCore::new(name, model, source, 5, obs_dim, config.max_episode_steps)?;
    Ok(TaskEnv::from_parts(core, HalfCheetahTask { config }))
}

impl Task for HalfCheetahTask {
    fn observe(&self, data: &Data, obs: &mut [f64]) {
        let (qpos, qvel) = (data.qpos(), data.qvel());
        let (positions, velocities) = obs.split_at_mut(qpos.len() - 1);
        positions.copy_from_slice(&qpos[1..]);
        velocities.copy_from_slice(qvel);
    }

    fn reset(&mut self, core: &mut MujocoCore, rng: &mut EnvRng) -> EnvResult<()> {
        let scale = self.config.reset_noise_scale;
        core.reset_noisy(rng, scale, Noise::Normal(scale))
    }

    fn progress_point(&self, data: &Data) -> [f64; 2] {
        [data.qpos()[0], 0.0]
    }

    fn outcome(&self, core: &MujocoCore, x_velocity: f64) -> (RewardTerms, bool) {
        let c = &self.config;
        let terms = RewardTerms {
            forward: c.forward_reward_weight * x_velocity,
            alive: 0.0,
            ctrl_cost: c.ctrl_cost_weight * core.action_sq_norm(),
            contact_cost: 0.0,
        };
        (terms, false)
    }
}
