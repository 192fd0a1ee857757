//! Affine layer `y = x W + b` over a batch in rows.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use rand::Rng;

use super::init::orthogonal_into;
use super::input_grad::InputGrad;
use super::params::{Param, ParamBuf, ParamLayout};
use super::reduce::add_column_sums;
use super::scalar::Scalar;

/// `y = x W + b`: `x` is `batch × input`, `W` is `input × output`, `b` is `1 × output`.
///
/// Holds only parameter handles (no values, no scalar type), so the same layer runs on `f32` and `f64`
/// buffers. A minibatch is one GEMM per pass; forward and backward allocate nothing (faer's `matmul` with
/// [`Par::Seq`] does not allocate either; with `Par::Rayon` rayon's task scheduling may).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Linear {
    weight: Param,
    bias: Option<Param>,
}

impl Linear {
    /// Registers `{prefix}.weight` (`input × output`) and `{prefix}.bias` (`1 × output`).
    pub fn new(layout: &mut ParamLayout, prefix: &str, input: usize, output: usize) -> Self {
        Self {
            weight: layout.add(format!("{prefix}.weight"), input, output),
            bias: Some(layout.add(format!("{prefix}.bias"), 1, output)),
        }
    }

    /// Registers only `{prefix}.weight`: `y = x W` (e.g. channel mixing that must not add an offset).
    pub fn new_no_bias(
        layout: &mut ParamLayout,
        prefix: &str,
        input: usize,
        output: usize,
    ) -> Self {
        Self {
            weight: layout.add(format!("{prefix}.weight"), input, output),
            bias: None,
        }
    }

    /// Input width.
    pub fn input(&self) -> usize {
        self.weight.rows()
    }
    /// Output width.
    pub fn output(&self) -> usize {
        self.weight.cols()
    }
    /// The weight handle.
    pub fn weight(&self) -> Param {
        self.weight
    }
    /// The bias handle, if any.
    pub fn bias(&self) -> Option<Param> {
        self.bias
    }

    /// Orthogonal weight scaled by `gain`, zero bias (CleanRL's `layer_init`).
    pub fn init_orthogonal<T: Scalar>(
        &self,
        params: &mut ParamBuf<T>,
        gain: f64,
        rng: &mut impl Rng,
    ) {
        orthogonal_into(params.view_mut(self.weight), gain, rng);
        if let Some(b) = self.bias {
            params.slice_mut(b).fill(T::ZERO);
        }
    }

    /// `y = x W + b` for a `batch × input` `x` into a `batch × output` `y`.
    #[track_caller]
    pub fn forward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        x: MatRef<'_, T>,
        y: MatMut<'_, T>,
        par: Par,
    ) {
        self.forward_accum(params, x, y, Accum::Replace, par);
    }

    /// `y (=|+=) x W + b`: with `Accum::Add` the result is added to `y` (e.g. summing two projections).
    #[track_caller]
    pub fn forward_accum<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        x: MatRef<'_, T>,
        y: MatMut<'_, T>,
        accum: Accum,
        par: Par,
    ) {
        let b = self.bias.map(|b| params.slice(b));
        affine_forward(x, params.view(self.weight), b, y, accum, par);
    }

    /// Backward pass: `dW += xᵀ dy`, `db += 1ᵀ dy`, and `dx (=|+=) dy Wᵀ` unless skipped.
    ///
    /// `x` must be the input of the matching forward call; `dy` is dL/dy (`batch × output`).
    #[track_caller]
    pub fn backward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        x: MatRef<'_, T>,
        dy: MatRef<'_, T>,
        dx: InputGrad<'_, T>,
        par: Par,
    ) {
        let (dw, db) = match self.bias {
            // Weight and bias are two parameters of one buffer: split it once to borrow both.
            Some(b) => {
                let (dw, db) = grads.two_mut(self.weight, b);
                (dw, Some(db))
            }
            None => (grads.view_mut(self.weight), None),
        };
        affine_backward(x, params.view(self.weight), dy, dw, db, dx, par);
    }
}

/// `y (=|+=) x W + b` for a `batch × input` `x`, an `input × output` `W` and an optional bias of `output`
/// values: the computation of [`Linear::forward_accum`] for weights that need not be parameters (e.g. a product
/// of two layers' weights).
#[track_caller]
pub fn affine_forward<T: Scalar>(
    x: MatRef<'_, T>,
    w: MatRef<'_, T>,
    b: Option<&[T]>,
    mut y: MatMut<'_, T>,
    accum: Accum,
    par: Par,
) {
    assert_eq!(x.ncols(), w.nrows(), "Linear: input width");
    assert_eq!(
        y.nrows(),
        x.nrows(),
        "Linear: output rows must equal batch size"
    );
    assert_eq!(y.ncols(), w.ncols(), "Linear: output width");
    let mut accum = accum;
    if let Some(b) = b {
        assert_eq!(b.len(), w.ncols(), "Linear: bias width");
        // Write (or add) the bias column by column, each one contiguous fill (a slice loop when the column is
        // contiguous: faer's generic fill and zip ran at a fraction of that), then let the GEMM add x W.
        for (j, &b) in b.iter().enumerate() {
            let mut col = y.as_mut().col_mut(j);
            match (accum, col.as_mut().try_as_col_major_mut()) {
                (Accum::Replace, Some(c)) => c.as_slice_mut().fill(b),
                (Accum::Add, Some(c)) => {
                    let c = c.as_slice_mut();
                    crate::nn::fastmath::vectorize(
                        #[inline(always)]
                        || {
                            for y in c.iter_mut() {
                                *y += b;
                            }
                        },
                    );
                }
                (Accum::Replace, None) => col.fill(b),
                (Accum::Add, None) => faer::zip!(col).for_each(|faer::unzip!(y)| *y += b),
            }
        }
        accum = Accum::Add;
    }
    matmul(y, accum, x, w, T::ONE, par);
}

/// Backward pass of [`affine_forward`]: `dW += xᵀ dy`, `db += 1ᵀ dy` (when there is a bias) and
/// `dx (=|+=) dy Wᵀ` unless skipped.
#[track_caller]
pub fn affine_backward<T: Scalar>(
    x: MatRef<'_, T>,
    w: MatRef<'_, T>,
    dy: MatRef<'_, T>,
    dw: MatMut<'_, T>,
    db: Option<&mut [T]>,
    dx: InputGrad<'_, T>,
    par: Par,
) {
    assert_eq!(x.ncols(), w.nrows(), "Linear: input width");
    assert_eq!(
        dy.nrows(),
        x.nrows(),
        "Linear: dy rows must equal batch size"
    );
    assert_eq!(dy.ncols(), w.ncols(), "Linear: dy width");
    assert_eq!(dw.shape(), w.shape(), "Linear: weight gradient shape");
    matmul(dw, Accum::Add, x.transpose(), dy, T::ONE, par);
    if let Some(db) = db {
        add_column_sums(db, dy);
    }
    if let Some((dx, accum)) = dx.into_parts() {
        assert_eq!(dx.nrows(), x.nrows(), "Linear: dx rows");
        assert_eq!(dx.ncols(), w.nrows(), "Linear: dx width");
        matmul(dx, accum, dy, w.transpose(), T::ONE, par);
    }
}
