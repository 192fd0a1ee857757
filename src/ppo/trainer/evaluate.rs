//! Evaluation episodes of the current policy on fresh environments, with the training normaliser frozen.

use std::ops::ControlFlow;

use faer::{Mat, Par};

use super::{normalize_inputs, Trainer, EVAL_SEED_SALT, TRAINER_STREAM};
use crate::envs::{env_rng, VecEnv};
use crate::policy::Policy;
use crate::ppo::error::PpoResult;

/// Returns of evaluation episodes.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalResult {
    pub returns: Vec<f64>,
    pub lengths: Vec<usize>,
}

impl EvalResult {
    pub fn mean(&self) -> f64 {
        self.returns.iter().sum::<f64>() / self.returns.len() as f64
    }

    /// Population standard deviation of the returns.
    pub fn std(&self) -> f64 {
        let mean = self.mean();
        (self.returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / self.returns.len() as f64)
            .sqrt()
    }
}

impl<P: Policy> Trainer<P> {
    /// Runs `episodes` evaluation episodes (one per environment of a fresh vectorised environment seeded from the
    /// run's seed and `eval_index`), with the current normaliser frozen. `deterministic` acts with the mean.
    pub fn evaluate(
        &mut self,
        episodes: usize,
        deterministic: bool,
        eval_index: u64,
    ) -> PpoResult<EvalResult> {
        let result = match self.pool.clone() {
            Some(pool) => pool.install(|| {
                self.evaluate_inner(episodes, deterministic, eval_index, false, &mut |_| {
                    ControlFlow::Continue(())
                })
            }),
            None => self.evaluate_inner(episodes, deterministic, eval_index, false, &mut |_| {
                ControlFlow::Continue(())
            }),
        }?;
        let (returns, lengths) = result
            .into_iter()
            .map(|r| r.expect("every slot finished"))
            .unzip();
        Ok(EvalResult { returns, lengths })
    }

    /// The same episodes as [`Trainer::evaluate`] with the same arguments, computed the same way, with `watch`
    /// called on the environments after the first reset and after every step (on this thread), until it breaks or
    /// every episode has finished. The environments keep their final states ([`VecEnv::final_data`]), so a
    /// watcher sees each episode's last state too. Returns each slot's first episode (return, length), `None` for
    /// those unfinished when the watcher stopped.
    pub fn evaluate_watched(
        &mut self,
        episodes: usize,
        deterministic: bool,
        eval_index: u64,
        watch: &mut dyn FnMut(&VecEnv) -> ControlFlow<()>,
    ) -> PpoResult<Vec<Option<(f64, usize)>>> {
        self.evaluate_inner(episodes, deterministic, eval_index, true, watch)
    }

    /// The evaluation loop; `watch` sees the environments after the reset and after each step. `keep_final`
    /// keeps each episode's final state ([`VecEnv::keep_final_data`]), which does not change the episodes.
    fn evaluate_inner(
        &mut self,
        episodes: usize,
        deterministic: bool,
        eval_index: u64,
        keep_final: bool,
        watch: &mut dyn FnMut(&VecEnv) -> ControlFlow<()>,
    ) -> PpoResult<Vec<Option<(f64, usize)>>> {
        let seed = self.seed ^ EVAL_SEED_SALT ^ eval_index.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let mut envs = VecEnv::with_pool(&self.maker, episodes, seed, self.pool.clone())?;
        envs.keep_final_data(keep_final);
        let (d, a) = (self.rollout.input_dim, self.rollout.action_dim);
        let mut input = Mat::<f32>::zeros(episodes, d);
        let mut ws = self.policy.workspace(episodes);
        let mut normalized = vec![0.0f32; episodes * d];
        let mut actions = vec![0.0; episodes * a];
        let mut rng = env_rng(seed, TRAINER_STREAM);
        let mut sample = Mat::<f32>::zeros(episodes, a);
        let mut result: Vec<Option<(f64, usize)>> = vec![None; episodes];
        if watch(&envs).is_break() {
            return Ok(result);
        }
        while result.iter().any(Option::is_none) {
            normalize_inputs(
                &self.state.obs_norm,
                envs.observations(),
                &mut normalized,
                &mut input,
            );
            let out = self
                .policy
                .forward(&self.params, &mut ws, input.as_ref(), Par::Seq);
            if deterministic {
                sample.as_mut().copy_from(out.mean);
            } else {
                out.distribution().sample(&mut rng, sample.as_mut());
            }
            for r in 0..episodes {
                for j in 0..a {
                    actions[r * a + j] = sample[(r, j)] as f64;
                }
            }
            envs.step(&actions)?;
            for episode in envs.finished_episodes() {
                result[episode.slot].get_or_insert((episode.episode_return, episode.length));
            }
            if watch(&envs).is_break() {
                break;
            }
        }
        Ok(result)
    }
}
