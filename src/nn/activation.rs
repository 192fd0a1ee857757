//! Element-wise activations whose derivative is computed from their output.
//!
//! Every activation here is monotone, so `f'(x)` can be written in terms of `y = f(x)`:
//! tanh `1 - y²`, ReLU `[y > 0]`, ELU `y > 0 ? 1 : y + α`. Backward passes therefore need only the output the
//! forward pass already stored, and no separate pre-activation cache.

use faer::{unzip, zip, Accum, MatMut, MatRef};
use serde::{Deserialize, Serialize};

use super::fastmath;
use super::input_grad::InputGrad;
use super::scalar::Scalar;

/// An element-wise nonlinearity (or none).
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// `y = x`.
    #[default]
    Identity,
    /// `y = tanh(x)`.
    Tanh,
    /// `y = max(x, 0)`; the derivative at 0 is taken as 0.
    Relu,
    /// `y = x` for `x > 0`, else `α (eˣ - 1)`; `α > 0`.
    Elu {
        /// Saturation value for negative inputs (1 in PyTorch's default).
        alpha: f64,
    },
}

impl Activation {
    /// ELU with PyTorch's default `α = 1`.
    pub const ELU: Self = Self::Elu { alpha: 1.0 };

    /// `f(x)`.
    #[inline]
    pub fn apply<T: Scalar>(self, x: T) -> T {
        match self {
            Self::Identity => x,
            Self::Tanh => x.tanh(),
            Self::Relu => {
                if x > T::ZERO {
                    x
                } else {
                    T::ZERO
                }
            }
            Self::Elu { alpha } => {
                if x > T::ZERO {
                    x
                } else {
                    T::from_f64(alpha) * x.exp_m1()
                }
            }
        }
    }

    /// `f'(x)` expressed through the output `y = f(x)`.
    #[inline]
    pub fn derivative_from_output<T: Scalar>(self, y: T) -> T {
        match self {
            Self::Identity => T::ONE,
            Self::Tanh => T::ONE - y * y,
            Self::Relu => {
                if y > T::ZERO {
                    T::ONE
                } else {
                    T::ZERO
                }
            }
            Self::Elu { alpha } => {
                if y > T::ZERO {
                    T::ONE
                } else {
                    y + T::from_f64(alpha)
                }
            }
        }
    }

    /// True for [`Activation::Identity`].
    pub fn is_identity(self) -> bool {
        matches!(self, Self::Identity)
    }

    /// `y = f(x)`.
    #[track_caller]
    pub fn forward<T: Scalar>(self, x: MatRef<'_, T>, mut y: MatMut<'_, T>) {
        y.copy_from(x);
        self.forward_in_place(y);
    }

    /// `y = f(y)`.
    ///
    /// Column-contiguous matrices (every workspace buffer) are processed a column slice at a time: tanh and
    /// ELU through [`Scalar::tanh_slice`] / [`Scalar::elu_slice`], which vectorise in f32.
    pub fn forward_in_place<T: Scalar>(self, mut y: MatMut<'_, T>) {
        let Some(cols) = y.as_mut().try_as_col_major_mut() else {
            if !self.is_identity() {
                zip!(y).for_each(|unzip!(y)| *y = self.apply(*y));
            }
            return;
        };
        for col in cols.col_iter_mut() {
            self.forward_slice(col.as_slice_mut());
        }
    }

    /// `xs = f(xs)` over a slice: tanh and ELU through [`Scalar::tanh_slice`] / [`Scalar::elu_slice`], which
    /// vectorise in f32.
    pub fn forward_slice<T: Scalar>(self, xs: &mut [T]) {
        match self {
            Self::Identity => {}
            Self::Tanh => T::tanh_slice(xs),
            Self::Elu { alpha } => T::elu_slice(xs, T::from_f64(alpha)),
            // Deliberately not inside `fastmath::vectorize`: with AVX2, LLVM turns "keep v where v > 0" into a
            // masked store (`vmaskmovps`), which is microcoded on AMD and 3-4x slower than this baseline loop.
            Self::Relu => {
                for v in xs {
                    *v = Self::Relu.apply(*v);
                }
            }
        }
    }

    /// `g = g ⊙ f'(x)` over slices, given the forward output `y`: [`Activation::backward_in_place`] on one
    /// column.
    #[track_caller]
    pub fn backward_slice<T: Scalar>(self, y: &[T], g: &mut [T]) {
        assert_eq!(y.len(), g.len(), "Activation::backward_slice: lengths");
        let n = y.len();
        self.backward_in_place(
            MatRef::from_column_major_slice(y, n, 1),
            MatMut::from_column_major_slice_mut(g, n, 1),
        );
    }

    /// Input gradient `dx (=|+=) dy ⊙ f'(x)`, given the forward output `y`.
    #[track_caller]
    pub fn backward<T: Scalar>(self, y: MatRef<'_, T>, dy: MatRef<'_, T>, dx: InputGrad<'_, T>) {
        let Some((dx, accum)) = dx.into_parts() else {
            return;
        };
        match (accum, self) {
            (Accum::Replace, Self::Identity) => map3(dx, y, dy, |_, _, g| g),
            (Accum::Replace, Self::Tanh) => map3(dx, y, dy, |_, y, g| g * tanh_d(y)),
            (Accum::Replace, Self::Relu) => map3(dx, y, dy, |_, y, g| g * relu_d(y)),
            (Accum::Replace, Self::Elu { alpha }) => {
                let alpha = T::from_f64(alpha);
                map3(dx, y, dy, |_, y, g| g * elu_d(y, alpha))
            }
            (Accum::Add, Self::Identity) => map3(dx, y, dy, |d, _, g| d + g),
            (Accum::Add, Self::Tanh) => map3(dx, y, dy, |d, y, g| d + g * tanh_d(y)),
            (Accum::Add, Self::Relu) => map3(dx, y, dy, |d, y, g| d + g * relu_d(y)),
            (Accum::Add, Self::Elu { alpha }) => {
                let alpha = T::from_f64(alpha);
                map3(dx, y, dy, |d, y, g| d + g * elu_d(y, alpha))
            }
        }
    }

    /// `g = g ⊙ f'(x)` in place, given the forward output `y`: turns dL/dy into dL/dx.
    #[track_caller]
    pub fn backward_in_place<T: Scalar>(self, y: MatRef<'_, T>, g: MatMut<'_, T>) {
        match self {
            Self::Identity => {}
            Self::Tanh => map2(g, y, |g, y| g * tanh_d(y)),
            Self::Relu => map2(g, y, |g, y| g * relu_d(y)),
            Self::Elu { alpha } => {
                let alpha = T::from_f64(alpha);
                map2(g, y, |g, y| g * elu_d(y, alpha))
            }
        }
    }
}

// Each activation's derivative as a free function, so that the backward loops below are monomorphised per
// activation (no `match` inside the element loop) and vectorise. They agree with
// [`Activation::derivative_from_output`].

#[inline(always)]
fn tanh_d<T: Scalar>(y: T) -> T {
    Activation::Tanh.derivative_from_output(y)
}

#[inline(always)]
fn relu_d<T: Scalar>(y: T) -> T {
    Activation::Relu.derivative_from_output(y)
}

#[inline(always)]
fn elu_d<T: Scalar>(y: T, alpha: T) -> T {
    if y > T::ZERO {
        T::ONE
    } else {
        y + alpha
    }
}

/// `out = f(out, y)` element-wise; column slices in one vectorised loop when both are column-contiguous.
#[track_caller]
#[inline(always)]
fn map2<T: Scalar>(mut out: MatMut<'_, T>, y: MatRef<'_, T>, f: impl Fn(T, T) -> T) {
    match (out.as_mut().try_as_col_major_mut(), y.try_as_col_major()) {
        (Some(o), Some(y)) => {
            assert_same_shape(o.nrows(), o.ncols(), y.nrows(), y.ncols());
            fastmath::vectorize(
                #[inline(always)]
                || {
                    for (o, y) in o.col_iter_mut().zip(y.col_iter()) {
                        for (o, &y) in o.as_slice_mut().iter_mut().zip(y.as_slice()) {
                            *o = f(*o, y);
                        }
                    }
                },
            )
        }
        _ => zip!(out, y).for_each(|unzip!(o, y)| *o = f(*o, *y)),
    }
}

/// `out = f(out, y, dy)` element-wise; column slices in one vectorised loop when all are column-contiguous.
#[track_caller]
#[inline(always)]
fn map3<T: Scalar>(
    mut out: MatMut<'_, T>,
    y: MatRef<'_, T>,
    dy: MatRef<'_, T>,
    f: impl Fn(T, T, T) -> T,
) {
    match (
        out.as_mut().try_as_col_major_mut(),
        y.try_as_col_major(),
        dy.try_as_col_major(),
    ) {
        (Some(o), Some(y), Some(dy)) => {
            assert_same_shape(o.nrows(), o.ncols(), y.nrows(), y.ncols());
            assert_same_shape(o.nrows(), o.ncols(), dy.nrows(), dy.ncols());
            fastmath::vectorize(
                #[inline(always)]
                || {
                    for ((o, y), dy) in o.col_iter_mut().zip(y.col_iter()).zip(dy.col_iter()) {
                        let (y, dy) = (y.as_slice(), dy.as_slice());
                        for ((o, &y), &g) in o.as_slice_mut().iter_mut().zip(y).zip(dy) {
                            *o = f(*o, y, g);
                        }
                    }
                },
            )
        }
        _ => zip!(out, y, dy).for_each(|unzip!(o, y, g)| *o = f(*o, *y, *g)),
    }
}

#[track_caller]
#[inline(always)]
fn assert_same_shape(rows: usize, cols: usize, other_rows: usize, other_cols: usize) {
    assert!(
        rows == other_rows && cols == other_cols,
        "Activation: shape mismatch, {rows}×{cols} vs {other_rows}×{other_cols}"
    );
}
