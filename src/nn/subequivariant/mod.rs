//! Subequivariant layers on stacks of 3-vectors (SGNN/SGRL, docs/sources.md §5; CoordiGraph in docs/graph-policies.md).
//!
//! # Vector stacks
//!
//! A *vector stack* of `rows` rows and `c` channels is a `3·rows × c` matrix whose row `a·rows + r` holds
//! coordinate `a` (x, y, z) of row `r`'s channel vectors. Every column must have unit row stride (all workspace
//! buffers and their column blocks do). Each column is then three contiguous blocks of `rows` values, so:
//!
//! - mixing channels (never coordinates) is one GEMM `(3·rows × c) · (c × c')` ([`ChannelMix`]);
//! - per-row invariants and equivariant updates are tight loops over contiguous columns ([`NormalizedGram`],
//!   [`EquivariantUpdate`], [`AxisTorque`]) instead of one small matrix product per row.
//!
//! Graph policies batch `(sample × node)` rows node-major, `row = node·batch + sample`; a stack of per-sample
//! global vectors (gravity, task direction) has `batch` rows and is broadcast to every node by [`ChannelMix`].

pub mod axis_torque;
pub mod fold;
pub mod gram;
pub mod mix;
pub mod update;

pub use axis_torque::AxisTorque;
pub use fold::{GramFold, GramFoldWorkspace};
pub use gram::{packed_index, GramWorkspace, NormalizedGram};
pub use mix::ChannelMix;
pub use update::{EquivariantUpdate, EquivariantUpdateWorkspace};

use faer::{MatMut, MatRef};

/// Number of rows of a vector stack with `stacked_rows = 3·rows` matrix rows.
#[track_caller]
pub(crate) fn stack_rows(stacked_rows: usize, what: &str) -> usize {
    assert!(
        stacked_rows % 3 == 0,
        "{what}: a vector stack has 3·rows matrix rows, got {stacked_rows}"
    );
    stacked_rows / 3
}

/// Column `j` of `m` as a slice (its rows must be contiguous).
#[track_caller]
pub(crate) fn col<'a, T>(m: MatRef<'a, T>, j: usize) -> &'a [T] {
    m.col(j)
        .try_as_col_major()
        .expect("subequivariant layers need matrices with contiguous columns (unit row stride)")
        .as_slice()
}

/// Column `j` of `m` as a mutable slice (its rows must be contiguous).
#[track_caller]
pub(crate) fn col_mut<'a, T>(m: MatMut<'a, T>, j: usize) -> &'a mut [T] {
    m.col_mut(j)
        .try_as_col_major_mut()
        .expect("subequivariant layers need matrices with contiguous columns (unit row stride)")
        .as_slice_mut()
}

/// The x, y and z blocks of one vector-stack column.
#[inline]
pub(crate) fn xyz<T>(column: &[T], rows: usize) -> (&[T], &[T], &[T]) {
    (
        &column[..rows],
        &column[rows..2 * rows],
        &column[2 * rows..3 * rows],
    )
}
