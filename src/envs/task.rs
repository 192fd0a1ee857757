//! A MuJoCo environment is a [`MujocoCore`] plus a [`Task`]: what is observed, rewarded and ends an episode.
//! [`TaskEnv`] joins the two and implements [`Env`] once for every agent.

use super::core::MujocoCore;
use super::error::EnvResult;
use super::spec::{Env, EnvRng, EnvSnapshot, EnvSpec, RewardTerms, StepInfo, Transition};
use crate::sim::Data;

/// The task-specific half of an environment.
pub trait Task: Send {
    /// Writes the observation of the current state (`obs` has the spec's length).
    fn observe(&self, data: &Data, obs: &mut [f64]);

    /// Draws and sets an initial state.
    fn reset(&mut self, core: &mut MujocoCore, rng: &mut EnvRng) -> EnvResult<()>;

    /// The x coordinate whose change over a step is the forward progress.
    fn progress_x(&self, data: &Data) -> f64;

    /// Reward terms and termination after a step, given the x velocity of the tracked point.
    fn outcome(&self, core: &MujocoCore, x_velocity: f64) -> (RewardTerms, bool);
}

/// An [`Env`] made of a simulator core and a task.
pub struct TaskEnv<T: Task> {
    pub(crate) core: MujocoCore,
    pub(crate) task: T,
}

impl<T: Task> TaskEnv<T> {
    pub fn from_parts(core: MujocoCore, task: T) -> TaskEnv<T> {
        TaskEnv { core, task }
    }

    pub fn task(&self) -> &T {
        &self.task
    }
}

impl<T: Task> Env for TaskEnv<T> {
    fn spec(&self) -> &EnvSpec {
        &self.core.spec
    }

    fn reset(&mut self, rng: &mut EnvRng, obs: &mut [f64]) -> EnvResult<()> {
        self.core.check_obs(obs)?;
        self.task.reset(&mut self.core, rng)?;
        self.task.observe(&self.core.data, obs);
        Ok(())
    }

    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> EnvResult<Transition> {
        self.core.check_obs(obs)?;
        let x_before = self.task.progress_x(&self.core.data);
        let sim_warnings = self.core.simulate(action)?;
        let x_velocity = (self.task.progress_x(&self.core.data) - x_before) / self.core.spec.dt;
        let (terms, terminated) = self.task.outcome(&self.core, x_velocity);
        self.task.observe(&self.core.data, obs);
        Ok(Transition {
            reward: terms.total(),
            terminated,
            truncated: self.core.truncated(),
            info: StepInfo {
                terms,
                x_velocity,
                sim_warnings,
            },
        })
    }

    fn set_state(&mut self, qpos: &[f64], qvel: &[f64], obs: &mut [f64]) -> EnvResult<()> {
        self.core.check_obs(obs)?;
        self.core.set_state(qpos, qvel)?;
        self.task.observe(&self.core.data, obs);
        Ok(())
    }

    fn data(&self) -> &Data {
        &self.core.data
    }

    fn elapsed_steps(&self) -> usize {
        self.core.elapsed()
    }

    fn snapshot(&self) -> EnvSnapshot {
        EnvSnapshot {
            data: self.core.data.snapshot(),
            elapsed_steps: self.core.elapsed(),
        }
    }

    fn restore(&mut self, snapshot: &EnvSnapshot) -> EnvResult<()> {
        self.core.restore(snapshot)
    }
}
