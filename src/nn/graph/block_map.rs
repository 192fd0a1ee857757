//! Sparse linear maps between block matrices: per-edge gathers of sender rows and (weighted) aggregation at
//! receivers, with their adjoints for the backward pass.

use faer::{Accum, MatMut, MatRef};

use crate::nn::fastmath;
use crate::nn::scalar::Scalar;

/// One term `dst[to] += weight · src[from]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BlockEntry {
    /// Source block.
    pub from: usize,
    /// Destination block.
    pub to: usize,
    /// Scale of the term.
    pub weight: f64,
}

/// `dst[to] = Σ weight · src[from]` over whole `batch`-row blocks of two matrices of equal width.
///
/// Block `k` of a matrix is its rows `k·batch .. (k+1)·batch` (a node's rows in a node-major matrix, or an
/// edge's rows in an edge-major one). Typical maps:
///
/// - [`BlockMap::gather`]: per-edge copy of the sender's rows (node-major → edge-major);
/// - [`BlockMap::scatter`]: per-edge messages summed at receivers with per-edge weights (edge-major →
///   node-major), e.g. with [`mean_weights`] or [`symmetric_norm_weights`];
/// - [`BlockMap::new`] with node-to-node entries: messages computed per node and aggregated along edges without
///   materialising per-edge rows (NerveNet: `m_v = mean_{u→v} M(h_u)`).
///
/// The map is linear in `src`, so its backward pass is [`BlockMap::apply_transpose`]. Terms are applied in a
/// fixed order, so results do not depend on threads.
#[derive(Clone, Debug, PartialEq)]
pub struct BlockMap {
    from_blocks: usize,
    to_blocks: usize,
    entries: Vec<BlockEntry>,
    /// How `apply` and `apply_transpose` write with `Accum::Replace`.
    forward: ReplacePlan,
    transpose: ReplacePlan,
}

/// For `Accum::Replace`: which terms are the first to reach their destination block (they write `0 + w·s`
/// instead of adding to a zeroed block, the same IEEE operations without the pass that zeroes), and the blocks
/// no term reaches (zeroed).
#[derive(Clone, Debug, PartialEq)]
struct ReplacePlan {
    first: Vec<bool>,
    unreached: Vec<usize>,
}

impl ReplacePlan {
    /// The plan for terms with these destinations, in application order, into `to_blocks` blocks.
    fn new(destinations: impl Iterator<Item = usize>, to_blocks: usize) -> Self {
        let mut reached = vec![false; to_blocks];
        let first = destinations
            .map(|to| !std::mem::replace(&mut reached[to], true))
            .collect();
        let unreached = (0..to_blocks).filter(|&b| !reached[b]).collect();
        Self { first, unreached }
    }
}

impl BlockMap {
    /// A map from `from_blocks` source blocks to `to_blocks` destination blocks with `(from, to, weight)` terms.
    ///
    /// # Panics
    /// If a block index is out of range or a weight is not finite.
    #[track_caller]
    pub fn new(
        from_blocks: usize,
        to_blocks: usize,
        entries: impl IntoIterator<Item = (usize, usize, f64)>,
    ) -> Self {
        let entries: Vec<BlockEntry> = entries
            .into_iter()
            .map(|(from, to, weight)| {
                assert!(
                    from < from_blocks && to < to_blocks,
                    "BlockMap: term {from} → {to} outside {from_blocks} → {to_blocks} blocks"
                );
                assert!(
                    weight.is_finite(),
                    "BlockMap: weight {weight} is not finite"
                );
                BlockEntry { from, to, weight }
            })
            .collect();
        let forward = ReplacePlan::new(entries.iter().map(|e| e.to), to_blocks);
        let transpose = ReplacePlan::new(entries.iter().map(|e| e.from), from_blocks);
        Self {
            from_blocks,
            to_blocks,
            entries,
            forward,
            transpose,
        }
    }

    /// `dst[e] = src[indices[e]]`: e.g. every edge's sender (or receiver) rows.
    #[track_caller]
    pub fn gather(from_blocks: usize, indices: &[usize]) -> Self {
        Self::new(
            from_blocks,
            indices.len(),
            indices.iter().enumerate().map(|(e, &i)| (i, e, 1.0)),
        )
    }

    /// `dst[indices[e]] += weights[e] · src[e]`: e.g. per-edge messages summed at their receivers.
    ///
    /// # Panics
    /// If `weights` and `indices` differ in length.
    #[track_caller]
    pub fn scatter(to_blocks: usize, indices: &[usize], weights: &[f64]) -> Self {
        assert_eq!(
            indices.len(),
            weights.len(),
            "BlockMap::scatter: one weight per index"
        );
        Self::new(
            indices.len(),
            to_blocks,
            indices
                .iter()
                .zip(weights)
                .enumerate()
                .map(|(e, (&i, &w))| (e, i, w)),
        )
    }

    /// Number of source blocks.
    pub fn from_blocks(&self) -> usize {
        self.from_blocks
    }
    /// Number of destination blocks.
    pub fn to_blocks(&self) -> usize {
        self.to_blocks
    }
    /// The terms, in application order.
    pub fn entries(&self) -> &[BlockEntry] {
        &self.entries
    }

    /// `dst (=|+=) map(src)`: `src` is `(from_blocks · batch) × w`, `dst` `(to_blocks · batch) × w`. With
    /// `Accum::Replace`, destination blocks no term reaches become zero.
    #[track_caller]
    pub fn apply<T: Scalar>(
        &self,
        src: MatRef<'_, T>,
        batch: usize,
        dst: MatMut<'_, T>,
        accum: Accum,
    ) {
        assert_eq!(
            src.nrows(),
            self.from_blocks * batch,
            "BlockMap::apply: source rows"
        );
        assert_eq!(
            dst.nrows(),
            self.to_blocks * batch,
            "BlockMap::apply: destination rows"
        );
        run(
            self.entries.iter().map(|e| (e.from, e.to, e.weight)),
            &self.forward,
            src,
            batch,
            dst,
            accum,
        );
    }

    /// [`BlockMap::apply`] on one column: `src` holds a source column's `from_blocks · batch` values, `dst` a
    /// destination column's `to_blocks · batch`; the same operations `apply` performs on that column, for a
    /// caller that fuses the map into a pass of its own over each column.
    #[track_caller]
    pub fn apply_column<T: Scalar>(&self, src: &[T], batch: usize, dst: &mut [T], accum: Accum) {
        assert_eq!(
            src.len(),
            self.from_blocks * batch,
            "BlockMap::apply_column: source rows"
        );
        assert_eq!(
            dst.len(),
            self.to_blocks * batch,
            "BlockMap::apply_column: destination rows"
        );
        run_column(
            self.entries.iter().map(|e| (e.from, e.to, e.weight)),
            &self.forward,
            src,
            batch,
            dst,
            accum,
        );
    }

    /// [`BlockMap::apply_transpose`] on one column (as [`BlockMap::apply_column`]).
    #[track_caller]
    pub fn apply_transpose_column<T: Scalar>(
        &self,
        src: &[T],
        batch: usize,
        dst: &mut [T],
        accum: Accum,
    ) {
        assert_eq!(
            src.len(),
            self.to_blocks * batch,
            "BlockMap::apply_transpose_column: source rows"
        );
        assert_eq!(
            dst.len(),
            self.from_blocks * batch,
            "BlockMap::apply_transpose_column: destination rows"
        );
        run_column(
            self.entries.iter().map(|e| (e.to, e.from, e.weight)),
            &self.transpose,
            src,
            batch,
            dst,
            accum,
        );
    }

    /// The adjoint: `dst (=|+=) mapᵀ(src)` with `src` `(to_blocks · batch) × w` and `dst`
    /// `(from_blocks · batch) × w`. This is the backward pass of [`BlockMap::apply`]: given dL/d(output) it
    /// gives dL/d(input).
    #[track_caller]
    pub fn apply_transpose<T: Scalar>(
        &self,
        src: MatRef<'_, T>,
        batch: usize,
        dst: MatMut<'_, T>,
        accum: Accum,
    ) {
        assert_eq!(
            src.nrows(),
            self.to_blocks * batch,
            "BlockMap::apply_transpose: source rows"
        );
        assert_eq!(
            dst.nrows(),
            self.from_blocks * batch,
            "BlockMap::apply_transpose: destination rows"
        );
        run(
            self.entries.iter().map(|e| (e.to, e.from, e.weight)),
            &self.transpose,
            src,
            batch,
            dst,
            accum,
        );
    }
}

/// `dst[to] += w · src[from]` for every term, column by column (each block column is a contiguous slice in a
/// column-major matrix). With `Accum::Replace` the first term into a block writes `0 + w · src[from]` (`plan`),
/// which is what adding it to a zeroed block gives, bit for bit.
#[track_caller]
fn run<T: Scalar>(
    terms: impl Iterator<Item = (usize, usize, f64)> + Clone,
    plan: &ReplacePlan,
    src: MatRef<'_, T>,
    batch: usize,
    mut dst: MatMut<'_, T>,
    accum: Accum,
) {
    assert_eq!(
        src.ncols(),
        dst.ncols(),
        "BlockMap: source and destination widths"
    );
    let replace = accum == Accum::Replace;
    // Under `Accum::Add` no term is a first write.
    let first = |k: usize| replace && plan.first[k];
    for j in 0..src.ncols() {
        let s = src.col(j);
        let mut d = dst.as_mut().col_mut(j);
        if let (Some(s), Some(d)) = (s.try_as_col_major(), d.as_mut().try_as_col_major_mut()) {
            run_column(
                terms.clone(),
                plan,
                s.as_slice(),
                batch,
                d.as_slice_mut(),
                accum,
            );
            continue;
        }
        // Strided: the same terms one value at a time.
        if replace {
            for &block in &plan.unreached {
                d.as_mut().subrows_mut(block * batch, batch).fill(T::ZERO);
            }
        }
        for (k, (from, to, w)) in terms.clone().enumerate() {
            let w = T::from_f64(w);
            for i in 0..batch {
                let term = w * s[from * batch + i];
                let d = &mut d[to * batch + i];
                *d = if first(k) { T::ZERO + term } else { *d + term };
            }
        }
    }
}

/// One column of [`run`] (`src` and `dst` a source and a destination column, contiguous), at the vector width
/// of the CPU: the blocks are a few dozen rows, so the width matters.
#[track_caller]
fn run_column<T: Scalar>(
    terms: impl Iterator<Item = (usize, usize, f64)>,
    plan: &ReplacePlan,
    src: &[T],
    batch: usize,
    dst: &mut [T],
    accum: Accum,
) {
    let replace = accum == Accum::Replace;
    if replace {
        for &block in &plan.unreached {
            dst[block * batch..][..batch].fill(T::ZERO);
        }
    }
    fastmath::vectorize(
        #[inline(always)]
        || {
            for (k, (from, to, w)) in terms.enumerate() {
                let w = T::from_f64(w);
                let (s, d) = (
                    &src[from * batch..][..batch],
                    &mut dst[to * batch..][..batch],
                );
                if replace && plan.first[k] {
                    for (d, &s) in d.iter_mut().zip(s) {
                        *d = T::ZERO + w * s;
                    }
                } else {
                    for (d, &s) in d.iter_mut().zip(s) {
                        *d += w * s;
                    }
                }
            }
        },
    );
}

/// Per-edge weight `1 / in-degree(receiver)`: with [`BlockMap::scatter`] (or node-to-node terms) the receiver
/// gets the mean of its incoming messages. A node without incoming edges receives zero.
pub fn mean_weights(receivers: &[usize], num_nodes: usize) -> Vec<f64> {
    let deg = in_degrees(receivers.iter().copied(), num_nodes);
    receivers.iter().map(|&v| 1.0 / deg[v] as f64).collect()
}

/// Per-edge weight `1 / √(|N(u)| |N(v)|)` for edge `u → v` (the GCN normalisation), with `|N(n)|` the number of
/// edges into `n`: for an undirected graph listed in both directions, its number of neighbours.
///
/// # Panics
/// If `senders` and `receivers` differ in length, a node index is not below `num_nodes`, or a sender has no
/// incoming edge.
#[track_caller]
pub fn symmetric_norm_weights(
    senders: &[usize],
    receivers: &[usize],
    num_nodes: usize,
) -> Vec<f64> {
    assert_eq!(
        senders.len(),
        receivers.len(),
        "symmetric_norm_weights: one sender per receiver"
    );
    let deg = in_degrees(receivers.iter().copied(), num_nodes);
    senders
        .iter()
        .zip(receivers)
        .map(|(&u, &v)| {
            assert!(u < num_nodes, "symmetric_norm_weights: sender {u} of {num_nodes} nodes");
            assert!(
                deg[u] > 0,
                "symmetric_norm_weights: sender {u} has no incoming edge (list undirected links both ways)"
            );
            1.0 / ((deg[u] * deg[v]) as f64).sqrt()
        })
        .collect()
}

/// Number of edges into each of `num_nodes` nodes, for edges with these receivers.
#[track_caller]
pub fn in_degrees(receivers: impl IntoIterator<Item = usize>, num_nodes: usize) -> Vec<usize> {
    let mut deg = vec![0usize; num_nodes];
    for v in receivers {
        assert!(v < num_nodes, "edge receiver {v} of {num_nodes} nodes");
        deg[v] += 1;
    }
    deg
}
