//! Gathering a batch of flat per-sample feature rows into node-major matrices, one per node group.

use faer::{MatMut, MatRef};

use super::groups::NodeGroups;
use crate::nn::scalar::Scalar;

/// For every group, the flat-row columns each of its nodes reads, in slot order.
///
/// [`GroupedColumns::gather_group`] turns a `batch × dim` feature matrix into the group's
/// `(batch · nodes) × width` node-major input: row `(s − first slot)·batch + i`, column `j` is sample `i`'s
/// feature `columns[node(s)][j]`. The features are observations, not learned values, so there is no backward.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GroupedColumns {
    /// Per group: the columns of its nodes, slot after slot (`nodes × width` indices).
    columns: Vec<Vec<usize>>,
    widths: Vec<usize>,
    groups: NodeGroups,
}

impl GroupedColumns {
    /// `node_columns[n]` lists the flat-row columns node `n` reads, in feature order.
    ///
    /// # Panics
    /// If `node_columns` does not have one entry per node, or two nodes of one group read different numbers of
    /// columns (their rows share one network).
    #[track_caller]
    pub fn new(groups: &NodeGroups, node_columns: &[Vec<usize>]) -> Self {
        assert_eq!(
            node_columns.len(),
            groups.num_nodes(),
            "GroupedColumns: one column list per node"
        );
        let mut columns = Vec::with_capacity(groups.num_groups());
        let mut widths = Vec::with_capacity(groups.num_groups());
        for g in 0..groups.num_groups() {
            let slots = groups.slots(g);
            let width = slots
                .clone()
                .next()
                .map_or(0, |s| node_columns[groups.node(s)].len());
            let mut cols = Vec::with_capacity(slots.len() * width);
            for s in slots {
                let node = groups.node(s);
                assert_eq!(
                    node_columns[node].len(),
                    width,
                    "GroupedColumns: node {node} reads {} columns, other nodes of group {g} read {width}",
                    node_columns[node].len()
                );
                cols.extend_from_slice(&node_columns[node]);
            }
            columns.push(cols);
            widths.push(width);
        }
        Self {
            columns,
            widths,
            groups: groups.clone(),
        }
    }

    /// Number of columns each node of `group` reads.
    pub fn width(&self, group: usize) -> usize {
        self.widths[group]
    }
    /// The slot order used.
    pub fn groups(&self) -> &NodeGroups {
        &self.groups
    }
    /// Largest column index read plus one (0 if nothing is read): the flat row must be at least this wide.
    pub fn min_input_width(&self) -> usize {
        self.columns.iter().flatten().max().map_or(0, |&c| c + 1)
    }

    /// Fills `out` (`(batch · nodes of group) × width(group)`) from `x` (`batch × dim`).
    #[track_caller]
    pub fn gather_group<T: Scalar>(&self, group: usize, x: MatRef<'_, T>, mut out: MatMut<'_, T>) {
        let batch = x.nrows();
        let width = self.widths[group];
        let nodes = self.groups.slots(group).len();
        assert_eq!(
            out.shape(),
            (nodes * batch, width),
            "GroupedColumns: output shape of group {group}"
        );
        for (k, cols) in self.columns[group].chunks(width.max(1)).enumerate() {
            for (j, &c) in cols.iter().enumerate() {
                out.as_mut()
                    .col_mut(j)
                    .subrows_mut(k * batch, batch)
                    .copy_from(x.col(c));
            }
        }
    }

    /// Fills the whole node-major `out` (`(batch · nodes) × width`) when every group reads the same number of
    /// columns (e.g. the 3-vector channels every node has).
    ///
    /// # Panics
    /// If the groups' widths differ.
    #[track_caller]
    pub fn gather_all<T: Scalar>(&self, x: MatRef<'_, T>, mut out: MatMut<'_, T>) {
        let batch = x.nrows();
        for g in 0..self.groups.num_groups() {
            let slots = self.groups.slots(g);
            if slots.is_empty() {
                continue;
            }
            let width = self.widths[g];
            assert_eq!(
                out.ncols(),
                width,
                "GroupedColumns::gather_all: group {g} reads {width} columns, the output has {}",
                out.ncols()
            );
            let rows = out
                .as_mut()
                .subrows_mut(slots.start * batch, slots.len() * batch);
            self.gather_group(g, x, rows);
        }
    }
}
