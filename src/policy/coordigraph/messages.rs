//! CoordiGraph's object-aware messages (the paper's eqs. 2-3): `m_uv = act(W_s a_u + W_r a_v + b)` per edge
//! `u → v`, summed at the receiver with weight `1/√(|N(u)| |N(v)|)`.

use faer::{Accum, MatMut, MatRef, Par};
use rand::Rng;

use crate::nn::graph::{symmetric_norm_weights, BlockMap};
use crate::nn::reduce::sum_slice;
use crate::nn::{
    fastmath, Activation, InputGrad, Linear, Param, ParamBuf, ParamLayout, Scalar, Scratch,
};

/// The message network of one layer and the edges it sends along.
///
/// `{prefix}.weight` (`node_hidden × 2H`) holds `[W_s | W_r]`, so the sender and receiver projections of every
/// node are one GEMM; `{prefix}.bias` (`1 × H`) is added once per edge.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Messages {
    projection: Linear,
    bias: Param,
    activation: Activation,
    /// Node-major → edge-major: every edge's sender rows.
    senders: BlockMap,
    /// Node-major → edge-major: every edge's receiver rows.
    receivers: BlockMap,
    /// Edge-major → node-major: `Σ_e w_e · msg_e` at every receiver.
    aggregate: BlockMap,
}

/// Scratch shared by the layers: the node projections `[S | R]` and the backward buffers.
#[derive(Clone, Debug)]
pub(super) struct MessageScratch<T> {
    projections: Scratch<T>,
    dprojections: Scratch<T>,
    dmessages: Scratch<T>,
}

impl<T: Scalar> MessageScratch<T> {
    pub(super) fn new(rows: usize, edge_rows: usize, hidden: usize) -> Self {
        Self {
            projections: Scratch::new(rows, 2 * hidden),
            dprojections: Scratch::new(rows, 2 * hidden),
            dmessages: Scratch::new(edge_rows, hidden),
        }
    }
}

impl Messages {
    /// Messages from `node_hidden`-wide invariants to `hidden`-wide node inputs along the `(sender, receiver)`
    /// slot pairs `edges` of a graph of `num_nodes` nodes (every link listed in both directions).
    pub(super) fn new(
        layout: &mut ParamLayout,
        prefix: &str,
        node_hidden: usize,
        hidden: usize,
        activation: Activation,
        edges: &[(usize, usize)],
        num_nodes: usize,
    ) -> Self {
        let (senders, receivers): (Vec<usize>, Vec<usize>) = edges.iter().copied().unzip();
        let weights = symmetric_norm_weights(&senders, &receivers, num_nodes);
        Self {
            projection: Linear::new_no_bias(layout, prefix, node_hidden, 2 * hidden),
            bias: layout.add(format!("{prefix}.bias"), 1, hidden),
            activation,
            senders: BlockMap::gather(num_nodes, &senders),
            receivers: BlockMap::gather(num_nodes, &receivers),
            aggregate: BlockMap::scatter(num_nodes, &receivers, &weights),
        }
    }

    fn hidden(&self) -> usize {
        self.bias.cols()
    }

    /// Number of edges.
    pub(super) fn num_edges(&self) -> usize {
        self.senders.to_blocks()
    }

    /// Orthogonal projection with `gain`, zero bias.
    pub(super) fn init_orthogonal<T: Scalar>(
        &self,
        params: &mut ParamBuf<T>,
        gain: f64,
        rng: &mut impl Rng,
    ) {
        self.projection.init_orthogonal(params, gain, rng);
        params.slice_mut(self.bias).fill(T::ZERO);
    }

    /// `out = m` (node-major `rows × H`) from the invariants `a` (`rows × node_hidden`); the per-edge messages
    /// stay in `messages` (`(edges · batch) × H`) for the backward pass.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn forward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        scratch: &mut MessageScratch<T>,
        a: MatRef<'_, T>,
        batch: usize,
        messages: &mut Scratch<T>,
        mut out: MatMut<'_, T>,
        par: Par,
    ) {
        let h = self.hidden();
        scratch.projections.resize(a.nrows(), 2 * h);
        self.projection
            .forward(params, a, scratch.projections.view_mut(), par);
        messages.resize(self.num_edges() * batch, h);
        let (projections, bias) = (scratch.projections.as_slice(), params.slice(self.bias));
        let rows = a.nrows();
        // One pass per column: every edge's `((0 + S[u]) + R[v]) + b`, the sums the sender gather into a
        // zeroed block, the receiver gather and the bias add make, then the activation and the aggregation at
        // the receivers while the column is in cache (a strided `out` is aggregated after, all columns at once).
        let fused = out.row_stride() == 1;
        for (j, msg) in messages
            .as_mut_slice()
            .chunks_exact_mut(self.num_edges() * batch)
            .enumerate()
        {
            let (s, r) = (
                &projections[j * rows..][..rows],
                &projections[(h + j) * rows..][..rows],
            );
            let b = bias[j];
            fastmath::vectorize(
                #[inline(always)]
                || {
                    // Both gathers list their terms in edge order (term e fills edge block e).
                    for (m, (se, re)) in msg
                        .chunks_exact_mut(batch)
                        .zip(self.senders.entries().iter().zip(self.receivers.entries()))
                    {
                        let (s, r) = (
                            &s[se.from * batch..][..batch],
                            &r[re.from * batch..][..batch],
                        );
                        for ((m, &s), &r) in m.iter_mut().zip(s).zip(r) {
                            *m = ((T::ZERO + s) + r) + b;
                        }
                    }
                },
            );
            self.activation.forward_slice(msg);
            if fused {
                let o = out
                    .as_mut()
                    .col_mut(j)
                    .try_as_col_major_mut()
                    .expect("unit row stride")
                    .as_slice_mut();
                self.aggregate.apply_column(msg, batch, o, Accum::Replace);
            }
        }
        if !fused {
            self.aggregate
                .apply(messages.view(), batch, out, Accum::Replace);
        }
    }

    /// Backward pass for the forward that left `messages`: `dm` is dL/d(out); accumulates the parameters'
    /// gradients and writes or adds dL/da into `da`.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn backward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        scratch: &mut MessageScratch<T>,
        a: MatRef<'_, T>,
        messages: MatRef<'_, T>,
        dm: MatRef<'_, T>,
        batch: usize,
        da: InputGrad<'_, T>,
        par: Par,
    ) {
        let h = self.hidden();
        let MessageScratch {
            dprojections,
            dmessages,
            ..
        } = scratch;
        dmessages.resize(messages.nrows(), h);
        dprojections.resize(a.nrows(), 2 * h);
        // Per column, in one pass while it is in cache: the aggregation's transpose (each edge's one term
        // `0 + w · dm[v]`, what it writes into a zeroed block), the activation's derivative, the bias gradient's
        // column sum, and the two gathers' transposes into dL/d[S | R].
        let edge_rows = messages.nrows();
        let (node_rows, bias_grad) = (a.nrows(), grads.slice_mut(self.bias));
        let (ds, dr) = dprojections.as_mut_slice().split_at_mut(h * node_rows);
        for j in 0..h {
            let (dm, y) = (dm.col(j), messages.col(j));
            let g = &mut dmessages.as_mut_slice()[j * edge_rows..][..edge_rows];
            // Both are workspace buffers (`Scratch`), whose columns are contiguous.
            let dm = dm
                .try_as_col_major()
                .expect("Messages::backward: dL/d(out) has contiguous columns")
                .as_slice();
            let y = y
                .try_as_col_major()
                .expect("Messages::backward: the messages have contiguous columns");
            fastmath::vectorize(
                #[inline(always)]
                || {
                    // Each edge block `term.from` has exactly one term, from its receiver `term.to`.
                    for term in self.aggregate.entries() {
                        let w = T::from_f64(term.weight);
                        let g = &mut g[term.from * batch..][..batch];
                        for (g, &d) in g.iter_mut().zip(&dm[term.to * batch..][..batch]) {
                            *g = T::ZERO + w * d;
                        }
                    }
                },
            );
            self.activation.backward_slice(y.as_slice(), g);
            bias_grad[j] += sum_slice(g);
            let (ds, dr) = (
                &mut ds[j * node_rows..][..node_rows],
                &mut dr[j * node_rows..][..node_rows],
            );
            self.senders
                .apply_transpose_column(g, batch, ds, Accum::Replace);
            self.receivers
                .apply_transpose_column(g, batch, dr, Accum::Replace);
        }
        self.projection
            .backward(params, grads, a, dprojections.view(), da, par);
    }
}
