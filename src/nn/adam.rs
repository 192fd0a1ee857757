//! Adam with bias correction, in PyTorch's formulation, over a flat [`ParamBuf`].

use serde::{Deserialize, Serialize};

use super::error::{NnError, NnResult};
use super::io::{load_record, record_bytes, ByteReader, ByteWriter};
use super::params::ParamBuf;
use super::scalar::Scalar;

const ADAM_MAGIC: &[u8; 8] = b"CGNNADAM";
const ADAM_VERSION: u32 = 1;

/// Adam hyper-parameters. Defaults are CleanRL's PPO: lr 3e-4, betas (0.9, 0.999), eps 1e-5.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    /// Learning rate (may be changed between steps with [`Adam::set_lr`]).
    pub lr: f64,
    /// Decay of the first moment.
    pub beta1: f64,
    /// Decay of the second moment.
    pub beta2: f64,
    /// Added to the bias-corrected RMS before dividing.
    pub eps: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            lr: 3e-4,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-5,
        }
    }
}

/// Adam's state for one model: hyper-parameters, both moment buffers and the step count.
///
/// Owns `m` and `v` (same layout as the parameters). All of it is saved by [`Adam::to_bytes`], so a resumed run
/// continues bit-identically.
#[derive(Clone, Debug)]
pub struct Adam<T> {
    config: AdamConfig,
    m: ParamBuf<T>,
    v: ParamBuf<T>,
    step: u64,
}

impl<T: Scalar> Adam<T> {
    /// Fresh state (zero moments, step 0) for the parameters in `params`.
    pub fn new(params: &ParamBuf<T>, config: AdamConfig) -> Self {
        Self {
            config,
            m: params.zeros_like(),
            v: params.zeros_like(),
            step: 0,
        }
    }

    /// The hyper-parameters.
    pub fn config(&self) -> &AdamConfig {
        &self.config
    }
    /// Current learning rate.
    pub fn lr(&self) -> f64 {
        self.config.lr
    }
    /// Sets the learning rate used by the next [`Adam::step`] (annealing, adaptive-KL schedules).
    pub fn set_lr(&mut self, lr: f64) {
        self.config.lr = lr;
    }
    /// Number of steps taken.
    pub fn step_count(&self) -> u64 {
        self.step
    }
    /// First-moment estimate.
    pub fn first_moment(&self) -> &ParamBuf<T> {
        &self.m
    }
    /// Second-moment estimate.
    pub fn second_moment(&self) -> &ParamBuf<T> {
        &self.v
    }

    /// One update of `params` from `grads`:
    ///
    /// ```text
    /// t += 1;  m = β1 m + (1-β1) g;  v = β2 v + (1-β2) g²
    /// p -= (lr / (1-β1ᵗ)) · m / (√v / √(1-β2ᵗ) + eps)
    /// ```
    #[track_caller]
    pub fn step(&mut self, params: &mut ParamBuf<T>, grads: &ParamBuf<T>) {
        self.m.assert_same_layout(params);
        params.assert_same_layout(grads);
        self.step += 1;
        let AdamConfig {
            lr,
            beta1,
            beta2,
            eps,
        } = self.config;
        // Scalar factors in f64: β^t for large t underflows gracefully and loses nothing for f32 training.
        let t = self.step as f64;
        let bc1 = 1.0 - beta1.powf(t);
        let bc2_sqrt = (1.0 - beta2.powf(t)).sqrt();
        let step_size = T::from_f64(lr / bc1);
        let inv_bc2_sqrt = T::from_f64(1.0 / bc2_sqrt);
        let (b1, b2) = (T::from_f64(beta1), T::from_f64(beta2));
        let (c1, c2) = (T::from_f64(1.0 - beta1), T::from_f64(1.0 - beta2));
        let eps = T::from_f64(eps);
        let p = params.as_mut_slice();
        let g = grads.as_slice();
        let m = self.m.as_mut_slice();
        let v = self.v.as_mut_slice();
        for k in 0..p.len() {
            let gk = g[k];
            m[k] = b1 * m[k] + c1 * gk;
            v[k] = b2 * v[k] + c2 * gk * gk;
            let denom = v[k].sqrt() * inv_bc2_sqrt + eps;
            p[k] -= step_size * m[k] / denom;
        }
    }

    /// Appends the whole state as a checkpoint record.
    pub fn write_record(&self, w: &mut ByteWriter) {
        w.bytes(ADAM_MAGIC);
        w.u32(ADAM_VERSION);
        w.f64(self.config.lr);
        w.f64(self.config.beta1);
        w.f64(self.config.beta2);
        w.f64(self.config.eps);
        w.u64(self.step);
        self.m.write_record(w);
        self.v.write_record(w);
    }

    /// Reads a record written by [`Adam::write_record`]; the moments must match this state's layout.
    ///
    /// On error `self` is unchanged.
    pub fn read_record(&mut self, r: &mut ByteReader<'_>) -> NnResult<()> {
        r.magic(ADAM_MAGIC, "Adam state")?;
        let version = r.u32("Adam format version")?;
        if version != ADAM_VERSION {
            return Err(NnError::UnsupportedVersion {
                what: "Adam state",
                found: version,
                supported: ADAM_VERSION,
            });
        }
        let config = AdamConfig {
            lr: r.f64("Adam lr")?,
            beta1: r.f64("Adam beta1")?,
            beta2: r.f64("Adam beta2")?,
            eps: r.f64("Adam eps")?,
        };
        let step = r.u64("Adam step")?;
        let mut m = self.m.clone();
        m.read_record(r)?;
        let mut v = self.v.clone();
        v.read_record(r)?;
        *self = Self { config, m, v, step };
        Ok(())
    }

    /// The whole state as a standalone record.
    pub fn to_bytes(&self) -> Vec<u8> {
        record_bytes(|w| self.write_record(w))
    }

    /// Restores state saved by [`Adam::to_bytes`]; errors on any mismatch or trailing bytes.
    pub fn load_bytes(&mut self, bytes: &[u8]) -> NnResult<()> {
        load_record(self, bytes, Self::read_record)
    }
}
