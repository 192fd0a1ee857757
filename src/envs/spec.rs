//! The environment interface: one trait for every agent, with typed outcomes.

use rand::SeedableRng;

use serde::{Deserialize, Serialize};

use super::direction::{DirectionState, DEFAULT_DIRECTION};
use super::error::EnvResult;
use super::obs_groups::ObsGroups;
use crate::sim::{Data, DataSnapshot};

/// The random stream an environment draws its reset noise from. One per environment, derived from a master seed.
pub type EnvRng = rand_chacha::ChaCha8Rng;

/// Makes the RNG of environment `index` under `master_seed`: the same seed, a separate ChaCha stream per index.
pub fn env_rng(master_seed: u64, index: u64) -> EnvRng {
    let mut rng = EnvRng::seed_from_u64(master_seed);
    rng.set_stream(index);
    rng
}

/// Static facts about an environment.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvSpec {
    /// Registry name, e.g. `hopper` or `centipede_six`.
    pub name: String,
    pub obs_dim: usize,
    pub action_dim: usize,
    /// Control period: `frame_skip × timestep`.
    pub dt: f64,
    pub frame_skip: usize,
    /// Episodes are truncated after this many steps.
    pub max_episode_steps: usize,
    /// Lower and upper bound of each action entry (the actuators' ctrlrange).
    pub action_low: Vec<f64>,
    pub action_high: Vec<f64>,
    /// Where the model came from: a path under `models/`, a user's file, or the Centipede generator.
    pub model_source: String,
    /// Whether the environment's own observation ends with the task direction d as (cos, sin) of its heading
    /// (`observe_direction`, on by default with `direction: random`).
    pub observes_direction: bool,
    /// Which observation coordinates share normalisation statistics; `None`: each coordinate has its own.
    pub obs_groups: Option<ObsGroups>,
}

impl EnvSpec {
    /// Fills `actions` (rows of `action_dim`) with uniform draws inside the control range, row by row.
    pub fn random_actions(&self, rng: &mut impl rand::Rng, actions: &mut [f64]) {
        for row in actions.chunks_mut(self.action_dim) {
            for (a, value) in row.iter_mut().enumerate() {
                *value = rng.random_range(self.action_low[a]..=self.action_high[a]);
            }
        }
    }
}

/// The parts a step's reward is made of (zero where a task has no such term).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RewardTerms {
    /// Forward progress term (weighted velocity).
    pub forward: f64,
    /// Constant reward for staying alive / healthy.
    pub alive: f64,
    /// Control cost (subtracted).
    pub ctrl_cost: f64,
    /// Contact cost (subtracted).
    pub contact_cost: f64,
}

impl RewardTerms {
    pub fn total(&self) -> f64 {
        self.forward + self.alive - self.ctrl_cost - self.contact_cost
    }
}

/// Diagnostics of one step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepInfo {
    pub terms: RewardTerms,
    /// Velocity of the tracked point along x (m/s).
    pub x_velocity: f64,
    /// Velocity of the tracked point along the task direction d (m/s): what the forward reward weighs. Equal to
    /// `x_velocity` for tasks without a direction and at the default heading.
    pub forward_velocity: f64,
    /// MuJoCo warnings raised during this step (an unstable simulation is reset by MuJoCo and counted here).
    pub sim_warnings: u32,
}

/// The outcome of one step. `terminated` means the task's end condition was reached (do not bootstrap);
/// `truncated` means the time limit cut the episode (bootstrap from the final observation).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Transition {
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
    pub info: StepInfo,
}

impl Transition {
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// The complete state of an environment, restorable bit for bit (for checkpoints).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvSnapshot {
    pub data: DataSnapshot,
    pub elapsed_steps: usize,
    /// The episode's heading and initial yaw (3D agents). Not part of this struct's serialised form, which
    /// stays that of the checkpoints written before directions existed: [`crate::envs::VecEnvSnapshot`]
    /// stores it after its slots.
    #[serde(skip)]
    pub direction: Option<DirectionState>,
}

/// An agent and its task. Observations are written into caller-owned buffers so stepping allocates nothing.
///
/// Stepping after `terminated` without a reset is allowed, as in gym: the dynamics continue and the flags are
/// recomputed each step.
pub trait Env: Send {
    fn spec(&self) -> &EnvSpec;

    /// Starts an episode from the task's initial-state distribution; writes the first observation.
    fn reset(&mut self, rng: &mut EnvRng, obs: &mut [f64]) -> EnvResult<()>;

    /// Applies `action` (clipped to the control range; wrong length or non-finite entries are errors) for
    /// `frame_skip` simulator steps and writes the next observation.
    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> EnvResult<Transition>;

    /// Sets the simulator state (positions, velocities), restarts the step counter and writes the observation.
    fn set_state(&mut self, qpos: &[f64], qvel: &[f64], obs: &mut [f64]) -> EnvResult<()>;

    /// The simulator state, for graph features and diagnostics.
    fn data(&self) -> &Data;

    /// Steps since the last reset.
    fn elapsed_steps(&self) -> usize;

    /// Copies the complete state (simulator and step counter).
    fn snapshot(&self) -> EnvSnapshot;

    /// Puts back a state from [`Env::snapshot`] of the same environment kind.
    fn restore(&mut self, snapshot: &EnvSnapshot) -> EnvResult<()>;

    /// The task direction d of the current episode (a horizontal unit vector): +x for tasks without one.
    fn task_direction(&self) -> [f64; 3] {
        DEFAULT_DIRECTION
    }

    /// Resets from a fresh RNG seeded with `seed` and returns the observation.
    fn reset_with_seed(&mut self, seed: u64) -> EnvResult<Vec<f64>> {
        let mut obs = vec![0.0; self.spec().obs_dim];
        self.reset(&mut env_rng(seed, 0), &mut obs)?;
        Ok(obs)
    }
}
