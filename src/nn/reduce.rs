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
    fastmath::vectorize(
        #[inline(always)]
        || {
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
        },
    )
}

/// `Σ xs[i]²` accumulated in f64, in [`LANES`] partial sums combined in a fixed order (a gradient norm's sum:
/// f32 squares are exact in f64, and the lanes let the loop run at the vector width instead of one dependent
/// add at a time).
pub fn sum_squares<T: Scalar>(xs: &[T]) -> f64 {
    fastmath::vectorize(
        #[inline(always)]
        || {
            let mut acc = [0.0f64; LANES];
            let chunks = xs.chunks_exact(LANES);
            let tail = chunks.remainder();
            for chunk in chunks {
                for (a, &v) in acc.iter_mut().zip(chunk) {
                    let v = v.to_f64();
                    *a += v * v;
                }
            }
            let mut width = LANES;
            while width > 1 {
                width /= 2;
                for l in 0..width {
                    acc[l] += acc[l + width];
                }
            }
            tail.iter().fold(acc[0], |s, &v| {
                let v = v.to_f64();
                s + v * v
            })
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    #[test]
    fn sum_squares_matches_a_plain_loop_and_sees_non_finite_values() {
        for n in [0, 1, 15, 16, 17, 100, 1000] {
            let xs: Vec<f32> = (0..n).map(|i| ((i as f32) * 0.71).sin() * 3.0).collect();
            let plain: f64 = xs.iter().map(|&v| (v as f64) * (v as f64)).sum();
            assert!(
                (sum_squares(&xs) - plain).abs() <= 1e-12 * plain.max(1.0),
                "n {n}"
            );
            assert!(crate::nn::check::all_finite(&xs));
            if n > 0 {
                for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
                    let mut ys = xs.clone();
                    ys[n - 1] = bad;
                    assert!(!sum_squares(&ys).is_finite(), "n {n} {bad}");
                    assert!(!crate::nn::check::all_finite(&ys), "n {n} {bad}");
                }
            }
        }
        // The largest f32 squared does not overflow the f64 sum.
        assert!(sum_squares(&[f32::MAX; 40]).is_finite());
    }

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
