//! Element-wise activations whose derivative is computed from their output.
//!
//! Every activation here is monotone, so `f'(x)` can be written in terms of `y = f(x)`:
//! tanh `1 - y²`, ReLU `[y > 0]`, ELU `y > 0 ? 1 : y + α`. Backward passes therefore need only the output the
//! forward pass already stored, and no separate pre-activation cache.

use faer::{unzip, zip, Accum, MatMut, MatRef};
use serde::{Deserialize, Serialize};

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
    pub fn forward<T: Scalar>(self, x: MatRef<'_, T>, y: MatMut<'_, T>) {
        zip!(y, x).for_each(|unzip!(y, x)| *y = self.apply(*x));
    }

    /// `y = f(y)`.
    pub fn forward_in_place<T: Scalar>(self, y: MatMut<'_, T>) {
        if !self.is_identity() {
            zip!(y).for_each(|unzip!(y)| *y = self.apply(*y));
        }
    }

    /// Input gradient `dx (=|+=) dy ⊙ f'(x)`, given the forward output `y`.
    #[track_caller]
    pub fn backward<T: Scalar>(self, y: MatRef<'_, T>, dy: MatRef<'_, T>, dx: InputGrad<'_, T>) {
        let Some((dx, accum)) = dx.into_parts() else {
            return;
        };
        match accum {
            Accum::Replace => zip!(dx, y, dy)
                .for_each(|unzip!(dx, y, dy)| *dx = *dy * self.derivative_from_output(*y)),
            Accum::Add => zip!(dx, y, dy)
                .for_each(|unzip!(dx, y, dy)| *dx += *dy * self.derivative_from_output(*y)),
        }
    }

    /// `g = g ⊙ f'(x)` in place, given the forward output `y`: turns dL/dy into dL/dx.
    #[track_caller]
    pub fn backward_in_place<T: Scalar>(self, y: MatRef<'_, T>, g: MatMut<'_, T>) {
        if !self.is_identity() {
            zip!(g, y).for_each(|unzip!(g, y)| *g *= self.derivative_from_output(*y));
        }
    }
}
