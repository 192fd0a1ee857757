//! Column sums of a batch, the gradient of every bias and embedding shared by the rows of a batch.

use faer::MatRef;

use super::fastmath;
use super::scalar::Scalar;

/// Lanes of independent partial sums: a multiple of the widest f32 vector, so the loop vectorises.
const LANES: usize = 16;

/// `dst[j] += Σ_i m[(i, j)]`.
///
/// Each column is summed in [`LANES`] interleaved partial sums combined in a fixed order, so the result
/// depends only on the values (never on threads), and the loop runs at the machine's vector width.
#[track_caller]
pub fn add_column_sums<T: Scalar>(dst: &mut [T], m: MatRef<'_, T>) {
    assert_eq!(dst.len(), m.ncols(), "add_column_sums: one sum per column");
    for (j, d) in dst.iter_mut().enumerate() {
        let col = m.col(j);
        *d += match col.try_as_col_major() {
            Some(col) => sum_slice(col.as_slice()),
            None => col.iter().fold(T::ZERO, |s, &v| s + v),
        };
    }
}

/// `Σ xs` in [`LANES`] partial sums (see [`add_column_sums`]).
pub fn sum_slice<T: Scalar>(xs: &[T]) -> T {
    fastmath::vectorize(|| {
        let mut acc = [T::ZERO; LANES];
        let chunks = xs.chunks_exact(LANES);
        let tail = chunks.remainder();
        for chunk in chunks {
            for (a, &v) in acc.iter_mut().zip(chunk) {
                *a += v;
            }
        }
        let mut width = LANES;
        while width > 1 {
            width /= 2;
            for l in 0..width {
                acc[l] += acc[l + width];
            }
        }
        tail.iter().fold(acc[0], |s, &v| s + v)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    #[test]
    fn column_sums_match_a_plain_loop_for_every_length_and_layout() {
        for rows in [0, 1, 7, 16, 17, 33, 100] {
            let m = Mat::<f64>::from_fn(rows, 3, |i, j| ((i * 3 + j) as f64 * 0.37).sin());
            let mut fast = vec![1.0; 3];
            add_column_sums(&mut fast, m.as_ref());
            // The transpose's columns are strided: the fallback path.
            let mut strided = vec![1.0; 3];
            let t = m.transpose().to_owned();
            add_column_sums(&mut strided, t.transpose());
            for j in 0..3 {
                let plain: f64 = 1.0 + (0..rows).map(|i| m[(i, j)]).sum::<f64>();
                assert!((fast[j] - plain).abs() < 1e-12, "rows {rows} col {j}");
                assert!((strided[j] - plain).abs() < 1e-12, "rows {rows} col {j}");
            }
        }
    }
}
