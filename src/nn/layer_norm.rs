//! Layer normalisation over the features of each row (Ba et al. 2016; PyTorch's `nn.LayerNorm` over the last
//! dimension, biased variance, `eps` inside the square root).
//!
//! ```text
//! μ_r = mean_c x_rc,   σ²_r = mean_c (x_rc − μ_r)²,   x̂_rc = (x_rc − μ_r) / √(σ²_r + ε)
//! y_rc = γ_c x̂_rc + β_c
//! ```
//!
//! Backward, with `g_rc = dy_rc γ_c` and `ρ_r = 1/√(σ²_r + ε)`:
//! `dx_rc = ρ_r (g_rc − mean_c g_rc − x̂_rc mean_c(g_rc x̂_rc))`, `dγ_c += Σ_r dy_rc x̂_rc`, `dβ_c += Σ_r dy_rc`.

use faer::{Accum, MatMut, MatRef};

use super::fastmath;
use super::input_grad::InputGrad;
use super::params::{Param, ParamBuf, ParamLayout};
use super::scalar::Scalar;
use super::scratch::Scratch;

/// ε of the variance, PyTorch's default.
pub const LAYER_NORM_EPS: f64 = 1e-5;

/// A layer norm over `width` features: `{prefix}.gain` (γ, `1 × width`) and `{prefix}.bias` (β, `1 × width`).
///
/// Holds parameter handles only; the caches of a forward pass live in a [`LayerNormWorkspace`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LayerNorm {
    gain: Param,
    bias: Param,
    width: usize,
}

/// x̂ and `1/√(σ² + ε)` of the last forward pass, and backward scratch.
#[derive(Clone, Debug)]
pub struct LayerNormWorkspace<T> {
    /// x̂ (`rows × width`); in the backward pass, `g = dy ⊙ γ` replaces it only in `scaled`.
    normalized: Scratch<T>,
    /// `dy ⊙ γ` (`rows × width`).
    scaled: Scratch<T>,
    /// `1/√(σ²_r + ε)` per row.
    inv_std: Scratch<T>,
    /// Per-row sums (the mean, then `mean_c g`).
    sum_a: Scratch<T>,
    /// Per-row sums (the variance, then `mean_c g x̂`).
    sum_b: Scratch<T>,
}

impl<T: Scalar> LayerNormWorkspace<T> {
    /// Buffers for up to `max_rows` rows.
    pub fn new(norm: &LayerNorm, max_rows: usize) -> Self {
        Self {
            normalized: Scratch::new(max_rows, norm.width),
            scaled: Scratch::new(max_rows, norm.width),
            inv_std: Scratch::new(max_rows, 1),
            sum_a: Scratch::new(max_rows, 1),
            sum_b: Scratch::new(max_rows, 1),
        }
    }
    /// x̂ of the last forward pass.
    pub fn normalized(&self) -> MatRef<'_, T> {
        self.normalized.view()
    }
    /// Rows of the last forward pass.
    pub fn rows(&self) -> usize {
        self.normalized.nrows()
    }
}

impl LayerNorm {
    /// Registers `{prefix}.gain` and `{prefix}.bias` (`1 × width` each).
    ///
    /// # Panics
    /// If `width` is 0.
    #[track_caller]
    pub fn new(layout: &mut ParamLayout, prefix: &str, width: usize) -> Self {
        assert!(width > 0, "LayerNorm: width must be at least 1");
        Self {
            gain: layout.add(format!("{prefix}.gain"), 1, width),
            bias: layout.add(format!("{prefix}.bias"), 1, width),
            width,
        }
    }

    /// Number of features normalised per row.
    pub fn width(&self) -> usize {
        self.width
    }
    /// γ.
    pub fn gain(&self) -> Param {
        self.gain
    }
    /// β.
    pub fn bias(&self) -> Param {
        self.bias
    }

    /// γ = 1, β = 0 (PyTorch's initialisation).
    pub fn init<T: Scalar>(&self, params: &mut ParamBuf<T>) {
        params.slice_mut(self.gain).fill(T::ONE);
        params.slice_mut(self.bias).fill(T::ZERO);
    }

    /// `y = LayerNorm(x)` for `rows × width` matrices (any strides).
    #[track_caller]
    pub fn forward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &mut LayerNormWorkspace<T>,
        x: MatRef<'_, T>,
        mut y: MatMut<'_, T>,
    ) {
        assert_eq!(x.ncols(), self.width, "LayerNorm: input width");
        assert_eq!(y.shape(), x.shape(), "LayerNorm: output shape");
        ws.normalized.resize(x.nrows(), self.width);
        ws.normalized.view_mut().copy_from(x);
        self.normalize(ws);
        self.affine(params, ws, y.as_mut());
    }

    /// `x ← LayerNorm(x)` in place.
    #[track_caller]
    pub fn forward_in_place<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &mut LayerNormWorkspace<T>,
        mut x: MatMut<'_, T>,
    ) {
        assert_eq!(x.ncols(), self.width, "LayerNorm: input width");
        ws.normalized.resize(x.nrows(), self.width);
        ws.normalized.view_mut().copy_from(x.as_ref());
        self.normalize(ws);
        self.affine(params, ws, x.as_mut());
    }

    /// `ws.normalized ← x̂` from `ws.normalized = x`, and `ws.inv_std`.
    fn normalize<T: Scalar>(&self, ws: &mut LayerNormWorkspace<T>) {
        let rows = ws.normalized.nrows();
        let w = self.width;
        ws.inv_std.resize(rows, 1);
        ws.sum_a.resize(rows, 1);
        if rows == 0 {
            return;
        }
        let inv_w = T::ONE / T::from_f64(w as f64);
        let eps = T::from_f64(LAYER_NORM_EPS);
        let data = ws.normalized.as_mut_slice();
        let mean = ws.sum_a.as_mut_slice();
        let var = ws.inv_std.as_mut_slice();
        fastmath::vectorize(
            #[inline(always)]
            || {
                mean.fill(T::ZERO);
                for column in data.chunks_exact(rows) {
                    for (m, &v) in mean.iter_mut().zip(column) {
                        *m += v;
                    }
                }
                for m in mean.iter_mut() {
                    *m *= inv_w;
                }
                var.fill(T::ZERO);
                for column in data.chunks_exact_mut(rows) {
                    for ((s, v), &m) in var.iter_mut().zip(column.iter_mut()).zip(mean.iter()) {
                        *v -= m;
                        *s += *v * *v;
                    }
                }
            },
        );
        for s in var.iter_mut() {
            *s = T::ONE / (*s * inv_w + eps).sqrt();
        }
        fastmath::vectorize(
            #[inline(always)]
            || {
                for column in data.chunks_exact_mut(rows) {
                    for (v, &r) in column.iter_mut().zip(var.iter()) {
                        *v *= r;
                    }
                }
            },
        );
    }

    /// `y = γ ⊙ x̂ + β`.
    fn affine<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &LayerNormWorkspace<T>,
        mut y: MatMut<'_, T>,
    ) {
        let (gain, bias) = (params.slice(self.gain), params.slice(self.bias));
        let xhat = ws.normalized.view();
        for c in 0..self.width {
            let (g, b) = (gain[c], bias[c]);
            faer::zip!(y.as_mut().col_mut(c), xhat.col(c))
                .for_each(|faer::unzip!(y, x)| *y = g * *x + b);
        }
    }

    /// Backward pass for the last forward on `ws`, given `dy = dL/dy`: accumulates dγ and dβ into `grads` and
    /// writes or adds dL/dx unless skipped.
    #[track_caller]
    pub fn backward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut LayerNormWorkspace<T>,
        dy: MatRef<'_, T>,
        dx: InputGrad<'_, T>,
    ) {
        self.backward_core(params, grads, ws, dy);
        if let Some((mut dx, accum)) = dx.into_parts() {
            assert_eq!(dx.shape(), dy.shape(), "LayerNorm: dx shape");
            let g = ws.scaled.view();
            match accum {
                Accum::Replace => dx.copy_from(g),
                Accum::Add => faer::zip!(dx, g).for_each(|faer::unzip!(d, g)| *d += *g),
            }
        }
    }

    /// [`LayerNorm::backward`] with dL/dy read from `d` and dL/dx written over it.
    #[track_caller]
    pub fn backward_in_place<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut LayerNormWorkspace<T>,
        mut d: MatMut<'_, T>,
    ) {
        self.backward_core(params, grads, ws, d.as_ref());
        d.copy_from(ws.scaled.view());
    }

    /// Parameter gradients, and dL/dx into `ws.scaled`.
    #[track_caller]
    fn backward_core<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut LayerNormWorkspace<T>,
        dy: MatRef<'_, T>,
    ) {
        let rows = ws.normalized.nrows();
        let w = self.width;
        assert_eq!(
            dy.shape(),
            (rows, w),
            "LayerNorm: dy shape differs from the forward pass"
        );
        ws.scaled.resize(rows, w);
        ws.scaled.view_mut().copy_from(dy);
        ws.sum_a.resize(rows, 1);
        ws.sum_b.resize(rows, 1);
        if rows == 0 {
            return;
        }
        let xhat = ws.normalized.as_slice();
        let g = ws.scaled.as_mut_slice();
        column_sums(grads.slice_mut(self.gain), g, Some(xhat), rows);
        column_sums(grads.slice_mut(self.bias), g, None, rows);
        let gain = params.slice(self.gain);
        let inv_w = T::ONE / T::from_f64(w as f64);
        let (a, b) = (ws.sum_a.as_mut_slice(), ws.sum_b.as_mut_slice());
        let inv_std = ws.inv_std.as_slice();
        fastmath::vectorize(
            #[inline(always)]
            || {
                a.fill(T::ZERO);
                b.fill(T::ZERO);
                for (c, (gc, xc)) in g
                    .chunks_exact_mut(rows)
                    .zip(xhat.chunks_exact(rows))
                    .enumerate()
                {
                    let gamma = gain[c];
                    for (((v, &x), a), b) in
                        gc.iter_mut().zip(xc).zip(a.iter_mut()).zip(b.iter_mut())
                    {
                        *v *= gamma;
                        *a += *v;
                        *b += *v * x;
                    }
                }
                for (a, b) in a.iter_mut().zip(b.iter_mut()) {
                    *a *= inv_w;
                    *b *= inv_w;
                }
                for (gc, xc) in g.chunks_exact_mut(rows).zip(xhat.chunks_exact(rows)) {
                    for ((((v, &x), &a), &b), &r) in gc
                        .iter_mut()
                        .zip(xc)
                        .zip(a.iter())
                        .zip(b.iter())
                        .zip(inv_std)
                    {
                        *v = r * (*v - a - x * b);
                    }
                }
            },
        );
    }
}

/// Columns summed at a time by [`column_sums`]: independent chains that keep the adder busy.
const INTERLEAVED: usize = 8;

/// `dst[c] += Σ_i g[c][i] · x[c][i]` (or `Σ_i g[c][i]` without `x`) over the `rows`-long columns of `g` and `x`,
/// each column summed row after row from zero, as one dependent chain per column would, but [`INTERLEAVED`]
/// columns at a time, so the chains overlap instead of waiting on each other: the same sums, bit for bit.
fn column_sums<T: Scalar>(dst: &mut [T], g: &[T], x: Option<&[T]>, rows: usize) {
    let term = |c: usize, i: usize| match x {
        Some(x) => g[c * rows + i] * x[c * rows + i],
        None => g[c * rows + i],
    };
    for (block, dst) in dst.chunks_mut(INTERLEAVED).enumerate() {
        let first = block * INTERLEAVED;
        let mut acc = [T::ZERO; INTERLEAVED];
        for i in 0..rows {
            for (k, a) in acc.iter_mut().enumerate().take(dst.len()) {
                *a += term(first + k, i);
            }
        }
        for (d, a) in dst.iter_mut().zip(acc) {
            *d += a;
        }
    }
}
