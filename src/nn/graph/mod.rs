//! Building blocks of graph networks over a batch of samples, shared by the graph policies (NerveNet,
//! CoordiGraph). Plain index slices in, so this layer knows nothing of morphologies.
//!
//! # Layout
//!
//! A **node-major** matrix holds, for a batch of `B` samples, the rows of the node in *slot* `s` at
//! `s·B .. (s+1)·B`. [`NodeGroups`] assigns slots so that the nodes of one group (node type) are consecutive:
//! the rows of a group form one contiguous block and a per-group network is one GEMM over
//! `(B · nodes of the group) × width`. An **edge-major** matrix is the same with one block per edge.
//! All buffers are column-major, so every block column is one contiguous slice.
//!
//! # Blocks
//!
//! | block | forward | backward |
//! |---|---|---|
//! | [`NodeGroups`] | slot order: nodes sorted by group, then index; [`block_rows`] | – |
//! | [`GroupedColumns`] | flat `B × dim` feature rows → node-major per-group inputs (per-node column lists) | – (inputs are observations) |
//! | [`GroupedMlp`] | one [`Mlp`](crate::nn::Mlp) per group of slots, one GEMM per layer | parameter grads, dL/dx |
//! | [`GroupedGru`] | one [`Gru`](crate::nn::Gru) cell per group of slots | parameter grads, dL/dx, dL/dh |
//! | [`BlockMap`] | `dst[to] += w · src[from]` on whole blocks: [`BlockMap::gather`] sender rows per edge, [`BlockMap::scatter`] per-edge messages to receivers, or node-to-node aggregation | [`BlockMap::apply_transpose`] |
//! | [`mean_weights`], [`symmetric_norm_weights`] | per-edge weights `1/deg(v)` (mean) and `1/√(deg(u) deg(v))` | – |
//! | [`NodeHeads`] | per-group scalar heads → `B × action_dim` in action order | parameter grads, dL/dx |
//! | [`PooledHead`] ([`mean_pool`]) | MLP on the mean over all slots (the value) | parameter grads, dL/dx ([`mean_pool_backward`]) |
//!
//! Every op with a backward pass is checked against f64 finite differences in `tests/suite/nn_graph_ops.rs`.
//!
//! # Workspaces and threads
//!
//! [`GroupedMlpWorkspace`], [`GroupedGruWorkspace`], [`NodeHeadsWorkspace`] and [`PooledHeadWorkspace`] are
//! sized for a maximum batch and only grow, so after one call at the largest batch nothing allocates (with
//! `Par::Seq`). `Par` is passed through to the GEMMs; the block maps and copies run sequentially in a fixed
//! order, so results do not depend on the thread count.
//!
//! # Example: mean aggregation of per-node messages along edges
//!
//! ```
//! use coordigraph::nn::graph::{mean_weights, BlockMap, NodeGroups};
//! use faer::{Accum, Mat};
//!
//! // Three nodes of types [0, 1, 1], edges 0↔1 and 0↔2; batch of 2 samples.
//! let groups = NodeGroups::new(&[0, 1, 1], 2);
//! let (senders, receivers) = ([0, 1, 0, 2], [1, 0, 2, 0]);
//! let w = mean_weights(&receivers, 3);
//! let map = BlockMap::new(
//!     3,
//!     3,
//!     (0..4).map(|e| (groups.slot(senders[e]), groups.slot(receivers[e]), w[e])),
//! );
//! let h = Mat::<f64>::from_fn(6, 1, |i, _| i as f64); // slot s, sample b at row 2s + b
//! let mut m = Mat::<f64>::zeros(6, 1);
//! map.apply(h.as_ref(), 2, m.as_mut(), Accum::Replace);
//! assert_eq!(m[(0, 0)], (2.0 + 4.0) / 2.0); // node 0 averages nodes 1 and 2 (sample 0)
//! assert_eq!(m[(3, 0)], 1.0); // node 1 hears node 0 only (sample 1)
//! ```

pub mod block_map;
pub mod gather;
pub mod grouped;
pub mod groups;
pub mod heads;

pub use block_map::{in_degrees, mean_weights, symmetric_norm_weights, BlockEntry, BlockMap};
pub use gather::GroupedColumns;
pub use grouped::{GroupedGru, GroupedGruWorkspace, GroupedMlp, GroupedMlpWorkspace};
pub use groups::{block_rows, NodeGroups};
pub use heads::{
    mean_pool, mean_pool_backward, NodeHeads, NodeHeadsWorkspace, PooledHead, PooledHeadWorkspace,
};
