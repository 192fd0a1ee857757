//! The Gram matrix read by a linear layer at the rank of its vectors: `vech(P) W = vech(R) (L W)`.
//!
//! With `Z' = [Z W_z, G]` (`3 × k` per row) write `Y = [Z, G]` (`3 × d`, d = m + |G| input channels) and
//! `M = [[W_z, 0], [0, I]]` (`d × k`), so that `Z' = Y M` and `P = Z'ᵀZ' = Mᵀ R M` with `R = YᵀY` (`d × d`).
//! Every entry of P is linear in R: `vech(P) = vech(R) L` for the `d(d+1)/2 × k(k+1)/2` matrix
//!
//! `L[(a,b), (i,j)] = M_ai M_bj + M_bi M_aj` for a < b, `M_ai M_aj` for a = b
//!
//! (rows and columns packed as [`packed_index`]). A layer that reads `vech(P) W` (k(k+1)/2 inputs per row) can
//! therefore read `vech(R)` (d(d+1)/2 inputs) through the folded weight `L W`, which depends on the parameters
//! only and is formed once per pass: at k = 32 and d = 9 the layer's GEMM reads 45 Gram inputs instead of 528,
//! and the per-row products shrink from 528 entries to 45. It is the same function (the tests compare it with
//! the literal `vech(P) W` in f64); the parameters stay `W_z` and `W`.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

use super::gram::packed_index;
use super::{col, col_mut, stack_rows, xyz};
use crate::nn::fastmath;
use crate::nn::input_grad::InputGrad;
use crate::nn::scalar::Scalar;
use crate::nn::scratch::Scratch;

/// `Σ x_i y_i` over 8 partial sums (lane l takes i ≡ l mod 8, then the tail, then the lanes in order): a fixed
/// order that the compiler can vectorise, which a single running sum is not (it may not reassociate).
#[inline(always)]
fn dot8<T: Scalar>(x: &[T], y: &[T]) -> T {
    let n = x.len() / 8 * 8;
    let mut lanes = [T::ZERO; 8];
    for (xs, ys) in x[..n].chunks_exact(8).zip(y[..n].chunks_exact(8)) {
        for l in 0..8 {
            lanes[l] += xs[l] * ys[l];
        }
    }
    let tail = x[n..]
        .iter()
        .zip(&y[n..])
        .fold(T::ZERO, |s, (&a, &b)| s + a * b);
    lanes.iter().fold(tail, |s, &l| s + l)
}

/// The fold of the Gram matrix of `Z' = [Z W_z, G]` (`channels` = m input channels, `globals` = |G|, `k`
/// output channels) into the Gram matrix of `Y = [Z, G]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GramFold {
    channels: usize,
    globals: usize,
    k: usize,
}

/// `Y = [Z, G]` of the last [`GramFold::features`] and the matrices `Mᵀ` and `dL/dMᵀ` of the fold.
#[derive(Clone, Debug)]
pub struct GramFoldWorkspace<T> {
    /// `3·rows × d`.
    y: Scratch<T>,
    /// `Mᵀ`, `k × d`.
    m: Scratch<T>,
    /// `dL/dMᵀ`, `k × d`.
    dm: Scratch<T>,
}

impl<T: Scalar> GramFoldWorkspace<T> {
    /// Buffers for stacks of up to `max_rows` rows.
    pub fn new(fold: &GramFold, max_rows: usize) -> Self {
        let d = fold.inputs();
        Self {
            y: Scratch::new(3 * max_rows, d),
            m: Scratch::new(fold.k, d),
            dm: Scratch::new(fold.k, d),
        }
    }
}

impl GramFold {
    /// The fold for `Z' = [Z W_z, G]` with `channels` columns in Z, `globals` in G and `k` in Z'.
    ///
    /// # Panics
    /// If `k <= globals` (no mixed channel).
    #[track_caller]
    pub fn new(channels: usize, k: usize, globals: usize) -> Self {
        assert!(
            k > globals,
            "GramFold: {k} channels leave no room for mixing after {globals} globals"
        );
        Self {
            channels,
            globals,
            k,
        }
    }

    /// d = m + |G|, the columns of Y.
    pub fn inputs(&self) -> usize {
        self.channels + self.globals
    }
    /// Width of `vech(R)`: d(d+1)/2.
    pub fn width(&self) -> usize {
        let d = self.inputs();
        d * (d + 1) / 2
    }
    /// Width of `vech(P)`: k(k+1)/2.
    pub fn gram_width(&self) -> usize {
        self.k * (self.k + 1) / 2
    }

    /// `Mᵀ` (`k × d`: column a is row a of M) from `W_z` (`channels × (k − globals)`) into the workspace.
    fn load_m<T: Scalar>(&self, wz: MatRef<'_, T>, ws: &mut GramFoldWorkspace<T>) {
        let (m, g, k) = (self.channels, self.globals, self.k);
        assert_eq!(wz.shape(), (m, k - g), "GramFold: W_z shape");
        ws.m.resize(k, m + g);
        let mut mt = ws.m.view_mut();
        mt.fill(T::ZERO);
        mt.as_mut()
            .submatrix_mut(0, 0, k - g, m)
            .copy_from(wz.transpose());
        for t in 0..g {
            mt[(k - g + t, m + t)] = T::ONE;
        }
    }

    /// `lt = L(W_z)ᵀ` (`k(k+1)/2 × d(d+1)/2`, contiguous columns) for the mixing weight `wz`: column (a, b) holds
    /// `M_ai M_bj + M_bi M_aj` (a < b) or `M_ai M_aj` (a = b) at row (i, j), so each triangle column j of it is
    /// an `axpy` of two rows of M.
    #[track_caller]
    pub fn fold_matrix<T: Scalar>(
        &self,
        wz: MatRef<'_, T>,
        mut lt: MatMut<'_, T>,
        ws: &mut GramFoldWorkspace<T>,
    ) {
        let (d, k) = (self.inputs(), self.k);
        assert_eq!(
            lt.shape(),
            (self.gram_width(), self.width()),
            "GramFold: Lᵀ shape"
        );
        self.load_m(wz, ws);
        let mt = ws.m.as_slice();
        let row = |a: usize| &mt[a * k..(a + 1) * k];
        for b in 0..d {
            let mb = row(b);
            for a in 0..=b {
                let ma = row(a);
                let out = col_mut(lt.as_mut(), packed_index(a, b));
                fastmath::vectorize(
                    #[inline(always)]
                    || {
                        for j in 0..k {
                            let o = &mut out[j * (j + 1) / 2..][..j + 1];
                            let (mai, mbi) = (&ma[..=j], &mb[..=j]);
                            let (maj, mbj) = (ma[j], mb[j]);
                            if a == b {
                                for (o, &x) in o.iter_mut().zip(mai) {
                                    *o = x * maj;
                                }
                            } else {
                                for ((o, &x), &y) in o.iter_mut().zip(mai).zip(mbi) {
                                    *o = x * mbj + y * maj;
                                }
                            }
                        }
                    },
                );
            }
        }
    }

    /// `dwz += ∂⟨dlt, L(W_z)ᵀ⟩/∂W_z` at the mixing weight `wz` (`dlt` shaped as [`GramFold::fold_matrix`]'s
    /// output).
    #[track_caller]
    pub fn fold_matrix_backward<T: Scalar>(
        &self,
        wz: MatRef<'_, T>,
        dlt: MatRef<'_, T>,
        mut dwz: MatMut<'_, T>,
        ws: &mut GramFoldWorkspace<T>,
    ) {
        let (d, k, m, g) = (self.inputs(), self.k, self.channels, self.globals);
        assert_eq!(
            dlt.shape(),
            (self.gram_width(), self.width()),
            "GramFold: dLᵀ shape"
        );
        assert_eq!(dwz.shape(), (m, k - g), "GramFold: dW_z shape");
        self.load_m(wz, ws);
        ws.dm.resize(k, d);
        let dmt = ws.dm.as_mut_slice();
        dmt.fill(T::ZERO);
        let mt = ws.m.as_slice();
        for b in 0..d {
            for a in 0..=b {
                let e = col(dlt, packed_index(a, b));
                let (ma, mb) = (&mt[a * k..(a + 1) * k], &mt[b * k..(b + 1) * k]);
                // With e_ij the entry (i, j) of this column: for a < b the column is Σ e_ij (M_ai M_bj + M_bi M_aj),
                // so dM_ai += Σ_j e_ij M_bj (an axpy of triangle column j into rows 0..=j), dM_bj += Σ_i e_ij M_ai
                // (a dot product), and the same with a and b swapped; for a = b it is Σ e_ij M_ai M_aj.
                if a == b {
                    let da = &mut dmt[a * k..(a + 1) * k];
                    fastmath::vectorize(
                        #[inline(always)]
                        || {
                            for j in 0..k {
                                let e = &e[j * (j + 1) / 2..][..j + 1];
                                let maj = ma[j];
                                let dot = dot8(e, &ma[..=j]);
                                for (d, &x) in da[..=j].iter_mut().zip(e) {
                                    *d += x * maj;
                                }
                                da[j] += dot;
                            }
                        },
                    );
                } else {
                    let (lo, hi) = dmt.split_at_mut(b * k);
                    let (da, db) = (&mut lo[a * k..(a + 1) * k], &mut hi[..k]);
                    fastmath::vectorize(
                        #[inline(always)]
                        || {
                            for j in 0..k {
                                let e = &e[j * (j + 1) / 2..][..j + 1];
                                let (maj, mbj) = (ma[j], mb[j]);
                                let (dot_a, dot_b) = (dot8(e, &ma[..=j]), dot8(e, &mb[..=j]));
                                for ((da, db), &x) in da[..=j].iter_mut().zip(&mut db[..=j]).zip(e)
                                {
                                    *da += x * mbj;
                                    *db += x * maj;
                                }
                                db[j] += dot_a;
                                da[j] += dot_b;
                            }
                        },
                    );
                }
            }
        }
        let dmt = ws.dm.view();
        faer::zip!(dwz.as_mut(), dmt.submatrix(0, 0, k - g, m).transpose())
            .for_each(|faer::unzip!(w, d)| *w += *d);
    }

    /// The two diagonal blocks of `Lᵀ` outside which it is zero whatever W_z: `(rows, columns)` of the block of Z
    /// pairs (a, b < m), the leading ones in both packings (rows (i, j) with j < k − |G|, the mixed channels), and
    /// of the pairs with a global (rows with j ≥ k − |G|, the rest).
    fn blocks(&self) -> [(core::ops::Range<usize>, core::ops::Range<usize>); 2] {
        let (m, mixed) = (self.channels, self.k - self.globals);
        let (rows, cols) = (mixed * (mixed + 1) / 2, m * (m + 1) / 2);
        [
            (0..rows, 0..cols),
            (rows..self.gram_width(), cols..self.width()),
        ]
    }

    /// `out = L W_P` (`d(d+1)/2 × n`) from `lt` ([`GramFold::fold_matrix`]) and `wp` (`k(k+1)/2 × n`): one
    /// product per diagonal block of `Lᵀ` (the Z pairs read only the mixed channels' entries of P, the pairs with
    /// a global only the rest), 59% of the full product's operations at k = 32.
    #[track_caller]
    pub fn fold_weight<T: Scalar>(
        &self,
        lt: MatRef<'_, T>,
        wp: MatRef<'_, T>,
        mut out: MatMut<'_, T>,
        par: Par,
    ) {
        assert_eq!(
            lt.shape(),
            (self.gram_width(), self.width()),
            "GramFold: Lᵀ shape"
        );
        assert_eq!(wp.nrows(), self.gram_width(), "GramFold: W_P rows");
        assert_eq!(
            out.shape(),
            (self.width(), wp.ncols()),
            "GramFold: L W_P shape"
        );
        for (rows, cols) in self.blocks() {
            matmul(
                out.as_mut().subrows_mut(cols.start, cols.len()),
                Accum::Replace,
                lt.submatrix(rows.start, cols.start, rows.len(), cols.len())
                    .transpose(),
                wp.subrows(rows.start, rows.len()),
                T::ONE,
                par,
            );
        }
    }

    /// Backward pass of [`GramFold::fold_weight`] given `db = dL/d(L W_P)`: `dW_P += Lᵀ dB'` per block, and `dlt (=|+=) W_P dB'ᵀ` on the blocks (with `Accum::Replace` the rest of
    /// `dlt` is zeroed; L does not depend on W_z there).
    #[allow(clippy::too_many_arguments)]
    #[track_caller]
    pub fn fold_weight_backward<T: Scalar>(
        &self,
        lt: MatRef<'_, T>,
        wp: MatRef<'_, T>,
        db: MatRef<'_, T>,
        mut dwp: MatMut<'_, T>,
        mut dlt: MatMut<'_, T>,
        accum: Accum,
        par: Par,
    ) {
        assert_eq!(
            db.shape(),
            (self.width(), wp.ncols()),
            "GramFold: dB' shape"
        );
        assert_eq!(dwp.shape(), wp.shape(), "GramFold: dW_P shape");
        assert_eq!(dlt.shape(), lt.shape(), "GramFold: dLᵀ shape");
        if accum == Accum::Replace {
            dlt.fill(T::ZERO);
        }
        for (rows, cols) in self.blocks() {
            let db = db.subrows(cols.start, cols.len());
            matmul(
                dwp.as_mut().subrows_mut(rows.start, rows.len()),
                Accum::Add,
                lt.submatrix(rows.start, cols.start, rows.len(), cols.len()),
                db,
                T::ONE,
                par,
            );
            matmul(
                dlt.as_mut()
                    .submatrix_mut(rows.start, cols.start, rows.len(), cols.len()),
                Accum::Add,
                wp.subrows(rows.start, rows.len()),
                db.transpose(),
                T::ONE,
                par,
            );
        }
    }

    /// `out[r] = s_r vech(R_r)` per row (`rows × d(d+1)/2`, contiguous columns), `R_r = Y_rᵀ Y_r` with
    /// `Y_r = [Z_r, G_s]` for `z` (`3·rows × channels`) and `globals` (`3·batch × globals`, broadcast to every
    /// node of a node-major batch); `s_r = scales[r]`, or 1 without scales. Keeps Y for the backward pass.
    #[track_caller]
    pub fn features<T: Scalar>(
        &self,
        z: MatRef<'_, T>,
        globals: MatRef<'_, T>,
        scales: Option<&[T]>,
        mut out: MatMut<'_, T>,
        ws: &mut GramFoldWorkspace<T>,
    ) {
        let (m, g, d) = (self.channels, self.globals, self.inputs());
        let rows = stack_rows(z.nrows(), "GramFold z");
        let batch = stack_rows(globals.nrows(), "GramFold globals");
        assert_eq!(z.ncols(), m, "GramFold: z width");
        assert_eq!(globals.ncols(), g, "GramFold: globals width");
        assert!(
            batch > 0 && rows % batch == 0,
            "GramFold: {rows} rows are not whole nodes of a batch of {batch}"
        );
        assert_eq!(out.shape(), (rows, self.width()), "GramFold: out shape");
        if let Some(s) = scales {
            assert_eq!(s.len(), rows, "GramFold: scales length");
        }
        ws.y.resize(3 * rows, d);
        let mut y = ws.y.view_mut();
        y.as_mut().subcols_mut(0, m).copy_from(z);
        for t in 0..g {
            let src = col(globals, t);
            let dst = col_mut(y.as_mut(), m + t);
            for a in 0..3 {
                let block = &src[a * batch..(a + 1) * batch];
                for n in 0..rows / batch {
                    let start = a * rows + n * batch;
                    dst[start..start + batch].copy_from_slice(block);
                }
            }
        }
        let y = ws.y.view();
        for b in 0..d {
            let (xb, yb, zb) = xyz(col(y, b), rows);
            for a in 0..=b {
                let (xa, ya, za) = xyz(col(y, a), rows);
                let dst = &mut col_mut(out.as_mut(), packed_index(a, b))[..rows];
                fastmath::vectorize(
                    #[inline(always)]
                    || match scales {
                        Some(s) => {
                            for r in 0..rows {
                                dst[r] = s[r] * (xa[r] * xb[r] + ya[r] * yb[r] + za[r] * zb[r]);
                            }
                        }
                        None => {
                            for r in 0..rows {
                                dst[r] = xa[r] * xb[r] + ya[r] * yb[r] + za[r] * zb[r];
                            }
                        }
                    },
                );
            }
        }
    }

    /// Backward pass of the last [`GramFold::features`] on `ws` with the same `scales`: `dz (=|+=) dL/dZ` from
    /// `dout = dL/d(out)`, and `dscale[r] += Σ_c dout_rc vech(R_r)_c` (dL/ds) when given. G gets no gradient.
    #[track_caller]
    pub fn features_backward<T: Scalar>(
        &self,
        scales: Option<&[T]>,
        dout: MatRef<'_, T>,
        dz: InputGrad<'_, T>,
        dscale: Option<&mut [T]>,
        ws: &GramFoldWorkspace<T>,
    ) {
        let (m, d) = (self.channels, self.inputs());
        let y = ws.y.view();
        let rows = stack_rows(y.nrows(), "GramFold Y");
        assert_eq!(dout.shape(), (rows, self.width()), "GramFold: dout shape");
        if let Some(s) = scales {
            assert_eq!(s.len(), rows, "GramFold: scales length");
        }
        if let Some(ds) = dscale {
            assert_eq!(ds.len(), rows, "GramFold: dscale length");
            for b in 0..d {
                let (xb, yb, zb) = xyz(col(y, b), rows);
                for a in 0..=b {
                    let (xa, ya, za) = xyz(col(y, a), rows);
                    let g = &col(dout, packed_index(a, b))[..rows];
                    fastmath::vectorize(
                        #[inline(always)]
                        || {
                            for r in 0..rows {
                                ds[r] += g[r] * (xa[r] * xb[r] + ya[r] * yb[r] + za[r] * zb[r]);
                            }
                        },
                    );
                }
            }
        }
        let Some((mut dz, accum)) = dz.into_parts() else {
            return;
        };
        assert_eq!(dz.shape(), (3 * rows, m), "GramFold: dz shape");
        if accum == faer::Accum::Replace {
            dz.fill(T::ZERO);
        }
        let two = T::from_f64(2.0);
        // dL/dY_a = s (Σ_{b≠a} g_ab Y_b + 2 g_aa Y_a), g_ab the gradient of the packed entry (min, max).
        for a in 0..m {
            let out = col_mut(dz.as_mut(), a);
            let (ox, rest) = out[..3 * rows].split_at_mut(rows);
            let (oy, oz) = rest.split_at_mut(rows);
            for b in 0..d {
                let (xb, yb, zb) = xyz(col(y, b), rows);
                let g = &col(dout, packed_index(a.min(b), a.max(b)))[..rows];
                let factor = if a == b { two } else { T::ONE };
                fastmath::vectorize(
                    #[inline(always)]
                    || match scales {
                        Some(s) => {
                            for r in 0..rows {
                                let c = factor * s[r] * g[r];
                                ox[r] += c * xb[r];
                                oy[r] += c * yb[r];
                                oz[r] += c * zb[r];
                            }
                        }
                        None => {
                            for r in 0..rows {
                                let c = factor * g[r];
                                ox[r] += c * xb[r];
                                oy[r] += c * yb[r];
                                oz[r] += c * zb[r];
                            }
                        }
                    },
                );
            }
        }
    }
}
