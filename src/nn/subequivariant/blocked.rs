//! Row-blocked kernels of the Gram matrix's forward and backward passes.
//!
//! The plain loops run entry by entry over all rows, so every packed entry reads and writes the per-row
//! accumulators (the norms, or dZ'_i) in memory. Here a block of [`LANES`] rows is taken through all entries
//! with its accumulators in registers, and the columns are addressed through arrays of slices built once per
//! call. The loops run inside pulp's `WithSimd::with_simd` (inlined into a function compiled for the CPU's
//! best instruction set; a large closure passed to `fastmath::vectorize` is not inlined and would run at the
//! baseline width). Per element the operations and their order are exactly the plain loops' (the accumulators start
//! from the values in memory and add the same terms in the same order), so results are bit-identical.

use faer::traits::pulp::{self, Simd, WithSimd};
use faer::{MatMut, MatRef};

use super::gram::packed_index;
use crate::nn::scalar::Scalar;

/// Rows per block: two AVX2 vectors of f32.
const LANES: usize = 16;
/// Largest k handled here (callers fall back to the plain loops above it): the slice arrays live on the stack.
pub(super) const MAX_CHANNELS: usize = 64;
const MAX_PACKED: usize = MAX_CHANNELS * (MAX_CHANNELS + 1) / 2;

/// Column slices of a matrix with contiguous columns, `N` at most.
fn columns<'a, T, const N: usize>(m: MatRef<'a, T>) -> [&'a [T]; N] {
    let mut out: [&'a [T]; N] = [&[]; N];
    for (slot, c) in out.iter_mut().zip(m.col_iter()) {
        *slot = c
            .try_as_col_major()
            .expect("subequivariant layers need matrices with contiguous columns (unit row stride)")
            .as_slice();
    }
    out
}

fn columns_mut<'a, T, const N: usize>(m: MatMut<'a, T>) -> [&'a mut [T]; N] {
    let mut out: [&'a mut [T]; N] = core::array::from_fn(|_| -> &'a mut [T] { &mut [] });
    for (slot, c) in out.iter_mut().zip(m.col_iter_mut()) {
        *slot = c
            .try_as_col_major_mut()
            .expect("subequivariant layers need matrices with contiguous columns (unit row stride)")
            .as_slice_mut();
    }
    out
}

#[inline(always)]
fn load<T: Copy, const N: usize>(s: &[T], start: usize) -> [T; N] {
    s[start..start + N].try_into().expect("a full block")
}

/// The x, y, z blocks of every column of a `3·rows × k` stack.
struct Stack<'a, T> {
    x: [&'a [T]; MAX_CHANNELS],
    y: [&'a [T]; MAX_CHANNELS],
    z: [&'a [T]; MAX_CHANNELS],
}

impl<'a, T> Stack<'a, T> {
    fn new(stack: MatRef<'a, T>, rows: usize) -> Self {
        let cols: [&'a [T]; MAX_CHANNELS] = columns(stack);
        Self {
            x: cols.map(|c| c.get(..rows).unwrap_or(&[])),
            y: cols.map(|c| c.get(rows..2 * rows).unwrap_or(&[])),
            z: cols.map(|c| c.get(2 * rows..3 * rows).unwrap_or(&[])),
        }
    }
}

/// `out = vech(P_r)` of every row and `norms[r] = Σ weight·P²` (the squared Frobenius norm), as
/// `NormalizedGram`'s plain loop computes them.
pub(super) fn products<T: Scalar>(
    z_prime: MatRef<'_, T>,
    k: usize,
    rows: usize,
    out: MatMut<'_, T>,
    norms: &mut [T],
) {
    debug_assert!(k <= MAX_CHANNELS);
    let zs = Stack::new(z_prime, rows);
    let out: [&mut [T]; MAX_PACKED] = columns_mut(out);
    pulp::Arch::new().dispatch(Products {
        zs: &zs,
        k,
        rows,
        out,
        norms,
    });
}

struct Products<'a, 'b, T> {
    zs: &'a Stack<'a, T>,
    k: usize,
    rows: usize,
    out: [&'b mut [T]; MAX_PACKED],
    norms: &'a mut [T],
}

impl<T: Scalar> WithSimd for Products<'_, '_, T> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: Simd>(self, _simd: S) {
        let Products {
            zs,
            k,
            rows,
            mut out,
            norms,
        } = self;
        let mut r0 = 0;
        while r0 + LANES <= rows {
            products_block::<T, LANES>(zs, k, r0, &mut out, norms);
            r0 += LANES;
        }
        for r in r0..rows {
            products_block::<T, 1>(zs, k, r, &mut out, norms);
        }
    }
}

#[inline(always)]
fn products_block<T: Scalar, const N: usize>(
    zs: &Stack<'_, T>,
    k: usize,
    r0: usize,
    out: &mut [&mut [T]; MAX_PACKED],
    norms: &mut [T],
) {
    let two = T::from_f64(2.0);
    let mut norm: [T; N] = load(norms, r0);
    for j in 0..k {
        let (xj, yj, zj): ([T; N], [T; N], [T; N]) =
            (load(zs.x[j], r0), load(zs.y[j], r0), load(zs.z[j], r0));
        for i in 0..=j {
            let (xi, yi, zi): ([T; N], [T; N], [T; N]) =
                (load(zs.x[i], r0), load(zs.y[i], r0), load(zs.z[i], r0));
            let weight = if i == j { T::ONE } else { two };
            let dst = &mut out[packed_index(i, j)][r0..r0 + N];
            for l in 0..N {
                let p = xi[l] * xj[l] + yi[l] * yj[l] + zi[l] * zj[l];
                dst[l] = p;
                norm[l] += weight * p * p;
            }
        }
    }
    norms[r0..r0 + N].copy_from_slice(&norm);
}

/// `dZ'_i += Σ_j s_ij Z'_j` for every row, with `s_ij = coefficient(i == j, q_c, dq_c, coef_r, scale_r)` for
/// the packed entry `c` of `(min(i, j), max(i, j))`: the accumulation of `NormalizedGram`'s backward passes.
#[allow(clippy::too_many_arguments)]
pub(super) fn accumulate<T: Scalar>(
    z_prime: MatRef<'_, T>,
    q: MatRef<'_, T>,
    dq: MatRef<'_, T>,
    coef: &[T],
    scales: &[T],
    k: usize,
    rows: usize,
    dz: MatMut<'_, T>,
    coefficient: impl Fn(bool, T, T, T, T) -> T + Copy,
) {
    debug_assert!(k <= MAX_CHANNELS);
    let zs = Stack::new(z_prime, rows);
    let (qs, dqs): ([&[T]; MAX_PACKED], [&[T]; MAX_PACKED]) = (columns(q), columns(dq));
    let dz: [&mut [T]; MAX_CHANNELS] = columns_mut(dz);
    pulp::Arch::new().dispatch(Accumulate {
        zs: &zs,
        qs: &qs,
        dqs: &dqs,
        coef,
        scales,
        k,
        rows,
        dz,
        coefficient,
    });
}

struct Accumulate<'a, 'b, T, F> {
    zs: &'a Stack<'a, T>,
    qs: &'a [&'a [T]; MAX_PACKED],
    dqs: &'a [&'a [T]; MAX_PACKED],
    coef: &'a [T],
    scales: &'a [T],
    k: usize,
    rows: usize,
    dz: [&'b mut [T]; MAX_CHANNELS],
    coefficient: F,
}

impl<T: Scalar, F: Fn(bool, T, T, T, T) -> T + Copy> WithSimd for Accumulate<'_, '_, T, F> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: Simd>(self, _simd: S) {
        let Accumulate {
            zs,
            qs,
            dqs,
            coef,
            scales,
            k,
            rows,
            mut dz,
            coefficient,
        } = self;
        let mut r0 = 0;
        while r0 + LANES <= rows {
            accumulate_block::<T, LANES>(
                zs,
                qs,
                dqs,
                coef,
                scales,
                k,
                rows,
                r0,
                &mut dz,
                coefficient,
            );
            r0 += LANES;
        }
        for r in r0..rows {
            accumulate_block::<T, 1>(zs, qs, dqs, coef, scales, k, rows, r, &mut dz, coefficient);
        }
    }
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn accumulate_block<T: Scalar, const N: usize>(
    zs: &Stack<'_, T>,
    qs: &[&[T]; MAX_PACKED],
    dqs: &[&[T]; MAX_PACKED],
    coef: &[T],
    scales: &[T],
    k: usize,
    rows: usize,
    r0: usize,
    dz: &mut [&mut [T]; MAX_CHANNELS],
    coefficient: impl Fn(bool, T, T, T, T) -> T,
) {
    let (cf, sc): ([T; N], [T; N]) = (load(coef, r0), load(scales, r0));
    for (i, out) in dz.iter_mut().enumerate().take(k) {
        let out = &mut **out;
        let (mut ox, mut oy, mut oz): ([T; N], [T; N], [T; N]) = (
            load(out, r0),
            load(out, rows + r0),
            load(out, 2 * rows + r0),
        );
        for j in 0..k {
            let (xj, yj, zj): ([T; N], [T; N], [T; N]) =
                (load(zs.x[j], r0), load(zs.y[j], r0), load(zs.z[j], r0));
            let c = packed_index(i.min(j), i.max(j));
            let (qv, dqv): ([T; N], [T; N]) = (load(qs[c], r0), load(dqs[c], r0));
            for l in 0..N {
                let s = coefficient(i == j, qv[l], dqv[l], cf[l], sc[l]);
                ox[l] += s * xj[l];
                oy[l] += s * yj[l];
                oz[l] += s * zj[l];
            }
        }
        out[r0..r0 + N].copy_from_slice(&ox);
        out[rows + r0..rows + r0 + N].copy_from_slice(&oy);
        out[2 * rows + r0..2 * rows + r0 + N].copy_from_slice(&oz);
    }
}
