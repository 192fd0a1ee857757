//! Running statistics for observation normalisation and reward scaling (gym's `NormalizeObservation` and
//! `NormalizeReward`, whose behaviour CleanRL's PPO results rely on). Kept in f64 and saved in checkpoints, so
//! evaluation and resumed runs use exactly the statistics training had.

use serde::{Deserialize, Serialize};

/// Per-dimension running mean and variance, merged batch by batch (Chan et al.'s parallel update).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunningMeanStd {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
    /// Starts at a tiny positive count so the first batch does not divide by zero (gym's `epsilon`).
    pub count: f64,
}

impl RunningMeanStd {
    pub fn new(dim: usize) -> RunningMeanStd {
        RunningMeanStd {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 1e-4,
        }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Merges a batch of `rows` (row-major, `dim` columns).
    pub fn update(&mut self, rows: &[f64]) {
        let dim = self.dim();
        let n = (rows.len() / dim) as f64;
        if n == 0.0 {
            return;
        }
        let total = self.count + n;
        for d in 0..dim {
            let column = rows.iter().skip(d).step_by(dim);
            let batch_mean = column.clone().sum::<f64>() / n;
            let batch_var = column.map(|x| (x - batch_mean).powi(2)).sum::<f64>() / n;
            let delta = batch_mean - self.mean[d];
            let m2 =
                self.var[d] * self.count + batch_var * n + delta * delta * self.count * n / total;
            self.mean[d] += delta * n / total;
            self.var[d] = m2 / total;
        }
        self.count = total;
    }
}

/// Normalises observations to zero mean and unit variance with running statistics, then clips.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObsNormalizer {
    pub stats: RunningMeanStd,
    pub clip: f64,
    /// When false, observations pass through unchanged (but are still clipped to ± `clip`).
    pub enabled: bool,
}

const EPS: f64 = 1e-8;

impl ObsNormalizer {
    pub fn new(dim: usize, clip: f64, enabled: bool) -> ObsNormalizer {
        ObsNormalizer {
            stats: RunningMeanStd::new(dim),
            clip,
            enabled,
        }
    }

    /// Updates the statistics with a batch of raw observations (row-major), if enabled.
    pub fn update(&mut self, rows: &[f64]) {
        if self.enabled {
            self.stats.update(rows);
        }
    }

    /// Writes the normalised rows into `out` (same shape) as f32, the policy's training type.
    pub fn normalize_into(&self, rows: &[f64], out: &mut [f32]) {
        let dim = self.stats.dim();
        for (chunk, out) in rows.chunks(dim).zip(out.chunks_mut(dim)) {
            for d in 0..dim {
                let x = if self.enabled {
                    (chunk[d] - self.stats.mean[d]) / (self.stats.var[d] + EPS).sqrt()
                } else {
                    chunk[d]
                };
                out[d] = x.clamp(-self.clip, self.clip) as f32;
            }
        }
    }
}

/// Scales rewards by the running standard deviation of each environment's discounted return, then clips.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RewardScaler {
    pub stats: RunningMeanStd,
    /// The discounted return of each environment's current episode.
    pub returns: Vec<f64>,
    pub gamma: f64,
    pub clip: f64,
    pub enabled: bool,
}

impl RewardScaler {
    pub fn new(num_envs: usize, gamma: f64, clip: f64, enabled: bool) -> RewardScaler {
        RewardScaler {
            stats: RunningMeanStd::new(1),
            returns: vec![0.0; num_envs],
            gamma,
            clip,
            enabled,
        }
    }

    /// Turns one step's raw rewards (one per environment) into training rewards, in place. `done[i]` ends
    /// environment i's episode after this step.
    pub fn scale(&mut self, rewards: &mut [f64], done: &[bool]) {
        if !self.enabled {
            return;
        }
        for (ret, &r) in self.returns.iter_mut().zip(rewards.iter()) {
            *ret = *ret * self.gamma + r;
        }
        self.stats.update(&self.returns);
        let std = (self.stats.var[0] + EPS).sqrt();
        for ((r, ret), &d) in rewards.iter_mut().zip(self.returns.iter_mut()).zip(done) {
            *r = (*r / std).clamp(-self.clip, self.clip);
            if d {
                *ret = 0.0;
            }
        }
    }
}
