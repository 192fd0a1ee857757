//! Reading a batch of flat feature rows into CoordiGraph's node-major inputs: per node type the invariant input
//! `[x_n, s_n]` (or the ablation's `[x_n, vec(Z_n), vec(G), s_n]`), the vector stack `Z⁰`, the globals `G` and
//! the node-major shape rows.

use faer::{MatMut, MatRef};

use crate::graph::{Morphology, NUM_VECTOR_CHANNELS, SHAPE_DIM};
use crate::nn::graph::GroupedColumns;
use crate::nn::Scalar;
use crate::policy::graph_common::GraphIndex;

/// Where every input of the policy comes from, resolved once per morphology.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct NodeInputs {
    /// Per node type: the flat-row columns its nodes read before the shape row.
    columns: GroupedColumns,
    /// Per slot: the flat-row column of channel `c`, coordinate `a` at `[c · 3 + a]`.
    vector_columns: Vec<Vec<usize>>,
    /// Flat-row column of coordinate `a` of global `q` at `[q · 3 + a]`.
    global_columns: Vec<usize>,
    /// Per slot: the node's shape row.
    shape_of_slot: Vec<[f64; SHAPE_DIM]>,
}

impl NodeInputs {
    /// The inputs of `m` with `globals` global vectors (g, then d); `raw_vectors` appends each node's vector
    /// coordinates and the globals to its invariant input (the `subequivariant: false` ablation).
    pub(super) fn new(
        m: &Morphology,
        index: &GraphIndex,
        globals: usize,
        raw_vectors: bool,
    ) -> Self {
        let features = &index.features;
        let global_columns: Vec<usize> = (0..3 * globals).map(|i| features.gravity() + i).collect();
        let node_columns: Vec<Vec<usize>> = (0..index.num_nodes())
            .map(|n| {
                let mut cols: Vec<usize> = index.scalar_columns(n).collect();
                if raw_vectors {
                    cols.extend(index.vector_columns(n));
                    cols.extend(&global_columns);
                }
                cols
            })
            .collect();
        let groups = &index.groups;
        let vector_columns = (0..index.num_nodes())
            .map(|s| {
                let node = groups.node(s);
                (0..NUM_VECTOR_CHANNELS)
                    .flat_map(|c| (0..3).map(move |a| features.vector(node, c) + a))
                    .collect()
            })
            .collect();
        let shape_of_slot = (0..index.num_nodes())
            .map(|s| m.shape[groups.node(s)])
            .collect();
        Self {
            columns: GroupedColumns::new(groups, &node_columns),
            vector_columns,
            global_columns,
            shape_of_slot,
        }
    }

    /// Width of the invariant input of type `t` before its shape row.
    pub(super) fn width(&self, t: usize) -> usize {
        self.columns.width(t)
    }

    /// Type `t`'s invariant inputs `[features, shape]` into `out` (`(batch · nodes of t) × (width(t) + SHAPE_DIM)`).
    #[track_caller]
    pub(super) fn gather_type<T: Scalar>(
        &self,
        t: usize,
        x: MatRef<'_, T>,
        mut out: MatMut<'_, T>,
    ) {
        let (batch, width) = (x.nrows(), self.width(t));
        self.columns
            .gather_group(t, x, out.as_mut().subcols_mut(0, width));
        let slots = self.columns.groups().slots(t);
        for (i, s) in slots.enumerate() {
            fill_shape(
                &self.shape_of_slot[s],
                out.as_mut()
                    .subrows_mut(i * batch, batch)
                    .subcols_mut(width, SHAPE_DIM),
            );
        }
    }

    /// The node-major shape rows of every slot (`(batch · nodes) × SHAPE_DIM`).
    pub(super) fn shape_rows<T: Scalar>(&self, batch: usize, mut out: MatMut<'_, T>) {
        for (s, shape) in self.shape_of_slot.iter().enumerate() {
            fill_shape(shape, out.as_mut().subrows_mut(s * batch, batch));
        }
    }

    /// The vector stack `Z⁰` (`3·(batch · nodes) × 7`): row `a·R + s·batch + i` holds coordinate `a` of sample
    /// `i`'s vectors of the node in slot `s`.
    pub(super) fn vectors<T: Scalar>(&self, x: MatRef<'_, T>, mut out: MatMut<'_, T>) {
        let batch = x.nrows();
        let rows = batch * self.vector_columns.len();
        for (s, cols) in self.vector_columns.iter().enumerate() {
            for c in 0..NUM_VECTOR_CHANNELS {
                for a in 0..3 {
                    out.as_mut()
                        .col_mut(c)
                        .subrows_mut(a * rows + s * batch, batch)
                        .copy_from(x.col(cols[c * 3 + a]));
                }
            }
        }
    }

    /// The globals stack `G` (`3·batch × globals`).
    pub(super) fn globals<T: Scalar>(&self, x: MatRef<'_, T>, mut out: MatMut<'_, T>) {
        let batch = x.nrows();
        for (i, &col) in self.global_columns.iter().enumerate() {
            let (q, a) = (i / 3, i % 3);
            out.as_mut()
                .col_mut(q)
                .subrows_mut(a * batch, batch)
                .copy_from(x.col(col));
        }
    }
}

fn fill_shape<T: Scalar>(shape: &[f64; SHAPE_DIM], mut out: MatMut<'_, T>) {
    for (j, &v) in shape.iter().enumerate() {
        out.as_mut().col_mut(j).fill(T::from_f64(v));
    }
}
