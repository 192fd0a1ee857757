//! CentipedeN-v1 (docs/sources.md §3, NerveNet's `centipede_env.py`): walk along +x without tipping over or turning
//! sideways. With a target direction (`envs::direction`): walk along d, and do not turn away from the initial
//! facing.

use std::path::PathBuf;
use std::sync::Arc;

use nalgebra::{Quaternion, UnitQuaternion};
use serde::{Deserialize, Serialize};

use super::generator::{centipede_xml, committed_model_path};
use crate::envs::core::{normal, uniform, write_clipped, MujocoCore};
use crate::envs::direction::{
    turn_free_root, DirectionMode, DirectionSettings, DirectionState, InitialYaw, TaskDirection,
};
use crate::envs::error::{EnvError, EnvResult};
use crate::envs::spec::{EnvRng, RewardTerms};
use crate::envs::task::{Task, TaskEnv};
use crate::sim::{Data, JointType, Model, ObjectKind};

/// Task settings; the defaults are docs/sources.md §3's values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CentipedeConfig {
    /// Weight of the forward velocity of the last torso segment.
    pub forward_reward_weight: f64,
    /// Control cost weight on ‖a‖² (of the action after clipping to the control range).
    pub ctrl_cost_weight: f64,
    /// Contact cost weight on Σ clip(cfrc_ext)² over all bodies.
    pub contact_cost_weight: f64,
    /// Multiply both cost weights by 4 / legs, as NerveNet does: ‖a‖² grows with the number of actuators, and the
    /// scaling keeps a longer centipede's total cost comparable to CentipedeFour's.
    pub scale_costs_by_legs: bool,
    /// Reward paid on every step (NerveNet's `survive_reward`), also on the one that terminates.
    pub alive_reward: f64,
    /// Healthy while every torso sphere's centre height is strictly inside this range.
    pub healthy_z_range: [f64; 2],
    /// Healthy while consecutive torso spheres are strictly closer than this in y (a turned body fails it). With
    /// an `initial_yaw`, "y" is taken across the body's initial facing: the body must not turn away from where it
    /// started.
    pub max_torso_y_offset: f64,
    /// End the episode when the state is unhealthy (non-finite, too low or high, turned).
    pub terminate_when_unhealthy: bool,
    /// `cfrc_ext` is clipped to ± this value in the observation and the contact cost.
    pub contact_force_clip: f64,
    pub frame_skip: usize,
    pub max_episode_steps: usize,
    /// Every ankle starts at this angle (degrees) before noise. The ankles are limited to 30..100 degrees; qpos0
    /// (0, where NerveNet started them) would put them outside their range.
    pub ankle_init_deg: f64,
    /// Half-width of the uniform noise added to every initial qpos entry (the root quaternion is renormalised).
    pub reset_qpos_noise: f64,
    /// Scale of the normal noise of the initial qvel: `reset_qvel_noise · N(0, 1)`.
    pub reset_qvel_noise: f64,
    /// Initial states are redrawn until healthy, at most this many times.
    pub max_reset_attempts: usize,
    /// Load this MJCF file instead of the generated model. It must have NerveNet's names: a free root joint
    /// first, bodies `torso_k` and geoms `torsoGeom_k` for every segment, and joints `ankle_i` for every leg.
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

impl Default for CentipedeConfig {
    fn default() -> CentipedeConfig {
        CentipedeConfig {
            forward_reward_weight: 1.0,
            ctrl_cost_weight: 0.5,
            contact_cost_weight: 0.5e-3,
            scale_costs_by_legs: true,
            alive_reward: 1.0,
            healthy_z_range: [0.35, 1.15],
            max_torso_y_offset: 0.45,
            terminate_when_unhealthy: true,
            contact_force_clip: 1.0,
            frame_skip: 5,
            max_episode_steps: 1000,
            ankle_init_deg: 60.0,
            reset_qpos_noise: 0.1,
            reset_qvel_noise: 0.1,
            max_reset_attempts: 100,
            model: None,
            direction: DirectionMode::Fixed,
            heading_deg: 0.0,
            initial_yaw: InitialYaw::Zero,
            observe_direction: None,
        }
    }
}

impl CentipedeConfig {
    fn direction_settings(&self) -> DirectionSettings {
        DirectionSettings {
            direction: self.direction,
            heading_deg: self.heading_deg,
            initial_yaw: self.initial_yaw,
            observe_direction: self.observe_direction,
        }
    }

    /// Rejects settings no episode could run with (the messages name the key).
    fn validate(&self, env: &str) -> EnvResult<()> {
        let problem = |message: String| {
            Err(EnvError::Config {
                env: env.to_string(),
                message,
            })
        };
        let finite = [
            ("forward_reward_weight", self.forward_reward_weight),
            ("ctrl_cost_weight", self.ctrl_cost_weight),
            ("contact_cost_weight", self.contact_cost_weight),
            ("alive_reward", self.alive_reward),
            ("ankle_init_deg", self.ankle_init_deg),
        ];
        if let Some((key, value)) = finite.iter().find(|(_, v)| !v.is_finite()) {
            return problem(format!("{key} must be finite, got {value}"));
        }
        let noise = [
            ("reset_qpos_noise", self.reset_qpos_noise),
            ("reset_qvel_noise", self.reset_qvel_noise),
        ];
        if let Some((key, value)) = noise.iter().find(|(_, v)| !(v.is_finite() && *v >= 0.0)) {
            return problem(format!("{key} must be finite and >= 0, got {value}"));
        }
        let [lo, hi] = self.healthy_z_range;
        if lo.is_nan() || hi.is_nan() || lo >= hi {
            return problem(format!(
                "healthy_z_range must be [low, high] with low < high, got [{lo}, {hi}]"
            ));
        }
        if self.max_torso_y_offset.is_nan() || self.max_torso_y_offset <= 0.0 {
            return problem(format!(
                "max_torso_y_offset must be > 0, got {}",
                self.max_torso_y_offset
            ));
        }
        if self.contact_force_clip.is_nan() || self.contact_force_clip <= 0.0 {
            return problem(format!(
                "contact_force_clip must be > 0, got {}",
                self.contact_force_clip
            ));
        }
        let counts = [
            ("frame_skip", self.frame_skip),
            ("max_episode_steps", self.max_episode_steps),
            ("max_reset_attempts", self.max_reset_attempts),
        ];
        if let Some((key, _)) = counts.iter().find(|(_, n)| *n == 0) {
            return problem(format!("{key} must be at least 1"));
        }
        Ok(())
    }
}

/// The registry name of CentipedeN: `centipede_four`, `centipede_six` and `centipede_ten` for the paper's three,
/// `centipede_<N>` for any other leg count.
pub fn env_name(legs: usize) -> String {
    match legs {
        4 => "centipede_four".into(),
        6 => "centipede_six".into(),
        10 => "centipede_ten".into(),
        _ => format!("centipede_{legs}"),
    }
}

/// CentipedeN-v1. Observation: `qpos[2..]`, `qvel`, then `clip(cfrc_ext)` of every body (world included), 6 per
/// body, then (cos, sin) of the heading when observed. Reward: velocity of the last torso along the task direction
/// (+x by default) + alive − control cost − contact cost.
pub type CentipedeEnv = TaskEnv<CentipedeTask>;

/// The Centipede task: where its parts are in the model, and its settings.
pub struct CentipedeTask {
    config: CentipedeConfig,
    legs: usize,
    /// Body `torso_{segments − 1}`: its `xpos` x is the progress measure.
    track_body: usize,
    /// Geoms `torsoGeom_k` in segment order, for the height and heading checks.
    torso_geoms: Vec<usize>,
    /// qpos addresses of the ankle joints, and of the root quaternion (w, x, y, z).
    ankle_qpos: Vec<usize>,
    root_quat: usize,
    /// qpos and dof addresses of the free root joint.
    root_qpos: usize,
    root_dof: usize,
    direction: TaskDirection,
    /// Cost weights after the optional 4 / legs scaling.
    ctrl_weight: f64,
    contact_weight: f64,
    /// Draws of the initial state, kept so that resets do not allocate.
    scratch_qpos: Vec<f64>,
    scratch_qvel: Vec<f64>,
    reset_attempts: usize,
}

/// Loads the configured file, or generates the model; returns it with its source description.
fn load(legs: usize, config: &CentipedeConfig) -> EnvResult<(Arc<Model>, String)> {
    if let Some(path) = &config.model {
        return Ok((
            Arc::new(Model::from_xml_path(path)?),
            path.display().to_string(),
        ));
    }
    let xml = centipede_xml(legs)?;
    let source = match committed_model_path(legs) {
        Some(path) => path.to_string(),
        None => format!("generated: centipede --legs {legs}"),
    };
    Ok((Arc::new(Model::from_xml_str(&xml)?), source))
}

impl TaskEnv<CentipedeTask> {
    /// Builds CentipedeN with `legs` legs. Without `config.model` the leg count must be even and at least 2 (the
    /// generator's rule); a user's model may have any count ≥ 1, its torso count being ⌈legs / 2⌉ as in NerveNet.
    pub fn new(legs: usize, config: CentipedeConfig) -> EnvResult<CentipedeEnv> {
        let name = env_name(legs);
        if legs == 0 {
            return Err(EnvError::Config {
                env: name,
                message: "a centipede needs at least one leg, got 0".into(),
            });
        }
        config.validate(&name)?;
        let direction = TaskDirection::new(&name, &config.direction_settings())?;
        let (model, source) = load(legs, &config)?;
        let layout = Layout::find(&name, &model, legs)?;
        layout.check_ankle_angle(&name, &model, config.ankle_init_deg)?;

        let obs_dim = model.nq() - 2 + model.nv() + 6 * model.nbody() + direction.obs_extra();
        let mut core = MujocoCore::new(
            &name,
            model,
            source,
            config.frame_skip,
            obs_dim,
            config.max_episode_steps,
        )?;
        core.spec.observes_direction = direction.observed();
        let ankle = config.ankle_init_deg.to_radians();
        for &adr in &layout.ankle_qpos {
            core.init_qpos[adr] = ankle;
        }
        // Show the initial pose (without noise) until the first reset.
        let (qpos, qvel) = (core.init_qpos.clone(), core.init_qvel.clone());
        core.set_state(&qpos, &qvel)?;

        let scale = if config.scale_costs_by_legs {
            4.0 / legs as f64
        } else {
            1.0
        };
        let task = CentipedeTask {
            ctrl_weight: config.ctrl_cost_weight * scale,
            contact_weight: config.contact_cost_weight * scale,
            scratch_qpos: qpos,
            scratch_qvel: qvel,
            config,
            legs,
            track_body: layout.track_body,
            torso_geoms: layout.torso_geoms,
            ankle_qpos: layout.ankle_qpos,
            root_quat: layout.root_quat,
            root_qpos: layout.root_qpos,
            root_dof: layout.root_dof,
            direction,
            reset_attempts: 0,
        };
        Ok(TaskEnv::from_parts(core, task))
    }

    pub fn config(&self) -> &CentipedeConfig {
        &self.task.config
    }

    pub fn legs(&self) -> usize {
        self.task.legs
    }

    /// Torso segments: ⌈legs / 2⌉.
    pub fn segments(&self) -> usize {
        self.task.torso_geoms.len()
    }

    /// Id of the body whose x position measures progress (`torso_{segments − 1}`).
    pub fn track_body(&self) -> usize {
        self.task.track_body
    }

    /// Ids of the torso sphere geoms, front segment first.
    pub fn torso_geoms(&self) -> &[usize] {
        &self.task.torso_geoms
    }

    /// qpos addresses of the ankle joints, leg 0 first.
    pub fn ankle_qpos(&self) -> &[usize] {
        &self.task.ankle_qpos
    }

    /// The state the reset noise is added to: qpos0 with the ankles at `ankle_init_deg`.
    pub fn init_qpos(&self) -> &[f64] {
        &self.core.init_qpos
    }

    /// How many draws the last reset needed (0 before the first reset).
    pub fn reset_attempts(&self) -> usize {
        self.task.reset_attempts
    }

    /// Whether the current state is healthy (see [`CentipedeTask::is_healthy`]).
    pub fn is_healthy(&self) -> bool {
        self.task.is_healthy(&self.core.data)
    }
}

impl CentipedeTask {
    /// Whether the current state is healthy: finite, every torso sphere's height inside `healthy_z_range`, and
    /// consecutive spheres less than `max_torso_y_offset` apart in y (across the initial facing). Positions are those MuJoCo computed last
    /// (inside the final step's last stage), as NerveNet read them.
    pub fn is_healthy(&self, data: &Data) -> bool {
        if !(data.qpos().iter().all(|q| q.is_finite()) && data.qvel().iter().all(|v| v.is_finite()))
        {
            return false;
        }
        let xpos = data.geom_xpos();
        let [low, high] = self.config.healthy_z_range;
        let heights_ok = self.torso_geoms.iter().all(|&g| {
            let z = xpos[3 * g + 2];
            low < z && z < high
        });
        // A NaN offset fails the comparison, so it counts as unhealthy.
        let heading_ok = self.torso_geoms.windows(2).all(|pair| {
            let offset = [
                xpos[3 * pair[0]] - xpos[3 * pair[1]],
                xpos[3 * pair[0] + 1] - xpos[3 * pair[1] + 1],
            ];
            self.direction.across_initial_facing(offset).abs() < self.config.max_torso_y_offset
        });
        heights_ok && heading_ok
    }

    fn write_observation(&self, data: &Data, obs: &mut [f64]) {
        let (qpos, qvel) = (data.qpos(), data.qvel());
        let (positions, rest) = obs.split_at_mut(qpos.len() - 2);
        let (velocities, rest) = rest.split_at_mut(qvel.len());
        let (forces, direction) = rest.split_at_mut(data.cfrc_ext().len());
        positions.copy_from_slice(&qpos[2..]);
        velocities.copy_from_slice(qvel);
        write_clipped(forces, data.cfrc_ext(), self.config.contact_force_clip);
        self.direction.write_observation(direction);
    }

    fn contact_sq_sum(&self, data: &Data) -> f64 {
        let clip = self.config.contact_force_clip;
        data.cfrc_ext()
            .iter()
            .map(|f| f.clamp(-clip, clip).powi(2))
            .sum()
    }

    /// Draws one initial state into the scratch buffers: qpos first, then qvel, from the same stream; then turns
    /// it by `yaw` about the vertical through the root, if given.
    fn draw_initial_state(&mut self, core: &MujocoCore, rng: &mut EnvRng, yaw: Option<f64>) {
        let (qpos_noise, qvel_noise) = (self.config.reset_qpos_noise, self.config.reset_qvel_noise);
        for (q, init) in self.scratch_qpos.iter_mut().zip(&core.init_qpos) {
            *q = init + uniform(rng, qpos_noise);
        }
        // The noise leaves the root quaternion off the unit sphere; MuJoCo would normalise it silently in
        // mj_forward, so do it here and keep qpos consistent with what is simulated.
        let q = &mut self.scratch_qpos[self.root_quat..self.root_quat + 4];
        // MuJoCo's order (w, x, y, z) is Quaternion::new's.
        if let Some(unit) = UnitQuaternion::try_new(Quaternion::new(q[0], q[1], q[2], q[3]), 0.0) {
            q.copy_from_slice(&[unit.w, unit.i, unit.j, unit.k]);
        }
        for (v, init) in self.scratch_qvel.iter_mut().zip(&core.init_qvel) {
            *v = init + qvel_noise * normal(rng);
        }
        if let Some(yaw) = yaw {
            turn_free_root(
                &mut self.scratch_qpos,
                &mut self.scratch_qvel,
                self.root_qpos,
                self.root_dof,
                yaw,
            );
        }
    }
}

impl Task for CentipedeTask {
    fn observe(&self, data: &Data, obs: &mut [f64]) {
        self.write_observation(data, obs);
    }

    /// Draws the episode's heading and yaw (when random), then redraws the state until it is healthy, at most
    /// `max_reset_attempts` times.
    fn reset(&mut self, core: &mut MujocoCore, rng: &mut EnvRng) -> EnvResult<()> {
        let yaw = self.direction.start_episode(rng);
        for attempt in 1..=self.config.max_reset_attempts {
            self.draw_initial_state(core, rng, yaw);
            core.set_state(&self.scratch_qpos, &self.scratch_qvel)?;
            if self.is_healthy(&core.data) {
                self.reset_attempts = attempt;
                return Ok(());
            }
        }
        Err(EnvError::ResetFailed {
            env: core.spec.name.clone(),
            attempts: self.config.max_reset_attempts,
        })
    }

    fn progress_point(&self, data: &Data) -> [f64; 2] {
        let xpos = data.xpos();
        [xpos[3 * self.track_body], xpos[3 * self.track_body + 1]]
    }

    fn direction(&self) -> Option<&TaskDirection> {
        Some(&self.direction)
    }

    fn restore_direction(&mut self, state: DirectionState) {
        self.direction.restore(state);
    }

    fn outcome(&self, core: &MujocoCore, forward_velocity: f64) -> (RewardTerms, bool) {
        let terms = RewardTerms {
            forward: self.config.forward_reward_weight * forward_velocity,
            alive: self.config.alive_reward,
            ctrl_cost: self.ctrl_weight * core.action_sq_norm(),
            contact_cost: self.contact_weight * self.contact_sq_sum(&core.data),
        };
        (
            terms,
            self.config.terminate_when_unhealthy && !self.is_healthy(&core.data),
        )
    }
}

/// Where the task's named parts are in a model, found once so that steps look nothing up.
struct Layout {
    track_body: usize,
    torso_geoms: Vec<usize>,
    ankle_qpos: Vec<usize>,
    ankle_joints: Vec<usize>,
    root_quat: usize,
    root_qpos: usize,
    root_dof: usize,
}

impl Layout {
    fn find(env: &str, model: &Model, legs: usize) -> EnvResult<Layout> {
        let missing = |message: String| EnvError::Model {
            env: env.to_string(),
            message,
        };
        if model.njnt() == 0 || model.joint_type(0) != JointType::Free {
            return Err(missing(
                "the first joint must be the free root joint of torso_0".into(),
            ));
        }
        let segments = legs.div_ceil(2);
        let lookup = |kind: ObjectKind, label: &str, name: String| {
            model.id(kind, &name).map_err(|_| {
                missing(format!(
                    "a {legs}-legged centipede needs a {label} named {name:?}"
                ))
            })
        };
        let torso_geoms = (0..segments)
            .map(|k| lookup(ObjectKind::Geom, "geom", format!("torsoGeom_{k}")))
            .collect::<EnvResult<Vec<_>>>()?;
        let track_body = lookup(ObjectKind::Body, "body", format!("torso_{}", segments - 1))?;
        let ankle_joints = (0..legs)
            .map(|i| lookup(ObjectKind::Joint, "joint", format!("ankle_{i}")))
            .collect::<EnvResult<Vec<_>>>()?;
        if let Some(&j) = ankle_joints
            .iter()
            .find(|&&j| model.joint_type(j) != JointType::Hinge)
        {
            return Err(missing(format!(
                "joint {:?} must be a hinge",
                model.name(ObjectKind::Joint, j)
            )));
        }
        let qposadr = model.jnt_qposadr();
        let ankle_qpos = ankle_joints.iter().map(|&j| qposadr[j] as usize).collect();
        Ok(Layout {
            track_body,
            torso_geoms,
            ankle_qpos,
            ankle_joints,
            root_quat: qposadr[0] as usize + 3,
            root_qpos: qposadr[0] as usize,
            root_dof: model.jnt_dofadr()[0] as usize,
        })
    }

    /// The configured start angle must lie inside every limited ankle's range, or the limits would kick the legs
    /// on the first step (NerveNet's start at 0 did).
    fn check_ankle_angle(&self, env: &str, model: &Model, degrees: f64) -> EnvResult<()> {
        let (limited, range) = (model.jnt_limited(), model.jnt_range());
        let angle = degrees.to_radians();
        for &j in &self.ankle_joints {
            let (lo, hi) = (range[2 * j], range[2 * j + 1]);
            if limited[j] != 0 && !(lo <= angle && angle <= hi) {
                return Err(EnvError::Config {
                    env: env.to_string(),
                    message: format!(
                        "ankle_init_deg {degrees} is outside joint {}'s range {:.1}..{:.1} degrees",
                        model.name(ObjectKind::Joint, j).unwrap_or("?"),
                        lo.to_degrees(),
                        hi.to_degrees()
                    ),
                });
            }
        }
        Ok(())
    }
}
