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
