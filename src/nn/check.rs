//! Numerical health checks: find the first NaN or infinity and say where it is.

use super::error::{NnError, NnResult};
use super::params::ParamBuf;
use super::scalar::Scalar;

/// Errors with [`NnError::NonFinite`] naming the first non-finite value of `buf` (parameter name, row, column,
/// flat index); `kind` says what the buffer holds ("parameter", "gradient", "adam m", …).
pub fn check_finite<T: Scalar>(buf: &ParamBuf<T>, kind: &'static str) -> NnResult<()> {
    match buf.as_slice().iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => {
            let (entry, row, col) = buf
                .layout()
                .locate(index)
                .expect("an index of the buffer is inside its layout");
            Err(NnError::NonFinite {
                kind,
                name: entry.name.clone(),
                row,
                col,
                index,
                value: buf.as_slice()[index].to_f64(),
            })
        }
    }
}

/// [`check_finite`] on parameters, then gradients: the check to run before each optimiser step.
pub fn check_params_and_grads<T: Scalar>(
    params: &ParamBuf<T>,
    grads: &ParamBuf<T>,
) -> NnResult<()> {
    check_finite(params, "parameter")?;
    check_finite(grads, "gradient")
}

/// Whether every value of `xs` is finite, in one vectorised pass (no early exit: `v · 0` is 0 for finite `v`
/// and NaN otherwise, summed in independent lanes).
pub fn all_finite<T: Scalar>(xs: &[T]) -> bool {
    const LANES: usize = 16;
    super::fastmath::vectorize(
        #[inline(always)]
        || {
            let mut acc = [T::ZERO; LANES];
            let chunks = xs.chunks_exact(LANES);
            let tail = chunks.remainder();
            for chunk in chunks {
                for (a, &v) in acc.iter_mut().zip(chunk) {
                    *a += v * T::ZERO;
                }
            }
            let tail = tail.iter().fold(T::ZERO, |s, &v| s + v * T::ZERO);
            acc.iter().fold(tail, |s, &a| s + a) == T::ZERO
        },
    )
}
