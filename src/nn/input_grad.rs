//! Where a backward pass puts the gradient with respect to its input.

use faer::{Accum, MatMut};

/// Destination of an input gradient in a backward pass.
///
/// Parameter gradients always accumulate into the gradient buffer; the input gradient is optional (the first
/// layer of a network usually does not need it, which saves a GEMM) and may overwrite or accumulate (a value
/// that fans out to several consumers sums their gradients).
#[derive(Debug)]
pub enum InputGrad<'a, T> {
    /// Do not compute it.
    Skip,
    /// Overwrite the destination.
    Write(MatMut<'a, T>),
    /// Add to the destination.
    Add(MatMut<'a, T>),
}

impl<'a, T> InputGrad<'a, T> {
    /// From a destination and a faer [`Accum`] (`Replace` = [`InputGrad::Write`], `Add` = [`InputGrad::Add`]).
    pub fn new(dst: MatMut<'a, T>, accum: Accum) -> Self {
        match accum {
            Accum::Replace => Self::Write(dst),
            Accum::Add => Self::Add(dst),
        }
    }

    /// The destination and accumulation mode, or `None` for [`InputGrad::Skip`].
    pub fn into_parts(self) -> Option<(MatMut<'a, T>, Accum)> {
        match self {
            Self::Skip => None,
            Self::Write(m) => Some((m, Accum::Replace)),
            Self::Add(m) => Some((m, Accum::Add)),
        }
    }
}
