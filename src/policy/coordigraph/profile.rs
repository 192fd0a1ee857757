//! Where a CoordiGraph training step spends its time, part by part (`coordigraph bench flops`), and how many
//! floating-point operations each part performs.
//!
//! Profiling is off unless [`CoordigraphWorkspace::enable_profile`](super::CoordigraphWorkspace::enable_profile)
//! is called: the passes then read the clock at every part boundary (tens of nanoseconds each), otherwise they
//! test one `Option`.

use std::time::Instant;

use super::{CoordigraphPolicy, Torque};
use crate::graph::{NUM_VECTOR_CHANNELS, SHAPE_DIM};
use crate::policy::config::GramNorm;

/// A part of the network (its forward and its backward pass are timed apart).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    /// Per-type input networks `h⁰ = act(W_in [x, s] + b_in)` (and gathering their inputs).
    InputNets,
    /// `Z' = [Z W_z, G]`.
    ChannelMix,
    /// The Gram inputs `vech(R)` of `Y = [Z, G]` (scaled by s with `gram_norm: input`), the norms `‖P‖_F` and
    /// scales s.
    Gram,
    /// `a = act([vech(R), h, s] [L W_P; W_h; W_s] + b_a)`, the same as `act(W_a [vech(Q), h, s] + b_a)` (the fold
    /// `L(W_z) W_P`, assembling the input, the GEMM).
    Invariant,
    /// Messages `act(W_s a_u + W_r a_v + b)` and their aggregation.
    Messages,
    /// The GRU (and, with `gram_norm: output`, the scaled residual and LayerNorm).
    ScalarUpdate,
    /// The mixing-matrix head `C = reshape(W_c h + b_c)`.
    MixingHead,
    /// `Z ← Z + Z' C`.
    VectorUpdate,
    /// The torque heads (action means).
    TorqueHead,
    /// The value head.
    ValueHead,
    /// Everything else inside the passes (shape rows, vector and global stacks, log σ, buffer set-up).
    Other,
}

impl Part {
    /// Every part, in table order.
    pub const ALL: [Part; 11] = [
        Part::InputNets,
        Part::ChannelMix,
        Part::Gram,
        Part::Invariant,
        Part::Messages,
        Part::ScalarUpdate,
        Part::MixingHead,
        Part::VectorUpdate,
        Part::TorqueHead,
        Part::ValueHead,
        Part::Other,
    ];

    /// A short name for tables.
    pub fn name(self) -> &'static str {
        match self {
            Part::InputNets => "input networks",
            Part::ChannelMix => "channel mix Z W_z",
            Part::Gram => "Gram vech(R) and norms",
            Part::Invariant => "invariant layer",
            Part::Messages => "messages",
            Part::ScalarUpdate => "scalar update (GRU)",
            Part::MixingHead => "mixing-matrix head W_c h",
            Part::VectorUpdate => "vector update Z'C",
            Part::TorqueHead => "torque heads",
            Part::ValueHead => "value head",
            Part::Other => "other",
        }
    }

    fn index(self) -> usize {
        Part::ALL.iter().position(|&p| p == self).expect("a part")
    }
}

/// Forward or backward.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pass {
    Forward,
    Backward,
}

/// Seconds per part and pass accumulated over the profiled passes.
#[derive(Clone, Debug)]
pub struct StepProfile {
    seconds: [[f64; 2]; Part::ALL.len()],
    last: Instant,
}

impl Default for StepProfile {
    fn default() -> Self {
        Self {
            seconds: [[0.0; 2]; Part::ALL.len()],
            last: Instant::now(),
        }
    }
}

impl StepProfile {
    /// Seconds spent in `part`'s `pass` so far.
    pub fn seconds(&self, part: Part, pass: Pass) -> f64 {
        self.seconds[part.index()][pass as usize]
    }
    /// Adds another profile's times (a separate critic's trunk).
    pub fn add(&mut self, other: &StepProfile) {
        for (a, b) in self.seconds.iter_mut().zip(&other.seconds) {
            a[0] += b[0];
            a[1] += b[1];
        }
    }
    /// Zeroes the accumulated times.
    pub fn reset(&mut self) {
        self.seconds = [[0.0; 2]; Part::ALL.len()];
    }
}

/// Starts timing a pass (the time since the last lap is not counted).
#[inline]
pub(super) fn start(profile: &mut Option<StepProfile>) {
    if let Some(p) = profile {
        p.last = Instant::now();
    }
}

/// Charges the time since the last lap (or start) to `part`'s `pass`.
#[inline]
pub(super) fn lap(profile: &mut Option<StepProfile>, part: Part, pass: Pass) {
    if let Some(p) = profile {
        let now = Instant::now();
        p.seconds[part.index()][pass as usize] += (now - p.last).as_secs_f64();
        p.last = now;
    }
}

/// Operations of one part, forward and backward, and the GEMM `(m, k, n)` its time is best compared with (the
/// part's largest matrix product, if it has one).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PartFlops {
    pub part: Part,
    pub forward: f64,
    pub backward: f64,
    pub gemm: Option<(usize, usize, usize)>,
}

/// `2·m·k·n`.
fn mm(m: usize, k: usize, n: usize) -> f64 {
    2.0 * (m * k * n) as f64
}

impl CoordigraphPolicy {
    /// Floating-point operations of one forward and one backward pass on `batch` samples, per [`Part`] (this
    /// trunk and a separate critic's together). Counted: `2mkn` per matrix product, one per elementwise
    /// add, multiply, division, square root or activation, as the code performs them (the Gram matrix's backward
    /// pass recomputes the forward's products, counted there).
    pub fn flop_account(&self, batch: usize) -> Vec<PartFlops> {
        let mut parts: Vec<PartFlops> = Part::ALL
            .iter()
            .map(|&part| PartFlops {
                part,
                forward: 0.0,
                backward: 0.0,
                gemm: None,
            })
            .collect();
        self.add_flops(batch, &mut parts);
        if let Some((critic, _)) = &self.critic {
            critic.add_flops(batch, &mut parts);
        }
        parts
    }

    fn add_flops(&self, b: usize, parts: &mut [PartFlops]) {
        let c = &self.config;
        let (h, nh, k) = (c.hidden, c.node_hidden, c.matrix_embedding);
        let n = self.index.num_nodes();
        let r = n * b;
        let m = NUM_VECTOR_CHANNELS;
        let g = self.globals;
        let q = self.q_width();
        let subeq = c.subequivariant;
        let raw = c.gram_norm == GramNorm::Output;
        let edges = self.layers.first().map_or(0, |l| l.messages.num_edges()) * b;
        let f = |x: usize| x as f64;
        let mut add = |part: Part, fwd: f64, bwd: f64, gemm: Option<(usize, usize, usize)>| {
            let p = &mut parts[part.index()];
            p.forward += fwd;
            p.backward += bwd;
            if let Some(s) = gemm {
                let bigger = p
                    .gemm
                    .is_none_or(|(a, bb, cc)| a * bb * cc < s.0 * s.1 * s.2);
                if bigger {
                    p.gemm = Some(s);
                }
            }
        };
        let groups = &self.index.groups;
        for t in 0..groups.num_groups() {
            let rows = groups.slots(t).len() * b;
            if rows == 0 {
                continue;
            }
            let w = self.inputs.width(t) + SHAPE_DIM;
            // Forward: GEMM, bias, activation; backward: activation', dW, db (no input gradient).
            add(
                Part::InputNets,
                mm(rows, w, h) + 2.0 * f(rows * h),
                2.0 * f(rows * h) + mm(rows, w, h) + f(rows * h),
                Some((rows, w, h)),
            );
        }
        // The invariant layers (and the invariant torque heads) read vech(R) of Y = [Z, G] through the folded
        // weight L(W_z) W_P (`nn::subequivariant::fold`): fw = d(d+1)/2 Gram inputs instead of q = k(k+1)/2.
        let fw = self.fold_width();
        let d = m + g;
        let x_width = fw + h + SHAPE_DIM;
        // The fold per weight of `out` columns: L (3 per entry) and L W_P forward; dW_P = Lᵀ dB', dL = dB' W_Pᵀ
        // and L's adjoint (8 per entry) backward.
        // L W_P is one product per diagonal block of Lᵀ: the Z pairs on the mixed channels' entries, the pairs with
        // a global on the rest.
        let mixed = k - g;
        let (zz_rows, zz_cols) = (mixed * (mixed + 1) / 2, m * (m + 1) / 2);
        let fold_product =
            |out: usize| mm(zz_cols, zz_rows, out) + mm(fw - zz_cols, q - zz_rows, out);
        let fold = |out: usize| -> (f64, f64) {
            if fw == 0 {
                return (0.0, 0.0);
            }
            (
                3.0 * f(fw * q) + fold_product(out),
                2.0 * fold_product(out) + 8.0 * f(fw * q),
            )
        };
        for (l, layer) in self.layers.iter().enumerate() {
            if subeq {
                let mixed = k - g;
                let dx = if l > 0 { mm(3 * r, mixed, m) } else { 0.0 };
                add(
                    Part::ChannelMix,
                    mm(3 * r, m, mixed),
                    mm(3 * r, m, mixed) + dx,
                    Some((3 * r, m, mixed)),
                );
                // Forward: S = Z'Z'ᵀ (6 entries of k multiply-adds), its norm and the scale (about 14), vech(R)
                // (a 3-dot per entry, 5, and with `gram_norm: input` the scale, 1). Backward: that recomputed,
                // dL/ds from vech(R) (`input`: 7 per entry), dZ from vech(R) (8 per Z channel and column of Y)
                // and dZ' from s (a 3 × 3 by 3 × k product and its scaling, 21 per channel).
                let per_entry = if raw { 5.0 } else { 6.0 };
                let fwd = f(r * 12 * k) + 14.0 * f(r) + per_entry * f(r * fw);
                let ds = if raw { 0.0 } else { 7.0 * f(r * fw) };
                add(
                    Part::Gram,
                    fwd,
                    fwd + ds + 8.0 * f(r * m * d) + 21.0 * f(r * k),
                    None,
                );
            }
            // Forward: the fold, GEMM, bias, activation; backward: activation', dW, db, dx, the fold's adjoint.
            let (fold_fwd, fold_bwd) = fold(nh);
            add(
                Part::Invariant,
                fold_fwd + mm(r, x_width, nh) + 2.0 * f(r * nh),
                fold_bwd + 2.0 * f(r * nh) + 2.0 * mm(r, x_width, nh) + f(r * nh),
                Some((r, x_width, nh)),
            );
            // Forward: the [W_s | W_r] projection, sender + receiver + bias per edge row (3), activation (1),
            // weighted sum at the receiver (2). Backward: the same maps transposed, activation' (2), the bias
            // sum (1), dW and dx of the projection.
            add(
                Part::Messages,
                mm(r, nh, 2 * h) + 6.0 * f(edges * h),
                2.0 * mm(r, nh, 2 * h)
                    + 2.0 * f(edges * h)
                    + 2.0 * f(edges * h)
                    + f(edges * h)
                    + 2.0 * f(edges * h),
                Some((r, nh, 2 * h)),
            );
            // Forward: two GEMMs, their biases (6H per row), the gates (sigmoid 2H, r·gh and sums 3H, tanh H,
            // the blend 3H); backward: the gate derivatives (about 20H per row), four GEMMs, two bias sums.
            let mut gru_fwd = 2.0 * mm(r, h, 3 * h) + 15.0 * f(r * h);
            let mut gru_bwd = 4.0 * mm(r, h, 3 * h) + 20.0 * f(r * h) + 6.0 * f(r * h);
            if layer.norm.is_some() {
                // The scaled residual (3) and LayerNorm (about 8 forward, 12 backward) per element.
                gru_fwd += 11.0 * f(r * h);
                gru_bwd += 16.0 * f(r * h);
            }
            add(Part::ScalarUpdate, gru_fwd, gru_bwd, Some((r, h, 3 * h)));
            if layer.update.is_some() {
                let km = k * m;
                let scale = if raw { f(r * km) } else { 0.0 };
                add(
                    Part::MixingHead,
                    mm(r, h, km) + f(r * km) + scale,
                    2.0 * mm(r, h, km) + f(r * km) + 2.0 * scale,
                    Some((r, h, km)),
                );
                // Forward: Z + Σ_i Z'_i C_ic (2 per term); backward: dC (5 per coefficient and row) and dZ' (2
                // per term).
                add(
                    Part::VectorUpdate,
                    2.0 * f(3 * r * k * m),
                    5.0 * f(r * k * m) + 2.0 * f(3 * r * k * m),
                    None,
                );
            }
        }
        let mlp_flops = |rows: usize, widths: &[usize]| -> (f64, f64, (usize, usize, usize)) {
            let (mut fwd, mut bwd) = (0.0, 0.0);
            let mut largest = (rows, widths[0], widths[1]);
            for (i, w) in widths.windows(2).enumerate() {
                let (a, o) = (w[0], w[1]);
                let act = if i + 2 < widths.len() { 1.0 } else { 0.0 };
                fwd += mm(rows, a, o) + f(rows * o) * (1.0 + act);
                bwd += 2.0 * mm(rows, a, o) + f(rows * o) * (1.0 + 2.0 * act);
                if a * o > largest.1 * largest.2 {
                    largest = (rows, a, o);
                }
            }
            (fwd, bwd, largest)
        };
        match &self.torque {
            Torque::Invariant(heads) => {
                let nets = heads.nets();
                for gi in 0..nets.nets().len() {
                    let rows = nets.slots(gi).len() * b;
                    if rows == 0 {
                        continue;
                    }
                    let mut widths = vec![fw + h];
                    widths.extend(&c.network);
                    widths.push(1);
                    let (fwd, bwd, shape) = mlp_flops(rows, &widths);
                    let (fold_fwd, fold_bwd) = fold(widths[1]);
                    add(
                        Part::TorqueHead,
                        fwd + fold_fwd,
                        bwd + fold_bwd,
                        Some(shape),
                    );
                }
            }
            Torque::Axis { nets, .. } => {
                for gi in 0..nets.nets().len() {
                    let rows = nets.slots(gi).len() * b;
                    if rows == 0 {
                        continue;
                    }
                    let mut widths = vec![h];
                    widths.extend(&c.network);
                    widths.push(k);
                    let (fwd, bwd, shape) = mlp_flops(rows, &widths);
                    // ⟨Z' w, axis⟩: 8 per channel and row forward, about 14 backward.
                    add(
                        Part::TorqueHead,
                        fwd + 8.0 * f(rows * k),
                        bwd + 14.0 * f(rows * k),
                        Some(shape),
                    );
                }
            }
            Torque::Absent => {}
        }
        if self.value.is_some() {
            let mut widths = vec![h];
            widths.extend(&c.network);
            widths.push(1);
            let (fwd, bwd, shape) = mlp_flops(b, &widths);
            // Mean pooling over the nodes and its adjoint.
            add(
                Part::ValueHead,
                fwd + f(r * h) + f(b * h),
                bwd + f(r * h),
                Some(shape),
            );
        }
    }
}
