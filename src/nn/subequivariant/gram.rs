//! The Gram matrix's normalisation: per row of a vector stack `Z'`, `‖P‖_F` of `P = Z'ᵀZ'` and the scale
//! `s = 1/(‖P‖_F + 1)` ([`NormalizedGram::norms`]), and the packing of P's upper triangle ([`packed_index`]).
//! The entries of P themselves are read through [`GramFold`](super::GramFold), at the rank of the vectors.

use faer::{MatMut, MatRef};

use super::{col, col_mut, stack_rows, xyz};
use crate::nn::fastmath;
use crate::nn::scalar::Scalar;
use crate::nn::scratch::Scratch;

/// The entries of the symmetric 3 × 3 `S = Z'Z'ᵀ` that [`NormalizedGram::norms`] keeps, in its columns' order.
const DUAL_ENTRIES: [(usize, usize); 6] = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];

/// Column of entry `(i, j)`, `i ≤ j`, in the upper-triangle packing: `j(j+1)/2 + i` (column after column of
/// the triangle: (0,0), (0,1), (1,1), (0,2), …).
pub fn packed_index(i: usize, j: usize) -> usize {
    debug_assert!(i <= j, "packed_index: ({i}, {j}) is below the diagonal");
    j * (j + 1) / 2 + i
}

/// For a `3·rows × k` stack `Z'`, the norm of row r's `P_r = Z'_rᵀ Z'_r` (`k × k`, whose `k(k+1)/2` entries on
/// and above the diagonal, [`packed_index`], are all of it) and its scale `1/(‖P_r‖_F + 1)`: `Q_r = s_r P_r` is
/// unchanged by any orthogonal map of the coordinates and bounded (`‖Q_r‖_F < 1`) whatever the vectors' scale.
/// No parameters; the per-row norms for the backward pass live in a [`GramWorkspace`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NormalizedGram {
    channels: usize,
}

/// Per-row norms of the last [`NormalizedGram::norms`], and scratch for the backward pass.
#[derive(Clone, Debug)]
pub struct GramWorkspace<T> {
    /// `‖P_r‖_F`.
    norms: Scratch<T>,
    /// `1 / (‖P_r‖_F + 1)`.
    scales: Scratch<T>,
    /// Backward: the per-row coefficient of [`NormalizedGram::norms_backward`].
    dots: Scratch<T>,
    /// [`NormalizedGram::norms`]: the 6 entries on and above the diagonal of `S_r = Z'_r Z'_rᵀ` (3 × 3).
    dual: Scratch<T>,
}

impl<T: Scalar> GramWorkspace<T> {
    /// Buffers for stacks of up to `max_rows` rows.
    pub fn new(max_rows: usize) -> Self {
        Self {
            norms: Scratch::new(max_rows, 1),
            scales: Scratch::new(max_rows, 1),
            dots: Scratch::new(max_rows, 1),
            dual: Scratch::new(max_rows, 6),
        }
    }

    /// `‖P_r‖_F` of every row of the last forward pass.
    pub fn norms(&self) -> &[T] {
        self.norms.as_slice()
    }

    /// `1/(‖P_r‖_F + 1)` of every row of the last forward pass.
    pub fn scales(&self) -> &[T] {
        self.scales.as_slice()
    }

    /// The mean of `‖P_r‖_F` over the rows of the last forward pass (0 for no rows).
    pub fn mean_norm(&self) -> f64 {
        let norms = self.norms.as_slice();
        if norms.is_empty() {
            return 0.0;
        }
        norms.iter().map(|n| n.to_f64()).sum::<f64>() / norms.len() as f64
    }
}

impl NormalizedGram {
    /// The invariant of stacks with `channels` (k) channels.
    pub fn new(channels: usize) -> Self {
        Self { channels }
    }
    /// k.
    pub fn channels(&self) -> usize {
        self.channels
    }
    /// Output width k(k+1)/2.
    pub fn output(&self) -> usize {
        self.channels * (self.channels + 1) / 2
    }

    /// Only the norms `‖P_r‖_F` and scales `1/(‖P_r‖_F + 1)` of every row ([`GramWorkspace::norms`],
    /// [`GramWorkspace::scales`]), from the 3 × 3 `S_r = Z'_r Z'_rᵀ`, whose Frobenius norm is that of
    /// `P_r = Z'_rᵀ Z'_r` (both are `Σ σ⁴` over Z'_r's singular values): 6 entries of k products instead of
    /// k(k+1)/2 of 3, for a caller that reads P through [`GramFold`](super::GramFold).
    #[track_caller]
    pub fn norms<T: Scalar>(&self, z_prime: MatRef<'_, T>, ws: &mut GramWorkspace<T>) {
        let k = self.channels;
        let rows = stack_rows(z_prime.nrows(), "NormalizedGram z_prime");
        assert_eq!(z_prime.ncols(), k, "NormalizedGram: z_prime width");
        ws.norms.resize(rows, 1);
        ws.scales.resize(rows, 1);
        ws.dual.resize(rows, 6);
        let mut dual = ws.dual.view_mut();
        dual.fill(T::ZERO);
        for (e, (x, y)) in DUAL_ENTRIES.iter().enumerate() {
            let out = &mut col_mut(dual.as_mut(), e)[..rows];
            for i in 0..k {
                let c = col(z_prime, i);
                let (a, b) = (&c[x * rows..(x + 1) * rows], &c[y * rows..(y + 1) * rows]);
                fastmath::vectorize(
                    #[inline(always)]
                    || {
                        for r in 0..rows {
                            out[r] += a[r] * b[r];
                        }
                    },
                );
            }
        }
        let dual = ws.dual.view();
        let two = T::from_f64(2.0);
        let norms = ws.norms.as_mut_slice();
        for (r, n) in norms.iter_mut().enumerate() {
            // ‖S‖_F²: the entries off the diagonal stand twice in S.
            let (mut diagonal, mut off) = (T::ZERO, T::ZERO);
            for (e, (x, y)) in DUAL_ENTRIES.iter().enumerate() {
                let v = dual[(r, e)] * dual[(r, e)];
                if x == y {
                    diagonal += v;
                } else {
                    off += v;
                }
            }
            *n = (diagonal + two * off).sqrt();
        }
        for (s, &n) in ws.scales.as_mut_slice().iter_mut().zip(ws.norms.as_slice()) {
            *s = T::ONE / (n + T::ONE);
        }
    }

    /// Backward pass of the last [`NormalizedGram::norms`] on `ws`: `dz_prime += dL/dZ'` from `dscale = dL/ds`
    /// per row, `s_r = 1/(‖P_r‖_F + 1)`: `dZ'_r += 2 c_r S_r Z'_r` with `c_r = −s_r² dscale_r / ‖P_r‖_F` (0 when
    /// the norm is 0).
    #[track_caller]
    pub fn norms_backward<T: Scalar>(
        &self,
        z_prime: MatRef<'_, T>,
        dscale: &[T],
        ws: &mut GramWorkspace<T>,
        mut dz_prime: MatMut<'_, T>,
    ) {
        let k = self.channels;
        let rows = stack_rows(z_prime.nrows(), "NormalizedGram z_prime");
        assert_eq!(z_prime.ncols(), k, "NormalizedGram: z_prime width");
        assert_eq!(
            dz_prime.shape(),
            z_prime.shape(),
            "NormalizedGram: dz_prime shape"
        );
        assert_eq!(dscale.len(), rows, "NormalizedGram: dscale length");
        assert_eq!(
            ws.dual.nrows(),
            rows,
            "NormalizedGram: backward rows differ from the forward pass"
        );
        ws.dots.resize(rows, 1);
        let two = T::from_f64(2.0);
        let (norms, scales) = (ws.norms.as_slice(), ws.scales.as_slice());
        for (r, c) in ws.dots.as_mut_slice().iter_mut().enumerate() {
            *c = if norms[r] > T::ZERO {
                two * (-(scales[r] * scales[r] * dscale[r]) / norms[r])
            } else {
                T::ZERO
            };
        }
        let (coef, dual) = (ws.dots.as_slice(), ws.dual.view());
        // S as a full 3 × 3 matrix of columns.
        let packed = |x: usize, y: usize| {
            DUAL_ENTRIES
                .iter()
                .position(|&e| e == (x.min(y), x.max(y)))
                .expect("an entry of a 3 × 3 matrix")
        };
        let s: [[&[T]; 3]; 3] =
            core::array::from_fn(|x| core::array::from_fn(|y| &col(dual, packed(x, y))[..rows]));
        for i in 0..k {
            let (zx, zy, zz) = xyz(col(z_prime, i), rows);
            let out = col_mut(dz_prime.as_mut(), i);
            for x in 0..3 {
                let [s0, s1, s2] = s[x];
                let o = &mut out[x * rows..(x + 1) * rows];
                fastmath::vectorize(
                    #[inline(always)]
                    || {
                        for r in 0..rows {
                            o[r] += coef[r] * (s0[r] * zx[r] + s1[r] * zy[r] + s2[r] * zz[r]);
                        }
                    },
                );
            }
        }
    }
}
