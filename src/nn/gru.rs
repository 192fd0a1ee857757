//! Gated recurrent unit cell in PyTorch's convention, batched in rows.
//!
//! ```text
//! r  = σ(x W_ir + b_ir + h W_hr + b_hr)
//! z  = σ(x W_iz + b_iz + h W_hz + b_hz)
//! n  = tanh(x W_in + b_in + r ⊙ (h W_hn + b_hn))
//! h' = (1 - z) ⊙ n + z ⊙ h
//! ```
//!
//! The three gates are stacked as column blocks `[r | z | n]` of one `input × 3H` and one `H × 3H` weight, so
//! each step is two GEMMs; PyTorch stacks the same blocks as rows of its transposed weights.

use faer::{Accum, MatRef, Par};
use rand::Rng;

use super::fastmath;
use super::init::orthogonal_into;
use super::input_grad::InputGrad;
use super::linear::Linear;
use super::params::{ParamBuf, ParamLayout};
use super::scalar::Scalar;
use super::scratch::Scratch;

/// A GRU cell: `{prefix}.ih` (input → 3H) and `{prefix}.hh` (hidden → 3H) affine maps.
///
/// Holds parameter handles only; caches live in a caller-owned [`GruWorkspace`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Gru {
    ih: Linear,
    hh: Linear,
    hidden: usize,
}

impl Gru {
    /// Registers `{prefix}.ih.weight` (`input × 3H`), `{prefix}.ih.bias`, `{prefix}.hh.weight` (`H × 3H`) and
    /// `{prefix}.hh.bias`.
    pub fn new(layout: &mut ParamLayout, prefix: &str, input: usize, hidden: usize) -> Self {
        Self {
            ih: Linear::new(layout, &format!("{prefix}.ih"), input, 3 * hidden),
            hh: Linear::new(layout, &format!("{prefix}.hh"), hidden, 3 * hidden),
            hidden,
        }
    }

    /// Input width.
    pub fn input(&self) -> usize {
        self.ih.input()
    }
    /// Hidden width `H`.
    pub fn hidden(&self) -> usize {
        self.hidden
    }
    /// The input-to-gates map (`input × 3H`, blocks `[r | z | n]`).
    pub fn input_map(&self) -> &Linear {
        &self.ih
    }
    /// The hidden-to-gates map (`H × 3H`, blocks `[r | z | n]`).
    pub fn hidden_map(&self) -> &Linear {
        &self.hh
    }

    /// Each gate's block of both weights orthogonal with `gain`, biases zero.
    pub fn init_orthogonal<T: Scalar>(
        &self,
        params: &mut ParamBuf<T>,
        gain: f64,
        rng: &mut impl Rng,
    ) {
        let h = self.hidden;
        for lin in [&self.ih, &self.hh] {
            let mut w = params.view_mut(lin.weight());
            for g in 0..3 {
                orthogonal_into(w.as_mut().subcols_mut(g * h, h), gain, rng);
            }
            if let Some(b) = lin.bias() {
                params.slice_mut(b).fill(T::ZERO);
            }
        }
    }

    /// One step: returns `h'` (`batch × H`, stored in `ws`) for inputs `x` (`batch × input`) and `h`
    /// (`batch × H`).
    #[track_caller]
    pub fn forward<'w, T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &'w mut GruWorkspace<T>,
        x: MatRef<'_, T>,
        h: MatRef<'_, T>,
        par: Par,
    ) -> MatRef<'w, T> {
        assert_eq!(x.ncols(), self.input(), "Gru: input width");
        let gates = self.input_gates_mut(ws, x.nrows());
        self.ih.forward(params, x, gates, par);
        self.forward_from_input_gates(params, ws, h, par)
    }

    /// Sizes `ws` for `batch` rows and returns its input-gate block (`batch × 3H`) for a caller that computes
    /// `x W_i + b_i` itself (e.g. with `W_i` folded into an earlier linear map), before
    /// [`Gru::forward_from_input_gates`].
    pub fn input_gates_mut<'w, T: Scalar>(
        &self,
        ws: &'w mut GruWorkspace<T>,
        batch: usize,
    ) -> faer::MatMut<'w, T> {
        ws.prepare(batch, self.hidden);
        ws.gates.view_mut()
    }

    /// The rest of [`Gru::forward`] once `ws`'s input gates hold `x W_i + b_i` ([`Gru::input_gates_mut`]).
    #[track_caller]
    pub fn forward_from_input_gates<'w, T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &'w mut GruWorkspace<T>,
        h: MatRef<'_, T>,
        par: Par,
    ) -> MatRef<'w, T> {
        let (b, hd) = (ws.batch, self.hidden);
        assert_eq!(h.nrows(), b, "Gru: h rows must equal x rows");
        assert_eq!(h.ncols(), hd, "Gru: h width");
        self.hh.forward(params, h, ws.gh.view_mut(), par);

        // Columns are contiguous, so each gate block is one slice of length b·H. Two vectorised passes: r and z
        // (σ of the two maps' sum), then a column at a time n = tanh(n_i + r ⊙ n_h) and h' = n + z ⊙ (h - n), with
        // h's columns read in place when its rows are contiguous (a strided column is copied into the output
        // first). Each element gets the same operations as stage by stage, in the same order.
        let bh = b * hd;
        if bh == 0 {
            return ws.out.view();
        }
        let (rz, n) = ws.gates.as_mut_slice().split_at_mut(2 * bh);
        let gh = ws.gh.as_slice();
        let (gh_rz, gh_n) = gh.split_at(2 * bh);
        fastmath::vectorize(
            #[inline(always)]
            || {
                for (x, &g) in rz.iter_mut().zip(gh_rz) {
                    *x = (*x + g).sigmoid();
                }
            },
        );
        let (r, z) = rz.split_at(bh);
        let out = ws.out.as_mut_slice();
        let columns = out
            .chunks_exact_mut(b)
            .zip(n.chunks_exact_mut(b))
            .zip(r.chunks_exact(b).zip(z.chunks_exact(b)))
            .zip(gh_n.chunks_exact(b));
        for (j, (((o, n), (r, z)), g)) in columns.enumerate() {
            let hc = h.col(j).try_as_col_major();
            if hc.is_none() {
                for (o, &h) in o.iter_mut().zip(h.col(j).iter()) {
                    *o = h;
                }
            }
            let (o, n, r, z, g) = (&mut o[..b], &mut n[..b], &r[..b], &z[..b], &g[..b]);
            macro_rules! update {
                ($h:expr) => {
                    fastmath::vectorize(
                        #[inline(always)]
                        || {
                            for k in 0..b {
                                let nv = (n[k] + r[k] * g[k]).tanh();
                                n[k] = nv;
                                o[k] = nv + z[k] * ($h[k] - nv);
                            }
                        },
                    )
                };
            }
            match hc {
                Some(hc) => {
                    let hv = &hc.as_slice()[..b];
                    update!(hv)
                }
                None => update!(o),
            }
        }
        ws.out.view()
    }

    /// Backward pass for the last forward on `ws`, given `dh_new` = dL/dh'.
    ///
    /// Accumulates parameter gradients into `grads`; writes or adds dL/dx into `dx` and dL/dh into `dh` unless
    /// skipped. `x` and `h` must be the inputs of that forward call.
    #[allow(clippy::too_many_arguments)]
    #[track_caller]
    pub fn backward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut GruWorkspace<T>,
        x: MatRef<'_, T>,
        h: MatRef<'_, T>,
        dh_new: MatRef<'_, T>,
        dx: InputGrad<'_, T>,
        dh: InputGrad<'_, T>,
        par: Par,
    ) {
        assert_eq!(
            x.nrows(),
            ws.batch,
            "Gru: x rows differ from the forward batch"
        );
        self.backward_to_input_gates(params, grads, ws, h, dh_new, dh, par);
        self.ih.backward(params, grads, x, ws.d_gi.view(), dx, par);
    }

    /// [`Gru::backward`] up to the input gates: the hidden map's gradients and dL/dh as there, and returns
    /// dL/d(x W_i + b_i) (`batch × 3H`) for a caller that computed the input gates itself.
    #[allow(clippy::too_many_arguments)]
    #[track_caller]
    pub fn backward_to_input_gates<'w, T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &'w mut GruWorkspace<T>,
        h: MatRef<'_, T>,
        dh_new: MatRef<'_, T>,
        dh: InputGrad<'_, T>,
        par: Par,
    ) -> MatRef<'w, T> {
        let (b, hd) = (ws.batch, self.hidden);
        assert_eq!(h.nrows(), b, "Gru: h rows differ from the forward batch");
        assert_eq!(h.ncols(), hd, "Gru: h width");
        assert_eq!(
            dh_new.nrows(),
            b,
            "Gru: dh' rows differ from the forward batch"
        );
        assert_eq!(dh_new.ncols(), hd, "Gru: dh' width");
        let bh = b * hd;
        if bh > 0 {
            let gates = ws.gates.as_slice();
            let (r, z, n) = (&gates[..bh], &gates[bh..2 * bh], &gates[2 * bh..3 * bh]);
            let gh_n = &ws.gh.as_slice()[2 * bh..3 * bh];
            let (di_r, rest) = ws.d_gi.as_mut_slice().split_at_mut(bh);
            let (di_z, di_n) = rest.split_at_mut(bh);
            let (dh_r, rest) = ws.d_gh.as_mut_slice().split_at_mut(bh);
            let (dh_z, dh_n) = rest.split_at_mut(bh);
            let cols = GateColumns {
                r,
                z,
                n,
                gh_n,
                di_r,
                di_z,
                di_n: &mut di_n[..bh],
                dh_r,
                dh_z: &mut dh_z[..bh],
                dh_n: &mut dh_n[..bh],
            };
            let (h_copy, direct) = (ws.h_copy.as_mut_slice(), ws.direct.as_mut_slice());
            gate_gradients(cols, h, dh_new, b, h_copy, direct);
        }
        let dh = match dh.into_parts() {
            None => InputGrad::Skip,
            Some((mut dst, accum)) => {
                assert_eq!(dst.nrows(), b, "Gru: dh rows");
                assert_eq!(dst.ncols(), hd, "Gru: dh width");
                match accum {
                    Accum::Replace => dst.copy_from(ws.direct.view()),
                    Accum::Add => faer::zip!(dst.as_mut(), ws.direct.view())
                        .for_each(|faer::unzip!(d, s)| *d += *s),
                }
                InputGrad::Add(dst)
            }
        };
        self.hh.backward(params, grads, h, ws.d_gh.view(), dh, par);
        ws.d_gi.view()
    }
}

/// Per-call caches of a [`Gru`] step: gate activations, the hidden projection, the output, and backward
/// scratch.
///
/// Sized at construction for `max_batch` rows; a larger batch grows it once, after which calls at or below the
/// largest batch seen allocate nothing.
#[derive(Clone, Debug)]
pub struct GruWorkspace<T> {
    /// `[r | z | n]` after their nonlinearities (`batch × 3H`); first holds `x W_i + b_i`.
    gates: Scratch<T>,
    /// `h W_h + b_h` (`batch × 3H`); its n block is needed for dL/dr.
    gh: Scratch<T>,
    /// `h'` (`batch × H`).
    out: Scratch<T>,
    /// dL/d(x W_i + b_i).
    d_gi: Scratch<T>,
    /// dL/d(h W_h + b_h).
    d_gh: Scratch<T>,
    /// A column of `h` in backward when the caller's view has strided rows.
    h_copy: Scratch<T>,
    /// dL/dh' in backward, then the direct part `dL/dh' ⊙ z` of dL/dh.
    direct: Scratch<T>,
    batch: usize,
}

impl<T: Scalar> GruWorkspace<T> {
    /// Buffers for batches of up to `max_batch` rows.
    pub fn new(gru: &Gru, max_batch: usize) -> Self {
        let h = gru.hidden;
        Self {
            gates: Scratch::new(max_batch, 3 * h),
            gh: Scratch::new(max_batch, 3 * h),
            out: Scratch::new(max_batch, h),
            d_gi: Scratch::new(max_batch, 3 * h),
            d_gh: Scratch::new(max_batch, 3 * h),
            h_copy: Scratch::new(max_batch, 1),
            direct: Scratch::new(max_batch, h),
            batch: 0,
        }
    }

    /// Batch size of the last forward pass.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// `h'` of the last forward pass.
    pub fn output(&self) -> MatRef<'_, T> {
        self.out.view()
    }

    fn prepare(&mut self, b: usize, h: usize) {
        for s in [
            &mut self.gates,
            &mut self.gh,
            &mut self.d_gi,
            &mut self.d_gh,
        ] {
            s.resize(b, 3 * h);
        }
        for s in [&mut self.out, &mut self.direct] {
            s.resize(b, h);
        }
        self.h_copy.resize(b, 1);
        self.batch = b;
    }
}

/// The gate blocks of one GRU step's forward caches and backward outputs, each `batch·H` long in column-major
/// order.
struct GateColumns<'a, T> {
    r: &'a [T],
    z: &'a [T],
    n: &'a [T],
    gh_n: &'a [T],
    di_r: &'a mut [T],
    di_z: &'a mut [T],
    di_n: &'a mut [T],
    dh_r: &'a mut [T],
    dh_z: &'a mut [T],
    dh_n: &'a mut [T],
}

/// dL/d(gates) from dL/dh' (`dh_new`), a column at a time, and the direct part `dL/dh' ⊙ z` of dL/dh into
/// `direct` (`batch × H`). `h` and `dh_new` are read in place when their rows are contiguous; a strided column
/// is copied first (`h` into `h_copy`, `dh_new` into `direct`).
fn gate_gradients<T: Scalar>(
    c: GateColumns<'_, T>,
    h: MatRef<'_, T>,
    dh_new: MatRef<'_, T>,
    b: usize,
    h_copy: &mut [T],
    direct: &mut [T],
) {
    let one = T::ONE;
    let h_copy = &mut h_copy[..b];
    let blocks =
        c.r.chunks_exact(b)
            .zip(c.z.chunks_exact(b))
            .zip(c.n.chunks_exact(b))
            .zip(c.gh_n.chunks_exact(b))
            .zip(c.di_r.chunks_exact_mut(b))
            .zip(c.di_z.chunks_exact_mut(b))
            .zip(c.di_n.chunks_exact_mut(b))
            .zip(c.dh_r.chunks_exact_mut(b))
            .zip(c.dh_z.chunks_exact_mut(b))
            .zip(c.dh_n.chunks_exact_mut(b))
            .zip(direct.chunks_exact_mut(b));
    for (j, ((((((((((r, z), n), gh_n), di_r), di_z), di_n), dh_r), dh_z), dh_n), direct)) in
        blocks.enumerate()
    {
        let hv: &[T] = match h.col(j).try_as_col_major() {
            Some(hc) => hc.as_slice(),
            None => {
                for (d, &s) in h_copy.iter_mut().zip(h.col(j).iter()) {
                    *d = s;
                }
                h_copy
            }
        };
        let dh_col = dh_new.col(j).try_as_col_major();
        if dh_col.is_none() {
            for (d, &s) in direct.iter_mut().zip(dh_new.col(j).iter()) {
                *d = s;
            }
        }
        let (hv, r, z, n, gh_n) = (&hv[..b], &r[..b], &z[..b], &n[..b], &gh_n[..b]);
        let (di_r, di_z, di_n) = (&mut di_r[..b], &mut di_z[..b], &mut di_n[..b]);
        let (dh_r, dh_z, dh_n) = (&mut dh_r[..b], &mut dh_z[..b], &mut dh_n[..b]);
        let direct = &mut direct[..b];
        // Every slice is exactly `b` long, so the indexing below is check-free and the loops vectorise. The two
        // loops differ only in where dL/dh' is read from.
        macro_rules! gate_loop {
            ($g:expr) => {
                fastmath::vectorize(
                    #[inline(always)]
                    || {
                        for k in 0..b {
                            let (g, r, z, n) = ($g[k], r[k], z[k], n[k]);
                            let dn_pre = g * (one - z) * (one - n * n);
                            let dz_pre = g * (hv[k] - n) * z * (one - z);
                            let dr_pre = dn_pre * gh_n[k] * r * (one - r);
                            di_r[k] = dr_pre;
                            di_z[k] = dz_pre;
                            di_n[k] = dn_pre;
                            dh_r[k] = dr_pre;
                            dh_z[k] = dz_pre;
                            dh_n[k] = dn_pre * r;
                            // What remains in `direct` is the path h → h' through z ⊙ h.
                            direct[k] = g * z;
                        }
                    },
                )
            };
        }
        match dh_col {
            Some(g) => {
                let g = &g.as_slice()[..b];
                gate_loop!(g)
            }
            None => gate_loop!(direct),
        }
    }
}
