//! Learning-rate schedules: constant, linear annealing (CleanRL) and NerveNet's adaptive KL rule.

use serde::{Deserialize, Serialize};

use super::config::{KlSchedule, LrSchedule, PpoConfig};

/// The current learning rate and how it moves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LrState {
    pub lr: f64,
}

impl LrState {
    pub fn new(config: &PpoConfig) -> LrState {
        LrState { lr: config.lr }
    }

    /// The rate for the update that starts after `steps_done` of `total_steps` environment steps.
    pub fn before_update(&mut self, config: &PpoConfig, steps_done: u64) -> f64 {
        if config.lr_schedule == LrSchedule::Linear {
            let remaining = 1.0 - steps_done as f64 / config.total_steps as f64;
            self.lr = config.lr * remaining.max(0.0);
        }
        self.lr
    }

    /// Adapts the rate to the KL the update produced (adaptive schedule only).
    pub fn after_update(&mut self, config: &PpoConfig, kl: f64) {
        let (LrSchedule::Adaptive, Some(target)) = (config.lr_schedule, config.target_kl) else {
            return;
        };
        if kl > config.adaptive_high * target {
            self.lr /= config.adaptive_factor_down;
        } else if kl < config.adaptive_low * target {
            self.lr *= config.adaptive_factor_up;
        }
        self.lr = self.lr.clamp(config.lr_min, config.lr_max);
    }
}

/// The KL penalty weight β for the next update: `kl_coef` until the adaptive schedule has moved it.
pub fn kl_coef(config: &PpoConfig, state: Option<f64>) -> f64 {
    match config.kl_schedule {
        KlSchedule::Constant => config.kl_coef,
        KlSchedule::Adaptive => state.unwrap_or(config.kl_coef),
    }
}

/// β after an update whose mean KL(π_θ ‖ π_old) was `kl` (the PPO paper's rule; constant: unchanged).
pub fn adapt_kl_coef(config: &PpoConfig, beta: f64, kl: f64) -> f64 {
    if config.kl_schedule != KlSchedule::Adaptive {
        return beta;
    }
    if kl > 1.5 * config.kl_target {
        beta * 2.0
    } else if kl < config.kl_target / 1.5 {
        beta / 2.0
    } else {
        beta
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adaptive_kl_doubles_above_and_halves_below_the_band() {
        let config = PpoConfig {
            kl_coef: 1.0,
            kl_schedule: KlSchedule::Adaptive,
            kl_target: 0.01,
            ..Default::default()
        };
        assert_eq!(kl_coef(&config, None), 1.0, "starts at kl_coef");
        assert_eq!(
            adapt_kl_coef(&config, 1.0, 0.016),
            2.0,
            "above 1.5 × target"
        );
        assert_eq!(
            adapt_kl_coef(&config, 1.0, 0.006),
            0.5,
            "below target / 1.5"
        );
        assert_eq!(adapt_kl_coef(&config, 1.0, 0.0149), 1.0, "inside the band");
        assert_eq!(adapt_kl_coef(&config, 1.0, 0.0067), 1.0, "inside the band");
        assert_eq!(kl_coef(&config, Some(0.25)), 0.25, "then follows the state");
        let constant = PpoConfig {
            kl_coef: 0.3,
            ..Default::default()
        };
        assert_eq!(adapt_kl_coef(&constant, 0.3, 1.0), 0.3);
        assert_eq!(
            kl_coef(&constant, Some(7.0)),
            0.3,
            "constant ignores any state"
        );
    }

    #[test]
    fn linear_anneals_to_zero() {
        let config = PpoConfig {
            lr: 1e-3,
            total_steps: 1000,
            lr_schedule: LrSchedule::Linear,
            ..Default::default()
        };
        let mut lr = LrState::new(&config);
        assert_eq!(lr.before_update(&config, 0), 1e-3);
        assert!((lr.before_update(&config, 250) - 7.5e-4).abs() < 1e-15);
        assert_eq!(lr.before_update(&config, 1000), 0.0);
    }

    #[test]
    fn adaptive_follows_nervenets_rule_within_bounds() {
        let config = PpoConfig {
            lr: 1e-3,
            lr_schedule: LrSchedule::Adaptive,
            target_kl: Some(0.01),
            lr_min: 1e-4,
            lr_max: 2e-3,
            ..Default::default()
        };
        let mut lr = LrState::new(&config);
        lr.after_update(&config, 0.03);
        assert!((lr.lr - 5e-4).abs() < 1e-15, "KL above 2× target halves");
        lr.after_update(&config, 0.001);
        assert!(
            (lr.lr - 7.5e-4).abs() < 1e-15,
            "KL below ½ target multiplies by 1.5"
        );
        lr.after_update(&config, 0.01);
        assert!(
            (lr.lr - 7.5e-4).abs() < 1e-15,
            "KL near target keeps the rate"
        );
        for _ in 0..20 {
            lr.after_update(&config, 1.0);
        }
        assert_eq!(lr.lr, 1e-4, "clamped at lr_min");
        let constant = PpoConfig {
            lr_schedule: LrSchedule::Constant,
            ..config
        };
        let mut fixed = LrState::new(&constant);
        fixed.after_update(&constant, 1.0);
        assert_eq!(fixed.before_update(&constant, 500), 1e-3);
    }
}
