//! Per-group networks on a node-major matrix: network `g` runs on the rows of its slot range, one GEMM per layer
//! over all of that group's nodes and samples.

use core::ops::Range;

use faer::{MatMut, MatRef, Par};
use rand::Rng;

use super::groups::block_rows;
use crate::nn::gru::{Gru, GruWorkspace};
use crate::nn::input_grad::InputGrad;
use crate::nn::mlp::{Mlp, MlpWorkspace};
use crate::nn::params::ParamBuf;
use crate::nn::scalar::Scalar;
use crate::nn::scratch::Scratch;

/// Checks that `ranges` are disjoint and inside `0..num_slots`.
#[track_caller]
fn check_ranges(what: &str, num_slots: usize, ranges: &[Range<usize>]) {
    for (g, r) in ranges.iter().enumerate() {
        assert!(
            r.start <= r.end && r.end <= num_slots,
            "{what}: slots {r:?} of network {g} outside 0..{num_slots}"
        );
        for (h, q) in ranges.iter().enumerate().take(g) {
            assert!(
                r.is_empty() || q.is_empty() || r.end <= q.start || q.end <= r.start,
                "{what}: slots {r:?} of network {g} overlap slots {q:?} of network {h}"
            );
        }
    }
}

/// Layers of equal widths (networks or cells) and the disjoint slot range each runs on.
#[derive(Clone, Debug, PartialEq, Eq)]
struct SlotGroups<L> {
    members: Vec<L>,
    slots: Vec<Range<usize>>,
    num_slots: usize,
}

impl<L> SlotGroups<L> {
    /// # Panics
    /// If there is no member, the `widths` (input, output) differ, or the slot ranges overlap or leave
    /// `0..num_slots`.
    #[track_caller]
    fn new(
        what: &str,
        unit: &str,
        num_slots: usize,
        members: Vec<(L, Range<usize>)>,
        widths: impl Fn(&L) -> (usize, usize),
    ) -> Self {
        assert!(!members.is_empty(), "{what}: at least one {unit}");
        let (members, slots): (Vec<L>, Vec<Range<usize>>) = members.into_iter().unzip();
        let first = widths(&members[0]);
        for (g, member) in members.iter().enumerate() {
            let (input, output) = widths(member);
            assert!(
                (input, output) == first,
                "{what}: {unit} {g} is {input} → {output}, {unit} 0 is {} → {}",
                first.0,
                first.1
            );
        }
        check_ranges(what, num_slots, &slots);
        Self {
            members,
            slots,
            num_slots,
        }
    }

    /// Each member with its slots, in group order.
    fn iter(&self) -> impl Iterator<Item = (&L, &Range<usize>)> {
        self.members.iter().zip(&self.slots)
    }
}

/// Splits an [`InputGrad`] over all rows into one per row range (same mode; ranges must be disjoint).
fn split_grad<'a, T>(
    dx: &'a mut Option<(MatMut<'_, T>, faer::Accum)>,
    rows: Range<usize>,
) -> InputGrad<'a, T> {
    match dx {
        None => InputGrad::Skip,
        Some((d, accum)) => InputGrad::new(d.as_mut().subrows_mut(rows.start, rows.len()), *accum),
    }
}

/// Per network, a weight used in place of its first layer's and that weight's gradient
/// ([`GroupedMlp::backward_with_first`]).
pub type FirstWeights<'a, T> = (&'a [Scratch<T>], &'a mut [Scratch<T>]);

/// One [`Mlp`] per group of slots (e.g. per node type), all with the same input and output widths.
///
/// Slots covered by no network are left alone: their output rows and input-gradient rows are not touched.
#[derive(Clone, Debug, PartialEq)]
pub struct GroupedMlp {
    groups: SlotGroups<Mlp>,
}

impl GroupedMlp {
    /// Networks and the slots each runs on, for node-major matrices of `num_slots` slots.
    ///
    /// # Panics
    /// If there is no network, the widths differ, or the slot ranges overlap or leave `0..num_slots`.
    #[track_caller]
    pub fn new(num_slots: usize, nets: Vec<(Mlp, Range<usize>)>) -> Self {
        Self {
            groups: SlotGroups::new("GroupedMlp", "network", num_slots, nets, |n| {
                (n.input(), n.output())
            }),
        }
    }

    /// The networks, in group order.
    pub fn nets(&self) -> &[Mlp] {
        &self.groups.members
    }
    /// The slots network `g` runs on.
    pub fn slots(&self, g: usize) -> Range<usize> {
        self.groups.slots[g].clone()
    }
    /// Slots of the node-major matrices this runs on.
    pub fn num_slots(&self) -> usize {
        self.groups.num_slots
    }
    /// Input width.
    pub fn input(&self) -> usize {
        self.groups.members[0].input()
    }
    /// Output width.
    pub fn output(&self) -> usize {
        self.groups.members[0].output()
    }

    /// [`Mlp::init_orthogonal`] on every network.
    pub fn init_orthogonal<T: Scalar>(
        &self,
        params: &mut ParamBuf<T>,
        hidden_gain: f64,
        output_gain: f64,
        rng: &mut impl Rng,
    ) {
        for n in &self.groups.members {
            n.init_orthogonal(params, hidden_gain, output_gain, rng);
        }
    }

    /// Forward pass on the node-major `x` (`(num_slots · batch) × input`); network `g`'s output
    /// (`(slots · batch) × output`) stays in `ws` ([`GroupedMlpWorkspace::output`]).
    #[track_caller]
    pub fn forward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &mut GroupedMlpWorkspace<T>,
        x: MatRef<'_, T>,
        batch: usize,
        par: Par,
    ) {
        self.forward_impl(params, ws, x, batch, None, par);
    }

    /// [`GroupedMlp::forward`] with `firsts[g]` (`x`'s width × the first layer's output) in place of network
    /// `g`'s first-layer weight ([`Mlp::forward_with_first`]).
    #[track_caller]
    pub fn forward_with_first<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &mut GroupedMlpWorkspace<T>,
        x: MatRef<'_, T>,
        batch: usize,
        firsts: &[Scratch<T>],
        par: Par,
    ) {
        assert_eq!(
            firsts.len(),
            self.groups.members.len(),
            "GroupedMlp: one first-layer weight per network"
        );
        self.forward_impl(params, ws, x, batch, Some(firsts), par);
    }

    fn forward_impl<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &mut GroupedMlpWorkspace<T>,
        x: MatRef<'_, T>,
        batch: usize,
        firsts: Option<&[Scratch<T>]>,
        par: Par,
    ) {
        assert_eq!(
            x.nrows(),
            self.groups.num_slots * batch,
            "GroupedMlp: input rows"
        );
        assert_eq!(
            ws.nets.len(),
            self.groups.members.len(),
            "GroupedMlp: workspace of another network"
        );
        for (g, ((net, slots), w)) in self.groups.iter().zip(&mut ws.nets).enumerate() {
            if !slots.is_empty() {
                let rows = block_rows(slots, batch);
                let x = x.subrows(rows.start, rows.len());
                match firsts {
                    Some(f) => net.forward_with_first(params, w, x, f[g].view(), par),
                    None => net.forward(params, w, x, par),
                };
            }
        }
    }

    /// [`GroupedMlp::forward`], then copies every network's output into its rows of `out`
    /// (`(num_slots · batch) × output`).
    #[track_caller]
    pub fn forward_into<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &mut GroupedMlpWorkspace<T>,
        x: MatRef<'_, T>,
        batch: usize,
        mut out: MatMut<'_, T>,
        par: Par,
    ) {
        assert_eq!(
            out.shape(),
            (self.groups.num_slots * batch, self.output()),
            "GroupedMlp: output shape"
        );
        self.forward(params, ws, x, batch, par);
        for (slots, w) in self.groups.slots.iter().zip(&ws.nets) {
            if !slots.is_empty() {
                let rows = block_rows(slots, batch);
                out.as_mut()
                    .subrows_mut(rows.start, rows.len())
                    .copy_from(w.output());
            }
        }
    }

    /// Backward pass for the last forward on `ws`: `dy` is dL/d(output) over all rows (rows of uncovered slots
    /// are ignored); parameter gradients accumulate, dL/dx goes to the covered rows of `dx`.
    #[allow(clippy::too_many_arguments)]
    #[track_caller]
    pub fn backward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut GroupedMlpWorkspace<T>,
        x: MatRef<'_, T>,
        dy: MatRef<'_, T>,
        batch: usize,
        dx: InputGrad<'_, T>,
        par: Par,
    ) {
        self.backward_impl(params, grads, ws, x, dy, batch, dx, None, par);
    }

    /// Backward pass of [`GroupedMlp::forward_with_first`] with the same `firsts`: network `g`'s first-layer
    /// weight gradient is added to `dfirsts[g]` ([`Mlp::backward_with_first`]).
    #[allow(clippy::too_many_arguments)]
    #[track_caller]
    pub fn backward_with_first<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut GroupedMlpWorkspace<T>,
        x: MatRef<'_, T>,
        dy: MatRef<'_, T>,
        batch: usize,
        dx: InputGrad<'_, T>,
        firsts: FirstWeights<'_, T>,
        par: Par,
    ) {
        let n = self.groups.members.len();
        assert!(
            firsts.0.len() == n && firsts.1.len() == n,
            "GroupedMlp: one first-layer weight and gradient per network"
        );
        self.backward_impl(params, grads, ws, x, dy, batch, dx, Some(firsts), par);
    }

    #[allow(clippy::too_many_arguments)]
    fn backward_impl<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut GroupedMlpWorkspace<T>,
        x: MatRef<'_, T>,
        dy: MatRef<'_, T>,
        batch: usize,
        dx: InputGrad<'_, T>,
        mut firsts: Option<FirstWeights<'_, T>>,
        par: Par,
    ) {
        assert_eq!(
            x.nrows(),
            self.groups.num_slots * batch,
            "GroupedMlp: input rows"
        );
        assert_eq!(
            dy.nrows(),
            self.groups.num_slots * batch,
            "GroupedMlp: dy rows"
        );
        let mut dx = dx.into_parts();
        for (g, ((net, slots), w)) in self.groups.iter().zip(&mut ws.nets).enumerate() {
            if slots.is_empty() {
                continue;
            }
            let rows = block_rows(slots, batch);
            let (x, dy) = (
                x.subrows(rows.start, rows.len()),
                dy.subrows(rows.start, rows.len()),
            );
            let dx = split_grad(&mut dx, rows);
            match firsts.as_mut() {
                Some((f, df)) => {
                    let first = (f[g].view(), df[g].view_mut());
                    net.backward_with_first(params, grads, w, x, dy, dx, first, par);
                }
                None => net.backward(params, grads, w, x, dy, dx, par),
            }
        }
    }
}

/// Forward caches of a [`GroupedMlp`]: one [`MlpWorkspace`] per network.
#[derive(Clone, Debug)]
pub struct GroupedMlpWorkspace<T> {
    nets: Vec<MlpWorkspace<T>>,
}

impl<T: Scalar> GroupedMlpWorkspace<T> {
    /// Buffers for batches of up to `max_batch` samples (network `g` gets `slots · max_batch` rows).
    pub fn new(mlp: &GroupedMlp, max_batch: usize) -> Self {
        Self {
            nets: mlp
                .groups
                .iter()
                .map(|(n, s)| MlpWorkspace::new(n, s.len() * max_batch))
                .collect(),
        }
    }

    /// Network `g`'s output of the last forward pass, `(slots · batch) × output`.
    pub fn output(&self, g: usize) -> MatRef<'_, T> {
        self.nets[g].output()
    }
}

/// One [`Gru`] cell per group of slots (e.g. per node type), all with the same input and hidden widths.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GroupedGru {
    groups: SlotGroups<Gru>,
}

impl GroupedGru {
    /// Cells and the slots each runs on, for node-major matrices of `num_slots` slots.
    ///
    /// # Panics
    /// If there is no cell, the widths differ, or the slot ranges overlap or leave `0..num_slots`.
    #[track_caller]
    pub fn new(num_slots: usize, cells: Vec<(Gru, Range<usize>)>) -> Self {
        Self {
            groups: SlotGroups::new("GroupedGru", "cell", num_slots, cells, |c| {
                (c.input(), c.hidden())
            }),
        }
    }

    /// The cells, in group order.
    pub fn cells(&self) -> &[Gru] {
        &self.groups.members
    }
    /// The slots cell `g` runs on.
    pub fn slots(&self, g: usize) -> Range<usize> {
        self.groups.slots[g].clone()
    }
    /// Input width.
    pub fn input(&self) -> usize {
        self.groups.members[0].input()
    }
    /// Hidden width.
    pub fn hidden(&self) -> usize {
        self.groups.members[0].hidden()
    }

    /// [`Gru::init_orthogonal`] on every cell.
    pub fn init_orthogonal<T: Scalar>(
        &self,
        params: &mut ParamBuf<T>,
        gain: f64,
        rng: &mut impl Rng,
    ) {
        for c in &self.groups.members {
            c.init_orthogonal(params, gain, rng);
        }
    }

    /// One step on node-major `x` (`(num_slots · batch) × input`) and `h` (`… × hidden`); writes `h'` into the
    /// covered rows of `out`.
    #[allow(clippy::too_many_arguments)]
    #[track_caller]
    pub fn forward_into<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &mut GroupedGruWorkspace<T>,
        x: MatRef<'_, T>,
        h: MatRef<'_, T>,
        batch: usize,
        out: MatMut<'_, T>,
        par: Par,
    ) {
        assert_eq!(
            x.nrows(),
            self.groups.num_slots * batch,
            "GroupedGru: x rows"
        );
        self.forward_into_with(
            params,
            ws,
            |g, rows, gates| {
                self.groups.members[g].input_map().forward(
                    params,
                    x.subrows(rows.start, rows.len()),
                    gates,
                    par,
                )
            },
            h,
            batch,
            out,
            par,
        );
    }

    /// [`GroupedGru::forward_into`] for a caller that computes the input gates `x W_i + b_i` itself:
    /// `input_gates(g, rows, gates)` writes those of cell `g` for node-major `rows` into `gates`.
    #[allow(clippy::too_many_arguments)]
    #[track_caller]
    pub fn forward_into_with<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &mut GroupedGruWorkspace<T>,
        mut input_gates: impl FnMut(usize, Range<usize>, MatMut<'_, T>),
        h: MatRef<'_, T>,
        batch: usize,
        mut out: MatMut<'_, T>,
        par: Par,
    ) {
        let n = self.groups.num_slots * batch;
        assert_eq!(h.nrows(), n, "GroupedGru: h rows");
        assert_eq!(out.shape(), (n, self.hidden()), "GroupedGru: output shape");
        assert_eq!(
            ws.cells.len(),
            self.groups.members.len(),
            "GroupedGru: workspace of another cell set"
        );
        for (g, ((cell, slots), w)) in self.groups.iter().zip(&mut ws.cells).enumerate() {
            if slots.is_empty() {
                continue;
            }
            let rows = block_rows(slots, batch);
            input_gates(g, rows.clone(), cell.input_gates_mut(w, rows.len()));
            let y =
                cell.forward_from_input_gates(params, w, h.subrows(rows.start, rows.len()), par);
            out.as_mut()
                .subrows_mut(rows.start, rows.len())
                .copy_from(y);
        }
    }

    /// Backward pass for the last forward on `ws`, given `dh_new` = dL/dh' over all rows. Parameter gradients
    /// accumulate; dL/dx and dL/dh go to the covered rows of `dx` and `dh`.
    #[allow(clippy::too_many_arguments)]
    #[track_caller]
    pub fn backward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut GroupedGruWorkspace<T>,
        x: MatRef<'_, T>,
        h: MatRef<'_, T>,
        dh_new: MatRef<'_, T>,
        batch: usize,
        dx: InputGrad<'_, T>,
        dh: InputGrad<'_, T>,
        par: Par,
    ) {
        assert_eq!(
            x.nrows(),
            self.groups.num_slots * batch,
            "GroupedGru: x rows"
        );
        let mut dx = dx.into_parts();
        self.backward_with(
            params,
            grads,
            ws,
            |grads, g, rows, d_gates| {
                self.groups.members[g].input_map().backward(
                    params,
                    grads,
                    x.subrows(rows.start, rows.len()),
                    d_gates,
                    split_grad(&mut dx, rows),
                    par,
                )
            },
            h,
            dh_new,
            batch,
            dh,
            par,
        );
    }

    /// [`GroupedGru::backward`] for input gates the caller computed ([`GroupedGru::forward_into_with`]):
    /// `d_input_gates(grads, g, rows, d_gates)` receives dL/d(x W_i + b_i) of cell `g` for node-major `rows`.
    #[allow(clippy::too_many_arguments)]
    #[track_caller]
    pub fn backward_with<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut GroupedGruWorkspace<T>,
        mut d_input_gates: impl FnMut(&mut ParamBuf<T>, usize, Range<usize>, MatRef<'_, T>),
        h: MatRef<'_, T>,
        dh_new: MatRef<'_, T>,
        batch: usize,
        dh: InputGrad<'_, T>,
        par: Par,
    ) {
        let n = self.groups.num_slots * batch;
        assert_eq!(h.nrows(), n, "GroupedGru: h rows");
        assert_eq!(dh_new.nrows(), n, "GroupedGru: dh' rows");
        let mut dh = dh.into_parts();
        for (g, ((cell, slots), w)) in self.groups.iter().zip(&mut ws.cells).enumerate() {
            if slots.is_empty() {
                continue;
            }
            let rows = block_rows(slots, batch);
            let (start, len) = (rows.start, rows.len());
            let d_gates = cell.backward_to_input_gates(
                params,
                grads,
                w,
                h.subrows(start, len),
                dh_new.subrows(start, len),
                split_grad(&mut dh, rows.clone()),
                par,
            );
            d_input_gates(grads, g, rows, d_gates);
        }
    }
}

/// Forward caches of a [`GroupedGru`]: one [`GruWorkspace`] per cell.
#[derive(Clone, Debug)]
pub struct GroupedGruWorkspace<T> {
    cells: Vec<GruWorkspace<T>>,
}

impl<T: Scalar> GroupedGruWorkspace<T> {
    /// Buffers for batches of up to `max_batch` samples.
    pub fn new(gru: &GroupedGru, max_batch: usize) -> Self {
        Self {
            cells: gru
                .groups
                .iter()
                .map(|(c, s)| GruWorkspace::new(c, s.len() * max_batch))
                .collect(),
        }
    }
}
