//! The PPO loop, top to bottom: collect a rollout from the vectorised environments, estimate advantages, then
//! several epochs of clipped-surrogate minibatch updates.
//!
//! Determinism: one master seed gives every environment its own RNG stream and the trainer one more (action
//! sampling, minibatch order). Each minibatch is split into a fixed number of gradient chunks whatever the thread
//! count, each chunk's GEMMs run with `Par::Seq`, and the chunk gradients are summed in a fixed order: the result is
//! bit-identical on 1 and 2 threads.

use std::ops::Range;
use std::sync::Arc;
use std::time::Instant;

use faer::{Mat, Par};
use rand::seq::SliceRandom;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::envs::{env_rng, thread_pool, EnvMaker, EnvRng, VecEnv};
use crate::nn::{check, Adam, AdamConfig, ParamBuf};
use crate::policy::Policy;
use crate::ppo::config::{KlSchedule, PpoConfig};
use crate::ppo::error::{PpoError, PpoResult};
use crate::ppo::gae::{compute_gae, explained_variance, GaeInputs};
use crate::ppo::loss::{normalize_advantages, PpoLossConfig, PpoLossStats};
use crate::ppo::normalize::{ObsNormalizer, RewardScaler};
use crate::ppo::rollout::Rollout;
use crate::ppo::schedule::{self, LrState};
use crate::ppo::update_step as optimizer;

mod evaluate;
mod grad_worker;
mod sections;

pub use evaluate::EvalResult;
use grad_worker::GradWorker;

/// Minibatches are split into this many gradient chunks (the unit of parallel work), independent of threads.
pub const GRAD_CHUNKS: usize = 2;
/// The RNG stream of the trainer itself (environments use streams 0..num_envs).
const TRAINER_STREAM: u64 = u64::MAX - 1;
/// Evaluation environments use a master seed derived from the run's, so they never replay training episodes.
const EVAL_SEED_SALT: u64 = 0x5EED_0E7A_1000_0001;

/// The scalar state of training that checkpoints carry (besides parameters, optimiser and environments).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainerState {
    pub iteration: u64,
    pub global_step: u64,
    pub lr: LrState,
    pub obs_norm: ObsNormalizer,
    pub reward_scaler: RewardScaler,
    pub rng: EnvRng,
    /// β of the adaptive KL penalty once it has moved (absent in older checkpoints: `kl_coef`).
    #[serde(default)]
    pub kl_coef: Option<f64>,
}

/// What one iteration measured. `values` are deterministic for a seed; `timing` depends on the machine.
#[derive(Debug, Clone, PartialEq)]
pub struct IterationMetrics {
    pub iteration: u64,
    pub global_step: u64,
    pub values: Vec<(&'static str, f64)>,
    pub timing: Vec<(&'static str, f64)>,
    /// Values whose names depend on the run (the separate critic's gradient norm, the policy's own
    /// diagnostics such as CoordiGraph's Gram norm per layer); deterministic like `values`.
    pub diagnostics: Vec<(String, f64)>,
    /// Episodes that finished during the rollout: (return, length).
    pub episodes: Vec<(f64, usize)>,
}

impl IterationMetrics {
    pub fn get(&self, name: &str) -> Option<f64> {
        self.values
            .iter()
            .chain(&self.timing)
            .find(|(n, _)| *n == name)
            .map(|(_, v)| *v)
            .or_else(|| {
                self.diagnostics
                    .iter()
                    .find(|(n, _)| n == name)
                    .map(|(_, v)| *v)
            })
    }
}

/// PPO on one policy and one vectorised environment.
pub struct Trainer<P: Policy> {
    config: PpoConfig,
    policy: P,
    params: ParamBuf<f32>,
    grads: ParamBuf<f32>,
    adam: Adam<f32>,
    envs: VecEnv,
    maker: EnvMaker,
    seed: u64,
    state: TrainerState,
    rollout: Rollout,
    workers: Vec<GradWorker<P>>,
    pool: Option<Arc<rayon::ThreadPool>>,
    /// Rollout-time buffers (one row per environment).
    act_ws: P::Workspace<f32>,
    act_input: Mat<f32>,
    act_sample: Mat<f32>,
    act_log_prob: Vec<f64>,
    /// log σ of the policy that collected the rollout (the "old" policy of the KL penalty).
    rollout_log_std: Mat<f32>,
    env_actions: Vec<f64>,
    /// The environments' raw observations, one row each, and their normalised copy.
    raw_obs: Vec<f64>,
    scratch_obs: Vec<f32>,
    scratch_rewards: Vec<f64>,
    scratch_done: Vec<bool>,
    minibatch_advantages: Vec<f64>,
    permutation: Vec<usize>,
    /// Per parameter block: the summed gradient's squared norms (outside, inside the critic) and, after Adam,
    /// whether the block's parameters are finite (`ppo::update_step`).
    block_norms: Vec<[f64; 2]>,
    block_finite: Vec<bool>,
}

impl<P: Policy> Trainer<P> {
    /// Builds the environments, initialises the policy's parameters from `seed` and prepares every buffer.
    pub fn new(
        config: PpoConfig,
        policy: P,
        maker: EnvMaker,
        seed: u64,
        threads: usize,
    ) -> PpoResult<Trainer<P>> {
        config.validate().map_err(PpoError::Config)?;
        let pool = thread_pool(threads.max(1)).map_err(PpoError::Config)?;
        let envs = VecEnv::with_pool(&maker, config.num_envs, seed, pool.clone())?;
        let spec = envs.spec().clone();
        if policy.input_dim() != spec.obs_dim || policy.action_dim() != spec.action_dim {
            return Err(PpoError::Config(format!(
                "policy takes {} inputs and gives {} actions; {} has {} observations and {} actions",
                policy.input_dim(),
                policy.action_dim(),
                spec.name,
                spec.obs_dim,
                spec.action_dim
            )));
        }
        let mut rng = env_rng(seed, TRAINER_STREAM);
        let params: ParamBuf<f32> = policy.new_params(&mut rng);
        let adam = Adam::new(
            &params,
            AdamConfig {
                lr: config.lr,
                eps: config.adam_eps,
                ..AdamConfig::default()
            },
        );
        let chunk_rows = config.minibatch_size().div_ceil(GRAD_CHUNKS).max(1);
        let workers = (0..GRAD_CHUNKS)
            .map(|_| GradWorker::new(&policy, &params, chunk_rows))
            .collect();
        let n = config.num_envs;
        let (d, a) = (spec.obs_dim, spec.action_dim);
        let state = TrainerState {
            iteration: 0,
            global_step: 0,
            lr: LrState::new(&config),
            obs_norm: ObsNormalizer::with_groups(
                d,
                spec.obs_groups.as_ref(),
                config.obs_clip,
                config.norm_obs,
            )
            .map_err(|e| PpoError::Config(format!("{}: observation groups: {e}", spec.name)))?,
            reward_scaler: RewardScaler::new(
                n,
                config.gamma,
                config.reward_clip,
                config.norm_reward,
            ),
            rng,
            kl_coef: None,
        };
        Ok(Trainer {
            rollout: Rollout::new(config.num_steps, n, d, a),
            act_ws: policy.workspace(n),
            act_input: Mat::zeros(n, d),
            act_sample: Mat::zeros(n, a),
            act_log_prob: vec![0.0; n],
            rollout_log_std: Mat::zeros(1, a),
            env_actions: vec![0.0; n * a],
            raw_obs: vec![0.0; n * d],
            scratch_obs: vec![0.0; n * d],
            scratch_rewards: vec![0.0; n],
            scratch_done: vec![false; n],
            minibatch_advantages: vec![0.0; config.minibatch_size()],
            permutation: (0..config.batch_size()).collect(),
            block_norms: vec![[0.0; 2]; optimizer::num_blocks(params.len())],
            block_finite: vec![true; optimizer::num_blocks(params.len())],
            grads: params.zeros_like(),
            params,
            adam,
            envs,
            maker,
            seed,
            state,
            workers,
            pool,
            config,
            policy,
        })
    }

    pub fn config(&self) -> &PpoConfig {
        &self.config
    }

    pub fn policy(&self) -> &P {
        &self.policy
    }

    pub fn params(&self) -> &ParamBuf<f32> {
        &self.params
    }

    pub fn state(&self) -> &TrainerState {
        &self.state
    }

    /// Iterations needed to reach `total_steps`.
    pub fn total_iterations(&self) -> u64 {
        self.config.total_steps / self.config.batch_size() as u64
    }

    pub fn finished(&self) -> bool {
        self.state.iteration >= self.total_iterations()
    }

    /// Writes normalised observations (row-major) into the acting input matrix.
    /// Normalises the environments' current observations (copied into `raw_obs`) into the policy's input rows.
    fn load_current_inputs(&mut self) {
        self.raw_obs.copy_from_slice(self.envs.observations());
        normalize_inputs(
            &self.state.obs_norm,
            &self.raw_obs,
            &mut self.scratch_obs,
            &mut self.act_input,
        );
    }

    /// The value of environment `env`'s final observation (of a truncated episode), through the first input row.
    fn final_value(&mut self, env: usize) -> f64 {
        let d = self.rollout.input_dim;
        let final_obs = self
            .envs
            .final_observation(env)
            .expect("a truncated slot has a final observation");
        self.raw_obs[..d].copy_from_slice(final_obs);
        normalize_inputs(
            &self.state.obs_norm,
            &self.raw_obs[..d],
            &mut self.scratch_obs,
            &mut self.act_input,
        );
        let out = self.policy.forward(
            &self.params,
            &mut self.act_ws,
            self.act_input.as_ref().subrows(0, 1),
            Par::Seq,
        );
        out.value[(0, 0)] as f64
    }

    /// Collects `num_steps` steps from every environment into the rollout buffer.
    fn collect(&mut self, episodes: &mut Vec<(f64, usize)>) -> PpoResult<()> {
        let (n, d, a) = (
            self.rollout.num_envs,
            self.rollout.input_dim,
            self.rollout.action_dim,
        );
        for t in 0..self.rollout.num_steps {
            let rows = self.rollout.step_rows(t);
            self.state.obs_norm.update(self.envs.observations());
            self.load_current_inputs();
            self.rollout.inputs[rows.start * d..rows.end * d]
                .copy_from_slice(&self.scratch_obs[..n * d]);
            let out = self.policy.forward(
                &self.params,
                &mut self.act_ws,
                self.act_input.as_ref(),
                Par::Seq,
            );
            let dist = out.distribution();
            dist.sample(&mut self.state.rng, self.act_sample.as_mut());
            dist.log_prob(self.act_sample.as_ref(), &mut self.act_log_prob);
            for r in 0..n {
                let row = rows.start + r;
                self.rollout.values[row] = out.value[(r, 0)] as f64;
                self.rollout.log_probs[row] = self.act_log_prob[r];
                for j in 0..a {
                    let action = self.act_sample[(r, j)];
                    self.rollout.means[row * a + j] = out.mean[(r, j)];
                    self.rollout.actions[row * a + j] = action;
                    self.env_actions[r * a + j] = action as f64;
                }
            }
            let transitions = self.envs.step(&self.env_actions)?;
            for (r, tr) in transitions.iter().enumerate() {
                self.scratch_rewards[r] = tr.reward;
                self.scratch_done[r] = tr.done();
                self.rollout.terminated[rows.start + r] = tr.terminated;
                self.rollout.truncated[rows.start + r] = tr.truncated && !tr.terminated;
            }
            if let Some((r, value)) = self
                .scratch_rewards
                .iter()
                .enumerate()
                .find(|(_, r)| !r.is_finite())
            {
                return Err(PpoError::NonFinite {
                    iteration: self.state.iteration,
                    what: format!("environment {r} returned reward {value}"),
                });
            }
            self.state
                .reward_scaler
                .scale(&mut self.scratch_rewards, &self.scratch_done);
            self.rollout.rewards[rows.clone()].copy_from_slice(&self.scratch_rewards);
            for episode in self.envs.finished_episodes() {
                episodes.push((episode.episode_return, episode.length));
            }
            for r in 0..n {
                if self.rollout.truncated[rows.start + r] {
                    self.rollout.final_values[rows.start + r] = self.final_value(r);
                }
            }
            self.state.global_step += n as u64;
        }
        self.load_current_inputs();
        let out = self.policy.forward(
            &self.params,
            &mut self.act_ws,
            self.act_input.as_ref(),
            Par::Seq,
        );
        for r in 0..n {
            self.rollout.next_values[r] = out.value[(r, 0)] as f64;
        }
        self.rollout_log_std.as_mut().copy_from(out.log_std);
        Ok(())
    }

    /// Runs the gradient chunks of one minibatch (on the pool if there is one) and sums them into `grads`;
    /// returns the loss statistics and the summed gradient's norms outside and inside a separate critic.
    fn minibatch_gradient(&mut self, positions: Range<usize>) -> (PpoLossStats, (f64, f64)) {
        let indices = &self.permutation[positions];
        let advantages = &mut self.minibatch_advantages[..indices.len()];
        for (adv, &i) in advantages.iter_mut().zip(indices) {
            *adv = self.rollout.advantages[i];
        }
        if self.config.norm_adv {
            normalize_advantages(advantages);
        }
        let chunk = indices.len().div_ceil(GRAD_CHUNKS);
        let total = indices.len() as f32;
        let (policy, params, rollout) = (&self.policy, &self.params, &self.rollout);
        let mut loss = PpoLossConfig::from(&self.config);
        loss.kl_coef = schedule::kl_coef(&self.config, self.state.kl_coef);
        let old_log_std = &self.rollout_log_std;
        let work = |(c, worker): (usize, &mut GradWorker<P>)| {
            let start = (c * chunk).min(indices.len());
            let end = ((c + 1) * chunk).min(indices.len());
            worker.gather(rollout, &indices[start..end], &advantages[start..end]);
            if end > start {
                worker.compute(
                    policy,
                    params,
                    old_log_std,
                    &loss,
                    (end - start) as f32 / total,
                );
            }
        };
        match &self.pool {
            None => self.workers.iter_mut().enumerate().for_each(work),
            Some(pool) => pool.install(|| self.workers.par_iter_mut().enumerate().for_each(work)),
        }
        let mut stats = PpoLossStats::default();
        let mut chunks = [(&[][..], 0.0f32); GRAD_CHUNKS];
        let mut used = 0;
        for worker in self.workers.iter().filter(|w| w.rows > 0) {
            chunks[used] = (worker.grads.as_slice(), worker.weight);
            used += 1;
            stats.add_scaled(&worker.stats, worker.rows as f64 / indices.len() as f64);
        }
        let critic = self.policy.critic_params();
        let norms = optimizer::sum_chunks(
            self.grads.as_mut_slice(),
            &chunks[..used],
            &critic,
            &mut self.block_norms,
            self.pool.is_some(),
        );
        (stats, norms)
    }

    /// Several epochs of minibatch updates on the collected rollout.
    fn update(&mut self, lr: f64) -> PpoResult<(PpoLossStats, GradNorms, usize)> {
        self.adam.set_lr(lr);
        let (mb_size, batch) = (self.config.minibatch_size(), self.config.batch_size());
        let mut sum = PpoLossStats::default();
        let (mut count, mut grad_norm_sum, mut critic_norm_sum) = (0usize, 0.0, 0.0);
        let mut epoch_kl;
        for _ in 0..self.config.update_epochs {
            // From the identity each epoch, so the order depends on the RNG alone (and survives a resume).
            for (i, p) in self.permutation.iter_mut().enumerate() {
                *p = i;
            }
            self.permutation.shuffle(&mut self.state.rng);
            epoch_kl = 0.0;
            let mut epoch_count = 0;
            for start in (0..batch - batch % mb_size).step_by(mb_size) {
                let (stats, (norm, critic_norm)) = self.minibatch_gradient(start..start + mb_size);
                if !stats.loss.is_finite() {
                    return Err(PpoError::NonFinite {
                        iteration: self.state.iteration,
                        what: format!(
                            "PPO loss {} (policy {}, value {})",
                            stats.loss, stats.policy_loss, stats.value_loss
                        ),
                    });
                }
                // A norm is finite exactly when every gradient is; the full scan runs only to name the culprit.
                if !(norm.is_finite() && critic_norm.is_finite()) {
                    check::check_finite(&self.grads, "gradient").map_err(|e| {
                        PpoError::NonFinite {
                            iteration: self.state.iteration,
                            what: e.to_string(),
                        }
                    })?;
                }
                // Clipping as `nn::clip` does it (PyTorch's factor, applied only below 1), fused into Adam.
                let max_norm = self.config.max_grad_norm;
                let factor = |n: f64| {
                    let coef = max_norm / (n + 1e-6);
                    (n.is_finite() && coef < 1.0).then_some(coef as f32)
                };
                let critic = self.policy.critic_params();
                grad_norm_sum += norm;
                if critic.is_some() {
                    critic_norm_sum += critic_norm;
                }
                let step = self.adam.begin_step();
                let finite = optimizer::adam_blocks(
                    &step,
                    self.params.as_mut_slice(),
                    self.grads.as_slice(),
                    self.adam.moments_mut(),
                    (factor(norm), factor(critic_norm)),
                    &critic,
                    &mut self.block_finite,
                    self.pool.is_some(),
                );
                if !finite {
                    check::check_finite(&self.params, "parameter").map_err(|e| {
                        PpoError::NonFinite {
                            iteration: self.state.iteration,
                            what: e.to_string(),
                        }
                    })?;
                }
                sum.add_scaled(&stats, 1.0);
                count += 1;
                epoch_kl += stats.approx_kl;
                epoch_count += 1;
            }
            epoch_kl /= epoch_count.max(1) as f64;
            if self
                .config
                .target_kl
                .is_some_and(|target| epoch_kl > target)
                && self.config.lr_schedule != super::config::LrSchedule::Adaptive
            {
                break;
            }
        }
        let mean = sum.scaled(1.0 / count.max(1) as f64);
        let per_update = 1.0 / count.max(1) as f64;
        let norms = GradNorms {
            actor: grad_norm_sum * per_update,
            critic: self
                .policy
                .critic_params()
                .map(|_| critic_norm_sum * per_update),
        };
        Ok((mean, norms, count))
    }

    /// One PPO iteration: a rollout and the update on it. Runs inside the thread pool (if any), so the parallel
    /// environment steps and gradient chunks are cheap fork-joins among already running workers.
    pub fn iteration(&mut self) -> PpoResult<IterationMetrics> {
        match self.pool.clone() {
            Some(pool) => pool.install(|| self.iteration_inner()),
            None => self.iteration_inner(),
        }
    }

    fn iteration_inner(&mut self) -> PpoResult<IterationMetrics> {
        let start = Instant::now();
        let mut episodes = Vec::new();
        let lr = self
            .state
            .lr
            .before_update(&self.config, self.state.global_step);
        self.collect(&mut episodes)?;
        let collect_seconds = start.elapsed().as_secs_f64();
        let inputs = GaeInputs {
            rewards: &self.rollout.rewards,
            values: &self.rollout.values,
            terminated: &self.rollout.terminated,
            truncated: &self.rollout.truncated,
            final_values: &self.rollout.final_values,
            next_values: &self.rollout.next_values,
        };
        compute_gae(
            &inputs,
            self.config.gamma,
            self.config.gae_lambda,
            &mut self.rollout.advantages,
            &mut self.rollout.returns,
        );
        let explained = explained_variance(&self.rollout.values, &self.rollout.returns);
        let kl_coef = schedule::kl_coef(&self.config, self.state.kl_coef);
        let (stats, grad_norm, updates) = self.update(lr)?;
        self.state.lr.after_update(&self.config, stats.approx_kl);
        if self.config.kl_schedule == KlSchedule::Adaptive {
            self.state.kl_coef = Some(schedule::adapt_kl_coef(
                &self.config,
                kl_coef,
                stats.kl_penalty,
            ));
        }
        self.state.iteration += 1;
        let seconds = start.elapsed().as_secs_f64();
        let (mean_return, mean_length) = if episodes.is_empty() {
            (f64::NAN, f64::NAN)
        } else {
            let n = episodes.len() as f64;
            (
                episodes.iter().map(|e| e.0).sum::<f64>() / n,
                episodes.iter().map(|e| e.1 as f64).sum::<f64>() / n,
            )
        };
        // Columns only a run with these options has: β moves only under the adaptive schedule (otherwise it is
        // the config's `kl_coef` throughout), and only a separate critic has a gradient norm of its own.
        let mut diagnostics = Vec::new();
        if self.config.kl_schedule == KlSchedule::Adaptive {
            diagnostics.push(("kl_coef".to_string(), kl_coef));
        }
        if let Some(critic) = grad_norm.critic {
            diagnostics.push(("critic_grad_norm".to_string(), critic));
        }
        self.policy.diagnostics(&self.act_ws, &mut diagnostics);
        let log_std = self.params.slice(self.policy.log_std());
        let mean_log_std = log_std.iter().map(|&v| v as f64).sum::<f64>() / log_std.len() as f64;
        // How large the deterministic actions are (before the env clips them): on agents with a large control
        // cost (the Centipedes) a policy must shrink them before it can stand.
        let means = &self.rollout.means;
        let mean_action_sq =
            means.iter().map(|&m| (m as f64) * (m as f64)).sum::<f64>() / means.len() as f64;
        Ok(IterationMetrics {
            iteration: self.state.iteration,
            global_step: self.state.global_step,
            values: vec![
                ("policy_loss", stats.policy_loss),
                ("value_loss", stats.value_loss),
                ("entropy", stats.entropy),
                ("approx_kl", stats.approx_kl),
                ("old_approx_kl", stats.old_approx_kl),
                ("clip_fraction", stats.clip_fraction),
                ("kl_penalty", stats.kl_penalty),
                ("explained_variance", explained),
                ("grad_norm", grad_norm.actor),
                ("learning_rate", lr),
                ("mean_log_std", mean_log_std),
                ("mean_action_sq", mean_action_sq),
                ("updates", updates as f64),
                ("episodes", episodes.len() as f64),
                ("episodic_return", mean_return),
                ("episodic_length", mean_length),
            ],
            timing: vec![
                (
                    "steps_per_second",
                    self.config.batch_size() as f64 / seconds,
                ),
                ("collect_seconds", collect_seconds),
                ("update_seconds", seconds - collect_seconds),
            ],
            diagnostics,
            episodes,
        })
    }
}

/// Mean gradient norms before clipping over an iteration's minibatch updates: of everything, or of the actor
/// and the separate critic apart.
#[derive(Clone, Copy, Debug)]
struct GradNorms {
    actor: f64,
    critic: Option<f64>,
}

/// Normalises raw observation rows (`input`'s width each) into `flat` and the first rows of the policy's `input`.
fn normalize_inputs(norm: &ObsNormalizer, raw: &[f64], flat: &mut [f32], input: &mut Mat<f32>) {
    let d = input.ncols();
    let rows = raw.len() / d;
    norm.normalize_into(raw, &mut flat[..rows * d]);
    for r in 0..rows {
        for j in 0..d {
            input[(r, j)] = flat[r * d + j];
        }
    }
}
