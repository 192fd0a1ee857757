//! Readouts of node-major states: per-node action heads (one output per actuated node, in action order) and a
//! mean-pooled graph-level head (the value).

use faer::{Accum, MatMut, MatRef, Par};
use rand::Rng;

use super::grouped::{FirstWeights, GroupedMlp, GroupedMlpWorkspace};
use crate::nn::input_grad::InputGrad;
use crate::nn::mlp::{Mlp, MlpWorkspace};
use crate::nn::params::ParamBuf;
use crate::nn::scalar::Scalar;
use crate::nn::scratch::Scratch;

/// Per-node scalar outputs gathered into a `batch × action_dim` matrix: slot `s` covered by a network writes
/// column `action_of_slot[s]`.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeHeads {
    nets: GroupedMlp,
    action_of_slot: Vec<Option<usize>>,
    action_dim: usize,
}

impl NodeHeads {
    /// `nets` (output width 1) and the action each slot produces (`None` for slots no network covers).
    ///
    /// # Panics
    /// Unless every covered slot has an action, every uncovered slot has none, and every action in
    /// `0..action_dim` comes from exactly one slot.
    #[track_caller]
    pub fn new(nets: GroupedMlp, action_of_slot: Vec<Option<usize>>, action_dim: usize) -> Self {
        assert_eq!(nets.output(), 1, "NodeHeads: networks must have one output");
        assert_eq!(
            action_of_slot.len(),
            nets.num_slots(),
            "NodeHeads: one action entry per slot"
        );
        let mut covered = vec![false; nets.num_slots()];
        for g in 0..nets.nets().len() {
            for s in nets.slots(g) {
                covered[s] = true;
            }
        }
        let mut seen = vec![false; action_dim];
        for (s, (&c, a)) in covered.iter().zip(&action_of_slot).enumerate() {
            match (c, a) {
                (true, Some(a)) => {
                    assert!(
                        *a < action_dim,
                        "NodeHeads: slot {s} has action {a} of {action_dim}"
                    );
                    assert!(!seen[*a], "NodeHeads: action {a} comes from two slots");
                    seen[*a] = true;
                }
                (true, None) => {
                    panic!("NodeHeads: slot {s} is covered by a head but has no action")
                }
                (false, Some(a)) => {
                    panic!("NodeHeads: slot {s} has action {a} but no head covers it")
                }
                (false, None) => {}
            }
        }
        if let Some(a) = seen.iter().position(|&s| !s) {
            panic!("NodeHeads: action {a} comes from no slot");
        }
        Self {
            nets,
            action_of_slot,
            action_dim,
        }
    }

    /// The per-group networks.
    pub fn nets(&self) -> &GroupedMlp {
        &self.nets
    }
    /// Number of actions.
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    /// [`GroupedMlp::init_orthogonal`].
    pub fn init_orthogonal<T: Scalar>(
        &self,
        params: &mut ParamBuf<T>,
        hidden_gain: f64,
        output_gain: f64,
        rng: &mut impl Rng,
    ) {
        self.nets
            .init_orthogonal(params, hidden_gain, output_gain, rng);
    }

    /// The `batch × action_dim` outputs for node-major `x` (`(num_slots · batch) × input`); they live in `ws`.
    #[track_caller]
    pub fn forward<'w, T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &'w mut NodeHeadsWorkspace<T>,
        x: MatRef<'_, T>,
        batch: usize,
        par: Par,
    ) -> MatRef<'w, T> {
        self.nets.forward(params, &mut ws.nets, x, batch, par);
        self.gather_outputs(ws, batch)
    }

    /// [`NodeHeads::forward`] with `firsts[g]` in place of network `g`'s first-layer weight
    /// ([`GroupedMlp::forward_with_first`]).
    #[track_caller]
    pub fn forward_with_first<'w, T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &'w mut NodeHeadsWorkspace<T>,
        x: MatRef<'_, T>,
        batch: usize,
        firsts: &[Scratch<T>],
        par: Par,
    ) -> MatRef<'w, T> {
        self.nets
            .forward_with_first(params, &mut ws.nets, x, batch, firsts, par);
        self.gather_outputs(ws, batch)
    }

    fn gather_outputs<'w, T: Scalar>(
        &self,
        ws: &'w mut NodeHeadsWorkspace<T>,
        batch: usize,
    ) -> MatRef<'w, T> {
        ws.out.resize(batch, self.action_dim);
        let mut out = ws.out.view_mut();
        for g in 0..self.nets.nets().len() {
            let slots = self.nets.slots(g);
            let y = ws.nets.output(g);
            for (k, s) in slots.enumerate() {
                let a = self.action_of_slot[s].expect("covered slots have actions");
                out.as_mut()
                    .col_mut(a)
                    .copy_from(y.col(0).subrows(k * batch, batch));
            }
        }
        ws.out.view()
    }

    /// Backward pass for the last forward on `ws`: `dout` is dL/d(outputs) (`batch × action_dim`); dL/dx goes to
    /// the covered rows of `dx`.
    #[allow(clippy::too_many_arguments)]
    #[track_caller]
    pub fn backward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut NodeHeadsWorkspace<T>,
        x: MatRef<'_, T>,
        dout: MatRef<'_, T>,
        batch: usize,
        dx: InputGrad<'_, T>,
        par: Par,
    ) {
        self.scatter_dout(ws, dout, batch);
        self.nets
            .backward(params, grads, &mut ws.nets, x, ws.dy.view(), batch, dx, par);
    }

    /// Backward pass of [`NodeHeads::forward_with_first`] with the same `firsts`: network `g`'s first-layer
    /// weight gradient is added to `dfirsts[g]`.
    #[allow(clippy::too_many_arguments)]
    #[track_caller]
    pub fn backward_with_first<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut NodeHeadsWorkspace<T>,
        x: MatRef<'_, T>,
        dout: MatRef<'_, T>,
        batch: usize,
        dx: InputGrad<'_, T>,
        firsts: FirstWeights<'_, T>,
        par: Par,
    ) {
        self.scatter_dout(ws, dout, batch);
        self.nets.backward_with_first(
            params,
            grads,
            &mut ws.nets,
            x,
            ws.dy.view(),
            batch,
            dx,
            firsts,
            par,
        );
    }

    /// dL/d(per-node output) in node-major order into `ws.dy`; uncovered rows are never read.
    fn scatter_dout<T: Scalar>(
        &self,
        ws: &mut NodeHeadsWorkspace<T>,
        dout: MatRef<'_, T>,
        batch: usize,
    ) {
        assert_eq!(
            dout.shape(),
            (batch, self.action_dim),
            "NodeHeads: dout shape"
        );
        ws.dy.resize(self.nets.num_slots() * batch, 1);
        let mut dy = ws.dy.view_mut();
        for (s, a) in self.action_of_slot.iter().enumerate() {
            if let Some(a) = a {
                dy.as_mut()
                    .col_mut(0)
                    .subrows_mut(s * batch, batch)
                    .copy_from(dout.col(*a));
            }
        }
    }
}

/// Forward caches of [`NodeHeads`].
#[derive(Clone, Debug)]
pub struct NodeHeadsWorkspace<T> {
    nets: GroupedMlpWorkspace<T>,
    out: Scratch<T>,
    dy: Scratch<T>,
}

impl<T: Scalar> NodeHeadsWorkspace<T> {
    /// Buffers for batches of up to `max_batch` samples.
    pub fn new(heads: &NodeHeads, max_batch: usize) -> Self {
        Self {
            nets: GroupedMlpWorkspace::new(&heads.nets, max_batch),
            out: Scratch::new(max_batch, heads.action_dim),
            dy: Scratch::new(heads.nets.num_slots() * max_batch, 1),
        }
    }
    /// The outputs of the last forward pass (`batch × action_dim`).
    pub fn output(&self) -> MatRef<'_, T> {
        self.out.view()
    }
}

/// `out = (1/S) Σ_s src[s]`: the mean over the `S = src.nrows() / batch` blocks of a node-major matrix
/// (`out` is `batch × width`).
#[track_caller]
pub fn mean_pool<T: Scalar>(src: MatRef<'_, T>, batch: usize, mut out: MatMut<'_, T>) {
    assert!(
        batch > 0 && src.nrows() % batch == 0,
        "mean_pool: rows not a multiple of the batch"
    );
    let slots = src.nrows() / batch;
    assert!(slots > 0, "mean_pool: no blocks");
    assert_eq!(out.shape(), (batch, src.ncols()), "mean_pool: output shape");
    out.copy_from(src.subrows(0, batch));
    for s in 1..slots {
        faer::zip!(out.as_mut(), src.subrows(s * batch, batch))
            .for_each(|faer::unzip!(o, x)| *o += *x);
    }
    let inv = T::ONE / T::from_f64(slots as f64);
    faer::zip!(out).for_each(|faer::unzip!(o)| *o *= inv);
}

/// Backward of [`mean_pool`]: every block of `dst` (`(slots · batch) × width`) gets (or has added)
/// `d_pooled / slots`.
#[track_caller]
pub fn mean_pool_backward<T: Scalar>(
    d_pooled: MatRef<'_, T>,
    slots: usize,
    mut dst: MatMut<'_, T>,
    accum: Accum,
) {
    let batch = d_pooled.nrows();
    assert_eq!(
        dst.shape(),
        (slots * batch, d_pooled.ncols()),
        "mean_pool_backward: destination shape"
    );
    let inv = T::ONE / T::from_f64(slots as f64);
    for s in 0..slots {
        let block = dst.as_mut().subrows_mut(s * batch, batch);
        match accum {
            Accum::Replace => {
                faer::zip!(block, d_pooled).for_each(|faer::unzip!(d, g)| *d = *g * inv)
            }
            Accum::Add => faer::zip!(block, d_pooled).for_each(|faer::unzip!(d, g)| *d += *g * inv),
        }
    }
}

/// An MLP on the mean over all nodes of a node-major matrix: a graph-level output (the value) whose parameters
/// do not depend on the number of nodes.
#[derive(Clone, Debug, PartialEq)]
pub struct PooledHead {
    mlp: Mlp,
}

impl PooledHead {
    /// The network applied to the pooled row.
    pub fn new(mlp: Mlp) -> Self {
        Self { mlp }
    }
    /// The network.
    pub fn mlp(&self) -> &Mlp {
        &self.mlp
    }

    /// `mlp(mean over blocks of x)` (`batch × output`, living in `ws`) for node-major `x`.
    #[track_caller]
    pub fn forward<'w, T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &'w mut PooledHeadWorkspace<T>,
        x: MatRef<'_, T>,
        batch: usize,
        par: Par,
    ) -> MatRef<'w, T> {
        ws.pooled.resize(batch, x.ncols());
        mean_pool(x, batch, ws.pooled.view_mut());
        ws.slots = x.nrows() / batch;
        self.mlp.forward(params, &mut ws.mlp, ws.pooled.view(), par)
    }

    /// Backward pass for the last forward on `ws`: `dout` is dL/d(output); dL/dx (every row) is written or
    /// added into `dx` unless skipped.
    #[track_caller]
    pub fn backward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut PooledHeadWorkspace<T>,
        dout: MatRef<'_, T>,
        dx: InputGrad<'_, T>,
        par: Par,
    ) {
        let PooledHeadWorkspace {
            mlp,
            pooled,
            d_pooled,
            slots,
        } = ws;
        let Some((dst, accum)) = dx.into_parts() else {
            self.mlp.backward(
                params,
                grads,
                mlp,
                pooled.view(),
                dout,
                InputGrad::Skip,
                par,
            );
            return;
        };
        d_pooled.resize(pooled.nrows(), pooled.ncols());
        self.mlp.backward(
            params,
            grads,
            mlp,
            pooled.view(),
            dout,
            InputGrad::Write(d_pooled.view_mut()),
            par,
        );
        mean_pool_backward(d_pooled.view(), *slots, dst, accum);
    }
}

/// Forward caches of a [`PooledHead`].
#[derive(Clone, Debug)]
pub struct PooledHeadWorkspace<T> {
    mlp: MlpWorkspace<T>,
    pooled: Scratch<T>,
    d_pooled: Scratch<T>,
    slots: usize,
}

impl<T: Scalar> PooledHeadWorkspace<T> {
    /// Buffers for batches of up to `max_batch` samples.
    pub fn new(head: &PooledHead, max_batch: usize) -> Self {
        let w = head.mlp.input();
        Self {
            mlp: MlpWorkspace::new(&head.mlp, max_batch),
            pooled: Scratch::new(max_batch, w),
            d_pooled: Scratch::new(max_batch, w),
            slots: 0,
        }
    }
    /// The pooled input of the last forward pass (`batch × width`).
    pub fn pooled(&self) -> MatRef<'_, T> {
        self.pooled.view()
    }
}
