//! A MuJoCo environment is a [`MujocoCore`] plus a [`Task`]: what is observed, rewarded and ends an episode.
//! [`TaskEnv`] joins the two and implements [`Env`] once for every agent.

use super::core::MujocoCore;
use super::direction::{DirectionState, TaskDirection, DEFAULT_DIRECTION};
use super::error::EnvResult;
use super::spec::{Env, EnvRng, EnvSnapshot, EnvSpec, RewardTerms, StepInfo, Transition};
use crate::sim::Data;

/// The task-specific half of an environment.
pub trait Task: Send {
    /// Writes the observation of the current state (`obs` has the spec's length).
    fn observe(&self, data: &Data, obs: &mut [f64]);

    /// Draws and sets an initial state.
    fn reset(&mut self, core: &mut MujocoCore, rng: &mut EnvRng) -> EnvResult<()>;

    /// The horizontal position (x, y) of the tracked point whose change over a step is the progress (planar
    /// agents: y = 0).
    fn progress_point(&self, data: &Data) -> [f64; 2];

    /// Reward terms and termination after a step, given the velocity of the tracked point along the task
    /// direction (the x velocity for tasks without one, and for the default heading).
    fn outcome(&self, core: &MujocoCore, forward_velocity: f64) -> (RewardTerms, bool);

    /// The task direction, for tasks that have one (the 3D agents).
    fn direction(&self) -> Option<&TaskDirection> {
        None
    }

    /// Puts back the direction state of a snapshot (tasks with a direction).
    fn restore_direction(&mut self, _state: DirectionState) {}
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
        let before = self.task.progress_point(&self.core.data);
        let sim_warnings = self.core.simulate(action)?;
        let after = self.task.progress_point(&self.core.data);
        let dt = self.core.spec.dt;
        let velocity = [(after[0] - before[0]) / dt, (after[1] - before[1]) / dt];
        let forward_velocity = match self.task.direction() {
            Some(direction) => direction.project(velocity),
            None => velocity[0],
        };
        let (terms, terminated) = self.task.outcome(&self.core, forward_velocity);
        self.task.observe(&self.core.data, obs);
        Ok(Transition {
            reward: terms.total(),
            terminated,
            truncated: self.core.truncated(),
            info: StepInfo {
                terms,
                x_velocity: velocity[0],
                forward_velocity,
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
            direction: self.task.direction().map(TaskDirection::state),
        }
    }

    fn restore(&mut self, snapshot: &EnvSnapshot) -> EnvResult<()> {
        self.core.restore(snapshot)?;
        if let Some(state) = snapshot.direction {
            self.task.restore_direction(state);
        }
        Ok(())
    }

    fn task_direction(&self) -> [f64; 3] {
        self.task
            .direction()
            .map_or(DEFAULT_DIRECTION, TaskDirection::vector)
    }
}
