//! The PPO loss on one minibatch, with its gradients with respect to the policy's outputs.
//!
//! The paper's objective, written as a loss to minimise (CleanRL's conventions for the clipped parts):
//!
//! ```text
//! L = pg_loss + β·mean_i KL(π_θ(·|s_i) ‖ π_old(·|s_i)) − c_ent·entropy + c_v·v_loss
//! pg_loss = mean_i max(−A_i r_i, −A_i clip(r_i, 1 − ε, 1 + ε)),   r_i = exp(log π_θ(a_i|s_i) − log π_old(a_i|s_i))
//! v_loss  = ½·mean_i max((V_i − R_i)², (V_old,i + clip(V_i − V_old,i, −ε, ε) − R_i)²)   (clip_vloss)
//!         = ½·mean_i (V_i − R_i)²                                                     (otherwise)
//! ```
//!
//! [`ppo_loss`] returns the value and diagnostics and writes dL/dmean, dL/dlog σ and dL/dvalue into a
//! [`PpoLossWorkspace`], ready for [`Policy::backward`](crate::policy::Policy::backward). All arithmetic is
//! in `f64`; the workspace only grows, so calls after the first at the largest minibatch allocate nothing.

use faer::MatRef;
use serde::{Deserialize, Serialize};

use super::config::PpoConfig;
use crate::nn::{Scalar, Scratch};
use crate::policy::{DiagGaussian, OutputGrads, PolicyOutput};

/// The loss's coefficients (a subset of [`PpoConfig`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpoLossConfig {
    /// Clipping ε of the ratio (and of the value change when `clip_vloss`).
    pub clip_coef: f64,
    /// Clip the value loss around the old values.
    pub clip_vloss: bool,
    /// Value loss weight c_v (α in the paper).
    pub vf_coef: f64,
    /// Entropy bonus weight c_ent.
    pub ent_coef: f64,
    /// KL penalty weight β.
    pub kl_coef: f64,
}

impl From<&PpoConfig> for PpoLossConfig {
    fn from(c: &PpoConfig) -> Self {
        Self {
            clip_coef: c.clip_coef,
            clip_vloss: c.clip_vloss,
            vf_coef: c.vf_coef,
            ent_coef: c.ent_coef,
            kl_coef: c.kl_coef,
        }
    }
}

/// What the rollout recorded for one minibatch (`B` rows, `A` action dimensions), gathered contiguously.
#[derive(Clone, Copy, Debug)]
pub struct PpoMinibatch<'a, T> {
    /// Actions taken, `B × A`.
    pub actions: MatRef<'a, T>,
    /// log π_old(a_i|s_i), `B`.
    pub old_log_prob: &'a [T],
    /// Action means of the old policy, `B × A` (for the KL penalty).
    pub old_mean: MatRef<'a, T>,
    /// log σ of the old policy, `1 × A`.
    pub old_log_std: MatRef<'a, T>,
    /// Advantages, `B`, already normalised if the run normalises them (see [`normalize_advantages`]).
    pub advantages: &'a [T],
    /// Value targets R_i, `B`.
    pub returns: &'a [T],
    /// Values predicted during the rollout, `B` (the centre of value clipping).
    pub old_values: &'a [T],
}

/// The loss and its diagnostics for one minibatch.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PpoLossStats {
    /// The total loss L.
    pub loss: f64,
    /// Clipped surrogate term.
    pub policy_loss: f64,
    /// Value term before its weight (including the ½).
    pub value_loss: f64,
    /// Mean entropy of the current policy.
    pub entropy: f64,
    /// mean((r − 1) − log r): the low-variance estimator of KL(π_old ‖ π_θ).
    pub approx_kl: f64,
    /// mean(−log r): the naive estimator.
    pub old_approx_kl: f64,
    /// Fraction of rows with |r − 1| > ε.
    pub clip_fraction: f64,
    /// mean KL(π_θ ‖ π_old), exact for Gaussians, before its weight β.
    pub kl_penalty: f64,
}

impl PpoLossStats {
    /// Adds `weight ×` each of `other`'s fields (weighted means over chunks, sums over minibatches).
    pub fn add_scaled(&mut self, other: &PpoLossStats, weight: f64) {
        self.loss += weight * other.loss;
        self.policy_loss += weight * other.policy_loss;
        self.value_loss += weight * other.value_loss;
        self.entropy += weight * other.entropy;
        self.approx_kl += weight * other.approx_kl;
        self.old_approx_kl += weight * other.old_approx_kl;
        self.clip_fraction += weight * other.clip_fraction;
        self.kl_penalty += weight * other.kl_penalty;
    }

    /// These statistics with every field multiplied by `factor`.
    pub fn scaled(&self, factor: f64) -> PpoLossStats {
        PpoLossStats {
            loss: factor * self.loss,
            policy_loss: factor * self.policy_loss,
            value_loss: factor * self.value_loss,
            entropy: factor * self.entropy,
            approx_kl: factor * self.approx_kl,
            old_approx_kl: factor * self.old_approx_kl,
            clip_fraction: factor * self.clip_fraction,
            kl_penalty: factor * self.kl_penalty,
        }
    }
}

/// Gradient buffers and per-row scratch of [`ppo_loss`], reused across minibatches.
#[derive(Clone, Debug, Default)]
pub struct PpoLossWorkspace<T> {
    dmean: Scratch<T>,
    dlog_std: Scratch<T>,
    dvalue: Scratch<T>,
    log_prob: Vec<f64>,
    kl: Vec<f64>,
    dlogp: Vec<f64>,
    dkl: Vec<f64>,
}

impl<T: Scalar> PpoLossWorkspace<T> {
    /// Buffers for minibatches of up to `max_batch` rows and `action_dim` actions.
    pub fn new(max_batch: usize, action_dim: usize) -> Self {
        let mut ws = Self::default();
        ws.prepare(max_batch, action_dim);
        ws
    }

    /// dL/dmean of the last call, `B × A`.
    pub fn dmean(&self) -> MatRef<'_, T> {
        self.dmean.view()
    }
    /// dL/dlog σ of the last call, `1 × A`.
    pub fn dlog_std(&self) -> MatRef<'_, T> {
        self.dlog_std.view()
    }
    /// dL/dvalue of the last call, `B × 1`.
    pub fn dvalue(&self) -> MatRef<'_, T> {
        self.dvalue.view()
    }
    /// All three gradients, as [`Policy::backward`](crate::policy::Policy::backward) takes them.
    pub fn grads(&self) -> OutputGrads<'_, T> {
        OutputGrads {
            mean: self.dmean(),
            log_std: self.dlog_std(),
            value: self.dvalue(),
        }
    }

    fn prepare(&mut self, batch: usize, action_dim: usize) {
        self.dmean.resize(batch, action_dim);
        self.dlog_std.resize(1, action_dim);
        self.dvalue.resize(batch, 1);
        for v in [
            &mut self.log_prob,
            &mut self.kl,
            &mut self.dlogp,
            &mut self.dkl,
        ] {
            if v.len() < batch {
                v.resize(batch, 0.0);
            }
        }
    }
}

/// One row's value loss (before the ½ and the mean) and its derivative with respect to the predicted value.
fn value_term(cfg: &PpoLossConfig, value: f64, ret: f64, old_value: f64) -> (f64, f64) {
    let err = value - ret;
    let unclipped = err * err;
    if !cfg.clip_vloss {
        return (unclipped, 2.0 * err);
    }
    let eps = cfg.clip_coef;
    let delta = value - old_value;
    let clipped_value = old_value + delta.clamp(-eps, eps);
    let clipped_err = clipped_value - ret;
    let clipped = clipped_err * clipped_err;
    if unclipped >= clipped {
        (unclipped, 2.0 * err)
    } else {
        // The clipped branch moves with the value only while the change is inside (−ε, ε).
        let inside = if delta.abs() < eps { 1.0 } else { 0.0 };
        (clipped, 2.0 * clipped_err * inside)
    }
}

/// The PPO loss of `out` (the current policy on the minibatch's inputs) against `mb`; writes dL/d(outputs) into
/// `ws` and returns the loss and diagnostics.
///
/// # Panics
/// On an empty minibatch or inconsistent shapes.
#[track_caller]
pub fn ppo_loss<T: Scalar>(
    cfg: &PpoLossConfig,
    out: &PolicyOutput<'_, T>,
    mb: &PpoMinibatch<'_, T>,
    ws: &mut PpoLossWorkspace<T>,
) -> PpoLossStats {
    let (b, a) = out.mean.shape();
    assert!(b > 0, "ppo_loss: empty minibatch");
    assert_eq!(out.value.shape(), (b, 1), "ppo_loss: value must be B × 1");
    assert_eq!(
        mb.actions.shape(),
        (b, a),
        "ppo_loss: actions must be B × A"
    );
    for (what, len) in [
        ("old_log_prob", mb.old_log_prob.len()),
        ("advantages", mb.advantages.len()),
        ("returns", mb.returns.len()),
        ("old_values", mb.old_values.len()),
    ] {
        assert_eq!(len, b, "ppo_loss: {what} needs one entry per row");
    }
    ws.prepare(b, a);
    let pi = out.distribution();
    let old = DiagGaussian::new(mb.old_mean, mb.old_log_std);
    pi.log_prob(mb.actions, &mut ws.log_prob[..b]);
    pi.kl(&old, &mut ws.kl[..b]);

    let inv_b = 1.0 / b as f64;
    let eps = cfg.clip_coef;
    let mut pg_sum = 0.0;
    let mut v_sum = 0.0;
    let mut approx_kl = 0.0;
    let mut old_approx_kl = 0.0;
    let mut clipped = 0usize;
    for (i, dvalue) in ws.dvalue.as_mut_slice().iter_mut().enumerate() {
        let log_ratio = ws.log_prob[i] - mb.old_log_prob[i].to_f64();
        let ratio = log_ratio.exp();
        let adv = mb.advantages[i].to_f64();
        let unclipped = -adv * ratio;
        let clipped_obj = -adv * ratio.clamp(1.0 - eps, 1.0 + eps);
        pg_sum += unclipped.max(clipped_obj);
        // Where the clipped term wins the ratio is outside [1 − ε, 1 + ε] (else the two are equal) and it is
        // constant there; elsewhere d(−A r)/dlog p = −A r.
        ws.dlogp[i] = if unclipped >= clipped_obj {
            -adv * ratio * inv_b
        } else {
            0.0
        };
        approx_kl += (ratio - 1.0) - log_ratio;
        old_approx_kl -= log_ratio;
        if (ratio - 1.0).abs() > eps {
            clipped += 1;
        }
        let (v, dv) = value_term(
            cfg,
            out.value[(i, 0)].to_f64(),
            mb.returns[i].to_f64(),
            mb.old_values[i].to_f64(),
        );
        v_sum += v;
        *dvalue = T::from_f64(cfg.vf_coef * 0.5 * dv * inv_b);
    }

    ws.dmean.as_mut_slice().fill(T::ZERO);
    ws.dlog_std.as_mut_slice().fill(T::ZERO);
    pi.log_prob_backward(
        mb.actions,
        &ws.dlogp[..b],
        ws.dmean.view_mut(),
        ws.dlog_std.view_mut(),
    );
    if cfg.kl_coef != 0.0 {
        ws.dkl[..b].fill(cfg.kl_coef * inv_b);
        pi.kl_backward(
            &old,
            &ws.dkl[..b],
            ws.dmean.view_mut(),
            ws.dlog_std.view_mut(),
        );
    }
    // The entropy is the same in every row, so its batch mean is one row's and −c_ent·H has dH/dlog σ_j = 1.
    pi.entropy_backward(-cfg.ent_coef, ws.dlog_std.view_mut());

    let policy_loss = pg_sum * inv_b;
    let value_loss = 0.5 * v_sum * inv_b;
    let entropy = pi.entropy();
    let kl_penalty = ws.kl[..b].iter().sum::<f64>() * inv_b;
    PpoLossStats {
        loss: policy_loss + cfg.kl_coef * kl_penalty - cfg.ent_coef * entropy
            + cfg.vf_coef * value_loss,
        policy_loss,
        value_loss,
        entropy,
        approx_kl: approx_kl * inv_b,
        old_approx_kl: old_approx_kl * inv_b,
        clip_fraction: clipped as f64 * inv_b,
        kl_penalty,
    }
}

/// `adv ← (adv − mean) / (std + 1e-8)` with the unbiased standard deviation, as CleanRL normalises each
/// minibatch's advantages. A single row becomes 0 (its std is undefined; PyTorch would give NaN).
pub fn normalize_advantages<T: Scalar>(adv: &mut [T]) {
    let n = adv.len();
    if n == 0 {
        return;
    }
    let mean = adv.iter().map(|v| v.to_f64()).sum::<f64>() / n as f64;
    let std = if n > 1 {
        let ss: f64 = adv
            .iter()
            .map(|v| {
                let d = v.to_f64() - mean;
                d * d
            })
            .sum();
        (ss / (n - 1) as f64).sqrt()
    } else {
        0.0
    };
    let inv = 1.0 / (std + 1e-8);
    for v in adv {
        *v = T::from_f64((v.to_f64() - mean) * inv);
    }
}
