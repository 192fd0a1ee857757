//! PPO hyperparameters. Defaults are CleanRL's continuous-control PPO (docs/sources.md §6) except where noted.

use serde::{Deserialize, Serialize};

/// How the learning rate changes over training.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LrSchedule {
    /// `lr` throughout.
    Constant,
    /// From `lr` down to 0 at `total_steps` (CleanRL's annealing).
    Linear,
    /// NerveNet's KL rule: after each update, divide by `adaptive_factor_down` when the mean KL exceeds
    /// `adaptive_high × target_kl`, multiply by `adaptive_factor_up` when it is below `adaptive_low × target_kl`,
    /// within [`lr_min`, `lr_max`].
    Adaptive,
}

/// How the KL penalty weight β (`kl_coef`) changes over training.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KlSchedule {
    /// β = `kl_coef` throughout.
    Constant,
    /// The PPO paper's adaptive penalty (Schulman et al. 2017, §4): after each update with mean KL d, β is
    /// doubled when d > 1.5 × `kl_target` and halved when d < `kl_target` / 1.5; it starts at `kl_coef`.
    Adaptive,
}

impl KlSchedule {
    pub fn is_constant(&self) -> bool {
        *self == KlSchedule::Constant
    }
}

const DEFAULT_KL_TARGET: f64 = 0.01;

fn is_default_kl_target(value: &f64) -> bool {
    *value == DEFAULT_KL_TARGET
}

/// Everything the PPO loop needs to know; every field is a config key under `ppo`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Environment steps to train for, in total over all environments.
    pub total_steps: u64,
    /// Parallel environments; a rollout is `num_envs × num_steps` transitions.
    pub num_envs: usize,
    /// Steps per environment per rollout.
    pub num_steps: usize,
    /// Discount γ.
    pub gamma: f64,
    /// GAE λ.
    pub gae_lambda: f64,
    /// Minibatches per epoch.
    pub num_minibatches: usize,
    /// Passes over each rollout.
    pub update_epochs: usize,
    /// Surrogate clipping ε.
    pub clip_coef: f64,
    /// Clip the value loss around the old values, as CleanRL does.
    pub clip_vloss: bool,
    /// Value loss weight α (the paper's eq. objective).
    pub vf_coef: f64,
    /// Entropy bonus weight.
    pub ent_coef: f64,
    /// KL penalty weight β on KL(π_θ ‖ π_old) (the paper's objective); 0 disables it.
    pub kl_coef: f64,
    // Keys added after runs were recorded stay out of the serialised config at their default, so older
    // runs keep their config hash and can still be resumed.
    #[serde(skip_serializing_if = "KlSchedule::is_constant")]
    pub kl_schedule: KlSchedule,
    /// The KL the adaptive schedule steers towards (its d_targ).
    #[serde(skip_serializing_if = "is_default_kl_target")]
    pub kl_target: f64,
    /// Normalise advantages per minibatch.
    pub norm_adv: bool,
    /// Stop the epochs early when the approximate KL exceeds this (and the adaptive schedule's target).
    pub target_kl: Option<f64>,
    /// Global gradient-norm clipping.
    pub max_grad_norm: f64,
    /// Adam learning rate at the start.
    pub lr: f64,
    pub lr_schedule: LrSchedule,
    /// Bounds and factors of the adaptive schedule.
    pub lr_min: f64,
    pub lr_max: f64,
    pub adaptive_high: f64,
    pub adaptive_low: f64,
    pub adaptive_factor_down: f64,
    pub adaptive_factor_up: f64,
    /// Adam ε.
    pub adam_eps: f64,
    /// Running mean/std normalisation of observations, clipped at ± `obs_clip`.
    pub norm_obs: bool,
    pub obs_clip: f64,
    /// Scale rewards by the running std of the discounted return, clipped at ± `reward_clip`.
    pub norm_reward: bool,
    pub reward_clip: f64,
    /// Initial log σ of the Gaussian policy (state-independent).
    pub init_log_std: f64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            total_steps: 1_000_000,
            num_envs: 2,
            num_steps: 1024,
            gamma: 0.99,
            gae_lambda: 0.95,
            num_minibatches: 32,
            update_epochs: 10,
            clip_coef: 0.2,
            clip_vloss: true,
            vf_coef: 0.5,
            ent_coef: 0.0,
            kl_coef: 0.0,
            kl_schedule: KlSchedule::Constant,
            kl_target: DEFAULT_KL_TARGET,
            norm_adv: true,
            target_kl: None,
            max_grad_norm: 0.5,
            lr: 3e-4,
            lr_schedule: LrSchedule::Linear,
            lr_min: 1e-6,
            lr_max: 1e-2,
            adaptive_high: 2.0,
            adaptive_low: 0.5,
            adaptive_factor_down: 2.0,
            adaptive_factor_up: 1.5,
            adam_eps: 1e-5,
            norm_obs: true,
            obs_clip: 10.0,
            norm_reward: true,
            reward_clip: 10.0,
            init_log_std: 0.0,
        }
    }
}

impl PpoConfig {
    /// Transitions per rollout.
    pub fn batch_size(&self) -> usize {
        self.num_envs * self.num_steps
    }

    /// Transitions per minibatch.
    pub fn minibatch_size(&self) -> usize {
        self.batch_size() / self.num_minibatches.max(1)
    }

    /// Checks ranges and consistency; each message names the key (relative to `ppo`) and the allowed values.
    pub fn validate(&self) -> Result<(), String> {
        let fail = |key: &str, rule: &str, got: String| {
            Err(format!("ppo.{key}: must be {rule}, got {got}"))
        };
        let positive = |x: f64| x.is_finite() && x > 0.0;
        if self.num_envs == 0 {
            return fail("num_envs", "at least 1", self.num_envs.to_string());
        }
        if self.num_steps == 0 {
            return fail("num_steps", "at least 1", self.num_steps.to_string());
        }
        if self.num_minibatches == 0 || self.num_minibatches > self.batch_size() {
            return fail(
                "num_minibatches",
                &format!("between 1 and num_envs × num_steps = {}", self.batch_size()),
                self.num_minibatches.to_string(),
            );
        }
        if self.update_epochs == 0 {
            return fail(
                "update_epochs",
                "at least 1",
                self.update_epochs.to_string(),
            );
        }
        if self.total_steps < self.batch_size() as u64 {
            return fail(
                "total_steps",
                &format!(
                    "at least one rollout (num_envs × num_steps = {})",
                    self.batch_size()
                ),
                self.total_steps.to_string(),
            );
        }
        for (key, value) in [("gamma", self.gamma), ("gae_lambda", self.gae_lambda)] {
            if !(value > 0.0 && value <= 1.0) {
                return fail(key, "in (0, 1]", value.to_string());
            }
        }
        for (key, value) in [
            ("clip_coef", self.clip_coef),
            ("max_grad_norm", self.max_grad_norm),
            ("lr", self.lr),
            ("lr_min", self.lr_min),
            ("lr_max", self.lr_max),
            ("adam_eps", self.adam_eps),
            ("obs_clip", self.obs_clip),
            ("reward_clip", self.reward_clip),
            ("adaptive_high", self.adaptive_high),
            ("adaptive_low", self.adaptive_low),
            ("adaptive_factor_down", self.adaptive_factor_down),
            ("adaptive_factor_up", self.adaptive_factor_up),
            ("kl_target", self.kl_target),
        ] {
            if !positive(value) {
                return fail(key, "a finite number > 0", value.to_string());
            }
        }
        for (key, value) in [
            ("vf_coef", self.vf_coef),
            ("ent_coef", self.ent_coef),
            ("kl_coef", self.kl_coef),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return fail(key, "a finite number ≥ 0", value.to_string());
            }
        }
        if !self.init_log_std.is_finite() {
            return fail("init_log_std", "finite", self.init_log_std.to_string());
        }
        if let Some(kl) = self.target_kl {
            if !positive(kl) {
                return fail("target_kl", "null or a finite number > 0", kl.to_string());
            }
        }
        if self.lr_schedule == LrSchedule::Adaptive && self.target_kl.is_none() {
            return fail(
                "target_kl",
                "set when lr_schedule is \"adaptive\" (its KL target)",
                "null".into(),
            );
        }
        if self.kl_schedule == KlSchedule::Adaptive && self.kl_coef == 0.0 {
            return fail(
                "kl_coef",
                "> 0 when kl_schedule is \"adaptive\" (its starting β; doubling or halving 0 leaves it 0)",
                "0".into(),
            );
        }
        if self.lr_min > self.lr_max {
            return fail(
                "lr_min",
                &format!("≤ lr_max ({})", self.lr_max),
                self.lr_min.to_string(),
            );
        }
        Ok(())
    }
}
