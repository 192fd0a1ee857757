//! Accuracy and special values of the branch-free f32 functions in `nn::fastmath`, checked against f64 libm,
//! and agreement of the vectorised slice paths (and the activations built on them) with the scalar functions.
//!
//! Error bounds, and why:
//! - tanh: absolute error ≤ 2e-7 on [-20, 20] (the requirement; an f32 ulp just below 1 is 6e-8, so this
//!   allows ~3 ulp there), and ≤ 2 ulp relative everywhere, which also pins down tiny arguments.
//! - exp, exp_m1, sigmoid: relative error ≤ 2.5e-7 (≈ 2 ulp at the top of a binade, 4 at the bottom) wherever
//!   the result is a normal f32. Rounding the exact result to f32 alone costs up to 6e-8 (half an ulp); the
//!   polynomial adds ≤ 1.4e-8, and the handful of f32 operations after it add at most a few half-ulps;
//!   measured worst cases are printed and stay ≤ 2 ulp. Subnormal results only get an absolute bound
//!   (their precision is lower by construction).

use coordigraph::nn::fastmath;
use coordigraph::nn::{Activation, InputGrad, Scalar};
use faer::Mat;

/// Distance in ulps between two finite f32 (exact for same-sign values; across zero it counts both sides).
fn ulps(a: f32, b: f32) -> u64 {
    let key = |v: f32| {
        let i = v.to_bits() as i32;
        if i < 0 {
            -((i & 0x7fff_ffff) as i64)
        } else {
            i as i64
        }
    };
    (key(a) - key(b)).unsigned_abs()
}

/// Uniform sweep of [lo, hi] with `n` intervals, plus log-spaced magnitudes 1e-30..1e1 of both signs inside it.
fn sweep(lo: f64, hi: f64, n: usize) -> Vec<f32> {
    let mut xs: Vec<f32> = (0..=n)
        .map(|i| (lo + (hi - lo) * i as f64 / n as f64) as f32)
        .collect();
    for i in 0..=20_000 {
        let m = 10f64.powf(-30.0 + 31.0 * i as f64 / 20_000.0);
        for v in [m, -m] {
            if v >= lo && v <= hi {
                xs.push(v as f32);
            }
        }
    }
    xs
}

/// Worst (absolute error, relative error, ulps) of `f` against `reference` over `xs`, with the argument of each.
struct Worst {
    abs: (f64, f32),
    rel: (f64, f32),
    ulps: (u64, f32),
}

fn worst(xs: &[f32], f: impl Fn(f32) -> f32, reference: impl Fn(f64) -> f64) -> Worst {
    let mut w = Worst {
        abs: (0.0, 0.0),
        rel: (0.0, 0.0),
        ulps: (0, 0.0),
    };
    for &x in xs {
        let got = f(x);
        let want = reference(x as f64);
        assert!(
            got.is_finite() == (want as f32).is_finite(),
            "f({x:e}) = {got:e}, want {want:e}"
        );
        if !want.is_finite() || !(want as f32).is_finite() {
            continue;
        }
        let abs = (got as f64 - want).abs();
        if abs > w.abs.0 {
            w.abs = (abs, x);
        }
        // Relative error and ulps only where the result is a normal f32.
        if (want.abs() as f32) >= f32::MIN_POSITIVE {
            let rel = abs / want.abs();
            if rel > w.rel.0 {
                w.rel = (rel, x);
            }
            let u = ulps(got, want as f32);
            if u > w.ulps.0 {
                w.ulps = (u, x);
            }
        }
    }
    w
}

fn report(name: &str, w: &Worst) {
    eprintln!(
        "{name:8} max abs {:.3e} (x = {:e}), max rel {:.3e} (x = {:e}), max {} ulp (x = {:e})",
        w.abs.0, w.abs.1, w.rel.0, w.rel.1, w.ulps.0, w.ulps.1
    );
}

#[test]
fn tanh_accuracy() {
    let xs = sweep(-20.0, 20.0, 4_000_000);
    let w = worst(&xs, fastmath::tanh, f64::tanh);
    report("tanh", &w);
    assert!(
        w.abs.0 <= 2e-7,
        "tanh abs error {:e} at {:e}",
        w.abs.0,
        w.abs.1
    );
    assert!(w.ulps.0 <= 2, "tanh: {} ulp at {:e}", w.ulps.0, w.ulps.1);
}

#[test]
fn exp_accuracy() {
    // Normal results: [ln(MIN_POSITIVE), ln(MAX)] ≈ [-87.34, 88.72]; beyond, down to -104 and up to 89.
    let xs = sweep(-104.0, 89.0, 4_000_000);
    let w = worst(&xs, fastmath::exp, f64::exp);
    report("exp", &w);
    assert!(
        w.rel.0 <= 2.5e-7,
        "exp rel error {:e} at {:e}",
        w.rel.0,
        w.rel.1
    );
    // Subnormal results: within one subnormal step (1.4e-45) of the exact value.
    let sub = worst(&sweep(-104.0, -87.0, 200_000), fastmath::exp, f64::exp);
    assert!(
        sub.abs.0 <= 1.5e-45,
        "exp subnormal abs error {:e}",
        sub.abs.0
    );
}

#[test]
fn exp_m1_accuracy() {
    let xs = sweep(-30.0, 89.0, 4_000_000);
    let w = worst(&xs, fastmath::exp_m1, f64::exp_m1);
    report("exp_m1", &w);
    assert!(
        w.rel.0 <= 2.5e-7,
        "exp_m1 rel error {:e} at {:e}",
        w.rel.0,
        w.rel.1
    );
}

#[test]
fn sigmoid_accuracy() {
    let sig = |x: f64| {
        if x >= 0.0 {
            1.0 / (1.0 + (-x).exp())
        } else {
            x.exp() / (1.0 + x.exp())
        }
    };
    let xs = sweep(-104.0, 30.0, 4_000_000);
    let w = worst(&xs, fastmath::sigmoid, sig);
    report("sigmoid", &w);
    assert!(
        w.rel.0 <= 2.5e-7,
        "sigmoid rel error {:e} at {:e}",
        w.rel.0,
        w.rel.1
    );
    assert!(
        w.abs.0 <= 1.2e-7,
        "sigmoid abs error {:e} at {:e}",
        w.abs.0,
        w.abs.1
    );
}

/// Bitwise equality that treats every NaN as equal.
fn same(a: f32, b: f32) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

#[test]
fn special_values() {
    let (inf, nan) = (f32::INFINITY, f32::NAN);
    let tiny = f32::from_bits(1); // smallest subnormal
    for (x, want) in [
        (0.0, 0.0),
        (-0.0, -0.0),
        (inf, 1.0),
        (-inf, -1.0),
        (9.1, 1.0),
        (-10.0, -1.0),
        (f32::MAX, 1.0),
        (f32::MIN, -1.0),
        (tiny, tiny),
        (-tiny, -tiny),
        (f32::MIN_POSITIVE, f32::MIN_POSITIVE),
        (1e-20, 1e-20),
    ] {
        assert!(
            same(fastmath::tanh(x), want),
            "tanh({x:e}) = {:e}",
            fastmath::tanh(x)
        );
    }
    assert!(fastmath::tanh(nan).is_nan() && fastmath::tanh(-nan).is_nan());

    for (x, want) in [
        (0.0, 1.0),
        (-0.0, 1.0),
        (inf, inf),
        (-inf, 0.0),
        (89.0, inf),
        (f32::MAX, inf),
        (-104.0, 0.0),
        (f32::MIN, 0.0),
        (1.0, core::f32::consts::E),
    ] {
        assert!(
            same(fastmath::exp(x), want),
            "exp({x:e}) = {:e}",
            fastmath::exp(x)
        );
    }
    assert!(fastmath::exp(88.72).is_finite());
    assert!(fastmath::exp(nan).is_nan());

    for (x, want) in [
        (0.0, 0.0),
        (-0.0, -0.0),
        (inf, inf),
        (-inf, -1.0),
        (-18.0, -1.0),
        (f32::MIN, -1.0),
        (f32::MAX, inf),
        (tiny, tiny),
        (-tiny, -tiny),
        (1e-9, 1e-9),
    ] {
        assert!(
            same(fastmath::exp_m1(x), want),
            "exp_m1({x:e}) = {:e}",
            fastmath::exp_m1(x)
        );
    }
    assert!(fastmath::exp_m1(88.72).is_finite());
    assert!(fastmath::exp_m1(nan).is_nan());

    for (x, want) in [
        (0.0, 0.5),
        (-0.0, 0.5),
        (inf, 1.0),
        (-inf, 0.0),
        (f32::MAX, 1.0),
        (f32::MIN, 0.0),
        (20.0, 1.0),
    ] {
        assert!(
            same(fastmath::sigmoid(x), want),
            "sigmoid({x:e}) = {:e}",
            fastmath::sigmoid(x)
        );
    }
    assert!(fastmath::sigmoid(nan).is_nan());
    // Symmetry σ(x) + σ(-x) = 1 up to rounding.
    for x in [0.1f32, 1.0, 3.0, 10.0] {
        assert!((fastmath::sigmoid(x) + fastmath::sigmoid(-x) - 1.0).abs() <= 1.2e-7);
    }
}

/// Inputs for the slice tests: a sweep plus special values, at a length that is no multiple of any vector
/// width, so the vector body and the scalar remainder are both exercised.
fn slice_inputs() -> Vec<f32> {
    let mut xs: Vec<f32> = (0..100_003)
        .map(|i| (i as f32 * 0.618_034).fract() * 240.0 - 120.0)
        .collect();
    xs.extend([
        0.0,
        -0.0,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
        f32::MAX,
        f32::MIN,
        f32::from_bits(1),
        1e-9,
        -1e-9,
    ]);
    xs
}

#[test]
fn slices_agree_with_scalar_functions_bitwise() {
    let xs = slice_inputs();
    type Case = (&'static str, fn(&mut [f32]), fn(f32) -> f32);
    let cases: [Case; 4] = [
        ("tanh", fastmath::tanh_slice, fastmath::tanh),
        ("sigmoid", fastmath::sigmoid_slice, fastmath::sigmoid),
        ("exp", fastmath::exp_slice, fastmath::exp),
        ("exp_m1", fastmath::exp_m1_slice, fastmath::exp_m1),
    ];
    for (name, slice_fn, scalar_fn) in cases {
        let mut v = xs.clone();
        slice_fn(&mut v);
        for (&x, &y) in xs.iter().zip(&v) {
            assert!(
                same(y, scalar_fn(x)),
                "{name}({x:e}): slice {y:e}, scalar {:e}",
                scalar_fn(x)
            );
        }
    }
    let mut v = xs.clone();
    fastmath::elu_slice(&mut v, 1.5);
    for (&x, &y) in xs.iter().zip(&v) {
        assert!(same(y, fastmath::elu(x, 1.5)));
    }
    // Through the Scalar trait.
    let mut v = xs.clone();
    <f32 as Scalar>::tanh_slice(&mut v);
    for (&x, &y) in xs.iter().zip(&v) {
        assert!(same(y, <f32 as Scalar>::tanh(x)));
    }
    let mut v = xs.clone();
    <f32 as Scalar>::sigmoid_slice(&mut v);
    for (&x, &y) in xs.iter().zip(&v) {
        assert!(same(y, <f32 as Scalar>::sigmoid(x)));
    }
}

#[test]
fn f64_keeps_libm() {
    let xs: Vec<f64> = slice_inputs().iter().map(|&x| x as f64 * 0.1).collect();
    let mut t = xs.clone();
    f64::tanh_slice(&mut t);
    let mut s = xs.clone();
    f64::sigmoid_slice(&mut s);
    let mut e = xs.clone();
    f64::elu_slice(&mut e, 1.0);
    for (i, &x) in xs.iter().enumerate() {
        assert!(t[i].to_bits() == x.tanh().to_bits() || x.is_nan());
        assert!(s[i].to_bits() == Scalar::sigmoid(x).to_bits() || x.is_nan());
        let elu = if x > 0.0 { x } else { x.exp_m1() };
        assert!(e[i].to_bits() == elu.to_bits() || x.is_nan());
    }
}

/// The activations give the same values whether they get contiguous column slices or a strided view.
#[test]
fn activations_contiguous_and_strided_agree() {
    let x = Mat::<f32>::from_fn(37, 9, |i, j| ((i * 9 + j) as f32 * 0.731).sin() * 6.0);
    let dy = Mat::<f32>::from_fn(37, 9, |i, j| ((i + 3 * j) as f32 * 0.37).cos());
    for act in [
        Activation::Identity,
        Activation::Tanh,
        Activation::Relu,
        Activation::Elu { alpha: 0.7 },
    ] {
        // Contiguous.
        let mut y = Mat::<f32>::zeros(37, 9);
        act.forward(x.as_ref(), y.as_mut());
        // Strided: the transpose of a row-major copy is a column-major view with row stride ≠ 1.
        let xt = x.transpose().to_owned();
        let mut yt = Mat::<f32>::zeros(9, 37);
        act.forward(xt.transpose(), yt.as_mut().transpose_mut());
        for i in 0..37 {
            for j in 0..9 {
                assert_eq!(y[(i, j)].to_bits(), yt[(j, i)].to_bits(), "{act:?} forward");
                assert_eq!(
                    y[(i, j)].to_bits(),
                    act.apply(x[(i, j)]).to_bits(),
                    "{act:?} apply"
                );
            }
        }
        // Backward, replace and add, contiguous vs strided.
        let mut dx = Mat::<f32>::zeros(37, 9);
        act.backward(y.as_ref(), dy.as_ref(), InputGrad::Write(dx.as_mut()));
        act.backward(y.as_ref(), dy.as_ref(), InputGrad::Add(dx.as_mut()));
        let mut dxt = Mat::<f32>::zeros(9, 37);
        let (yt_ref, dyt) = (y.transpose().to_owned(), dy.transpose().to_owned());
        act.backward(
            yt_ref.transpose(),
            dyt.transpose(),
            InputGrad::Write(dxt.as_mut().transpose_mut()),
        );
        act.backward(
            yt_ref.transpose(),
            dyt.transpose(),
            InputGrad::Add(dxt.as_mut().transpose_mut()),
        );
        let mut g = dy.clone();
        act.backward_in_place(y.as_ref(), g.as_mut());
        for i in 0..37 {
            for j in 0..9 {
                let want = dy[(i, j)] * act.derivative_from_output(y[(i, j)]);
                assert_eq!(
                    g[(i, j)].to_bits(),
                    want.to_bits(),
                    "{act:?} backward_in_place"
                );
                assert_eq!(
                    dx[(i, j)].to_bits(),
                    (want + want).to_bits(),
                    "{act:?} backward"
                );
                assert_eq!(
                    dxt[(j, i)].to_bits(),
                    (want + want).to_bits(),
                    "{act:?} strided backward"
                );
            }
        }
    }
}
