//! Global gradient-norm clipping.

use super::params::ParamBuf;
use super::scalar::Scalar;

/// Euclidean norm of all gradients together, accumulated in `f64`.
pub fn grad_norm<T: Scalar>(grads: &ParamBuf<T>) -> f64 {
    grads.norm_l2()
}

/// Scales all gradients so their global norm is at most `max_norm`; returns the norm before clipping.
///
/// As PyTorch's `clip_grad_norm_`: the factor is `max_norm / (norm + 1e-6)`, applied only when below 1. A
/// non-finite norm is returned without touching the gradients, so the caller can stop with
/// [`check_finite`](super::check::check_finite) naming the culprit instead of spreading NaN into every entry.
pub fn clip_grad_norm<T: Scalar>(grads: &mut ParamBuf<T>, max_norm: f64) -> f64 {
    let norm = grad_norm(grads);
    if norm.is_finite() {
        let coef = max_norm / (norm + 1e-6);
        if coef < 1.0 {
            grads.scale(T::from_f64(coef));
        }
    }
    norm
}
