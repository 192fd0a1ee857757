//! N environments stepped in parallel by rayon workers, with automatic resets.
//!
//! Each slot owns its environment and its RNG stream (`env_rng(seed, slot)`), and slots never share state, so the
//! results are bit-identical for any number of threads. Buffers are allocated once; stepping allocates nothing.

use rayon::prelude::*;

use super::error::{EnvError, EnvResult};
use super::registry::EnvMaker;
use super::spec::{env_rng, Env, EnvRng, EnvSpec, Transition};

/// A finished episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeStats {
    pub slot: usize,
    pub episode_return: f64,
    pub length: usize,
    pub terminated: bool,
}

struct Slot {
    env: Box<dyn Env>,
    rng: EnvRng,
    episode_return: f64,
    episode_length: usize,
    finished: Option<EpisodeStats>,
}

impl Slot {
    /// Steps; on episode end writes the last observation to `final_obs` and resets into `obs`.
    fn step(
        &mut self,
        index: usize,
        action: &[f64],
        obs: &mut [f64],
        final_obs: &mut [f64],
    ) -> EnvResult<Transition> {
        let transition = self.env.step(action, obs)?;
        self.episode_return += transition.reward;
        self.episode_length += 1;
        self.finished = None;
        if transition.done() {
            final_obs.copy_from_slice(obs);
            self.finished = Some(EpisodeStats {
                slot: index,
                episode_return: self.episode_return,
                length: self.episode_length,
                terminated: transition.terminated,
            });
            self.episode_return = 0.0;
            self.episode_length = 0;
            self.env.reset(&mut self.rng, obs)?;
        }
        Ok(transition)
    }
}

/// Owns N environments of one kind, their observation buffers and a thread pool.
pub struct VecEnv {
    slots: Vec<Slot>,
    spec: EnvSpec,
    obs: Vec<f64>,
    final_obs: Vec<f64>,
    transitions: Vec<Transition>,
    pool: rayon::ThreadPool,
}

impl VecEnv {
    /// Builds `count` environments from `maker`, seeded from `seed`, stepped on `threads` worker threads.
    pub fn new(maker: &EnvMaker, count: usize, seed: u64, threads: usize) -> EnvResult<VecEnv> {
        if count == 0 {
            return Err(EnvError::Config {
                env: maker.name.clone(),
                message: "need at least one environment".into(),
            });
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.max(1))
            .build()
            .map_err(|e| EnvError::Config {
                env: maker.name.clone(),
                message: format!("cannot start {threads} threads: {e}"),
            })?;
        let slots = (0..count)
            .map(|i| {
                Ok(Slot {
                    env: maker.build()?,
                    rng: env_rng(seed, i as u64),
                    episode_return: 0.0,
                    episode_length: 0,
                    finished: None,
                })
            })
            .collect::<EnvResult<Vec<_>>>()?;
        let spec = slots[0].env.spec().clone();
        let obs = vec![0.0; count * spec.obs_dim];
        let mut vec_env = VecEnv {
            final_obs: obs.clone(),
            obs,
            transitions: vec![Transition::default(); count],
            slots,
            spec,
            pool,
        };
        vec_env.reset()?;
        Ok(vec_env)
    }

    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    pub fn len(&self) -> usize {
        self.slots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    /// Resets every environment (continuing each slot's RNG stream).
    pub fn reset(&mut self) -> EnvResult<()> {
        let dim = self.spec.obs_dim;
        let slots = &mut self.slots;
        let obs = &mut self.obs;
        self.pool.install(|| {
            slots
                .par_iter_mut()
                .zip(obs.par_chunks_mut(dim))
                .try_for_each(|(slot, obs)| {
                    slot.episode_return = 0.0;
                    slot.episode_length = 0;
                    slot.finished = None;
                    slot.env.reset(&mut slot.rng, obs)
                })
        })
    }

    /// Steps every environment with its row of `actions` (N × action_dim, row-major). Finished episodes are reset
    /// automatically: `observations()` then holds the first observation of the new episode and `final_observation`
    /// the last one of the old.
    pub fn step(&mut self, actions: &[f64]) -> EnvResult<&[Transition]> {
        let (dim, adim) = (self.spec.obs_dim, self.spec.action_dim);
        if actions.len() != self.slots.len() * adim {
            return Err(EnvError::ActionLength {
                env: format!("{} × {}", self.slots.len(), self.spec.name),
                expected: self.slots.len() * adim,
                got: actions.len(),
            });
        }
        let (slots, obs, final_obs, transitions) = (
            &mut self.slots,
            &mut self.obs,
            &mut self.final_obs,
            &mut self.transitions,
        );
        self.pool.install(|| {
            slots
                .par_iter_mut()
                .zip(obs.par_chunks_mut(dim))
                .zip(final_obs.par_chunks_mut(dim))
                .zip(actions.par_chunks(adim))
                .zip(transitions.par_iter_mut())
                .enumerate()
                .try_for_each(|(i, ((((slot, obs), final_obs), action), transition))| {
                    *transition = slot.step(i, action, obs, final_obs)?;
                    EnvResult::Ok(())
                })
        })?;
        Ok(&self.transitions)
    }

    /// Current observations, N × obs_dim row-major.
    pub fn observations(&self) -> &[f64] {
        &self.obs
    }

    /// The last observation of slot `i`'s episode if it ended on the latest step.
    pub fn final_observation(&self, i: usize) -> Option<&[f64]> {
        let dim = self.spec.obs_dim;
        self.slots[i]
            .finished
            .map(|_| &self.final_obs[i * dim..(i + 1) * dim])
    }

    /// Episodes that ended on the latest step, in slot order.
    pub fn finished_episodes(&self) -> impl Iterator<Item = EpisodeStats> + '_ {
        self.slots.iter().filter_map(|slot| slot.finished)
    }

    /// Environment `i`, e.g. for graph features read from its simulator state.
    pub fn env(&self, i: usize) -> &dyn Env {
        self.slots[i].env.as_ref()
    }
}
