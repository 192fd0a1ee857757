//! Observations other than an environment's own: an [`Observer`] computes features from the simulator state (a
//! graph policy's per-node features, for instance), and [`ObservedEnv`] makes any environment emit them.
//!
//! The environment layer knows nothing of what an observer computes; layers above implement the trait.

use std::fmt::Debug;
use std::sync::Arc;

use super::error::{EnvError, EnvResult};
use super::obs_groups::ObsGroups;
use super::spec::{Env, EnvRng, EnvSnapshot, EnvSpec, Transition};
use crate::sim::{Data, Model};

/// Computes an observation from an environment's simulator state. Shared read-only by every environment slot.
pub trait Observer: Send + Sync + Debug {
    /// Length of the observation this observer writes.
    fn obs_dim(&self) -> usize;

    /// How the normaliser pools statistics over this observation's coordinates.
    fn obs_groups(&self) -> ObsGroups;

    /// Whether this observer can read `model`'s states (called once per environment, before any `observe`).
    /// The message says what does not fit.
    fn check_model(&self, model: &Model) -> Result<(), String>;

    /// Writes the observation of `data`'s current state into `out` (length [`Observer::obs_dim`]). `base_obs` is
    /// the environment's own observation of the same state, `direction` its current task direction d (a
    /// horizontal unit vector, see [`Env::task_direction`]). Must not allocate: it runs on every step.
    fn observe(&self, data: &Data, base_obs: &[f64], direction: [f64; 3], out: &mut [f64]);

    /// One line naming the observer and everything that determines its output; two observers with the same
    /// description write the same observations.
    fn describe(&self) -> String;
}

/// An environment whose observations are an observer's: it steps the inner environment into a private buffer of
/// the inner observation, then lets the observer write the outer one.
pub struct ObservedEnv {
    inner: Box<dyn Env>,
    observer: Arc<dyn Observer>,
    spec: EnvSpec,
    base_obs: Vec<f64>,
}

impl ObservedEnv {
    /// Wraps `inner`; fails when the observer does not fit its model or its groups do not fit its observation.
    pub fn new(inner: Box<dyn Env>, observer: Arc<dyn Observer>) -> EnvResult<ObservedEnv> {
        let fail = |message: String| EnvError::Observer {
            env: inner.spec().name.clone(),
            observer: observer.describe(),
            message,
        };
        observer.check_model(inner.data().model()).map_err(fail)?;
        let groups = observer.obs_groups();
        groups
            .check_dim(observer.obs_dim())
            .map_err(|e| fail(format!("observation groups: {e}")))?;
        let spec = EnvSpec {
            obs_dim: observer.obs_dim(),
            obs_groups: Some(groups),
            ..inner.spec().clone()
        };
        Ok(ObservedEnv {
            base_obs: vec![0.0; inner.spec().obs_dim],
            inner,
            observer,
            spec,
        })
    }

    pub fn observer(&self) -> &Arc<dyn Observer> {
        &self.observer
    }

    fn check_obs(&self, obs: &[f64]) -> EnvResult<()> {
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

    fn observe(&self, obs: &mut [f64]) {
        self.observer.observe(
            self.inner.data(),
            &self.base_obs,
            self.inner.task_direction(),
            obs,
        );
    }
}

impl Env for ObservedEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, rng: &mut EnvRng, obs: &mut [f64]) -> EnvResult<()> {
        self.check_obs(obs)?;
        self.inner.reset(rng, &mut self.base_obs)?;
        self.observe(obs);
        Ok(())
    }

    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> EnvResult<Transition> {
        self.check_obs(obs)?;
        let transition = self.inner.step(action, &mut self.base_obs)?;
        self.observe(obs);
        Ok(transition)
    }

    fn set_state(&mut self, qpos: &[f64], qvel: &[f64], obs: &mut [f64]) -> EnvResult<()> {
        self.check_obs(obs)?;
        self.inner.set_state(qpos, qvel, &mut self.base_obs)?;
        self.observe(obs);
        Ok(())
    }

    fn data(&self) -> &Data {
        self.inner.data()
    }

    fn elapsed_steps(&self) -> usize {
        self.inner.elapsed_steps()
    }

    fn snapshot(&self) -> EnvSnapshot {
        self.inner.snapshot()
    }

    fn task_direction(&self) -> [f64; 3] {
        self.inner.task_direction()
    }

    /// Restores the inner environment; the base observation is recomputed by the next reset, step or set_state
    /// (the vectorised environment keeps the outer observation in its own snapshot).
    fn restore(&mut self, snapshot: &EnvSnapshot) -> EnvResult<()> {
        self.inner.restore(snapshot)
    }
}
