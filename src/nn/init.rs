//! Seeded parameter initialisation.
//!
//! All randomness flows through an explicit `Rng`; [`rng`] gives the project's standard generator (ChaCha8) so a
//! seed fixes a model's initial parameters on every platform.

use faer::{Mat, MatMut};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::scalar::Scalar;

/// The generator used for initialisation: ChaCha8 seeded from a `u64`.
pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A `rows × cols` matrix of independent `N(0, std²)` samples, drawn column by column.
pub fn gaussian<T: Scalar>(rows: usize, cols: usize, std: f64, rng: &mut impl Rng) -> Mat<T> {
    Mat::from_fn(rows, cols, |_, _| {
        T::from_f64(std * rng.sample::<f64, _>(StandardNormal))
    })
}

/// A `rows × cols` matrix with orthonormal columns (if `rows ≥ cols`) or rows (otherwise), times `gain`.
///
/// The algorithm of PyTorch's `orthogonal_`: QR-factor a Gaussian `max × min` matrix, flip each column of Q by
/// the sign of R's diagonal (so the result is Haar-distributed rather than biased by the QR convention), and
/// transpose for wide shapes. Computed in `f64`, then rounded to `T`.
pub fn orthogonal<T: Scalar>(rows: usize, cols: usize, gain: f64, rng: &mut impl Rng) -> Mat<T> {
    let mut out = Mat::<T>::zeros(rows, cols);
    orthogonal_into(out.as_mut(), gain, rng);
    out
}

/// [`orthogonal`] written into an existing matrix (e.g. a parameter view or one gate's column block).
pub fn orthogonal_into<T: Scalar>(mut dst: MatMut<'_, T>, gain: f64, rng: &mut impl Rng) {
    let (rows, cols) = (dst.nrows(), dst.ncols());
    if rows == 0 || cols == 0 {
        return;
    }
    let tall = rows >= cols;
    let (m, n) = if tall { (rows, cols) } else { (cols, rows) };
    let g = gaussian::<f64>(m, n, 1.0, rng);
    let qr = g.qr();
    let mut q = qr.compute_thin_Q();
    let r = qr.thin_R();
    for j in 0..n {
        // PyTorch multiplies by sign(diag(R)); a zero diagonal has probability zero, keep the column then.
        if r[(j, j)] < 0.0 {
            for i in 0..m {
                q[(i, j)] = -q[(i, j)];
            }
        }
    }
    for j in 0..cols {
        for i in 0..rows {
            let v = if tall { q[(i, j)] } else { q[(j, i)] };
            dst[(i, j)] = T::from_f64(gain * v);
        }
    }
}
