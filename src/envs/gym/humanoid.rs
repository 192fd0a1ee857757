//! Humanoid: walk forward without falling. Observation and healthy range as gym -v2 / gymnasium v4.
//!
//! The contact cost is off by default (`contact_cost_weight: 0`), as in gymnasium's v4 and as every -v2 run under
//! mujoco-py ≥ 2.0 experienced it (cfrc_ext was never filled, so the cost was zero). Setting it to 5e-7 gives the
//! -v2 definition as written, computed from real contact forces.
//!
//! With a target direction (`envs::direction`), the forward term is the centre of mass's velocity along d and the
//! observation may end with d; termination (the root height) does not depend on the heading.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::envs::core::{healthy_outcome, MujocoCore, Noise};
use crate::envs::direction::{
    DirectionMode, DirectionSettings, DirectionState, InitialYaw, TaskDirection,
};
use crate::envs::error::{EnvError, EnvResult};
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
    /// `fixed` (`heading_deg` every episode) or `random` (a heading per episode); see `envs::direction`.
    pub direction: DirectionMode,
    /// The target heading in degrees from +x towards +y when `direction` is `fixed`.
    pub heading_deg: f64,
    /// How the body starts turned: `zero` (facing +x), `match` (the heading) or `random`.
    pub initial_yaw: InitialYaw,
    /// Whether the observation ends with (cos, sin) of the heading; null: when `direction` is `random`.
    pub observe_direction: Option<bool>,
}

impl HumanoidConfig {
    fn direction_settings(&self) -> DirectionSettings {
        DirectionSettings {
            direction: self.direction,
            heading_deg: self.heading_deg,
            initial_yaw: self.initial_yaw,
            observe_direction: self.observe_direction,
        }
    }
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
            direction: DirectionMode::Fixed,
            heading_deg: 0.0,
            initial_yaw: InitialYaw::Zero,
            observe_direction: None,
        }
    }
}

pub struct HumanoidTask {
    config: HumanoidConfig,
    /// Body masses and their sum, for the centre of mass.
    body_mass: Vec<f64>,
    total_mass: f64,
    direction: TaskDirection,
}

pub type Humanoid = TaskEnv<HumanoidTask>;

pub fn humanoid(config: HumanoidConfig) -> EnvResult<Humanoid> {
    let name = "humanoid";
    let (model, source) = load_model(name, "humanoid.xml", config.model.as_deref())?;
    let direction = TaskDirection::new(name, &config.direction_settings())?;
    if config.initial_yaw != InitialYaw::Zero
        && (model.njnt() == 0 || model.joint_type(0) != crate::sim::JointType::Free)
    {
        return Err(EnvError::Config {
            env: name.to_string(),
            message: "initial_yaw turns the body about its root, which needs a free first joint; this model \
                      has none"
                .into(),
        });
    }
    let nbody = model.nbody();
    let obs_dim = (model.nq() - 2)
        + model.nv()
        + 10 * nbody
        + 6 * nbody
        + model.nv()
        + 6 * nbody
        + direction.obs_extra();
    let body_mass = model.body_mass().to_vec();
    let total_mass = body_mass.iter().sum();
    let mut core = MujocoCore::new(name, model, source, 5, obs_dim, config.max_episode_steps)?;
    core.spec.observes_direction = direction.observed();
    Ok(TaskEnv::from_parts(
        core,
        HumanoidTask {
            config,
            body_mass,
            total_mass,
            direction,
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
        self.direction.write_observation(&mut obs[offset..]);
    }

    /// Draws the episode's heading and yaw (when random), then the noisy state, turned by the yaw if any.
    fn reset(&mut self, core: &mut MujocoCore, rng: &mut EnvRng) -> EnvResult<()> {
        let yaw = self.direction.start_episode(rng);
        let scale = self.config.reset_noise_scale;
        core.reset_noisy_turned(rng, scale, Noise::Uniform(scale), yaw)
    }

    /// x and y of the whole body's centre of mass (body COMs `xipos` weighted by mass).
    fn progress_point(&self, data: &Data) -> [f64; 2] {
        let xipos = data.xipos();
        let moment = |axis: usize| -> f64 {
            self.body_mass
                .iter()
                .enumerate()
                .map(|(b, m)| m * xipos[3 * b + axis])
                .sum()
        };
        [moment(0) / self.total_mass, moment(1) / self.total_mass]
    }

    fn direction(&self) -> Option<&TaskDirection> {
        Some(&self.direction)
    }

    fn restore_direction(&mut self, state: DirectionState) {
        self.direction.restore(state);
    }

    fn outcome(&self, core: &MujocoCore, forward_velocity: f64) -> (RewardTerms, bool) {
        let c = &self.config;
        let z = core.data.qpos()[2];
        let healthy = c.healthy_z_range[0] < z && z < c.healthy_z_range[1];
        let contact: f64 = core.data.cfrc_ext().iter().map(|f| f * f).sum();
        let (alive, terminated) =
            healthy_outcome(healthy, c.terminate_when_unhealthy, c.healthy_reward);
        let terms = RewardTerms {
            forward: c.forward_reward_weight * forward_velocity,
            alive,
            ctrl_cost: c.ctrl_cost_weight * core.action_sq_norm(),
            contact_cost: (c.contact_cost_weight * contact).min(c.contact_cost_max),
        };
        (terms, terminated)
    }
}
