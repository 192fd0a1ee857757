//! Branch-free f32 `exp`, `exp_m1`, `tanh` and sigmoid that the compiler vectorises over slices.
//!
//! The f32 activations of the training path used to go through one f64 libm `exp` per element (~10 ns, never
//! vectorised), which made tanh costlier than the GEMMs of a 64-wide MLP. The functions here are straight-line
//! arithmetic: no branches (saturation and special values are handled with selects, which become `min`/`max`/
//! blend instructions), no libm calls and no float-to-int conversions (integers come from the bits of a rounded
//! float). A loop over a slice therefore vectorises: 4 lanes with the x86-64 baseline (SSE2), 8 lanes when the
//! `*_slice` functions run on a CPU with AVX2 and FMA, which [`vectorize`] detects at run time through `pulp`
//! (re-exported by faer), so no `target-cpu` flag is needed.
//!
//! Results do not depend on the vector width: Rust never contracts `a * b + c` into an FMA, so every lane
//! performs the same IEEE operations as the scalar function, and the slice functions agree bit for bit with
//! the scalar ones on every machine.
//!
//! # Method
//!
//! All four functions share one reduction and one polynomial. `x = n·ln2 + r` with `n = round(x / ln2)` and
//! `|r| ≤ ln2/2` (Cody–Waite: `ln2 = LN2_HI + LN2_LO`, `LN2_HI = 355/512` has 9 significant bits, so `n·LN2_HI`
//! is exact for every `n` that occurs). Then `e^r - 1 ≈ r + r²·P(r)` with `P` of degree 4, whose coefficients
//! were fitted for this module by a discrete minimax of the *relative* error of `e^r - 1` on `[-0.35, 0.35]`
//! (Lawson's iteration on 1200 Chebyshev nodes, 40-digit arithmetic); in exact arithmetic the fit's relative
//! error is 1.4e-8 (0.23 f32 ulp), and a test re-checks that bound for the f32-rounded coefficients. Finally:
//!
//! - `exp(x) = 2^n · (1 + q)`, with `2^n` applied as two factors so that results in the subnormal range and
//!   overflow to `+inf` come out right;
//! - `exp_m1(x) = 2 · (h·q + (h - ½))`, `h = 2^(n-1)`: for `n = 0` that is `q` itself, so small arguments keep
//!   full relative accuracy, and `h` stays finite up to the overflow threshold;
//! - `tanh(|x|) = y / (y + 1)` with `y = (e^{2|x|} - 1)/2` from the same formula, and the sign copied from `x`;
//!   the relative error of `y` passes to the quotient damped by `1/(y + 1)`. `|x|` is clamped at 9.1, past
//!   which `tanh` rounds to 1 in f32 (`1 - tanh(9.1) ≈ 2.5e-8 < 2⁻²⁵`);
//! - `sigmoid(x) = (x ≥ 0 ? 1 : e) / (1 + e)` with `e = e^{-|x|} ≤ 1`, so nothing overflows and both tails keep
//!   relative accuracy.
//!
//! Measured accuracy (`tests/suite/nn_fastmath.rs`, against f64 libm): see [`tanh`], [`exp`], [`exp_m1`],
//! [`sigmoid`]. On a 64×64 batch (AMD EPYC Zen 1, 2 GHz, AVX2) tanh costs 1.7 ns per element instead of 10 ns
//! (glibc's `tanhf`: 20 ns); `tests/suite/nn_fastmath_bench.rs` measures it.

use faer::traits::pulp::{self, Simd, WithSimd};

const LOG2_E: f32 = core::f32::consts::LOG2_E;
/// High part of ln 2: 355/512 (9 significant bits).
const LN2_HI: f32 = 0.693_359_4;
/// `ln 2 - LN2_HI`, rounded to f32.
const LN2_LO: f32 = -2.121_944_4e-4;
/// 1.5·2²³: for `|v| < 2²²`, `v + ROUND` rounds `v` to the nearest integer (ties to even), which then sits in
/// the low mantissa bits of the sum.
const ROUND: f32 = 12_582_912.0;

/// Coefficients of `P` in `e^r - 1 ≈ r + r²·(C2 + C3 r + C4 r² + C5 r³ + C6 r⁴)`, `|r| ≤ 0.35` (see the module
/// documentation for how they were obtained; they are close to, but not, the Taylor coefficients
/// 1/2, 1/6, 1/24, 1/120, 1/720).
const C2: f32 = 0.499_999_98;
const C3: f32 = 0.166_665_39;
const C4: f32 = 0.041_667_22;
const C5: f32 = 0.008_367_173;
const C6: f32 = 0.001_388_239_7;

/// `v` clamped to `[lo, hi]`, with NaN passed through (`f32::clamp` would too, but written as two selects it
/// compiles to `minps`/`maxps` in a vector loop).
#[inline(always)]
fn clamp(v: f32, lo: f32, hi: f32) -> f32 {
    let v = if v > hi { hi } else { v };
    if v < lo {
        lo
    } else {
        v
    }
}

/// `2^k` for `-126 ≤ k ≤ 127`, built from its exponent bits (other `k`, which only NaN inputs produce, give some
/// value that the NaN then absorbs).
#[inline(always)]
fn pow2i(k: i32) -> f32 {
    f32::from_bits((k.wrapping_add(127) as u32) << 23)
}

/// `x = n·ln2 + r`: returns `(n, r)`, `|r| ≤ ln2/2` up to rounding. Needs `|x| < 2²¹` (callers clamp).
#[inline(always)]
fn reduce(x: f32) -> (i32, f32) {
    let s = x * LOG2_E + ROUND;
    let n_f = s - ROUND;
    let n = (s.to_bits() as i32).wrapping_sub(ROUND.to_bits() as i32);
    let r = (x - n_f * LN2_HI) - n_f * LN2_LO;
    (n, r)
}

/// `e^r - 1` for `|r| ≤ 0.35`.
#[inline(always)]
fn expm1_reduced(r: f32) -> f32 {
    let p = C2 + r * (C3 + r * (C4 + r * (C5 + r * C6)));
    r + r * r * p
}

/// `e^x` for f32, branch-free.
///
/// Measured over a dense sweep of [-104, 89]: ≤ 1 ulp (relative error 8.2e-8) for normal results, within one
/// subnormal step for subnormal ones; `+inf` above ln(`f32::MAX`) ≈ 88.72, 0 below ≈ -103.97;
/// `exp(-inf) = 0`, `exp(inf) = inf`, NaN → NaN.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    // e^89 overflows and e^-104 is below half the smallest subnormal; the clamp keeps n in [-150, 128].
    let (n, r) = reduce(clamp(x, -104.0, 89.0));
    let n1 = n >> 1;
    (1.0 + expm1_reduced(r)) * pow2i(n1) * pow2i(n.wrapping_sub(n1))
}

/// `e^x - 1` for f32, branch-free, accurate near zero.
///
/// Measured over a dense sweep of [-30, 89]: ≤ 2 ulp (relative error 1.2e-7) wherever the result is finite;
/// `-1` below -18 (where `e^x < 2⁻²⁵` no longer changes the rounded result), `+inf` above ≈ 88.72; tiny
/// arguments, subnormals and ±0 are returned unchanged (exact); NaN → NaN.
#[inline(always)]
pub fn exp_m1(x: f32) -> f32 {
    let (n, r) = reduce(clamp(x, -18.0, 89.0));
    let q = expm1_reduced(r);
    // h = 2^(n-1), n - 1 ∈ [-27, 127]; 2·(h q + h - ½) = 2^n (1 + q) - 1, and is exactly q when n = 0.
    let h = pow2i(n.wrapping_sub(1));
    let y = 2.0 * (h * q + (h - 0.5));
    // Below 2⁻²⁵, e^x - 1 rounds to x; returning x also keeps -0 and subnormals exact.
    if x.abs() < 1e-8 {
        x
    } else {
        y
    }
}

/// `tanh(x)` for f32, branch-free.
///
/// Measured against f64 `tanh` over a dense sweep of [-20, 20] (4M points plus log-spaced magnitudes down to
/// 1e-30): absolute error ≤ 8.9e-8 (the requirement is 2e-7), ≤ 2 ulp (relative error 1.6e-7), so small
/// arguments keep full relative precision; subnormals and ±0 are exact; `±inf → ±1`, NaN → NaN.
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    const SIGN: u32 = 0x8000_0000;
    let a = x.abs();
    // One-sided clamp (a ≥ 0), written so that NaN passes through.
    let a = if a > 9.1 { 9.1 } else { a };
    let (n, r) = reduce(a + a);
    let h = pow2i(n.wrapping_sub(1));
    // y = (e^{2a} - 1) / 2; tanh a = (e^{2a} - 1) / (e^{2a} + 1) = y / (y + 1).
    let y = h * expm1_reduced(r) + (h - 0.5);
    // The quotient is ≥ +0 (or NaN), so OR-ing in x's sign bit is copysign in two instructions instead of three.
    f32::from_bits((y / (y + 1.0)).to_bits() | (x.to_bits() & SIGN))
}

/// The logistic function `1 / (1 + e^-x)` for f32, branch-free.
///
/// Measured over a dense sweep of [-104, 30]: ≤ 2 ulp (relative error 1.8e-7) for normal results, absolute
/// error ≤ 9e-8; 0 below ≈ -103.97, exactly 1 above ≈ 17.3; NaN → NaN.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    let e = exp(-x.abs());
    let num = if x >= 0.0 { 1.0 } else { e };
    num / (1.0 + e)
}

/// ELU `x > 0 ? x : α (eˣ - 1)` for f32 (`α > 0`), branch-free.
///
/// Written as the sum `(x > 0 ? x : -0) + α (e^{min(x, 0)} - 1)`, which equals the select for every input
/// (signed zeros and NaN included) but, unlike `x > 0 ? x : …` stored back over `x`, is not turned into a
/// masked store ("store only where x ≤ 0"): `vmaskmovps` is microcoded and slow on AMD CPUs.
#[inline(always)]
pub fn elu(x: f32, alpha: f32) -> f32 {
    let pos = if x > 0.0 { x } else { -0.0 };
    let neg = if x > 0.0 { 0.0 } else { x };
    pos + alpha * exp_m1(neg)
}

/// Runs `f` compiled for the best instruction set this CPU has (AVX2 + FMA if present, else the build's
/// baseline), so that plain loops inside it are auto-vectorised at that width.
///
/// `f` runs inside a function carrying the detected target features; the detection is a cached flag, so the
/// call costs a few nanoseconds. Write the closure as `vectorize(#[inline(always)] || …)`: a closure body LLVM
/// chooses not to inline is compiled as a function of its own, without those features, and runs at the
/// baseline's 4 lanes (most of CoordiGraph's elementwise loops did, until issue 23's profile showed only `xmm`
/// registers in them). Anything `f` calls that is not inlined runs at the baseline width likewise.
#[inline]
pub fn vectorize<R>(f: impl FnOnce() -> R) -> R {
    pulp::Arch::new().dispatch(Vectorized(f))
}

struct Vectorized<F>(F);

impl<R, F: FnOnce() -> R> WithSimd for Vectorized<F> {
    type Output = R;
    #[inline(always)]
    fn with_simd<S: Simd>(self, _simd: S) -> R {
        (self.0)()
    }
}

/// `xs[i] = f(xs[i])` in one vectorised loop.
#[inline(always)]
fn map_in_place(xs: &mut [f32], f: impl Fn(f32) -> f32) {
    pulp::Arch::new().dispatch(MapInPlace { xs, f });
}

struct MapInPlace<'a, F> {
    xs: &'a mut [f32],
    f: F,
}

impl<F: Fn(f32) -> f32> WithSimd for MapInPlace<'_, F> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: Simd>(self, _simd: S) {
        for x in self.xs.iter_mut() {
            *x = (self.f)(*x);
        }
    }
}

/// `xs[i] = tanh(xs[i])` (see [`tanh`]).
pub fn tanh_slice(xs: &mut [f32]) {
    map_in_place(xs, tanh);
}

/// `xs[i] = sigmoid(xs[i])` (see [`sigmoid`]).
pub fn sigmoid_slice(xs: &mut [f32]) {
    map_in_place(xs, sigmoid);
}

/// `xs[i] = exp(xs[i])` (see [`exp`]).
pub fn exp_slice(xs: &mut [f32]) {
    map_in_place(xs, exp);
}

/// `xs[i] = exp_m1(xs[i])` (see [`exp_m1`]).
pub fn exp_m1_slice(xs: &mut [f32]) {
    map_in_place(xs, exp_m1);
}

/// `xs[i] = elu(xs[i], alpha)` (see [`elu`]).
pub fn elu_slice(xs: &mut [f32], alpha: f32) {
    map_in_place(xs, |x| elu(x, alpha));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The f32 coefficients of `P`, evaluated in f64, approximate `e^r - 1` to the fit's relative error.
    #[test]
    fn polynomial_fit_error() {
        let mut worst = 0f64;
        for i in 0..=70_000 {
            let r = -0.35 + 0.7 * i as f64 / 70_000.0;
            if r == 0.0 {
                continue;
            }
            let p = C2 as f64 + r * (C3 as f64 + r * (C4 as f64 + r * (C5 as f64 + r * C6 as f64)));
            let q = r + r * r * p;
            worst = worst.max(((q - r.exp_m1()) / r.exp_m1()).abs());
        }
        assert!(worst < 2.5e-8, "relative error of the fit {worst:e}");
    }

    #[test]
    fn ln2_split_is_exact_enough() {
        assert_eq!(LN2_HI as f64, 355.0 / 512.0);
        assert!((LN2_HI as f64 + LN2_LO as f64 - std::f64::consts::LN_2).abs() < 1e-11);
        assert_eq!(ROUND.to_bits(), 0x4B40_0000);
    }
}
