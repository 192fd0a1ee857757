//! Learning-rate schedules: constant, linear annealing (CleanRL) and NerveNet's adaptive KL rule.

use serde::{Deserialize, Serialize};

use super::config::{LrSchedule, PpoConfig};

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

#[cfg(test)]
mod tests {
    use super::*;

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
