//! The Gram invariant of every row of a vector stack, as its upper triangle: normalised,
//! `Q = Z'ᵀZ' / (‖Z'ᵀZ'‖_F + 1)` ([`NormalizedGram::forward`]), or raw, `P = Z'ᵀZ'`
//! ([`NormalizedGram::forward_raw`], whose consumers divide their outputs by `‖P‖_F + 1` instead).

use faer::{MatMut, MatRef};

use super::{blocked, col, col_mut, stack_rows, xyz};
use crate::nn::fastmath;
use crate::nn::input_grad::InputGrad;
use crate::nn::scalar::Scalar;
use crate::nn::scratch::Scratch;

/// The entries of the symmetric 3 × 3 `S = Z'Z'ᵀ` that [`NormalizedGram::norms`] keeps, in its columns' order.
const DUAL_ENTRIES: [(usize, usize); 6] = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];

/// Column of entry `(i, j)`, `i ≤ j`, in the upper-triangle packing: `j(j+1)/2 + i` (column after column of
/// the triangle: (0,0), (0,1), (1,1), (0,2), …).
pub fn packed_index(i: usize, j: usize) -> usize {
    debug_assert!(i <= j, "packed_index: ({i}, {j}) is below the diagonal");
    j * (j + 1) / 2 + i
}

/// For a `3·rows × k` stack `Z'`, row `r`'s `Q_r = P_r / (‖P_r‖_F + 1)` with `P_r = Z'_rᵀ Z'_r` (`k × k`),
/// written as the `k(k+1)/2` entries on and above the diagonal ([`packed_index`]). `Q_r` is symmetric, so they
/// are all of it; the norm is the Frobenius norm of the whole matrix.
///
/// `Q_r` is unchanged by any orthogonal map of the coordinates (it only sees dot products); it is the
/// invariant a policy reads from equivariant vectors. The normalisation keeps it bounded (`‖Q_r‖_F < 1`)
/// whatever the vectors' scale. No parameters; the per-row norms for the backward pass live in a
/// [`GramWorkspace`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NormalizedGram {
    channels: usize,
}

/// Per-row norms of the last [`NormalizedGram::forward`], and scratch for the backward pass.
#[derive(Clone, Debug)]
pub struct GramWorkspace<T> {
    /// `‖P_r‖_F`.
    norms: Scratch<T>,
    /// `1 / (‖P_r‖_F + 1)`.
    scales: Scratch<T>,
    /// Backward: `Σ dQ_r ⊙ Q_r`, then the normalisation's correction coefficient.
    dots: Scratch<T>,
    /// [`NormalizedGram::norms`]: the 6 entries on and above the diagonal of `S_r = Z'_r Z'_rᵀ` (3 × 3).
    dual: Scratch<T>,
}

impl<T: Scalar> GramWorkspace<T> {
    /// Buffers for stacks of up to `max_rows` rows.
    pub fn new(max_rows: usize) -> Self {
        Self {
            norms: Scratch::new(max_rows, 1),
            scales: Scratch::new(max_rows, 1),
            dots: Scratch::new(max_rows, 1),
            dual: Scratch::new(max_rows, 6),
        }
    }

    /// `‖P_r‖_F` of every row of the last forward pass.
    pub fn norms(&self) -> &[T] {
        self.norms.as_slice()
    }

    /// `1/(‖P_r‖_F + 1)` of every row of the last forward pass.
    pub fn scales(&self) -> &[T] {
        self.scales.as_slice()
    }

    /// The mean of `‖P_r‖_F` over the rows of the last forward pass (0 for no rows).
    pub fn mean_norm(&self) -> f64 {
        let norms = self.norms.as_slice();
        if norms.is_empty() {
            return 0.0;
        }
        norms.iter().map(|n| n.to_f64()).sum::<f64>() / norms.len() as f64
    }
}

impl NormalizedGram {
    /// The invariant of stacks with `channels` (k) channels.
    pub fn new(channels: usize) -> Self {
        Self { channels }
    }
    /// k.
    pub fn channels(&self) -> usize {
        self.channels
    }
    /// Output width k(k+1)/2.
    pub fn output(&self) -> usize {
        self.channels * (self.channels + 1) / 2
    }

    /// `q = Q_r`'s upper triangle per row (`rows × k(k+1)/2`) of the stack `z_prime` (`3·rows × k`).
    #[track_caller]
    pub fn forward<T: Scalar>(
        &self,
        z_prime: MatRef<'_, T>,
        mut q: MatMut<'_, T>,
        ws: &mut GramWorkspace<T>,
    ) {
        let rows = self.products(z_prime, q.as_mut(), ws);
        let scales = ws.scales.as_slice();
        fastmath::vectorize(
            #[inline(always)]
            || {
                for c in 0..self.output() {
                    let out = &mut col_mut(q.as_mut(), c)[..rows];
                    for (v, &s) in out.iter_mut().zip(scales) {
                        *v *= s;
                    }
                }
            },
        );
    }

    /// The raw Gram matrix: `p = P_r`'s upper triangle per row (`rows × k(k+1)/2`, not normalised), for
    /// `gram_norm: output`. The workspace keeps `‖P_r‖_F` and `1/(‖P_r‖_F + 1)` ([`GramWorkspace::scales`]) as
    /// for [`NormalizedGram::forward`].
    #[track_caller]
    pub fn forward_raw<T: Scalar>(
        &self,
        z_prime: MatRef<'_, T>,
        p: MatMut<'_, T>,
        ws: &mut GramWorkspace<T>,
    ) {
        self.products(z_prime, p, ws);
    }

    /// Only the norms `‖P_r‖_F` and scales `1/(‖P_r‖_F + 1)` of every row ([`GramWorkspace::norms`],
    /// [`GramWorkspace::scales`]), from the 3 × 3 `S_r = Z'_r Z'_rᵀ`, whose Frobenius norm is that of
    /// `P_r = Z'_rᵀ Z'_r` (both are `Σ σ⁴` over Z'_r's singular values): 6 entries of k products instead of
    /// k(k+1)/2 of 3, for a caller that reads P through [`GramFold`](super::GramFold).
    #[track_caller]
    pub fn norms<T: Scalar>(&self, z_prime: MatRef<'_, T>, ws: &mut GramWorkspace<T>) {
        let k = self.channels;
        let rows = stack_rows(z_prime.nrows(), "NormalizedGram z_prime");
        assert_eq!(z_prime.ncols(), k, "NormalizedGram: z_prime width");
        ws.norms.resize(rows, 1);
        ws.scales.resize(rows, 1);
        ws.dual.resize(rows, 6);
        let mut dual = ws.dual.view_mut();
        dual.fill(T::ZERO);
        for (e, (x, y)) in DUAL_ENTRIES.iter().enumerate() {
            let out = &mut col_mut(dual.as_mut(), e)[..rows];
            for i in 0..k {
                let c = col(z_prime, i);
                let (a, b) = (&c[x * rows..(x + 1) * rows], &c[y * rows..(y + 1) * rows]);
                fastmath::vectorize(
                    #[inline(always)]
                    || {
                        for r in 0..rows {
                            out[r] += a[r] * b[r];
                        }
                    },
                );
            }
        }
        let dual = ws.dual.view();
        let two = T::from_f64(2.0);
        let norms = ws.norms.as_mut_slice();
        for (r, n) in norms.iter_mut().enumerate() {
            let s = |e: usize| dual[(r, e)];
            let diagonal = s(0) * s(0) + s(3) * s(3) + s(5) * s(5);
            let off = s(1) * s(1) + s(2) * s(2) + s(4) * s(4);
            *n = (diagonal + two * off).sqrt();
        }
        for (s, &n) in ws.scales.as_mut_slice().iter_mut().zip(ws.norms.as_slice()) {
            *s = T::ONE / (n + T::ONE);
        }
    }

    /// Backward pass of the last [`NormalizedGram::norms`] on `ws`: `dz_prime += dL/dZ'` from `dscale = dL/ds`
    /// per row, `s_r = 1/(‖P_r‖_F + 1)`: `dZ'_r += 2 c_r S_r Z'_r` with `c_r = −s_r² dscale_r / ‖P_r‖_F` (0 when
    /// the norm is 0).
    #[track_caller]
    pub fn norms_backward<T: Scalar>(
        &self,
        z_prime: MatRef<'_, T>,
        dscale: &[T],
        ws: &mut GramWorkspace<T>,
        mut dz_prime: MatMut<'_, T>,
    ) {
        let k = self.channels;
        let rows = stack_rows(z_prime.nrows(), "NormalizedGram z_prime");
        assert_eq!(z_prime.ncols(), k, "NormalizedGram: z_prime width");
        assert_eq!(
            dz_prime.shape(),
            z_prime.shape(),
            "NormalizedGram: dz_prime shape"
        );
        assert_eq!(dscale.len(), rows, "NormalizedGram: dscale length");
        assert_eq!(
            ws.dual.nrows(),
            rows,
            "NormalizedGram: backward rows differ from the forward pass"
        );
        ws.dots.resize(rows, 1);
        let two = T::from_f64(2.0);
        let (norms, scales) = (ws.norms.as_slice(), ws.scales.as_slice());
        for (r, c) in ws.dots.as_mut_slice().iter_mut().enumerate() {
            *c = if norms[r] > T::ZERO {
                two * (-(scales[r] * scales[r] * dscale[r]) / norms[r])
            } else {
                T::ZERO
            };
        }
        let (coef, dual) = (ws.dots.as_slice(), ws.dual.view());
        // S as a full 3 × 3 matrix of columns.
        let packed = |x: usize, y: usize| match (x.min(y), x.max(y)) {
            (0, 0) => 0,
            (0, 1) => 1,
            (0, 2) => 2,
            (1, 1) => 3,
            (1, 2) => 4,
            _ => 5,
        };
        let s: [[&[T]; 3]; 3] =
            core::array::from_fn(|x| core::array::from_fn(|y| &col(dual, packed(x, y))[..rows]));
        for i in 0..k {
            let (zx, zy, zz) = xyz(col(z_prime, i), rows);
            let out = col_mut(dz_prime.as_mut(), i);
            for x in 0..3 {
                let [s0, s1, s2] = s[x];
                let o = &mut out[x * rows..(x + 1) * rows];
                fastmath::vectorize(
                    #[inline(always)]
                    || {
                        for r in 0..rows {
                            o[r] += coef[r] * (s0[r] * zx[r] + s1[r] * zy[r] + s2[r] * zz[r]);
                        }
                    },
                );
            }
        }
    }

    /// `out = vech(P_r)`, the norms and the scales; returns the rows.
    #[track_caller]
    fn products<T: Scalar>(
        &self,
        z_prime: MatRef<'_, T>,
        mut q: MatMut<'_, T>,
        ws: &mut GramWorkspace<T>,
    ) -> usize {
        let k = self.channels;
        let rows = stack_rows(z_prime.nrows(), "NormalizedGram z_prime");
        assert_eq!(z_prime.ncols(), k, "NormalizedGram: z_prime width");
        assert_eq!(q.shape(), (rows, self.output()), "NormalizedGram: q shape");
        ws.norms.resize(rows, 1);
        ws.scales.resize(rows, 1);
        let norms = ws.norms.as_mut_slice();
        norms.fill(T::ZERO);
        let two = T::from_f64(2.0);
        if k <= blocked::MAX_CHANNELS {
            blocked::products(z_prime, k, rows, q.as_mut(), norms);
        } else {
            self.products_plain(z_prime, q.as_mut(), norms, two);
        }
        let scales = ws.scales.as_mut_slice();
        for (n, s) in norms.iter_mut().zip(scales.iter_mut()) {
            *n = n.sqrt();
            *s = T::ONE / (*n + T::ONE);
        }
        rows
    }

    /// The plain loop of [`NormalizedGram::products`] (k above the blocked kernels' limit).
    fn products_plain<T: Scalar>(
        &self,
        z_prime: MatRef<'_, T>,
        mut q: MatMut<'_, T>,
        norms: &mut [T],
        two: T,
    ) {
        let k = self.channels;
        let rows = norms.len();
        fastmath::vectorize(
            #[inline(always)]
            || {
                // ‖P_r‖²: off-diagonal entries count twice.
                for j in 0..k {
                    let (xj, yj, zj) = xyz(col(z_prime, j), rows);
                    for i in 0..=j {
                        let (xi, yi, zi) = xyz(col(z_prime, i), rows);
                        let out = &mut col_mut(q.as_mut(), packed_index(i, j))[..rows];
                        let weight = if i == j { T::ONE } else { two };
                        for r in 0..rows {
                            let p = xi[r] * xj[r] + yi[r] * yj[r] + zi[r] * zj[r];
                            out[r] = p;
                            norms[r] += weight * p * p;
                        }
                    }
                }
            },
        );
    }

    /// Backward pass for the last forward on `ws`: `dz_prime (=|+=) dL/dZ'` from `dq = dL/dq`. `z_prime` and `q`
    /// must be that forward's input and output.
    ///
    /// Each packed entry `q_ij` (`i ≤ j`) depends on `Z'_i·Z'_j` and, through `n = ‖P‖_F`, on all of `P`. With
    /// `c = (n + 1)/n · Σ_{i≤j} dq_ij q_ij` (0 when `n = 0`): `dZ'_i = Σ_j s_ij Z'_j` with
    /// `s_ij = (dq_ij − 2c·q_ij)/(n + 1)` off the diagonal (`s` symmetric) and `s_ii = 2 (dq_ii − c·q_ii)/(n + 1)`.
    #[track_caller]
    pub fn backward<T: Scalar>(
        &self,
        z_prime: MatRef<'_, T>,
        q: MatRef<'_, T>,
        dq: MatRef<'_, T>,
        ws: &mut GramWorkspace<T>,
        dz_prime: InputGrad<'_, T>,
    ) {
        let Some((mut dz, accum)) = dz_prime.into_parts() else {
            return;
        };
        let k = self.channels;
        let rows = stack_rows(z_prime.nrows(), "NormalizedGram z_prime");
        assert_eq!(z_prime.ncols(), k, "NormalizedGram: z_prime width");
        assert_eq!(q.shape(), (rows, self.output()), "NormalizedGram: q shape");
        assert_eq!(
            dq.shape(),
            (rows, self.output()),
            "NormalizedGram: dq shape"
        );
        assert_eq!(
            dz.shape(),
            z_prime.shape(),
            "NormalizedGram: dz_prime shape"
        );
        assert_eq!(
            ws.norms.nrows(),
            rows,
            "NormalizedGram: backward rows differ from the forward pass"
        );
        if accum == faer::Accum::Replace {
            dz.fill(T::ZERO);
        }
        ws.dots.resize(rows, 1);
        let dots = ws.dots.as_mut_slice();
        dots.fill(T::ZERO);
        fastmath::vectorize(
            #[inline(always)]
            || {
                for c in 0..self.output() {
                    let (qc, dqc) = (&col(q, c)[..rows], &col(dq, c)[..rows]);
                    for r in 0..rows {
                        dots[r] += qc[r] * dqc[r];
                    }
                }
            },
        );
        // dots ← the correction coefficient c of each row.
        for (d, &n) in dots.iter_mut().zip(ws.norms.as_slice()) {
            *d = if n > T::ZERO {
                *d * (n + T::ONE) / n
            } else {
                T::ZERO
            };
        }
        let (coef, scales) = (ws.dots.as_slice(), ws.scales.as_slice());
        let two = T::from_f64(2.0);
        if k <= blocked::MAX_CHANNELS {
            // s_ij = a·(dq − b·c·q)/(n + 1): (a, b) = (2, 1) on the diagonal, (1, 2) off it.
            let s = move |diag: bool, q: T, dq: T, c: T, scale: T| {
                let (a, b) = if diag { (two, T::ONE) } else { (T::ONE, two) };
                a * scale * (dq - b * c * q)
            };
            blocked::accumulate(z_prime, q, dq, coef, scales, k, rows, dz, s);
            return;
        }
        fastmath::vectorize(
            #[inline(always)]
            || {
                for i in 0..k {
                    let out = col_mut(dz.as_mut(), i);
                    let (ox, rest) = out[..3 * rows].split_at_mut(rows);
                    let (oy, oz) = rest.split_at_mut(rows);
                    for j in 0..k {
                        let (xj, yj, zj) = xyz(col(z_prime, j), rows);
                        let c = packed_index(i.min(j), i.max(j));
                        let (qij, dqij) = (&col(q, c)[..rows], &col(dq, c)[..rows]);
                        // s_ij = a·(dq − b·c·q)/(n + 1): (a, b) = (2, 1) on the diagonal, (1, 2) off it.
                        let (a, b) = if i == j { (two, T::ONE) } else { (T::ONE, two) };
                        for r in 0..rows {
                            let s = a * scales[r] * (dqij[r] - b * coef[r] * qij[r]);
                            ox[r] += s * xj[r];
                            oy[r] += s * yj[r];
                            oz[r] += s * zj[r];
                        }
                    }
                }
            },
        );
    }

    /// Backward pass for the last [`NormalizedGram::forward_raw`] on `ws`: `dz_prime (=|+=) dL/dZ'` from
    /// `dp = dL/dvech(P)` and, optionally, `dscale = dL/ds` per row for the scale `s_r = 1/(‖P_r‖_F + 1)` that
    /// the caller divided by. `z_prime` and `p` must be that forward's input and output.
    ///
    /// With `n = ‖P‖_F`, `dL/dn = −s² dscale` and `c = (dL/dn)/n` (0 when `n = 0`): `dZ'_i = Σ_j s_ij Z'_j` with
    /// `s_ij = dp_ij + 2c·p_ij` off the diagonal (`s` symmetric) and `s_ii = 2 (dp_ii + c·p_ii)`.
    #[track_caller]
    pub fn backward_raw<T: Scalar>(
        &self,
        z_prime: MatRef<'_, T>,
        p: MatRef<'_, T>,
        dp: MatRef<'_, T>,
        dscale: Option<&[T]>,
        ws: &mut GramWorkspace<T>,
        dz_prime: InputGrad<'_, T>,
    ) {
        let Some((mut dz, accum)) = dz_prime.into_parts() else {
            return;
        };
        let k = self.channels;
        let rows = stack_rows(z_prime.nrows(), "NormalizedGram z_prime");
        assert_eq!(z_prime.ncols(), k, "NormalizedGram: z_prime width");
        assert_eq!(p.shape(), (rows, self.output()), "NormalizedGram: p shape");
        assert_eq!(
            dp.shape(),
            (rows, self.output()),
            "NormalizedGram: dp shape"
        );
        assert_eq!(
            dz.shape(),
            z_prime.shape(),
            "NormalizedGram: dz_prime shape"
        );
        assert_eq!(
            ws.norms.nrows(),
            rows,
            "NormalizedGram: backward rows differ from the forward pass"
        );
        if accum == faer::Accum::Replace {
            dz.fill(T::ZERO);
        }
        ws.dots.resize(rows, 1);
        let coef = ws.dots.as_mut_slice();
        match dscale {
            Some(ds) => {
                assert_eq!(ds.len(), rows, "NormalizedGram: dscale length");
                let (norms, scales) = (ws.norms.as_slice(), ws.scales.as_slice());
                for r in 0..rows {
                    coef[r] = if norms[r] > T::ZERO {
                        -(scales[r] * scales[r] * ds[r]) / norms[r]
                    } else {
                        T::ZERO
                    };
                }
            }
            None => coef.fill(T::ZERO),
        }
        let coef = ws.dots.as_slice();
        let two = T::from_f64(2.0);
        if k <= blocked::MAX_CHANNELS {
            // s_ij = a·(dp + b·c·p): (a, b) = (2, 1) on the diagonal, (1, 2) off it.
            let s = move |diag: bool, p: T, dp: T, c: T, _scale: T| {
                let (a, b) = if diag { (two, T::ONE) } else { (T::ONE, two) };
                a * (dp + b * c * p)
            };
            let scales = ws.scales.as_slice();
            blocked::accumulate(z_prime, p, dp, coef, scales, k, rows, dz, s);
            return;
        }
        fastmath::vectorize(
            #[inline(always)]
            || {
                for i in 0..k {
                    let out = col_mut(dz.as_mut(), i);
                    let (ox, rest) = out[..3 * rows].split_at_mut(rows);
                    let (oy, oz) = rest.split_at_mut(rows);
                    for j in 0..k {
                        let (xj, yj, zj) = xyz(col(z_prime, j), rows);
                        let c = packed_index(i.min(j), i.max(j));
                        let (pij, dpij) = (&col(p, c)[..rows], &col(dp, c)[..rows]);
                        // s_ij = a·(dp + b·c·p): (a, b) = (2, 1) on the diagonal, (1, 2) off it.
                        let (a, b) = if i == j { (two, T::ONE) } else { (T::ONE, two) };
                        for r in 0..rows {
                            let s = a * (dpij[r] + b * coef[r] * pij[r]);
                            ox[r] += s * xj[r];
                            oy[r] += s * yj[r];
                            oz[r] += s * zj[r];
                        }
                    }
                }
            },
        );
    }
}
