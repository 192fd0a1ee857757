//! The normalised Gram invariant `Q = Z'ᵀZ' / (‖Z'ᵀZ'‖_F + 1)` of every row of a vector stack, flattened.

use faer::{MatMut, MatRef};

use super::{col, col_mut, stack_rows, xyz};
use crate::nn::fastmath;
use crate::nn::input_grad::InputGrad;
use crate::nn::scalar::Scalar;
use crate::nn::scratch::Scratch;

/// For a `3·rows × k` stack `Z'`, row `r`'s `Q_r = P_r / (‖P_r‖_F + 1)` with `P_r = Z'_rᵀ Z'_r` (`k × k`),
/// written as `k²` columns: entry `(i, j)` in column `i + j·k`.
///
/// `Q_r` is unchanged by any orthogonal map of the coordinates (it only sees dot products); it is the
/// invariant a policy reads from equivariant vectors. The normalisation keeps it bounded (`‖Q_r‖_F < 1`)
/// whatever the vectors' scale. No parameters; the per-row norms for the backward pass live in a
/// [`GramWorkspace`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NormalizedGram {
    channels: usize,
}

/// Per-row norms of the last [`NormalizedGram::forward`], and scratch for the backward pass.
#[derive(Clone, Debug)]
pub struct GramWorkspace<T> {
    /// `‖P_r‖_F`.
    norms: Scratch<T>,
    /// `1 / (‖P_r‖_F + 1)`.
    scales: Scratch<T>,
    /// Backward: `Σ dQ_r ⊙ Q_r`, then the normalisation's correction coefficient.
    dots: Scratch<T>,
}

impl<T: Scalar> GramWorkspace<T> {
    /// Buffers for stacks of up to `max_rows` rows.
    pub fn new(max_rows: usize) -> Self {
        Self {
            norms: Scratch::new(max_rows, 1),
            scales: Scratch::new(max_rows, 1),
            dots: Scratch::new(max_rows, 1),
        }
    }

    /// `‖P_r‖_F` of every row of the last forward pass.
    pub fn norms(&self) -> &[T] {
        self.norms.as_slice()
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
    /// Output width k².
    pub fn output(&self) -> usize {
        self.channels * self.channels
    }

    /// `q = vec(Q_r)` per row (`rows × k²`) of the stack `z_prime` (`3·rows × k`).
    #[track_caller]
    pub fn forward<T: Scalar>(
        &self,
        z_prime: MatRef<'_, T>,
        mut q: MatMut<'_, T>,
        ws: &mut GramWorkspace<T>,
    ) {
        let k = self.channels;
        let rows = stack_rows(z_prime.nrows(), "NormalizedGram z_prime");
        assert_eq!(z_prime.ncols(), k, "NormalizedGram: z_prime width");
        assert_eq!(q.shape(), (rows, k * k), "NormalizedGram: q shape");
        ws.norms.resize(rows, 1);
        ws.scales.resize(rows, 1);
        let norms = ws.norms.as_mut_slice();
        norms.fill(T::ZERO);
        let two = T::from_f64(2.0);
        fastmath::vectorize(|| {
            // Upper triangle first, accumulating ‖P_r‖² (off-diagonal entries count twice).
            for j in 0..k {
                let (xj, yj, zj) = xyz(col(z_prime, j), rows);
                for i in 0..=j {
                    let (xi, yi, zi) = xyz(col(z_prime, i), rows);
                    let out = &mut col_mut(q.as_mut(), i + j * k)[..rows];
                    let weight = if i == j { T::ONE } else { two };
                    for r in 0..rows {
                        let p = xi[r] * xj[r] + yi[r] * yj[r] + zi[r] * zj[r];
                        out[r] = p;
                        norms[r] += weight * p * p;
                    }
                }
            }
        });
        let scales = ws.scales.as_mut_slice();
        for (n, s) in norms.iter_mut().zip(scales.iter_mut()) {
            *n = n.sqrt();
            *s = T::ONE / (*n + T::ONE);
        }
        let scales = ws.scales.as_slice();
        fastmath::vectorize(|| {
            for j in 0..k {
                for i in 0..=j {
                    let upper = &mut col_mut(q.as_mut(), i + j * k)[..rows];
                    for (v, &s) in upper.iter_mut().zip(scales) {
                        *v *= s;
                    }
                    if i != j {
                        // The lower entry (j, i) sits in an earlier column than the upper one (i, j).
                        let (lower, upper) = q.as_mut().split_at_col_mut(i + j * k);
                        let src = &col(upper.as_ref(), 0)[..rows];
                        col_mut(lower, j + i * k)[..rows].copy_from_slice(src);
                    }
                }
            }
        });
    }

    /// Backward pass for the last forward on `ws`: `dz_prime (=|+=) dL/dZ'` from `dq = dL/dq`. `z_prime` and `q`
    /// must be that forward's input and output.
    ///
    /// With `n = ‖P‖_F`: `dP = (dQ − c·Q) / (n + 1)`, `c = (n + 1)/n · Σ dQ ⊙ Q` (0 when `n = 0`), and
    /// `dZ'_i = Σ_j (dP_ij + dP_ji) Z'_j`.
    #[track_caller]
    pub fn backward<T: Scalar>(
        &self,
        z_prime: MatRef<'_, T>,
        q: MatRef<'_, T>,
        dq: MatRef<'_, T>,
        ws: &mut GramWorkspace<T>,
        dz_prime: InputGrad<'_, T>,
    ) {
        let Some((mut dz, accum)) = dz_prime.into_parts() else {
            return;
        };
        let k = self.channels;
        let rows = stack_rows(z_prime.nrows(), "NormalizedGram z_prime");
        assert_eq!(z_prime.ncols(), k, "NormalizedGram: z_prime width");
        assert_eq!(q.shape(), (rows, k * k), "NormalizedGram: q shape");
        assert_eq!(dq.shape(), (rows, k * k), "NormalizedGram: dq shape");
        assert_eq!(
            dz.shape(),
            z_prime.shape(),
            "NormalizedGram: dz_prime shape"
        );
        assert_eq!(
            ws.norms.nrows(),
            rows,
            "NormalizedGram: backward rows differ from the forward pass"
        );
        if accum == faer::Accum::Replace {
            dz.fill(T::ZERO);
        }
        ws.dots.resize(rows, 1);
        let dots = ws.dots.as_mut_slice();
        dots.fill(T::ZERO);
        fastmath::vectorize(|| {
            for c in 0..k * k {
                let (qc, dqc) = (&col(q, c)[..rows], &col(dq, c)[..rows]);
                for r in 0..rows {
                    dots[r] += qc[r] * dqc[r];
                }
            }
        });
        // dots ← the correction coefficient c of each row.
        for (d, &n) in dots.iter_mut().zip(ws.norms.as_slice()) {
            *d = if n > T::ZERO {
                *d * (n + T::ONE) / n
            } else {
                T::ZERO
            };
        }
        let (coef, scales) = (ws.dots.as_slice(), ws.scales.as_slice());
        let two = T::from_f64(2.0);
        fastmath::vectorize(|| {
            for i in 0..k {
                let out = col_mut(dz.as_mut(), i);
                let (ox, rest) = out[..3 * rows].split_at_mut(rows);
                let (oy, oz) = rest.split_at_mut(rows);
                for j in 0..k {
                    let (xj, yj, zj) = xyz(col(z_prime, j), rows);
                    let qij = &col(q, i + j * k)[..rows];
                    let dqij = &col(dq, i + j * k)[..rows];
                    let dqji = &col(dq, j + i * k)[..rows];
                    for r in 0..rows {
                        let s = scales[r] * (dqij[r] + dqji[r] - two * coef[r] * qij[r]);
                        ox[r] += s * xj[r];
                        oy[r] += s * yj[r];
                        oz[r] += s * zj[r];
                    }
                }
            }
        });
    }
}
