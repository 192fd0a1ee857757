//! Adam with bias correction, in PyTorch's formulation, over a flat [`ParamBuf`].

use serde::{Deserialize, Serialize};

use super::error::{NnError, NnResult};
use super::io::{load_record, record_bytes, ByteReader, ByteWriter};
use super::params::ParamBuf;
use super::scalar::Scalar;
use faer::traits::pulp::{self, Simd, WithSimd};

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

/// The scalar factors of one Adam step ([`Adam::begin_step`]).
#[derive(Clone, Copy, Debug)]
pub struct AdamStep<T> {
    step_size: T,
    inv_bc2_sqrt: T,
    b1: T,
    b2: T,
    c1: T,
    c2: T,
    eps: T,
}

impl<T: Scalar> AdamStep<T> {
    /// The update of [`Adam::step`] on matching slices of parameters, gradients and moments; with
    /// `grad_scale = Some(c)` each gradient is multiplied by `c` first (gradient clipping fused into the step:
    /// the same rounding as scaling the gradients beforehand).
    #[track_caller]
    pub fn apply(&self, p: &mut [T], g: &[T], m: &mut [T], v: &mut [T], grad_scale: Option<T>) {
        let n = p.len();
        assert!(
            g.len() == n && m.len() == n && v.len() == n,
            "AdamStep::apply: slices of different lengths"
        );
        // Per element the same IEEE operations whatever the vector width (no contraction into FMAs), so the
        // vectorised loop is bit-identical to the scalar one. The loop runs inside `with_simd` with the factors
        // as locals and the slices zipped (a closure over captured factors and indexed slices compiled to scalar
        // code that reloaded every factor per element).
        pulp::Arch::new().dispatch(AdamLoop {
            step: *self,
            p,
            g,
            m,
            v,
            grad_scale,
        });
    }
}

struct AdamLoop<'a, T> {
    step: AdamStep<T>,
    p: &'a mut [T],
    g: &'a [T],
    m: &'a mut [T],
    v: &'a mut [T],
    grad_scale: Option<T>,
}

impl<T: Scalar> WithSimd for AdamLoop<'_, T> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: Simd>(self, _simd: S) {
        let AdamStep {
            step_size,
            inv_bc2_sqrt,
            b1,
            b2,
            c1,
            c2,
            eps,
        } = self.step;
        let lanes = self
            .p
            .iter_mut()
            .zip(self.g)
            .zip(self.m.iter_mut())
            .zip(self.v.iter_mut());
        match self.grad_scale {
            None => {
                for (((p, &g), m), v) in lanes {
                    *m = b1 * *m + c1 * g;
                    *v = b2 * *v + c2 * g * g;
                    let denom = (*v).sqrt() * inv_bc2_sqrt + eps;
                    *p -= step_size * *m / denom;
                }
            }
            Some(c) => {
                for (((p, &g), m), v) in lanes {
                    let g = g * c;
                    *m = b1 * *m + c1 * g;
                    *v = b2 * *v + c2 * g * g;
                    let denom = (*v).sqrt() * inv_bc2_sqrt + eps;
                    *p -= step_size * *m / denom;
                }
            }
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
        let step = self.begin_step();
        step.apply(
            params.as_mut_slice(),
            grads.as_slice(),
            self.m.as_mut_slice(),
            self.v.as_mut_slice(),
            None,
        );
    }

    /// Counts one step and returns its scalar factors, for a caller that applies the update to the parameters
    /// piece by piece ([`AdamStep::apply`] on matching slices of the parameters, gradients and
    /// [`Adam::moments_mut`]), e.g. in parallel blocks. Every element must then be updated exactly once.
    pub fn begin_step(&mut self) -> AdamStep<T> {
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
        AdamStep {
            step_size: T::from_f64(lr / bc1),
            inv_bc2_sqrt: T::from_f64(1.0 / bc2_sqrt),
            b1: T::from_f64(beta1),
            b2: T::from_f64(beta2),
            c1: T::from_f64(1.0 - beta1),
            c2: T::from_f64(1.0 - beta2),
            eps: T::from_f64(eps),
        }
    }

    /// Both moment buffers, mutably (flat, in the parameters' layout), for [`AdamStep::apply`].
    pub fn moments_mut(&mut self) -> (&mut [T], &mut [T]) {
        (self.m.as_mut_slice(), self.v.as_mut_slice())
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
