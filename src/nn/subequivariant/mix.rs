//! Channel mixing with appended globals: `Z' = [Z W, G]` (bias-free, so it commutes with any rotation or
//! reflection of the coordinates).

use faer::{MatMut, MatRef, Par};
use rand::Rng;

use super::{col, col_mut, stack_rows};
use crate::nn::input_grad::InputGrad;
use crate::nn::linear::Linear;
use crate::nn::params::{Param, ParamBuf, ParamLayout};
use crate::nn::scalar::Scalar;

/// `Z'_r = [Z_r W, G_s]` for every row `r = node·batch + s`: `Z_r` is `3 × channels`, `W` is
/// `channels × (out_channels − globals)`, `G_s` the `3 × globals` global vectors of sample `s`.
///
/// Holds one parameter handle, `{prefix}.weight`; no bias, since an offset would break equivariance.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ChannelMix {
    mix: Linear,
    globals: usize,
}

impl ChannelMix {
    /// Registers `{prefix}.weight` (`channels × (out_channels − globals)`).
    ///
    /// # Panics
    /// If `out_channels <= globals`: at least one mixed channel is needed.
    #[track_caller]
    pub fn new(
        layout: &mut ParamLayout,
        prefix: &str,
        channels: usize,
        out_channels: usize,
        globals: usize,
    ) -> Self {
        assert!(
            out_channels > globals,
            "ChannelMix: {out_channels} output channels leave no room for mixing after {globals} globals"
        );
        Self {
            mix: Linear::new_no_bias(layout, prefix, channels, out_channels - globals),
            globals,
        }
    }

    /// Input channels `m`.
    pub fn channels(&self) -> usize {
        self.mix.input()
    }
    /// Output channels `k` (mixed channels, then the globals).
    pub fn out_channels(&self) -> usize {
        self.mix.output() + self.globals
    }
    /// Number of global vectors appended.
    pub fn globals(&self) -> usize {
        self.globals
    }
    /// The mixing weight handle.
    pub fn weight(&self) -> Param {
        self.mix.weight()
    }

    /// Orthogonal mixing weight scaled by `gain`.
    pub fn init_orthogonal<T: Scalar>(
        &self,
        params: &mut ParamBuf<T>,
        gain: f64,
        rng: &mut impl Rng,
    ) {
        self.mix.init_orthogonal(params, gain, rng);
    }

    /// `z_prime = [z W, G]` for a `3·rows × channels` stack `z` and a `3·batch × globals` stack `globals`
    /// (`rows` a multiple of `batch`, node-major) into a `3·rows × out_channels` stack.
    #[track_caller]
    pub fn forward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        z: MatRef<'_, T>,
        globals: MatRef<'_, T>,
        mut z_prime: MatMut<'_, T>,
        par: Par,
    ) {
        let rows = stack_rows(z.nrows(), "ChannelMix z");
        let batch = stack_rows(globals.nrows(), "ChannelMix globals");
        assert_eq!(globals.ncols(), self.globals, "ChannelMix: globals width");
        assert!(
            batch > 0 && rows % batch == 0,
            "ChannelMix: {rows} rows are not whole nodes of a batch of {batch}"
        );
        assert_eq!(
            z_prime.shape(),
            (z.nrows(), self.out_channels()),
            "ChannelMix: z_prime shape"
        );
        let mixed = self.mix.output();
        self.mix
            .forward(params, z, z_prime.as_mut().subcols_mut(0, mixed), par);
        let nodes = rows / batch;
        for q in 0..self.globals {
            let g = col(globals, q);
            let out = col_mut(z_prime.as_mut(), mixed + q);
            for a in 0..3 {
                let src = &g[a * batch..(a + 1) * batch];
                for n in 0..nodes {
                    let start = a * rows + n * batch;
                    out[start..start + batch].copy_from_slice(src);
                }
            }
        }
    }

    /// Backward pass: `dW += zᵀ dZ'_mixed` and `dz (=|+=) dZ'_mixed Wᵀ` unless skipped. The globals are inputs
    /// (gravity, task direction) and get no gradient.
    #[track_caller]
    pub fn backward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        z: MatRef<'_, T>,
        dz_prime: MatRef<'_, T>,
        dz: InputGrad<'_, T>,
        par: Par,
    ) {
        assert_eq!(
            dz_prime.shape(),
            (z.nrows(), self.out_channels()),
            "ChannelMix: dz_prime shape"
        );
        self.mix.backward(
            params,
            grads,
            z,
            dz_prime.subcols(0, self.mix.output()),
            dz,
            par,
        );
    }
}
