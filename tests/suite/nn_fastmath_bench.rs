//! Timing of the f32 element-wise activations and of an MLP forward + backward pass.
//!
//! Ignored by default (timings mean nothing in a debug or loaded run). Run in release:
//!
//! ```text
//! cargo test --release --test suite nn_fastmath_bench:: -- --ignored --nocapture --test-threads 1
//! ```
//!
//! `reference_*` are the f32 functions `src/nn/scalar.rs` used before the vectorisable ones (one f64 libm `exp`
//! per element), kept here so that one run prints old and new side by side. The file uses only API that
//! existed before `nn::fastmath` apart from the one `fastmath::tanh_slice` line, so dropping that line lets
//! it run on an older checkout for the MLP before/after comparison.
//!
//! Measured on an AMD EPYC (Zen 1, 2 GHz, AVX2), alternating old and new builds, three runs each:
//!
//! | ns per element, 64×64 f32        | before | after |
//! |----------------------------------|-------:|------:|
//! | `Activation::Tanh` forward       | 10.0   | 1.7   |
//! | `Activation::ELU` forward        | 4.5    | 1.8   |
//! | `Scalar::sigmoid` element loop   | 8.2    | 2.15  |
//! | `Activation::Relu` forward       | 0.14   | 0.12  |
//!
//! | MLP 11→64→64→3 tanh, batch 64     | before | after  |
//! |-----------------------------------|-------:|-------:|
//! | forward                           | 100 µs | 35 µs  |
//! | forward + backward                | 141 µs | 75 µs  |
//!
//! `mlp_profile_loop` is the target for `perf record`: before, tanh (inlined into `Mlp::forward`, plus libm
//! `exp`) took ~56% of the samples and the GEMMs ~35%; after, the tanh kernel takes ~18% and the GEMMs ~60%.

use std::hint::black_box;
use std::sync::Arc;
use std::time::Instant;

use coordigraph::nn::fastmath;
use coordigraph::nn::{
    self, Activation, InputGrad, Mlp, MlpConfig, MlpWorkspace, ParamBuf, ParamLayout, Scalar,
};
use faer::{Mat, Par};

/// The previous f32 tanh: `1 - 2/(e^{2|x|} + 1)` through one f64 `exp`.
#[inline]
fn reference_tanh(x: f32) -> f32 {
    let a = x.abs();
    if a < 1e-4 {
        return x * (1.0 - x * x / 3.0);
    }
    if a > 10.0 {
        return 1f32.copysign(x);
    }
    let e = (2.0 * a as f64).exp();
    ((1.0 - 2.0 / (e + 1.0)) as f32).copysign(x)
}

/// The previous f32 `exp_m1` through one f64 `exp`.
#[inline]
fn reference_exp_m1(x: f32) -> f32 {
    if x.abs() < 1e-5 {
        return x * (1.0 + 0.5 * x);
    }
    ((x as f64).exp() - 1.0) as f32
}

/// Best of `rounds` timings of `reps` calls of `f`, in nanoseconds per call.
fn best_ns(rounds: usize, reps: usize, mut f: impl FnMut()) -> f64 {
    f();
    (0..rounds)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..reps {
                f();
            }
            t.elapsed().as_nanos() as f64 / reps as f64
        })
        .fold(f64::INFINITY, f64::min)
}

/// A 64×64 batch of pre-activations spread over [-4, 4] (the range a tanh layer actually sees).
fn batch() -> Mat<f32> {
    Mat::from_fn(64, 64, |i, j| {
        (((i * 64 + j) as f32 * 0.618_034).fract() - 0.5) * 8.0
    })
}

#[test]
#[ignore = "timing; run in release with --ignored --nocapture"]
fn activation_ns_per_element() {
    let x0 = batch();
    let n = (x0.nrows() * x0.ncols()) as f64;
    let mut buf = x0.clone();
    let (rounds, reps) = (15, 400);
    let slice_loop = |buf: &mut Mat<f32>, f: fn(f32) -> f32| {
        buf.copy_from(&x0);
        for j in 0..buf.ncols() {
            for v in buf.col_as_slice_mut(j) {
                *v = f(*v);
            }
        }
        black_box(&buf);
    };
    let copy = best_ns(rounds, reps, || {
        buf.copy_from(&x0);
        black_box(&buf);
    });
    let per = |t: f64| (t - copy).max(0.0) / n;

    let t_libm = best_ns(rounds, reps, || slice_loop(&mut buf, f32::tanh));
    let t_old = best_ns(rounds, reps, || slice_loop(&mut buf, reference_tanh));
    let t_scalar = best_ns(rounds, reps, || slice_loop(&mut buf, <f32 as Scalar>::tanh));
    let t_new = best_ns(rounds, reps, || {
        buf.copy_from(&x0);
        Activation::Tanh.forward_in_place(buf.as_mut());
        black_box(&buf);
    });
    let mut flat: Vec<f32> = (0..x0.ncols())
        .flat_map(|j| x0.col_as_slice(j).to_vec())
        .collect();
    let flat0 = flat.clone();
    let t_flat_copy = best_ns(rounds, reps, || {
        flat.copy_from_slice(&flat0);
        black_box(&flat);
    });
    let t_flat = best_ns(rounds, reps, || {
        flat.copy_from_slice(&flat0);
        fastmath::tanh_slice(&mut flat);
        black_box(&flat);
    });
    eprintln!("tanh, 64x64 f32 batch, ns/element:");
    eprintln!("  glibc tanhf                          {:6.2}", per(t_libm));
    eprintln!("  old (f64 exp per element)            {:6.2}", per(t_old));
    eprintln!(
        "  Scalar::tanh, element loop           {:6.2}",
        per(t_scalar)
    );
    eprintln!("  Activation::Tanh.forward_in_place    {:6.2}", per(t_new));
    eprintln!(
        "  fastmath::tanh_slice, one 4096 slice {:6.2}",
        (t_flat - t_flat_copy).max(0.0) / n
    );

    let elu_old = |x: f32| if x > 0.0 { x } else { reference_exp_m1(x) };
    let t_elu_old = best_ns(rounds, reps, || slice_loop(&mut buf, elu_old));
    let t_elu_new = best_ns(rounds, reps, || {
        buf.copy_from(&x0);
        Activation::ELU.forward_in_place(buf.as_mut());
        black_box(&buf);
    });
    eprintln!("ELU, ns/element:");
    eprintln!(
        "  old (f64 exp per element)            {:6.2}",
        per(t_elu_old)
    );
    eprintln!(
        "  Activation::ELU.forward_in_place     {:6.2}",
        per(t_elu_new)
    );

    let relu_old = |x: f32| if x > 0.0 { x } else { 0.0 };
    let t_relu_old = best_ns(rounds, reps, || slice_loop(&mut buf, relu_old));
    let t_relu_new = best_ns(rounds, reps, || {
        buf.copy_from(&x0);
        Activation::Relu.forward_in_place(buf.as_mut());
        black_box(&buf);
    });
    eprintln!("ReLU, ns/element:");
    eprintln!(
        "  element loop                         {:6.2}",
        per(t_relu_old)
    );
    eprintln!(
        "  Activation::Relu.forward_in_place    {:6.2}",
        per(t_relu_new)
    );

    let sig_old = |x: f32| {
        if x >= 0.0 {
            1.0 / (1.0 + (-x).exp())
        } else {
            let e = x.exp();
            e / (1.0 + e)
        }
    };
    let t_sig_old = best_ns(rounds, reps, || slice_loop(&mut buf, sig_old));
    let t_sig_new = best_ns(rounds, reps, || {
        slice_loop(&mut buf, <f32 as Scalar>::sigmoid)
    });
    eprintln!("sigmoid, ns/element:");
    eprintln!(
        "  old (two-branch, glibc expf)         {:6.2}",
        per(t_sig_old)
    );
    eprintln!(
        "  Scalar::sigmoid, element loop        {:6.2}",
        per(t_sig_new)
    );
}

/// CleanRL's actor shape for Hopper: 11 → 64 → 64 → 3, tanh hidden layers.
fn hopper_mlp() -> (Mlp, ParamBuf<f32>) {
    let mut layout = ParamLayout::new();
    let mlp = Mlp::new(&mut layout, "pi", &MlpConfig::new(11, &[64, 64], 3));
    let layout = Arc::new(layout);
    let mut params = ParamBuf::<f32>::zeros(&layout);
    mlp.init_orthogonal(&mut params, 2f64.sqrt(), 0.01, &mut nn::init::rng(3));
    (mlp, params)
}

fn mlp_step(
    mlp: &Mlp,
    params: &ParamBuf<f32>,
    grads: &mut ParamBuf<f32>,
    ws: &mut MlpWorkspace<f32>,
    x: &Mat<f32>,
    dy: &Mat<f32>,
) {
    mlp.forward(params, ws, x.as_ref(), Par::Seq);
    mlp.backward(
        params,
        grads,
        ws,
        x.as_ref(),
        dy.as_ref(),
        InputGrad::Skip,
        Par::Seq,
    );
    black_box(&grads);
}

#[test]
#[ignore = "timing; run in release with --ignored --nocapture"]
fn mlp_forward_backward() {
    let (mlp, params) = hopper_mlp();
    let mut grads = params.zeros_like();
    let mut ws = MlpWorkspace::new(&mlp, 64);
    let x = Mat::<f32>::from_fn(64, 11, |i, j| ((i * 11 + j) as f32 * 0.37).sin() * 2.0);
    let dy = Mat::<f32>::from_fn(64, 3, |i, j| ((i * 3 + j) as f32 * 0.11).cos() / 64.0);
    let t = best_ns(15, 2_000, || {
        mlp_step(&mlp, &params, &mut grads, &mut ws, &x, &dy)
    });
    let t_fwd = best_ns(15, 2_000, || {
        black_box(mlp.forward(&params, &mut ws, x.as_ref(), Par::Seq));
    });
    eprintln!("Mlp 11→64→64→3 tanh, batch 64, f32, Par::Seq:");
    eprintln!("  forward             {:7.2} µs", t_fwd / 1e3);
    eprintln!("  forward + backward  {:7.2} µs", t / 1e3);
}

/// A long run of the same MLP step for `perf record` (run with `-- --ignored mlp_profile_loop`).
#[test]
#[ignore = "profiling target"]
fn mlp_profile_loop() {
    let (mlp, params) = hopper_mlp();
    let mut grads = params.zeros_like();
    let mut ws = MlpWorkspace::new(&mlp, 64);
    let x = Mat::<f32>::from_fn(64, 11, |i, j| ((i * 11 + j) as f32 * 0.37).sin() * 2.0);
    let dy = Mat::<f32>::from_fn(64, 3, |i, j| ((i * 3 + j) as f32 * 0.11).cos() / 64.0);
    for _ in 0..200_000 {
        mlp_step(&mlp, &params, &mut grads, &mut ws, &x, &dy);
    }
}
