//! Growable contiguous matrix buffers for workspaces.

use faer::{MatMut, MatRef};

use super::scalar::Scalar;

/// A contiguous column-major `rows × cols` matrix whose storage only ever grows.
///
/// Owns a `Vec<T>`. Workspaces keep one per cached activation; [`Scratch::resize`] to a shape that fits the
/// storage already allocated does not allocate, so after a warm-up call at the largest batch size every later
/// call is allocation-free. Because the column stride equals `rows`, a block of whole columns is one contiguous
/// slice, which keeps element-wise loops simple and GEMM operands dense.
#[derive(Clone, Debug, Default)]
pub struct Scratch<T> {
    data: Vec<T>,
    rows: usize,
    cols: usize,
}

impl<T: Scalar> Scratch<T> {
    /// A zeroed `rows × cols` buffer.
    pub fn new(rows: usize, cols: usize) -> Self {
        Self {
            data: vec![T::ZERO; rows * cols],
            rows,
            cols,
        }
    }

    /// Sets the shape; allocates only if `rows * cols` exceeds every size used before.
    ///
    /// Contents are unspecified afterwards (callers overwrite them).
    pub fn resize(&mut self, rows: usize, cols: usize) {
        let n = rows * cols;
        if n > self.data.len() {
            self.data.resize(n, T::ZERO);
        }
        self.rows = rows;
        self.cols = cols;
    }

    /// Current number of rows.
    pub fn nrows(&self) -> usize {
        self.rows
    }
    /// Current number of columns.
    pub fn ncols(&self) -> usize {
        self.cols
    }
    /// Elements the storage holds without reallocating.
    pub fn capacity(&self) -> usize {
        self.data.len()
    }

    /// The current matrix.
    pub fn view(&self) -> MatRef<'_, T> {
        MatRef::from_column_major_slice(self.as_slice(), self.rows, self.cols)
    }
    /// The current matrix, mutably.
    pub fn view_mut(&mut self) -> MatMut<'_, T> {
        let (rows, cols) = (self.rows, self.cols);
        MatMut::from_column_major_slice_mut(self.as_mut_slice(), rows, cols)
    }
    /// The current matrix's elements, column after column.
    pub fn as_slice(&self) -> &[T] {
        &self.data[..self.rows * self.cols]
    }
    /// The current matrix's elements, column after column.
    pub fn as_mut_slice(&mut self) -> &mut [T] {
        let n = self.rows * self.cols;
        &mut self.data[..n]
    }
}

/// `f(dst column, src column)` for every column as slices, or `None` (nothing done) unless both have contiguous
/// columns: the fast path of the element loops over workspace column blocks (faer's generic `copy_from` and
/// `zip!` ran at a fraction of a slice loop on them).
#[track_caller]
pub fn for_each_column_pair<T: Scalar>(
    mut dst: MatMut<'_, T>,
    src: MatRef<'_, T>,
    mut f: impl FnMut(&mut [T], &[T]),
) -> Option<()> {
    assert_eq!(dst.shape(), src.shape(), "column pairs: shapes differ");
    if dst.row_stride() != 1 || src.row_stride() != 1 {
        return None;
    }
    for j in 0..dst.ncols() {
        let d = dst
            .as_mut()
            .col_mut(j)
            .try_as_col_major_mut()?
            .as_slice_mut();
        f(d, src.col(j).try_as_col_major()?.as_slice());
    }
    Some(())
}

/// `dst = src`, a column at a time as slice copies when both have contiguous columns, else through faer.
#[track_caller]
pub fn copy_columns<T: Scalar>(mut dst: MatMut<'_, T>, src: MatRef<'_, T>) {
    if for_each_column_pair(dst.as_mut(), src, |d, s| d.copy_from_slice(s)).is_none() {
        dst.copy_from(src);
    }
}
