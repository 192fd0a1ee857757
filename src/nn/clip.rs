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

/// [`clip_grad_norm`] on two parts apart: the flat range `second` (a separate critic's parameters) and
/// everything else, each scaled to a norm of at most `max_norm`; returns both norms before clipping (rest,
/// second).
pub fn clip_grad_norm_split<T: Scalar>(
    grads: &mut ParamBuf<T>,
    second: core::ops::Range<usize>,
    max_norm: f64,
) -> (f64, f64) {
    let data = grads.as_mut_slice();
    let (head, rest) = data.split_at_mut(second.start);
    let (mid, tail) = rest.split_at_mut(second.end - second.start);
    let first = clip_parts(&mut [head, tail], max_norm);
    let second = clip_parts(&mut [mid], max_norm);
    (first, second)
}

/// Clips the slices together to a joint norm of at most `max_norm`; the norm before clipping.
fn clip_parts<T: Scalar>(parts: &mut [&mut [T]], max_norm: f64) -> f64 {
    let norm = parts
        .iter()
        .flat_map(|p| p.iter())
        .map(|v| {
            let v = v.to_f64();
            v * v
        })
        .sum::<f64>()
        .sqrt();
    if norm.is_finite() {
        let coef = max_norm / (norm + 1e-6);
        if coef < 1.0 {
            let c = T::from_f64(coef);
            for p in parts.iter_mut() {
                p.iter_mut().for_each(|v| *v *= c);
            }
        }
    }
    norm
}
