//! Finite-difference checks (f64) of every hand-written backward pass, w.r.t. inputs and parameters, with the
//! random linear loss L = Σ c ⊙ y (so dL/dy = c).

use crate::nn_common;

use std::sync::Arc;

use coordigraph::nn::gradcheck::{
    check_input, check_params, weighted_sum, GradCheck, GradCheckReport,
};
use coordigraph::nn::{
    init, Activation, Gru, GruWorkspace, InputGrad, LayerNorm, LayerNormWorkspace, Linear, Mlp,
    MlpConfig, MlpWorkspace, ParamBuf, ParamLayout,
};
use faer::{Mat, MatRef, Par};
use nn_common::{gaussian_away_from_zero, max_abs_diff, randomize};

const SEQ: Par = Par::Seq;

fn opts() -> GradCheck {
    GradCheck::default()
}

/// Prints the report (visible with `--nocapture`) and fails the test unless it passed.
trait PipeOk {
    fn pipe_ok(self, what: &str);
}

impl PipeOk for GradCheckReport {
    #[track_caller]
    fn pipe_ok(self, what: &str) {
        eprintln!("{what}: {self}");
        self.assert_ok(what);
    }
}

fn check_linear(batch: usize, input: usize, output: usize, bias: bool, seed: u64) {
    let mut layout = ParamLayout::new();
    let lin = if bias {
        Linear::new(&mut layout, "lin", input, output)
    } else {
        Linear::new_no_bias(&mut layout, "lin", input, output)
    };
    let layout = Arc::new(layout);
    let mut rng = init::rng(seed);
    let mut params = ParamBuf::<f64>::zeros(&layout);
    randomize(&mut params, 0.7, &mut rng);
    let x = init::gaussian::<f64>(batch, input, 1.0, &mut rng);
    let c = init::gaussian::<f64>(batch, output, 1.0, &mut rng);
    let loss = |p: &ParamBuf<f64>, x: MatRef<'_, f64>| {
        let mut y = Mat::<f64>::zeros(batch, output);
        lin.forward(p, x, y.as_mut(), SEQ);
        weighted_sum(c.as_ref(), y.as_ref())
    };

    let mut grads = params.zeros_like();
    let mut dx = Mat::<f64>::zeros(batch, input);
    lin.backward(
        &params,
        &mut grads,
        x.as_ref(),
        c.as_ref(),
        InputGrad::Write(dx.as_mut()),
        SEQ,
    );
    check_params(&mut params, &grads, opts(), |p| loss(p, x.as_ref())).pipe_ok("Linear params");
    check_input(&mut x.clone(), dx.as_ref(), "x", opts(), |x| {
        loss(&params, x)
    })
    .pipe_ok("Linear input");
}

#[test]
fn linear_gradients() {
    check_linear(5, 4, 3, true, 1);
    check_linear(1, 7, 2, true, 2);
    check_linear(6, 3, 5, false, 3);
}

#[test]
fn linear_accumulates_parameter_and_input_gradients() {
    let mut layout = ParamLayout::new();
    let lin = Linear::new(&mut layout, "lin", 3, 2);
    let layout = Arc::new(layout);
    let mut rng = init::rng(4);
    let mut params = ParamBuf::<f64>::zeros(&layout);
    randomize(&mut params, 1.0, &mut rng);
    let x = init::gaussian::<f64>(4, 3, 1.0, &mut rng);
    let dy = init::gaussian::<f64>(4, 2, 1.0, &mut rng);

    let mut once = params.zeros_like();
    let mut dx_once = Mat::<f64>::zeros(4, 3);
    lin.backward(
        &params,
        &mut once,
        x.as_ref(),
        dy.as_ref(),
        InputGrad::Write(dx_once.as_mut()),
        SEQ,
    );

    let mut twice = params.zeros_like();
    let mut dx_twice = Mat::<f64>::from_fn(4, 3, |_, _| 123.0); // Write must ignore old contents
    lin.backward(
        &params,
        &mut twice,
        x.as_ref(),
        dy.as_ref(),
        InputGrad::Write(dx_twice.as_mut()),
        SEQ,
    );
    lin.backward(
        &params,
        &mut twice,
        x.as_ref(),
        dy.as_ref(),
        InputGrad::Add(dx_twice.as_mut()),
        SEQ,
    );

    for (a, b) in once.as_slice().iter().zip(twice.as_slice()) {
        assert!((2.0 * a - b).abs() < 1e-12);
    }
    let doubled = Mat::<f64>::from_fn(4, 3, |i, j| 2.0 * dx_once[(i, j)]);
    assert!(max_abs_diff(doubled.as_ref(), dx_twice.as_ref()) < 1e-12);
}

#[test]
fn linear_accepts_strided_views_and_matches_per_row() {
    // A row-major input (a transposed view) and a sub-block output must give the same result as dense ones.
    let mut layout = ParamLayout::new();
    let lin = Linear::new(&mut layout, "lin", 4, 3);
    let layout = Arc::new(layout);
    let mut rng = init::rng(5);
    let mut params = ParamBuf::<f64>::zeros(&layout);
    randomize(&mut params, 1.0, &mut rng);
    let xt = init::gaussian::<f64>(4, 6, 1.0, &mut rng);
    let x = xt.transpose();

    let mut big = Mat::<f64>::zeros(10, 5);
    lin.forward(&params, x, big.as_mut().submatrix_mut(2, 1, 6, 3), SEQ);
    let y = big.as_ref().submatrix(2, 1, 6, 3);
    for i in 0..6 {
        let mut yi = Mat::<f64>::zeros(1, 3);
        lin.forward(&params, x.subrows(i, 1), yi.as_mut(), SEQ);
        assert!(max_abs_diff(yi.as_ref(), y.subrows(i, 1)) < 1e-12);
        // y_i = x_i W + b, by hand.
        for j in 0..3 {
            let mut s = params.view(lin.bias().unwrap())[(0, j)];
            for k in 0..4 {
                s += x[(i, k)] * params.view(lin.weight())[(k, j)];
            }
            assert!((s - y[(i, j)]).abs() < 1e-12);
        }
    }
}

fn check_activation(act: Activation, seed: u64) {
    let mut rng = init::rng(seed);
    let (b, n) = (5, 4);
    let x = gaussian_away_from_zero(b, n, 0.05, &mut rng);
    let c = init::gaussian::<f64>(b, n, 1.0, &mut rng);
    let loss = |x: MatRef<'_, f64>| {
        let mut y = Mat::<f64>::zeros(b, n);
        act.forward(x, y.as_mut());
        weighted_sum(c.as_ref(), y.as_ref())
    };
    let mut y = Mat::<f64>::zeros(b, n);
    act.forward(x.as_ref(), y.as_mut());
    let mut dx = Mat::<f64>::zeros(b, n);
    act.backward(y.as_ref(), c.as_ref(), InputGrad::Write(dx.as_mut()));
    check_input(&mut x.clone(), dx.as_ref(), "x", opts(), loss).pipe_ok(&format!("{act:?}"));

    // The in-place variants agree with the out-of-place ones.
    let mut y2 = x.clone();
    act.forward_in_place(y2.as_mut());
    assert_eq!(max_abs_diff(y.as_ref(), y2.as_ref()), 0.0);
    let mut g = c.clone();
    act.backward_in_place(y.as_ref(), g.as_mut());
    assert_eq!(max_abs_diff(g.as_ref(), dx.as_ref()), 0.0);
}

#[test]
fn activation_gradients() {
    check_activation(Activation::Identity, 10);
    check_activation(Activation::Tanh, 11);
    check_activation(Activation::Relu, 12);
    check_activation(Activation::ELU, 13);
    check_activation(Activation::Elu { alpha: 0.3 }, 14);
}

#[test]
fn activation_values() {
    assert_eq!(Activation::Relu.apply(-2.0f64), 0.0);
    assert_eq!(Activation::Relu.apply(2.0f64), 2.0);
    assert!((Activation::ELU.apply(-1.0f64) - (1.0f64.exp().recip() - 1.0)).abs() < 1e-15);
    assert!(
        (Activation::Elu { alpha: 2.0 }.apply(-1.0f64) - 2.0 * (1.0f64.exp().recip() - 1.0)).abs()
            < 1e-15
    );
    assert_eq!(Activation::Tanh.apply(0.5f32), 0.5f32.tanh());
}

fn check_mlp(config: MlpConfig, batch: usize, seed: u64) {
    let mut layout = ParamLayout::new();
    let mlp = Mlp::new(&mut layout, "mlp", &config);
    let layout = Arc::new(layout);
    let mut rng = init::rng(seed);
    let mut params = ParamBuf::<f64>::zeros(&layout);
    randomize(&mut params, 0.6, &mut rng);
    let x = init::gaussian::<f64>(batch, config.input, 1.0, &mut rng);
    let c = init::gaussian::<f64>(batch, config.output, 1.0, &mut rng);
    // A workspace smaller than the batch: the first forward grows it.
    let mut ws = MlpWorkspace::new(&mlp, 1);
    let mut loss = |p: &ParamBuf<f64>, x: MatRef<'_, f64>| {
        let y = mlp.forward(p, &mut ws, x, SEQ);
        weighted_sum(c.as_ref(), y)
    };
    loss(&params, x.as_ref());

    let mut ws = MlpWorkspace::new(&mlp, batch);
    mlp.forward(&params, &mut ws, x.as_ref(), SEQ);
    let mut grads = params.zeros_like();
    let mut dx = Mat::<f64>::zeros(batch, config.input);
    mlp.backward(
        &params,
        &mut grads,
        &mut ws,
        x.as_ref(),
        c.as_ref(),
        InputGrad::Write(dx.as_mut()),
        SEQ,
    );
    let what = format!("Mlp {:?} → {:?}", config.hidden, config.activation);
    check_params(&mut params, &grads, opts(), |p| loss(p, x.as_ref())).pipe_ok(&what);
    check_input(&mut x.clone(), dx.as_ref(), "x", opts(), |x| {
        loss(&params, x)
    })
    .pipe_ok(&what);

    // Skipping dx leaves parameter gradients unchanged.
    let mut grads_skip = params.zeros_like();
    mlp.forward(&params, &mut ws, x.as_ref(), SEQ);
    mlp.backward(
        &params,
        &mut grads_skip,
        &mut ws,
        x.as_ref(),
        c.as_ref(),
        InputGrad::Skip,
        SEQ,
    );
    assert_eq!(grads_skip.as_slice(), grads.as_slice());
}

#[test]
fn mlp_gradients() {
    check_mlp(MlpConfig::new(3, &[5, 7], 2), 4, 20);
    check_mlp(
        MlpConfig::new(4, &[6], 3).with_activation(Activation::Relu),
        6,
        21,
    );
    check_mlp(
        MlpConfig::new(3, &[4, 4], 2)
            .with_activation(Activation::ELU)
            .with_output_activation(Activation::Tanh),
        5,
        22,
    );
    check_mlp(
        MlpConfig::new(5, &[], 3).with_output_activation(Activation::ELU),
        3,
        23,
    );
    // Narrow → wide → narrow exercises the ping-pong buffers at differing widths.
    check_mlp(MlpConfig::new(2, &[9, 3, 8], 1), 3, 24);
}

#[test]
fn mlp_shared_weights_accumulate() {
    // The same MLP applied to two inputs (two workspaces), summed: gradients must be those of the sum, and the
    // two input gradients can be accumulated into one buffer.
    let config = MlpConfig::new(3, &[4], 2);
    let mut layout = ParamLayout::new();
    let mlp = Mlp::new(&mut layout, "shared", &config);
    let layout = Arc::new(layout);
    let mut rng = init::rng(30);
    let mut params = ParamBuf::<f64>::zeros(&layout);
    randomize(&mut params, 0.8, &mut rng);
    let x = init::gaussian::<f64>(3, 3, 1.0, &mut rng);
    let c1 = init::gaussian::<f64>(3, 2, 1.0, &mut rng);
    let c2 = init::gaussian::<f64>(3, 2, 1.0, &mut rng);
    let (mut ws1, mut ws2) = (MlpWorkspace::new(&mlp, 3), MlpWorkspace::new(&mlp, 3));
    // L = Σ c1 ⊙ f(x) + Σ c2 ⊙ f(2x)
    let x2 = Mat::<f64>::from_fn(3, 3, |i, j| 2.0 * x[(i, j)]);
    let mut loss = |p: &ParamBuf<f64>, x: MatRef<'_, f64>| {
        let xx = Mat::<f64>::from_fn(3, 3, |i, j| 2.0 * x[(i, j)]);
        let a = weighted_sum(c1.as_ref(), mlp.forward(p, &mut ws1, x, SEQ));
        a + weighted_sum(c2.as_ref(), mlp.forward(p, &mut ws2, xx.as_ref(), SEQ))
    };
    loss(&params, x.as_ref());
    let (mut ws1, mut ws2) = (MlpWorkspace::new(&mlp, 3), MlpWorkspace::new(&mlp, 3));
    mlp.forward(&params, &mut ws1, x.as_ref(), SEQ);
    mlp.forward(&params, &mut ws2, x2.as_ref(), SEQ);
    let mut grads = params.zeros_like();
    let mut dx = Mat::<f64>::zeros(3, 3);
    let mut dx2 = Mat::<f64>::zeros(3, 3);
    mlp.backward(
        &params,
        &mut grads,
        &mut ws1,
        x.as_ref(),
        c1.as_ref(),
        InputGrad::Write(dx.as_mut()),
        SEQ,
    );
    mlp.backward(
        &params,
        &mut grads,
        &mut ws2,
        x2.as_ref(),
        c2.as_ref(),
        InputGrad::Write(dx2.as_mut()),
        SEQ,
    );
    // dL/dx = dx + 2 dx2
    let total = Mat::<f64>::from_fn(3, 3, |i, j| dx[(i, j)] + 2.0 * dx2[(i, j)]);
    check_params(&mut params, &grads, opts(), |p| loss(p, x.as_ref())).pipe_ok("shared Mlp params");
    check_input(&mut x.clone(), total.as_ref(), "x", opts(), |x| {
        loss(&params, x)
    })
    .pipe_ok("shared Mlp input");
}

/// A GRU with random parameters and random `x` (`batch × input`), `h` and loss weights `c` (`batch × hidden`).
fn gru_setup(
    batch: usize,
    input: usize,
    hidden: usize,
    seed: u64,
) -> (Gru, ParamBuf<f64>, Mat<f64>, Mat<f64>, Mat<f64>) {
    let mut layout = ParamLayout::new();
    let gru = Gru::new(&mut layout, "gru", input, hidden);
    let layout = Arc::new(layout);
    let mut rng = init::rng(seed);
    let mut params = ParamBuf::<f64>::zeros(&layout);
    randomize(&mut params, 0.6, &mut rng);
    let x = init::gaussian::<f64>(batch, input, 1.0, &mut rng);
    let h = init::gaussian::<f64>(batch, hidden, 0.8, &mut rng);
    let c = init::gaussian::<f64>(batch, hidden, 1.0, &mut rng);
    (gru, params, x, h, c)
}

/// One GRU step forward and back from `dh_new`: `h'`, the parameter gradients, dL/dx and dL/dh.
fn gru_step(
    gru: &Gru,
    params: &ParamBuf<f64>,
    x: MatRef<'_, f64>,
    h: MatRef<'_, f64>,
    dh_new: MatRef<'_, f64>,
) -> (Mat<f64>, ParamBuf<f64>, Mat<f64>, Mat<f64>) {
    let batch = x.nrows();
    let mut ws = GruWorkspace::new(gru, batch);
    let out = gru.forward(params, &mut ws, x, h, SEQ).to_owned();
    let mut grads = params.zeros_like();
    let mut dx = Mat::<f64>::zeros(batch, gru.input());
    let mut dh = Mat::<f64>::zeros(batch, gru.hidden());
    gru.backward(
        params,
        &mut grads,
        &mut ws,
        x,
        h,
        dh_new,
        InputGrad::Write(dx.as_mut()),
        InputGrad::Write(dh.as_mut()),
        SEQ,
    );
    (out, grads, dx, dh)
}

fn check_gru(batch: usize, input: usize, hidden: usize, seed: u64) {
    let (gru, mut params, x, h, c) = gru_setup(batch, input, hidden, seed);
    let mut ws = GruWorkspace::new(&gru, batch);
    let mut loss = |p: &ParamBuf<f64>, x: MatRef<'_, f64>, h: MatRef<'_, f64>| {
        weighted_sum(c.as_ref(), gru.forward(p, &mut ws, x, h, SEQ))
    };
    loss(&params, x.as_ref(), h.as_ref());

    let (_, grads, dx, dh) = gru_step(&gru, &params, x.as_ref(), h.as_ref(), c.as_ref());
    check_params(&mut params, &grads, opts(), |p| {
        loss(p, x.as_ref(), h.as_ref())
    })
    .pipe_ok("Gru params");
    check_input(&mut x.clone(), dx.as_ref(), "x", opts(), |x| {
        loss(&params, x, h.as_ref())
    })
    .pipe_ok("Gru input");
    check_input(&mut h.clone(), dh.as_ref(), "h", opts(), |h| {
        loss(&params, x.as_ref(), h)
    })
    .pipe_ok("Gru hidden");
}

#[test]
fn gru_gradients() {
    check_gru(4, 3, 5, 40);
    check_gru(1, 6, 2, 41);
    check_gru(7, 2, 3, 42);
}

#[test]
fn gru_strided_views_match_contiguous() {
    // h and dh' given as transposed (row-major) views take the copying path; outputs and every gradient must
    // equal the in-place path's bit for bit.
    let (gru, params, x, h, c) = gru_setup(5, 3, 4, 45);
    let (h_t, c_t) = (h.transpose().to_owned(), c.transpose().to_owned());
    let run = |h: MatRef<'_, f64>, dh_new: MatRef<'_, f64>| {
        let (out, grads, dx, dh) = gru_step(&gru, &params, x.as_ref(), h, dh_new);
        (out, dx, dh, grads.as_slice().to_vec())
    };
    let dense = run(h.as_ref(), c.as_ref());
    assert!(h_t.transpose().col(0).try_as_col_major().is_none());
    for (what, strided) in [
        ("strided h", run(h_t.transpose(), c.as_ref())),
        ("strided dh'", run(h.as_ref(), c_t.transpose())),
        ("both strided", run(h_t.transpose(), c_t.transpose())),
    ] {
        assert_eq!(dense.0, strided.0, "{what}: h'");
        assert_eq!(dense.1, strided.1, "{what}: dx");
        assert_eq!(dense.2, strided.2, "{what}: dh");
        let same = dense
            .3
            .iter()
            .zip(&strided.3)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "{what}: parameter gradients");
    }
}

#[test]
fn gru_matches_pytorch_equations() {
    // One row, computed by hand from the documented equations with PyTorch's [r | z | n] gate order.
    let (input, hidden) = (2, 3);
    let mut layout = ParamLayout::new();
    let gru = Gru::new(&mut layout, "gru", input, hidden);
    let layout = Arc::new(layout);
    let mut rng = init::rng(43);
    let mut params = ParamBuf::<f64>::zeros(&layout);
    randomize(&mut params, 0.5, &mut rng);
    let x = init::gaussian::<f64>(1, input, 1.0, &mut rng);
    let h = init::gaussian::<f64>(1, hidden, 1.0, &mut rng);
    let mut ws = GruWorkspace::new(&gru, 1);
    let out = gru
        .forward(&params, &mut ws, x.as_ref(), h.as_ref(), SEQ)
        .to_owned();
    let (wi, bi) = (
        params.view(gru.input_map().weight()),
        params.view(gru.input_map().bias().unwrap()),
    );
    let (wh, bh) = (
        params.view(gru.hidden_map().weight()),
        params.view(gru.hidden_map().bias().unwrap()),
    );
    let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
    let gi = |col: usize| bi[(0, col)] + (0..input).map(|k| x[(0, k)] * wi[(k, col)]).sum::<f64>();
    let gh = |col: usize| bh[(0, col)] + (0..hidden).map(|k| h[(0, k)] * wh[(k, col)]).sum::<f64>();
    for j in 0..hidden {
        let r = sig(gi(j) + gh(j));
        let z = sig(gi(hidden + j) + gh(hidden + j));
        let n = (gi(2 * hidden + j) + r * gh(2 * hidden + j)).tanh();
        let expect = (1.0 - z) * n + z * h[(0, j)];
        assert!((out[(0, j)] - expect).abs() < 1e-12, "h'[{j}]");
    }
}

#[test]
fn gru_unrolled_two_steps() {
    // h1 = GRU(x1, h0), h2 = GRU(x2, h1), L = Σ c1 ⊙ h1 + Σ c2 ⊙ h2: exercises dh accumulation (InputGrad::Add)
    // and shared-weight gradient accumulation across steps.
    let (b, input, hidden) = (3, 2, 4);
    let mut layout = ParamLayout::new();
    let gru = Gru::new(&mut layout, "gru", input, hidden);
    let layout = Arc::new(layout);
    let mut rng = init::rng(44);
    let mut params = ParamBuf::<f64>::zeros(&layout);
    randomize(&mut params, 0.6, &mut rng);
    let x1 = init::gaussian::<f64>(b, input, 1.0, &mut rng);
    let x2 = init::gaussian::<f64>(b, input, 1.0, &mut rng);
    let h0 = init::gaussian::<f64>(b, hidden, 1.0, &mut rng);
    let c1 = init::gaussian::<f64>(b, hidden, 1.0, &mut rng);
    let c2 = init::gaussian::<f64>(b, hidden, 1.0, &mut rng);
    let (mut w1, mut w2) = (GruWorkspace::new(&gru, b), GruWorkspace::new(&gru, b));
    let mut loss = |p: &ParamBuf<f64>, h0: MatRef<'_, f64>| {
        let h1 = gru.forward(p, &mut w1, x1.as_ref(), h0, SEQ);
        let l1 = weighted_sum(c1.as_ref(), h1);
        let h2 = gru.forward(p, &mut w2, x2.as_ref(), h1, SEQ);
        l1 + weighted_sum(c2.as_ref(), h2)
    };
    loss(&params, h0.as_ref());

    let (mut w1, mut w2) = (GruWorkspace::new(&gru, b), GruWorkspace::new(&gru, b));
    let h1 = gru
        .forward(&params, &mut w1, x1.as_ref(), h0.as_ref(), SEQ)
        .to_owned();
    gru.forward(&params, &mut w2, x2.as_ref(), h1.as_ref(), SEQ);
    let mut grads = params.zeros_like();
    // dL/dh1 = c1 + (through step 2)
    let mut dh1 = c1.clone();
    gru.backward(
        &params,
        &mut grads,
        &mut w2,
        x2.as_ref(),
        h1.as_ref(),
        c2.as_ref(),
        InputGrad::Skip,
        InputGrad::Add(dh1.as_mut()),
        SEQ,
    );
    let mut dh0 = Mat::<f64>::zeros(b, hidden);
    gru.backward(
        &params,
        &mut grads,
        &mut w1,
        x1.as_ref(),
        h0.as_ref(),
        dh1.as_ref(),
        InputGrad::Skip,
        InputGrad::Write(dh0.as_mut()),
        SEQ,
    );
    check_params(&mut params, &grads, opts(), |p| loss(p, h0.as_ref()))
        .pipe_ok("unrolled Gru params");
    check_input(&mut h0.clone(), dh0.as_ref(), "h0", opts(), |h| {
        loss(&params, h)
    })
    .pipe_ok("unrolled Gru h0");
}

#[test]
fn check_detects_wrong_gradients() {
    let config = MlpConfig::new(3, &[4], 2);
    let mut layout = ParamLayout::new();
    let mlp = Mlp::new(&mut layout, "mlp", &config);
    let layout = Arc::new(layout);
    let mut rng = init::rng(50);
    let mut params = ParamBuf::<f64>::zeros(&layout);
    randomize(&mut params, 0.7, &mut rng);
    let x = init::gaussian::<f64>(4, 3, 1.0, &mut rng);
    let c = init::gaussian::<f64>(4, 2, 1.0, &mut rng);
    let mut ws = MlpWorkspace::new(&mlp, 4);
    mlp.forward(&params, &mut ws, x.as_ref(), SEQ);
    let mut grads = params.zeros_like();
    let mut dx = Mat::<f64>::zeros(4, 3);
    mlp.backward(
        &params,
        &mut grads,
        &mut ws,
        x.as_ref(),
        c.as_ref(),
        InputGrad::Write(dx.as_mut()),
        SEQ,
    );
    let mut loss = |p: &ParamBuf<f64>, x: MatRef<'_, f64>| {
        weighted_sum(c.as_ref(), mlp.forward(p, &mut ws, x, SEQ))
    };

    // Correct gradients pass …
    assert!(check_params(&mut params, &grads, opts(), |p| loss(p, x.as_ref())).passed());

    // … a single wrong entry (off by 1e-4) fails and is named.
    let w1 = layout.find("mlp.l1.weight").unwrap();
    let mut wrong = grads.clone();
    wrong.view_mut(w1)[(2, 1)] += 1e-4;
    let report = check_params(&mut params, &wrong, opts(), |p| loss(p, x.as_ref()));
    assert!(!report.passed(), "{report}");
    assert_eq!(
        report.worst.as_ref().unwrap().label,
        "mlp.l1.weight[(2, 1)]"
    );
    let msg = std::panic::catch_unwind(|| report.assert_ok("deliberately wrong")).unwrap_err();
    let msg = msg.downcast_ref::<String>().unwrap();
    assert!(msg.contains("mlp.l1.weight[(2, 1)]"), "{msg}");

    // … a forgotten bias gradient (the classic bug) fails.
    let b0 = layout.find("mlp.l0.bias").unwrap();
    let mut no_bias = grads.clone();
    no_bias.slice_mut(b0).fill(0.0);
    let report = check_params(&mut params, &no_bias, opts(), |p| loss(p, x.as_ref()));
    assert!(!report.passed());
    assert!(report.worst.unwrap().label.starts_with("mlp.l0.bias"));

    // … and an input gradient with a wrong sign fails.
    let neg = Mat::<f64>::from_fn(4, 3, |i, j| -dx[(i, j)]);
    let report = check_input(&mut x.clone(), neg.as_ref(), "x", opts(), |x| {
        loss(&params, x)
    });
    assert!(!report.passed());

    // A NaN gradient never passes.
    let mut nan = grads.clone();
    nan.as_mut_slice()[0] = f64::NAN;
    assert!(!check_params(&mut params, &nan, opts(), |p| loss(p, x.as_ref())).passed());
}

#[test]
fn f32_forward_matches_f64() {
    let config = MlpConfig::new(6, &[32, 32], 4);
    let mut layout = ParamLayout::new();
    let mlp = Mlp::new(&mut layout, "mlp", &config);
    let layout = Arc::new(layout);
    let mut rng = init::rng(60);
    let mut p32 = ParamBuf::<f32>::zeros(&layout);
    mlp.init_orthogonal(&mut p32, 2f64.sqrt(), 1.0, &mut rng);
    let p64 = p32.cast::<f64>();
    let x64 = init::gaussian::<f64>(16, 6, 1.0, &mut rng);
    let x32 = Mat::<f32>::from_fn(16, 6, |i, j| x64[(i, j)] as f32);
    let mut ws32 = MlpWorkspace::new(&mlp, 16);
    let mut ws64 = MlpWorkspace::new(&mlp, 16);
    let y32 = mlp.forward(&p32, &mut ws32, x32.as_ref(), SEQ);
    let y64 = mlp.forward(&p64, &mut ws64, x64.as_ref(), SEQ);
    let y32 = Mat::<f64>::from_fn(16, 4, |i, j| y32[(i, j)] as f64);
    assert!(max_abs_diff(y32.as_ref(), y64) < 1e-5);
}

#[test]
fn rayon_matches_sequential() {
    let config = MlpConfig::new(17, &[64, 64], 8);
    let mut layout = ParamLayout::new();
    let mlp = Mlp::new(&mut layout, "mlp", &config);
    let layout = Arc::new(layout);
    let mut rng = init::rng(61);
    let mut params = ParamBuf::<f64>::zeros(&layout);
    randomize(&mut params, 0.3, &mut rng);
    let x = init::gaussian::<f64>(256, 17, 1.0, &mut rng);
    let dy = init::gaussian::<f64>(256, 8, 1.0, &mut rng);
    let run = |par: Par| {
        let mut ws = MlpWorkspace::new(&mlp, 256);
        let y = mlp.forward(&params, &mut ws, x.as_ref(), par).to_owned();
        let mut g = params.zeros_like();
        mlp.backward(
            &params,
            &mut g,
            &mut ws,
            x.as_ref(),
            dy.as_ref(),
            InputGrad::Skip,
            par,
        );
        (y, g)
    };
    let (y_seq, g_seq) = run(Par::Seq);
    let (y_par, g_par) = run(Par::rayon(2));
    assert!(max_abs_diff(y_seq.as_ref(), y_par.as_ref()) < 1e-10);
    for (a, b) in g_seq.as_slice().iter().zip(g_par.as_slice()) {
        assert!((a - b).abs() < 1e-9 * (1.0 + a.abs()));
    }
}

fn check_layer_norm(batch: usize, width: usize, seed: u64) {
    let mut layout = ParamLayout::new();
    let norm = LayerNorm::new(&mut layout, "norm", width);
    let layout = Arc::new(layout);
    let mut rng = init::rng(seed);
    let mut params = ParamBuf::<f64>::zeros(&layout);
    norm.init(&mut params);
    // γ near 1 and β near 0, perturbed so that neither gradient is trivially symmetric.
    let noise = init::gaussian::<f64>(params.len(), 1, 0.5, &mut rng);
    for (v, n) in params.as_mut_slice().iter_mut().zip(noise.col(0).iter()) {
        *v += n;
    }
    let x = init::gaussian::<f64>(batch, width, 1.5, &mut rng);
    let c = init::gaussian::<f64>(batch, width, 1.0, &mut rng);
    let loss = |p: &ParamBuf<f64>, x: MatRef<'_, f64>| {
        let mut ws = LayerNormWorkspace::new(&norm, 1);
        let mut y = Mat::<f64>::zeros(batch, width);
        norm.forward(p, &mut ws, x, y.as_mut());
        weighted_sum(c.as_ref(), y.as_ref())
    };

    let mut ws = LayerNormWorkspace::new(&norm, batch);
    let mut y = Mat::<f64>::zeros(batch, width);
    norm.forward(&params, &mut ws, x.as_ref(), y.as_mut());
    let mut grads = params.zeros_like();
    let mut dx = Mat::<f64>::zeros(batch, width);
    norm.backward(
        &params,
        &mut grads,
        &mut ws,
        c.as_ref(),
        InputGrad::Write(dx.as_mut()),
    );
    check_params(&mut params, &grads, opts(), |p| loss(p, x.as_ref())).pipe_ok("LayerNorm params");
    // dL/dx of a normalisation is a difference of near-equal terms: entries ~1e-6 carry ~1e-11 rounding, so
    // they are judged by absolute error below 1e-4.
    let input_opts = GradCheck {
        floor: 1e-4,
        ..opts()
    };
    check_input(&mut x.clone(), dx.as_ref(), "x", input_opts, |x| {
        loss(&params, x)
    })
    .pipe_ok("LayerNorm input");

    // In place: the same output and the same gradients; Add accumulates.
    let mut inplace = x.clone();
    norm.forward_in_place(&params, &mut ws, inplace.as_mut());
    assert_eq!(max_abs_diff(inplace.as_ref(), y.as_ref()), 0.0);
    let mut grads2 = params.zeros_like();
    let mut d = c.clone();
    norm.backward_in_place(&params, &mut grads2, &mut ws, d.as_mut());
    assert_eq!(max_abs_diff(d.as_ref(), dx.as_ref()), 0.0);
    assert_eq!(grads2.as_slice(), grads.as_slice());
    let mut acc = dx.clone();
    norm.backward(
        &params,
        &mut grads2,
        &mut ws,
        c.as_ref(),
        InputGrad::Add(acc.as_mut()),
    );
    for (a, b) in acc.as_ref().col_iter().zip(dx.as_ref().col_iter()) {
        for (a, b) in a.iter().zip(b.iter()) {
            assert!((a - 2.0 * b).abs() <= 1e-12 * b.abs().max(1.0));
        }
    }
}

#[test]
fn layer_norm_gradients() {
    check_layer_norm(4, 5, 60);
    check_layer_norm(1, 7, 61);
    check_layer_norm(9, 2, 62);
}

/// With γ = 1 and β = 0 every row comes out with mean 0 and variance `σ²/(σ² + ε)` (PyTorch's biased variance),
/// whatever its offset and scale; γ and β act per feature.
#[test]
fn layer_norm_values() {
    let (batch, width) = (3, 6);
    let mut layout = ParamLayout::new();
    let norm = LayerNorm::new(&mut layout, "norm", width);
    let layout = Arc::new(layout);
    let mut params = ParamBuf::<f64>::zeros(&layout);
    norm.init(&mut params);
    assert!(params.slice(norm.gain()).iter().all(|&g| g == 1.0));
    assert!(params.slice(norm.bias()).iter().all(|&b| b == 0.0));
    let mut rng = init::rng(63);
    let mut x = init::gaussian::<f64>(batch, width, 1.0, &mut rng);
    for r in 0..batch {
        for j in 0..width {
            x[(r, j)] = 10.0 * r as f64 + (1.0 + r as f64) * x[(r, j)];
        }
    }
    let mut ws = LayerNormWorkspace::new(&norm, batch);
    let mut y = Mat::<f64>::zeros(batch, width);
    norm.forward(&params, &mut ws, x.as_ref(), y.as_mut());
    for r in 0..batch {
        let row: Vec<f64> = (0..width).map(|j| x[(r, j)]).collect();
        let mu = row.iter().sum::<f64>() / width as f64;
        let var = row.iter().map(|v| (v - mu) * (v - mu)).sum::<f64>() / width as f64;
        for j in 0..width {
            let want = (x[(r, j)] - mu) / (var + 1e-5).sqrt();
            assert!((y[(r, j)] - want).abs() < 1e-12, "row {r}, col {j}");
        }
    }
    params
        .slice_mut(norm.gain())
        .copy_from_slice(&[1.0, 2.0, -1.0, 0.5, 0.0, 3.0]);
    params
        .slice_mut(norm.bias())
        .copy_from_slice(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
    let mut z = Mat::<f64>::zeros(batch, width);
    norm.forward(&params, &mut ws, x.as_ref(), z.as_mut());
    let (g, b) = (params.slice(norm.gain()), params.slice(norm.bias()));
    for r in 0..batch {
        for j in 0..width {
            assert!((z[(r, j)] - (g[j] * y[(r, j)] + b[j])).abs() < 1e-12);
        }
    }
    // f32 agrees with f64.
    let p32 = params.cast::<f32>();
    let x32 = x.as_ref().map(|&v| v as f32);
    let mut ws32 = LayerNormWorkspace::<f32>::new(&norm, batch);
    let mut z32 = Mat::<f32>::zeros(batch, width);
    norm.forward(&p32, &mut ws32, x32.as_ref(), z32.as_mut());
    for r in 0..batch {
        for j in 0..width {
            assert!((f64::from(z32[(r, j)]) - z[(r, j)]).abs() < 1e-4);
        }
    }
}
