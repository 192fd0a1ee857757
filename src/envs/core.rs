//! What every MuJoCo task shares: the simulator, action checks and clipping, frame skipping and the step counter.

use std::sync::Arc;

use rand::Rng;
use rand_distr::StandardNormal;

use super::direction::turn_free_root;
use super::error::{EnvError, EnvResult};
use super::spec::{EnvRng, EnvSnapshot, EnvSpec};
use crate::sim::{Data, Model};

/// Owns one simulator instance and the bookkeeping around it; tasks add observation, reward and termination.
pub struct MujocoCore {
    pub spec: EnvSpec,
    pub data: Data,
    /// The last applied (clipped) action, reused as the control buffer.
    pub action: Vec<f64>,
    elapsed: usize,
    /// The centre of the initial-state distribution (`qpos0` and zero velocity unless a task changes them).
    pub init_qpos: Vec<f64>,
    pub init_qvel: Vec<f64>,
    /// Scratch for drawn initial states, so resets allocate nothing.
    scratch_qpos: Vec<f64>,
    scratch_qvel: Vec<f64>,
}

impl MujocoCore {
    /// Builds the core: spec facts derived from the model, `obs_dim` from the task.
    pub fn new(
        name: &str,
        model: Arc<Model>,
        model_source: String,
        frame_skip: usize,
        obs_dim: usize,
        max_episode_steps: usize,
    ) -> EnvResult<MujocoCore> {
        let nu = model.nu();
        let range = model.actuator_ctrlrange();
        let limited = model.actuator_ctrllimited();
        let bound = |a: usize, side: usize| {
            if limited[a] != 0 {
                range[2 * a + side]
            } else if side == 0 {
                f64::NEG_INFINITY
            } else {
                f64::INFINITY
            }
        };
        let spec = EnvSpec {
            name: name.to_string(),
            obs_dim,
            action_dim: nu,
            dt: model.timestep() * frame_skip as f64,
            frame_skip,
            max_episode_steps,
            action_low: (0..nu).map(|a| bound(a, 0)).collect(),
            action_high: (0..nu).map(|a| bound(a, 1)).collect(),
            model_source,
            observes_direction: false,
            obs_groups: None,
        };
        let init_qpos = model.qpos0().to_vec();
        let init_qvel = vec![0.0; model.nv()];
        let data = Data::new(model)?;
        Ok(MujocoCore {
            spec,
            data,
            action: vec![0.0; nu],
            elapsed: 0,
            scratch_qpos: init_qpos.clone(),
            scratch_qvel: init_qvel.clone(),
            init_qpos,
            init_qvel,
        })
    }

    pub fn model(&self) -> &Arc<Model> {
        self.data.model()
    }

    pub fn elapsed(&self) -> usize {
        self.elapsed
    }

    /// Checks the observation buffer's length.
    pub fn check_obs(&self, obs: &[f64]) -> EnvResult<()> {
        if obs.len() == self.spec.obs_dim {
            Ok(())
        } else {
            Err(EnvError::ObservationLength {
                env: self.spec.name.clone(),
                expected: self.spec.obs_dim,
                got: obs.len(),
            })
        }
    }

    /// Validates `action`, clips it into the control range and stores it as the control.
    fn apply_action(&mut self, action: &[f64]) -> EnvResult<()> {
        if action.len() != self.spec.action_dim {
            return Err(EnvError::ActionLength {
                env: self.spec.name.clone(),
                expected: self.spec.action_dim,
                got: action.len(),
            });
        }
        if let Some((index, &value)) = action.iter().enumerate().find(|(_, a)| !a.is_finite()) {
            return Err(EnvError::NonFiniteAction { index, value });
        }
        for (i, (&a, stored)) in action.iter().zip(self.action.iter_mut()).enumerate() {
            *stored = a.clamp(self.spec.action_low[i], self.spec.action_high[i]);
        }
        self.data.ctrl_mut().copy_from_slice(&self.action);
        Ok(())
    }

    /// Applies the action for `frame_skip` steps, then fills `cfrc_ext` (gym v4's `do_simulation`). Derived
    /// quantities (xpos, cvel, ...) are those MuJoCo left after the last step, as in gym: no extra `mj_forward`.
    /// Returns the number of MuJoCo warnings raised by these steps.
    ///
    /// The counters are taken (read and zeroed) after every substep: MuJoCo's auto-reset clears them and sets the
    /// one that caused it to 1, so a before/after difference would miss every instability after the first. Warnings
    /// raised before this call (by a reset's `mj_forward`) are discarded, and the counters read 0 afterwards.
    pub fn simulate(&mut self, action: &[f64]) -> EnvResult<u32> {
        self.apply_action(action)?;
        self.data.take_warnings();
        let mut warnings = 0u32;
        for _ in 0..self.spec.frame_skip {
            self.data.step();
            warnings = warnings.saturating_add(self.data.take_warnings().total());
        }
        self.data.rne_post_constraint();
        self.elapsed += 1;
        Ok(warnings)
    }

    /// Puts back the simulator state and step counter of a snapshot.
    pub fn restore(&mut self, snapshot: &EnvSnapshot) -> EnvResult<()> {
        self.data.restore(&snapshot.data)?;
        self.elapsed = snapshot.elapsed_steps;
        Ok(())
    }

    /// Whether the time limit has been reached.
    pub fn truncated(&self) -> bool {
        self.elapsed >= self.spec.max_episode_steps
    }

    /// Sets the state with derived quantities (forward + contact forces) and restarts the step counter.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> EnvResult<()> {
        self.data.reset();
        self.data.set_state(qpos, qvel)?;
        self.data.rne_post_constraint();
        self.elapsed = 0;
        Ok(())
    }

    /// Draws `init_qpos + U(±qpos_scale)` (positions first), then velocities around `init_qvel` with `qvel_noise`,
    /// and sets the state.
    pub fn reset_noisy(
        &mut self,
        rng: &mut EnvRng,
        qpos_scale: f64,
        qvel_noise: Noise,
    ) -> EnvResult<()> {
        self.reset_noisy_turned(rng, qpos_scale, qvel_noise, None)
    }

    /// [`MujocoCore::reset_noisy`], with the drawn state turned by `yaw` radians about the vertical through the
    /// root when given (the first joint must be free; see [`turn_free_root`]).
    pub fn reset_noisy_turned(
        &mut self,
        rng: &mut EnvRng,
        qpos_scale: f64,
        qvel_noise: Noise,
        yaw: Option<f64>,
    ) -> EnvResult<()> {
        let (mut qpos, mut qvel) = (
            std::mem::take(&mut self.scratch_qpos),
            std::mem::take(&mut self.scratch_qvel),
        );
        for (q, init) in qpos.iter_mut().zip(&self.init_qpos) {
            *q = init + uniform(rng, qpos_scale);
        }
        for (v, init) in qvel.iter_mut().zip(&self.init_qvel) {
            *v = init + qvel_noise.draw(rng);
        }
        if let Some(yaw) = yaw {
            turn_free_root(&mut qpos, &mut qvel, 0, 0, yaw);
        }
        let result = self.set_state(&qpos, &qvel);
        (self.scratch_qpos, self.scratch_qvel) = (qpos, qvel);
        result
    }

    /// Squared norm of the applied (clipped) action.
    pub fn action_sq_norm(&self) -> f64 {
        self.action.iter().map(|a| a * a).sum()
    }
}

/// gym's healthy-reward rule: the reward is paid on every step when unhealthy states end the episode (the
/// terminating step included), else only while healthy. Returns the alive reward and whether the step terminates.
pub fn healthy_outcome(
    healthy: bool,
    terminate_when_unhealthy: bool,
    healthy_reward: f64,
) -> (f64, bool) {
    let alive = if healthy || terminate_when_unhealthy {
        healthy_reward
    } else {
        0.0
    };
    (alive, terminate_when_unhealthy && !healthy)
}

/// A zero-mean noise distribution for reset states.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Noise {
    /// U(−scale, scale).
    Uniform(f64),
    /// scale · N(0, 1).
    Normal(f64),
}

impl Noise {
    pub fn draw(self, rng: &mut EnvRng) -> f64 {
        match self {
            Noise::Uniform(scale) => uniform(rng, scale),
            Noise::Normal(scale) => scale * normal(rng),
        }
    }
}

/// A draw from U(−scale, scale).
pub fn uniform(rng: &mut EnvRng, scale: f64) -> f64 {
    if scale == 0.0 {
        0.0
    } else {
        rng.random_range(-scale..scale)
    }
}

/// A draw from N(0, 1).
pub fn normal(rng: &mut EnvRng) -> f64 {
    rng.sample(StandardNormal)
}

/// Writes `values` clipped to ±`limit` into `out`.
pub fn write_clipped(out: &mut [f64], values: &[f64], limit: f64) {
    for (o, v) in out.iter_mut().zip(values) {
        *o = v.clamp(-limit, limit);
    }
}
