//! The per-minibatch work on whole parameter buffers — summing the chunk gradients, their norm (and finiteness),
//! clipping, Adam and the parameters' finiteness — fused into two passes over fixed blocks that run in parallel.
//!
//! Unfused, these were nine serial passes over every parameter (a sequential f64 sum among them), which at the
//! shipped graph configs took a third of the PPO update's CPU time while the second core waited. Every element
//! gets the same IEEE operations as before (sum from zero in chunk order, clipping as one multiply before Adam),
//! so parameters are bit-identical; only the norm's f64 partial sums are grouped by block and lane, which moves
//! the norm in its last bits (the f32 clip factor practically never). Blocks are fixed, so nothing depends on the
//! thread count.

use std::ops::Range;

use rayon::prelude::*;

use crate::nn::check::all_finite;
use crate::nn::fastmath;
use crate::nn::reduce::sum_squares;
use crate::nn::AdamStep;

/// Elements per block: the unit of parallel work and of the norm's partial sums (64 KiB of f32, cache-resident).
pub const BLOCK: usize = 1 << 14;

/// `(start, end, part)` pieces of block `b` (elements `b·BLOCK ..` of a buffer of `len`): part 1 is inside the
/// `critic` range, part 0 outside. At most three pieces.
fn pieces(b: usize, len: usize, critic: &Option<Range<usize>>) -> [(usize, usize, usize); 3] {
    let (start, end) = (b * BLOCK, ((b + 1) * BLOCK).min(len));
    match critic {
        None => [(start, end, 0), (end, end, 0), (end, end, 0)],
        Some(c) => {
            let (c0, c1) = (c.start.clamp(start, end), c.end.clamp(start, end));
            [(start, c0, 0), (c0, c1, 1), (c1, end, 0)]
        }
    }
}

/// Runs `f(b, block of a, block of b_)` for every block, in parallel when `parallel`.
fn for_blocks<A: Send, B: Send>(
    a: &mut [A],
    b: &mut [B],
    per_block_b: usize,
    parallel: bool,
    f: impl Fn(usize, &mut [A], &mut [B]) + Sync,
) {
    if parallel {
        a.par_chunks_mut(BLOCK)
            .zip(b.par_chunks_mut(per_block_b))
            .enumerate()
            .for_each(|(i, (a, b))| f(i, a, b));
    } else {
        a.chunks_mut(BLOCK)
            .zip(b.chunks_mut(per_block_b))
            .enumerate()
            .for_each(|(i, (a, b))| f(i, a, b));
    }
}

/// Number of blocks of a buffer of `len` elements.
pub fn num_blocks(len: usize) -> usize {
    len.div_ceil(BLOCK)
}

/// `grads = Σ_c w_c g_c` over `chunks` `(g_c, w_c)` in order, starting from zero (what scaling each chunk and
/// adding them one by one into a zeroed buffer gives), and the gradient's norms outside and inside `critic`
/// (`(rest, critic)`; the critic's is 0 without one). A norm is finite exactly when its gradients all are (f32
/// squares cannot overflow an f64 sum). `partial` holds one entry per block.
pub fn sum_chunks(
    grads: &mut [f32],
    chunks: &[(&[f32], f32)],
    critic: &Option<Range<usize>>,
    partial: &mut [[f64; 2]],
    parallel: bool,
) -> (f64, f64) {
    let len = grads.len();
    assert_eq!(
        partial.len(),
        num_blocks(len),
        "sum_chunks: one partial per block"
    );
    for (g, _) in chunks {
        assert_eq!(g.len(), len, "sum_chunks: chunk gradient length");
    }
    for_blocks(grads, partial, 1, parallel, |b, dst, part| {
        let offset = b * BLOCK;
        dst.fill(0.0);
        for &(g, w) in chunks {
            let src = &g[offset..offset + dst.len()];
            fastmath::vectorize(
                #[inline(always)]
                || {
                    for (d, &s) in dst.iter_mut().zip(src) {
                        *d += s * w;
                    }
                },
            );
        }
        let mut sums = [0.0; 2];
        for (start, end, p) in pieces(b, len, critic) {
            sums[p] += sum_squares(&dst[start - offset..end - offset]);
        }
        part[0] = sums;
    });
    let (mut rest, mut inside) = (0.0, 0.0);
    for p in partial.iter() {
        rest += p[0];
        inside += p[1];
    }
    (rest.sqrt(), inside.sqrt())
}

/// The Adam step `step` on every parameter, each gradient first multiplied by its part's clip factor
/// (`scales.0` outside `critic`, `scales.1` inside; `None`: unclipped). Returns whether every parameter is
/// finite afterwards.
#[allow(clippy::too_many_arguments)]
pub fn adam_blocks(
    step: &AdamStep<f32>,
    params: &mut [f32],
    grads: &[f32],
    (m, v): (&mut [f32], &mut [f32]),
    scales: (Option<f32>, Option<f32>),
    critic: &Option<Range<usize>>,
    finite: &mut [bool],
    parallel: bool,
) -> bool {
    let len = params.len();
    assert!(
        grads.len() == len && m.len() == len && v.len() == len,
        "adam_blocks: buffers of different lengths"
    );
    assert_eq!(
        finite.len(),
        num_blocks(len),
        "adam_blocks: one flag per block"
    );
    let work = |b: usize, p: &mut [f32], m: &mut [f32], v: &mut [f32], ok: &mut bool| {
        let offset = b * BLOCK;
        for (start, end, part) in pieces(b, len, critic) {
            let r = start - offset..end - offset;
            let scale = if part == 0 { scales.0 } else { scales.1 };
            step.apply(
                &mut p[r.clone()],
                &grads[start..end],
                &mut m[r.clone()],
                &mut v[r],
                scale,
            );
        }
        *ok = all_finite(p);
    };
    if parallel {
        params
            .par_chunks_mut(BLOCK)
            .zip(m.par_chunks_mut(BLOCK))
            .zip(v.par_chunks_mut(BLOCK))
            .zip(finite.par_iter_mut())
            .enumerate()
            .for_each(|(b, (((p, m), v), ok))| work(b, p, m, v, ok));
    } else {
        params
            .chunks_mut(BLOCK)
            .zip(m.chunks_mut(BLOCK))
            .zip(v.chunks_mut(BLOCK))
            .zip(finite.iter_mut())
            .enumerate()
            .for_each(|(b, (((p, m), v), ok))| work(b, p, m, v, ok));
    }
    finite.iter().all(|&ok| ok)
}
