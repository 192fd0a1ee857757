//! Helpers shared by the nn integration tests.
#![allow(dead_code)]

use coordigraph::nn::{init, ParamBuf};
use faer::Mat;
use rand::Rng;
use rand_distr::StandardNormal;

/// Fills every parameter (biases included, so their gradients are exercised) with N(0, std²).
pub fn randomize(params: &mut ParamBuf<f64>, std: f64, rng: &mut impl Rng) {
    for v in params.as_mut_slice() {
        *v = std * rng.sample::<f64, _>(StandardNormal);
    }
}

/// Gaussian matrix with every entry at least `margin` away from 0, so no finite difference straddles the kink
/// of ReLU or ELU.
pub fn gaussian_away_from_zero(
    rows: usize,
    cols: usize,
    margin: f64,
    rng: &mut impl Rng,
) -> Mat<f64> {
    let m = init::gaussian::<f64>(rows, cols, 1.0, rng);
    Mat::from_fn(rows, cols, |i, j| {
        let v = m[(i, j)];
        v.signum() * (v.abs() + margin)
    })
}

/// Largest absolute entry-wise difference.
pub fn max_abs_diff(a: faer::MatRef<'_, f64>, b: faer::MatRef<'_, f64>) -> f64 {
    assert_eq!(a.shape(), b.shape());
    let mut m = 0.0f64;
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            m = m.max((a[(i, j)] - b[(i, j)]).abs());
        }
    }
    m
}
