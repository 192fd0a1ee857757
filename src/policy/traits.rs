//! The interface every policy architecture implements (the MLP baseline, NerveNet, CoordiGraph) and PPO drives.
//!
//! A policy maps a `batch × input_dim` matrix of per-sample features (the flat observation for the MLP; graph
//! policies define their own flat encoding of a sample) to the mean of a diagonal Gaussian over actions
//! (`batch × action_dim`) and a value estimate (`batch × 1`), with one state-independent log σ parameter.
//!
//! The trait is statically dispatched: PPO is generic over `P: Policy`, and the methods are generic over the
//! scalar type (`f32` training, `f64` gradient checks). Like the nn layers, a policy holds only parameter handles;
//! values live in a [`ParamBuf`] with the policy's [`ParamLayout`], forward caches live in a caller-owned
//! [`Policy::Workspace`], and [`Policy::backward`] adds into a gradient buffer.

use std::sync::Arc;

use faer::{MatRef, Par};
use rand::Rng;

use super::gaussian::DiagGaussian;
use super::spec::PolicySpec;
use crate::nn::{Param, ParamBuf, ParamLayout, Scalar};

/// What a forward pass produces: action means, the log σ row and values.
#[derive(Clone, Copy, Debug)]
pub struct PolicyOutput<'a, T> {
    /// Action means, `batch × action_dim`.
    pub mean: MatRef<'a, T>,
    /// State-independent log σ, `1 × action_dim`.
    pub log_std: MatRef<'a, T>,
    /// Value estimates, `batch × 1`.
    pub value: MatRef<'a, T>,
}

impl<'a, T: Scalar> PolicyOutput<'a, T> {
    /// The action distribution of every row.
    pub fn distribution(&self) -> DiagGaussian<'a, T> {
        DiagGaussian::new(self.mean, self.log_std)
    }
    /// Number of rows.
    pub fn batch(&self) -> usize {
        self.mean.nrows()
    }
}

/// A loss's derivatives with respect to a [`PolicyOutput`]: the input of [`Policy::backward`].
#[derive(Clone, Copy, Debug)]
pub struct OutputGrads<'a, T> {
    /// dL/dmean, `batch × action_dim`.
    pub mean: MatRef<'a, T>,
    /// dL/dlog σ, `1 × action_dim`.
    pub log_std: MatRef<'a, T>,
    /// dL/dvalue, `batch × 1`.
    pub value: MatRef<'a, T>,
}

/// A Gaussian actor-critic policy over flat per-sample features.
///
/// `Send + Sync` because rollout and update workers share one policy by reference; each worker owns its own
/// workspace and gradient buffer.
pub trait Policy: Send + Sync {
    /// Forward caches needed by [`Policy::backward`], sized for a maximum batch. After one call at the largest
    /// batch, forward and backward allocate nothing (with `Par::Seq`).
    type Workspace<T: Scalar>: Send;

    /// Width of the per-sample input features.
    fn input_dim(&self) -> usize;
    /// Action dimension.
    fn action_dim(&self) -> usize;
    /// The parameter layout; every parameter, gradient and optimiser buffer of this policy uses it.
    fn layout(&self) -> &Arc<ParamLayout>;
    /// The state-independent log σ parameter (`1 × action_dim`).
    fn log_std(&self) -> Param;
    /// Self-description for checkpoints: parameters load only into a policy with the same architecture.
    fn spec(&self) -> PolicySpec;

    /// Writes initial values into every parameter (log σ at its configured initial value).
    fn init_params<T: Scalar>(&self, params: &mut ParamBuf<T>, rng: &mut impl Rng);

    /// A workspace for batches of up to `max_batch` rows (larger batches grow it once).
    fn workspace<T: Scalar>(&self, max_batch: usize) -> Self::Workspace<T>;

    /// Forward pass on `input` (`batch × input_dim`). The outputs live in `ws` and `params`; the caches for
    /// [`Policy::backward`] stay in `ws`.
    fn forward<'a, T: Scalar>(
        &self,
        params: &'a ParamBuf<T>,
        ws: &'a mut Self::Workspace<T>,
        input: MatRef<'_, T>,
        par: Par,
    ) -> PolicyOutput<'a, T>;

    /// Backward pass for the last forward on `ws` (whose input was `input`): adds dL/dθ for every parameter,
    /// including log σ, into `grads`.
    fn backward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut Self::Workspace<T>,
        input: MatRef<'_, T>,
        dout: OutputGrads<'_, T>,
        par: Par,
    );

    /// The flat range of a separate critic's parameters (`critic.*`), whose gradients PPO clips apart from the
    /// actor's; `None` when one network serves both losses.
    fn critic_params(&self) -> Option<core::ops::Range<usize>> {
        None
    }

    /// Diagnostics of the last forward pass on `ws`, as `(name, value)` pairs appended to `out` (e.g.
    /// CoordiGraph's mean Gram norm per layer). None by default.
    fn diagnostics<T: Scalar>(&self, ws: &Self::Workspace<T>, out: &mut Vec<(String, f64)>) {
        let _ = (ws, out);
    }

    /// Number of scalar parameters.
    fn num_params(&self) -> usize {
        self.layout().len()
    }

    /// A freshly initialised parameter buffer.
    fn new_params<T: Scalar>(&self, rng: &mut impl Rng) -> ParamBuf<T> {
        let mut params = ParamBuf::zeros(self.layout());
        self.init_params(&mut params, rng);
        params
    }
}
