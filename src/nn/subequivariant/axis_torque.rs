//! The axis torque head (SGRL's actor): an equivariant vector per row, dotted with the row's joint axis.

use core::ops::Range;

use faer::{MatMut, MatRef};

use super::{col, col_mut, stack_rows, xyz};
use crate::nn::fastmath;
use crate::nn::input_grad::InputGrad;
use crate::nn::scalar::Scalar;

/// `torque_r = ⟨Z'_r w_r, axis_r⟩` for the rows `r` of a range of a vector stack: `Z'_r` is `3 × k`, the
/// invariant weights `w_r ∈ R^k` come from a network on the row's state and `axis_r` is the joint's world axis.
///
/// `Z'_r w_r` is an equivariant vector and the axis rotates with the body, so the torque is invariant. No
/// parameters and no workspace.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AxisTorque {
    channels: usize,
}

impl AxisTorque {
    /// The head for stacks of `channels` (k) channels.
    pub fn new(channels: usize) -> Self {
        Self { channels }
    }
    /// k, the width of the weights `w`.
    pub fn channels(&self) -> usize {
        self.channels
    }

    #[track_caller]
    fn check(
        &self,
        z_prime: MatRef<'_, impl Sized>,
        axis: MatRef<'_, impl Sized>,
        rows: &Range<usize>,
    ) -> usize {
        let total = stack_rows(z_prime.nrows(), "AxisTorque z_prime");
        assert_eq!(z_prime.ncols(), self.channels, "AxisTorque: z_prime width");
        assert_eq!(
            axis.shape(),
            (3 * total, 1),
            "AxisTorque: axis must be a one-channel stack of z_prime's rows"
        );
        assert!(
            rows.end <= total,
            "AxisTorque: rows {rows:?} exceed the stack's {total}"
        );
        total
    }

    /// `torque[r − rows.start] = ⟨Z'_r w[r − rows.start], axis_r⟩` for `r` in `rows`; `z_prime` is a
    /// `3·total × k` stack, `axis` a `3·total × 1` stack, `w` is `rows.len() × k` and `torque` `rows.len() × 1`.
    #[track_caller]
    pub fn forward<T: Scalar>(
        &self,
        z_prime: MatRef<'_, T>,
        axis: MatRef<'_, T>,
        rows: Range<usize>,
        w: MatRef<'_, T>,
        mut torque: MatMut<'_, T>,
    ) {
        let total = self.check(z_prime, axis, &rows);
        let n = rows.len();
        assert_eq!(w.shape(), (n, self.channels), "AxisTorque: w shape");
        assert_eq!(torque.shape(), (n, 1), "AxisTorque: torque shape");
        let out = &mut col_mut(torque.as_mut(), 0)[..n];
        out.fill(T::ZERO);
        let (ax, ay, az) = axis_blocks(axis, total, &rows);
        fastmath::vectorize(
            #[inline(always)]
            || {
                for i in 0..self.channels {
                    let (xi, yi, zi) = stack_blocks(z_prime, i, total, &rows);
                    let wi = &col(w, i)[..n];
                    for r in 0..n {
                        out[r] += wi[r] * (xi[r] * ax[r] + yi[r] * ay[r] + zi[r] * az[r]);
                    }
                }
            },
        );
    }

    /// Backward pass given `dtorque` (`rows.len() × 1`): `dw (=|+=) dtorque_r ⟨Z'_r,i, axis_r⟩` and
    /// `dz_prime (=|+=) dtorque_r · axis_r w_rᵀ` on the range's rows (other rows untouched when adding, zero when
    /// writing). The axis is an input and gets no gradient.
    #[allow(clippy::too_many_arguments)]
    #[track_caller]
    pub fn backward<T: Scalar>(
        &self,
        z_prime: MatRef<'_, T>,
        axis: MatRef<'_, T>,
        rows: Range<usize>,
        w: MatRef<'_, T>,
        dtorque: MatRef<'_, T>,
        dw: InputGrad<'_, T>,
        dz_prime: InputGrad<'_, T>,
    ) {
        let total = self.check(z_prime, axis, &rows);
        let n = rows.len();
        assert_eq!(w.shape(), (n, self.channels), "AxisTorque: w shape");
        assert_eq!(dtorque.shape(), (n, 1), "AxisTorque: dtorque shape");
        let g = &col(dtorque, 0)[..n];
        let (ax, ay, az) = axis_blocks(axis, total, &rows);
        if let Some((mut dw, accum)) = dw.into_parts() {
            assert_eq!(dw.shape(), (n, self.channels), "AxisTorque: dw shape");
            if accum == faer::Accum::Replace {
                dw.fill(T::ZERO);
            }
            fastmath::vectorize(
                #[inline(always)]
                || {
                    for i in 0..self.channels {
                        let (xi, yi, zi) = stack_blocks(z_prime, i, total, &rows);
                        let out = &mut col_mut(dw.as_mut(), i)[..n];
                        for r in 0..n {
                            out[r] += g[r] * (xi[r] * ax[r] + yi[r] * ay[r] + zi[r] * az[r]);
                        }
                    }
                },
            );
        }
        if let Some((mut dz, accum)) = dz_prime.into_parts() {
            assert_eq!(dz.shape(), z_prime.shape(), "AxisTorque: dz_prime shape");
            if accum == faer::Accum::Replace {
                dz.fill(T::ZERO);
            }
            fastmath::vectorize(
                #[inline(always)]
                || {
                    for i in 0..self.channels {
                        let wi = &col(w, i)[..n];
                        let column = col_mut(dz.as_mut(), i);
                        for (a, axis_a) in [ax, ay, az].into_iter().enumerate() {
                            let start = a * total + rows.start;
                            let out = &mut column[start..start + n];
                            for r in 0..n {
                                out[r] += g[r] * wi[r] * axis_a[r];
                            }
                        }
                    }
                },
            );
        }
    }
}

/// The x, y and z blocks of channel `i` of a `3·total`-row stack, restricted to `rows`.
fn stack_blocks<'a, T>(
    stack: MatRef<'a, T>,
    i: usize,
    total: usize,
    rows: &Range<usize>,
) -> (&'a [T], &'a [T], &'a [T]) {
    let (x, y, z) = xyz(col(stack, i), total);
    (&x[rows.clone()], &y[rows.clone()], &z[rows.clone()])
}

fn axis_blocks<'a, T>(
    axis: MatRef<'a, T>,
    total: usize,
    rows: &Range<usize>,
) -> (&'a [T], &'a [T], &'a [T]) {
    stack_blocks(axis, 0, total, rows)
}
