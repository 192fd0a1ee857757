//! The flat parameter store: one layout, many same-shaped buffers (values, gradients, Adam moments).
//!
//! Every parameter of a model lives in one contiguous `Vec<T>`; a layer holds only [`Param`] handles (offset and
//! shape) and views its slice as a column-major faer matrix. Whole-model operations (Adam, gradient clipping,
//! zeroing, checkpoints, finite differences, summing per-worker gradients) are then plain loops over one slice.

use std::collections::HashMap;
use std::sync::Arc;

use faer::{MatMut, MatRef};

use super::scalar::Scalar;

/// A typed handle to one parameter matrix inside a [`ParamLayout`].
///
/// Copyable and scalar-free, so the same layer structs run on `f32` and `f64` buffers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Param {
    index: usize,
    offset: usize,
    rows: usize,
    cols: usize,
}

impl Param {
    /// Position of this parameter in its layout.
    pub fn index(&self) -> usize {
        self.index
    }
    /// First element in the flat buffer.
    pub fn offset(&self) -> usize {
        self.offset
    }
    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.rows
    }
    /// Number of columns.
    pub fn cols(&self) -> usize {
        self.cols
    }
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.rows * self.cols
    }
    /// True for a parameter with no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The flat-buffer range this parameter occupies.
    pub fn range(&self) -> core::ops::Range<usize> {
        self.offset..self.offset + self.len()
    }
}

/// Name and shape of one parameter, as recorded in a layout and in checkpoints.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ParamEntry {
    /// Unique dotted name, e.g. `actor.l0.weight`.
    pub name: String,
    /// Number of rows.
    pub rows: usize,
    /// Number of columns.
    pub cols: usize,
    /// First element in the flat buffer.
    pub offset: usize,
}

impl ParamEntry {
    /// `name [rows×cols]`, the form used in error messages.
    pub fn describe(&self) -> String {
        format!("`{}` [{}×{}]", self.name, self.rows, self.cols)
    }
}

/// The ordered list of a model's parameters: names, shapes and offsets into the flat buffer.
///
/// Built once, while layers are constructed (each layer's `new` calls [`ParamLayout::add`]), then frozen in an
/// `Arc` and shared by every [`ParamBuf`] of the model.
#[derive(Clone, Debug, Default)]
pub struct ParamLayout {
    entries: Vec<ParamEntry>,
    by_name: HashMap<String, usize>,
    len: usize,
    /// Prepended to every name added while set ([`ParamLayout::scoped`]), e.g. `critic.`.
    prefix: String,
}

impl PartialEq for ParamLayout {
    fn eq(&self, other: &Self) -> bool {
        // `by_name` is derived from `entries`.
        self.entries == other.entries
    }
}

impl ParamLayout {
    /// An empty layout.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends a `rows × cols` parameter and returns its handle.
    ///
    /// # Panics
    /// If `name` is already used: checkpoints match parameters by name, so names must be unique.
    #[track_caller]
    pub fn add(&mut self, name: impl Into<String>, rows: usize, cols: usize) -> Param {
        let name = format!("{}{}", self.prefix, name.into());
        assert!(
            !self.by_name.contains_key(&name),
            "parameter name `{name}` is already in the layout"
        );
        let index = self.entries.len();
        let offset = self.len;
        self.len += rows * cols;
        self.by_name.insert(name.clone(), index);
        self.entries.push(ParamEntry {
            name,
            rows,
            cols,
            offset,
        });
        Param {
            index,
            offset,
            rows,
            cols,
        }
    }

    /// Runs `build` with every name it adds prefixed by `scope.` (nested scopes join: `a.b.`), so a second
    /// network of the same kind (a separate critic) can be built by the same code under its own names.
    pub fn scoped<R>(&mut self, scope: &str, build: impl FnOnce(&mut Self) -> R) -> R {
        let saved = self.prefix.len();
        self.prefix.push_str(scope);
        self.prefix.push('.');
        let out = build(self);
        self.prefix.truncate(saved);
        out
    }

    /// Total number of scalars.
    pub fn len(&self) -> usize {
        self.len
    }
    /// True when no scalars are stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// The parameters in layout order.
    pub fn entries(&self) -> &[ParamEntry] {
        &self.entries
    }
    /// The entry behind a handle.
    pub fn entry(&self, p: Param) -> &ParamEntry {
        &self.entries[p.index]
    }
    /// The handle of the parameter called `name`.
    pub fn find(&self, name: &str) -> Option<Param> {
        self.by_name.get(name).map(|&index| {
            let e = &self.entries[index];
            Param {
                index,
                offset: e.offset,
                rows: e.rows,
                cols: e.cols,
            }
        })
    }

    /// Which parameter holds flat index `flat`, and at which (row, col) of it.
    pub fn locate(&self, flat: usize) -> Option<(&ParamEntry, usize, usize)> {
        if flat >= self.len {
            return None;
        }
        // Offsets are increasing; zero-sized entries share an offset with their successor, so take the last
        // entry starting at or before `flat`.
        let pos = self.entries.partition_point(|e| e.offset <= flat) - 1;
        let e = &self.entries[pos];
        let local = flat - e.offset;
        Some((e, local % e.rows, local / e.rows))
    }

    /// `name[(row, col)]` for a flat index, used in reports.
    pub fn label(&self, flat: usize) -> String {
        match self.locate(flat) {
            Some((e, r, c)) => format!("{}[({r}, {c})]", e.name),
            None => format!("<flat index {flat} out of range>"),
        }
    }

    #[track_caller]
    fn check_handle(&self, p: Param) {
        // A handle from another layout would silently alias the wrong parameter; three compares prevent that.
        let e = self.entries.get(p.index);
        assert!(
            e.is_some_and(|e| e.offset == p.offset && e.rows == p.rows && e.cols == p.cols),
            "parameter handle {p:?} does not belong to this layout"
        );
    }
}

/// One flat buffer shaped by a [`ParamLayout`]: a model's parameter values, its gradients, or an optimiser moment.
///
/// Owns its `Vec<T>`; shares the layout. Parameter `p` is the column-major `p.rows() × p.cols()` matrix at
/// `p.range()`.
#[derive(Clone, Debug)]
pub struct ParamBuf<T> {
    layout: Arc<ParamLayout>,
    data: Vec<T>,
}

impl<T: Scalar> ParamBuf<T> {
    /// A buffer of zeros.
    pub fn zeros(layout: &Arc<ParamLayout>) -> Self {
        Self {
            layout: Arc::clone(layout),
            data: vec![T::ZERO; layout.len()],
        }
    }

    /// Wraps existing values; `data.len()` must equal `layout.len()`.
    #[track_caller]
    pub fn from_vec(layout: &Arc<ParamLayout>, data: Vec<T>) -> Self {
        assert_eq!(
            data.len(),
            layout.len(),
            "buffer length does not match the layout"
        );
        Self {
            layout: Arc::clone(layout),
            data,
        }
    }

    /// A same-layout buffer of zeros (e.g. the gradient buffer for a parameter buffer).
    pub fn zeros_like(&self) -> Self {
        Self::zeros(&self.layout)
    }

    /// The same values in another precision (e.g. `f32` parameters widened to `f64` for a gradient check).
    pub fn cast<U: Scalar>(&self) -> ParamBuf<U> {
        ParamBuf {
            layout: Arc::clone(&self.layout),
            data: self.data.iter().map(|&v| U::from_f64(v.to_f64())).collect(),
        }
    }

    /// The shared layout.
    pub fn layout(&self) -> &Arc<ParamLayout> {
        &self.layout
    }
    /// Number of scalars.
    pub fn len(&self) -> usize {
        self.data.len()
    }
    /// True when no scalars are stored.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
    /// All values, in layout order.
    pub fn as_slice(&self) -> &[T] {
        &self.data
    }
    /// All values, in layout order.
    pub fn as_mut_slice(&mut self) -> &mut [T] {
        &mut self.data
    }

    /// Parameter `p` as a column-major matrix.
    #[track_caller]
    pub fn view(&self, p: Param) -> MatRef<'_, T> {
        self.layout.check_handle(p);
        MatRef::from_column_major_slice(&self.data[p.range()], p.rows, p.cols)
    }

    /// Parameter `p` as a mutable column-major matrix.
    #[track_caller]
    pub fn view_mut(&mut self, p: Param) -> MatMut<'_, T> {
        self.layout.check_handle(p);
        MatMut::from_column_major_slice_mut(&mut self.data[p.range()], p.rows, p.cols)
    }

    /// Parameter `p` as a flat column-major slice.
    #[track_caller]
    pub fn slice(&self, p: Param) -> &[T] {
        self.layout.check_handle(p);
        &self.data[p.range()]
    }

    /// Parameter `p` as a mutable flat column-major slice.
    #[track_caller]
    pub fn slice_mut(&mut self, p: Param) -> &mut [T] {
        self.layout.check_handle(p);
        &mut self.data[p.range()]
    }

    /// Two different parameters at once: `a` as a mutable matrix and `b` as a mutable flat slice (e.g. a
    /// layer's weight and bias gradients).
    ///
    /// # Panics
    /// If `a` and `b` are the same parameter.
    #[track_caller]
    pub fn two_mut(&mut self, a: Param, b: Param) -> (MatMut<'_, T>, &mut [T]) {
        self.layout.check_handle(a);
        self.layout.check_handle(b);
        let (ra, rb) = (a.range(), b.range());
        assert!(
            ra.end <= rb.start || rb.end <= ra.start,
            "ParamBuf::two_mut: a parameter cannot be borrowed twice"
        );
        let (a_data, b_data) = if ra.end <= rb.start {
            let (lo, hi) = self.data.split_at_mut(rb.start);
            (&mut lo[ra], &mut hi[..rb.len()])
        } else {
            let (lo, hi) = self.data.split_at_mut(ra.start);
            (&mut hi[..ra.len()], &mut lo[rb])
        };
        (
            MatMut::from_column_major_slice_mut(a_data, a.rows, a.cols),
            b_data,
        )
    }

    /// Sets every value to zero (call on the gradient buffer before each minibatch: backward passes accumulate).
    pub fn fill_zero(&mut self) {
        self.data.fill(T::ZERO);
    }

    /// Copies all values from a buffer of the same layout.
    #[track_caller]
    pub fn copy_from(&mut self, other: &Self) {
        self.assert_same_layout(other);
        self.data.copy_from_slice(&other.data);
    }

    /// `self += other`, e.g. to sum gradients computed by several workers.
    #[track_caller]
    pub fn add_assign(&mut self, other: &Self) {
        self.assert_same_layout(other);
        for (a, &b) in self.data.iter_mut().zip(&other.data) {
            *a += b;
        }
    }

    /// `self *= factor`.
    pub fn scale(&mut self, factor: T) {
        for a in &mut self.data {
            *a *= factor;
        }
    }

    /// Euclidean norm of all values, accumulated in `f64`.
    pub fn norm_l2(&self) -> f64 {
        self.data
            .iter()
            .map(|&v| {
                let v = v.to_f64();
                v * v
            })
            .sum::<f64>()
            .sqrt()
    }

    /// True when `other` has the same layout (same `Arc`, or equal entries).
    pub fn same_layout<U>(&self, other: &ParamBuf<U>) -> bool {
        Arc::ptr_eq(&self.layout, &other.layout) || *self.layout == *other.layout
    }

    #[track_caller]
    pub(crate) fn assert_same_layout<U>(&self, other: &ParamBuf<U>) {
        assert!(
            self.same_layout(other),
            "parameter buffers have different layouts"
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locate_skips_empty_entries() {
        let mut l = ParamLayout::new();
        l.add("a", 2, 3);
        l.add("empty", 0, 4);
        l.add("b", 1, 2);
        assert_eq!(l.len(), 8);
        let (e, r, c) = l.locate(5).unwrap();
        assert_eq!((e.name.as_str(), r, c), ("a", 1, 2));
        let (e, r, c) = l.locate(7).unwrap();
        assert_eq!((e.name.as_str(), r, c), ("b", 0, 1));
        assert!(l.locate(8).is_none());
        assert_eq!(l.label(1), "a[(1, 0)]");
    }
}
