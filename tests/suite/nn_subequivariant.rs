//! The subequivariant layers (`nn::subequivariant`): f64 finite-difference checks of every backward pass, each
//! layer against a naive per-row computation, and the symmetry each one promises (rotations and reflections of
//! the coordinates).

use crate::nn_common;

use std::sync::Arc;

use coordigraph::nn::gradcheck::{check_input, check_params, weighted_sum, GradCheck};
use coordigraph::nn::subequivariant::{
    packed_index, AxisTorque, ChannelMix, EquivariantUpdate, EquivariantUpdateWorkspace,
    GramWorkspace, NormalizedGram,
};
use coordigraph::nn::{init, InputGrad, ParamBuf, ParamLayout};
use faer::{Mat, MatRef, Par};
use nn_common::{max_abs_diff, randomize};

const SEQ: Par = Par::Seq;

/// `y = M v` for every 3-vector of a `3·rows × c` stack.
fn transform(m: &[[f64; 3]; 3], stack: MatRef<'_, f64>) -> Mat<f64> {
    let rows = stack.nrows() / 3;
    Mat::from_fn(stack.nrows(), stack.ncols(), |i, c| {
        let (a, r) = (i / rows, i % rows);
        (0..3).map(|b| m[a][b] * stack[(b * rows + r, c)]).sum()
    })
}

/// A rotation about a random axis composed with a reflection: a generic element of O(3).
fn orthogonal_map(seed: u64) -> [[f64; 3]; 3] {
    let q = init::orthogonal::<f64>(3, 3, 1.0, &mut init::rng(seed));
    let mut m = [[0.0; 3]; 3];
    for (a, row) in m.iter_mut().enumerate() {
        for (b, v) in row.iter_mut().enumerate() {
            *v = q[(a, b)];
        }
    }
    m
}

fn mix_setup(seed: u64) -> (ChannelMix, Arc<ParamLayout>, ParamBuf<f64>) {
    let mut layout = ParamLayout::new();
    let mix = ChannelMix::new(&mut layout, "mix", 4, 6, 2);
    let layout = Arc::new(layout);
    let mut params = ParamBuf::zeros(&layout);
    randomize(&mut params, 0.8, &mut init::rng(seed));
    (mix, layout, params)
}

#[test]
fn channel_mix_appends_broadcast_globals_and_checks_gradients() {
    let (mix, layout, mut params) = mix_setup(1);
    assert_eq!(layout.entries().len(), 1, "bias-free: one weight only");
    assert_eq!(
        (mix.channels(), mix.out_channels(), mix.globals()),
        (4, 6, 2)
    );
    let (nodes, batch) = (3, 2);
    let rows = nodes * batch;
    let mut g = init::rng(2);
    let z = init::gaussian::<f64>(3 * rows, 4, 1.0, &mut g);
    let globals = init::gaussian::<f64>(3 * batch, 2, 1.0, &mut g);
    let mut zp = Mat::<f64>::zeros(3 * rows, 6);
    mix.forward(&params, z.as_ref(), globals.as_ref(), zp.as_mut(), SEQ);
    let w = params.view(mix.weight());
    for a in 0..3 {
        for n in 0..nodes {
            for b in 0..batch {
                let i = a * rows + n * batch + b;
                for j in 0..4 {
                    let naive: f64 = (0..4).map(|c| z[(i, c)] * w[(c, j)]).sum();
                    assert!((zp[(i, j)] - naive).abs() < 1e-12);
                }
                for q in 0..2 {
                    assert_eq!(zp[(i, 4 + q)], globals[(a * batch + b, q)]);
                }
            }
        }
    }

    let c = init::gaussian::<f64>(3 * rows, 6, 1.0, &mut g);
    let loss = |p: &ParamBuf<f64>, z: MatRef<'_, f64>| {
        let mut out = Mat::<f64>::zeros(3 * rows, 6);
        mix.forward(p, z, globals.as_ref(), out.as_mut(), SEQ);
        weighted_sum(c.as_ref(), out.as_ref())
    };
    let mut grads = params.zeros_like();
    let mut dz = Mat::<f64>::zeros(3 * rows, 4);
    mix.backward(
        &params,
        &mut grads,
        z.as_ref(),
        c.as_ref(),
        InputGrad::Write(dz.as_mut()),
        SEQ,
    );
    check_params(&mut params, &grads, GradCheck::default(), |p| {
        loss(p, z.as_ref())
    })
    .assert_ok("ChannelMix params");
    check_input(
        &mut z.clone(),
        dz.as_ref(),
        "z",
        GradCheck::default(),
        |z| loss(&params, z),
    )
    .assert_ok("ChannelMix input");
}

#[test]
fn channel_mix_is_equivariant() {
    let (mix, _, params) = mix_setup(3);
    let (rows, batch) = (8, 4);
    let mut g = init::rng(4);
    let z = init::gaussian::<f64>(3 * rows, 4, 1.0, &mut g);
    let globals = init::gaussian::<f64>(3 * batch, 2, 1.0, &mut g);
    let m = orthogonal_map(5);
    let mut plain = Mat::<f64>::zeros(3 * rows, 6);
    let mut moved = Mat::<f64>::zeros(3 * rows, 6);
    mix.forward(&params, z.as_ref(), globals.as_ref(), plain.as_mut(), SEQ);
    let (zm, gm) = (transform(&m, z.as_ref()), transform(&m, globals.as_ref()));
    mix.forward(&params, zm.as_ref(), gm.as_ref(), moved.as_mut(), SEQ);
    assert!(max_abs_diff(moved.as_ref(), transform(&m, plain.as_ref()).as_ref()) < 1e-12);
}

/// `Q_r` by the definition, one row at a time: the full k × k matrix, entry (i, j) at `i + j·k`.
fn naive_gram(zp: MatRef<'_, f64>, r: usize) -> Vec<f64> {
    let (rows, k) = (zp.nrows() / 3, zp.ncols());
    let mut p = vec![0.0; k * k];
    for j in 0..k {
        for i in 0..k {
            p[i + j * k] = (0..3)
                .map(|a| zp[(a * rows + r, i)] * zp[(a * rows + r, j)])
                .sum();
        }
    }
    let norm = p.iter().map(|v| v * v).sum::<f64>().sqrt();
    p.iter().map(|v| v / (norm + 1.0)).collect()
}

#[test]
fn gram_matches_definition_is_invariant_and_checks_gradients() {
    let (rows, k) = (5, 4);
    let gram = NormalizedGram::new(k);
    let packed = k * (k + 1) / 2;
    assert_eq!(gram.output(), packed);
    let order: Vec<(usize, usize)> = (0..k).flat_map(|j| (0..=j).map(move |i| (i, j))).collect();
    assert!(order
        .iter()
        .enumerate()
        .all(|(c, &(i, j))| packed_index(i, j) == c));
    let mut g = init::rng(6);
    let zp = init::gaussian::<f64>(3 * rows, k, 1.0, &mut g);
    let mut ws = GramWorkspace::new(2);
    let mut q = Mat::<f64>::zeros(rows, packed);
    gram.forward(zp.as_ref(), q.as_mut(), &mut ws);
    for r in 0..rows {
        let full = naive_gram(zp.as_ref(), r);
        for &(i, j) in &order {
            let v = q[(r, packed_index(i, j))];
            assert!(
                (v - full[i + j * k]).abs() < 1e-13,
                "row {r} entry ({i}, {j})"
            );
            assert!((v - full[j + i * k]).abs() < 1e-13, "symmetric");
        }
    }

    let m = orthogonal_map(7);
    let mut moved = Mat::<f64>::zeros(rows, packed);
    gram.forward(transform(&m, zp.as_ref()).as_ref(), moved.as_mut(), &mut ws);
    assert!(max_abs_diff(moved.as_ref(), q.as_ref()) < 1e-13);

    let c = init::gaussian::<f64>(rows, packed, 1.0, &mut g);
    gram.forward(zp.as_ref(), q.as_mut(), &mut ws);
    let mut dz = init::gaussian::<f64>(3 * rows, k, 1.0, &mut g);
    let before = dz.clone();
    gram.backward(
        zp.as_ref(),
        q.as_ref(),
        c.as_ref(),
        &mut ws,
        InputGrad::Add(dz.as_mut()),
    );
    let mut write = Mat::<f64>::zeros(3 * rows, k);
    gram.backward(
        zp.as_ref(),
        q.as_ref(),
        c.as_ref(),
        &mut ws,
        InputGrad::Write(write.as_mut()),
    );
    let added = Mat::<f64>::from_fn(3 * rows, k, |i, j| dz[(i, j)] - before[(i, j)]);
    assert!(
        max_abs_diff(added.as_ref(), write.as_ref()) < 1e-12,
        "Add and Write agree"
    );
    let mut ws_check = GramWorkspace::new(rows);
    check_input(
        &mut zp.clone(),
        write.as_ref(),
        "z_prime",
        GradCheck::default(),
        |z| {
            let mut out = Mat::<f64>::zeros(rows, packed);
            gram.forward(z, out.as_mut(), &mut ws_check);
            weighted_sum(c.as_ref(), out.as_ref())
        },
    )
    .assert_ok("NormalizedGram input");
}

#[test]
fn gram_of_a_zero_stack_is_zero_with_finite_gradients() {
    let (rows, k) = (3, 3);
    let gram = NormalizedGram::new(k);
    let zp = Mat::<f64>::zeros(3 * rows, k);
    let mut ws = GramWorkspace::new(rows);
    let mut q = Mat::<f64>::from_fn(rows, gram.output(), |_, _| 7.0);
    gram.forward(zp.as_ref(), q.as_mut(), &mut ws);
    assert!(q.as_ref().col_iter().all(|c| c.iter().all(|&v| v == 0.0)));
    let dq = Mat::<f64>::from_fn(rows, gram.output(), |i, j| (i + j) as f64);
    let mut dz = Mat::<f64>::zeros(3 * rows, k);
    gram.backward(
        zp.as_ref(),
        q.as_ref(),
        dq.as_ref(),
        &mut ws,
        InputGrad::Write(dz.as_mut()),
    );
    assert!(dz
        .as_ref()
        .col_iter()
        .all(|c| c.iter().all(|v| v.is_finite())));
}

fn update_setup(seed: u64) -> (EquivariantUpdate, ParamBuf<f64>) {
    let mut layout = ParamLayout::new();
    let update = EquivariantUpdate::new(&mut layout, "update", 5, 4, 3);
    let layout = Arc::new(layout);
    let mut params = ParamBuf::zeros(&layout);
    randomize(&mut params, 0.6, &mut init::rng(seed));
    (update, params)
}

#[test]
fn equivariant_update_matches_definition_and_checks_gradients() {
    let (update, mut params) = update_setup(8);
    let (rows, hidden, k, m) = (6, 5, 4, 3);
    let mut g = init::rng(9);
    let h = init::gaussian::<f64>(rows, hidden, 1.0, &mut g);
    let zp = init::gaussian::<f64>(3 * rows, k, 1.0, &mut g);
    let z = init::gaussian::<f64>(3 * rows, m, 1.0, &mut g);
    let mut ws = EquivariantUpdateWorkspace::new(&update, 2);
    let mut out = Mat::<f64>::zeros(3 * rows, m);
    update.forward(
        &params,
        &mut ws,
        h.as_ref(),
        zp.as_ref(),
        z.as_ref(),
        out.as_mut(),
        SEQ,
    );
    let (w, b) = (
        params.view(update.coefficient_map().weight()),
        params.view(update.coefficient_map().bias().unwrap()),
    );
    for r in 0..rows {
        // C_r[i, c] = (h_r W + b)[c·k + i]
        let coef = |i: usize, c: usize| {
            b[(0, c * k + i)]
                + (0..hidden)
                    .map(|t| h[(r, t)] * w[(t, c * k + i)])
                    .sum::<f64>()
        };
        for a in 0..3 {
            for c in 0..m {
                let i0 = a * rows + r;
                let naive = z[(i0, c)] + (0..k).map(|i| zp[(i0, i)] * coef(i, c)).sum::<f64>();
                assert!((out[(i0, c)] - naive).abs() < 1e-12);
            }
        }
    }

    let c = init::gaussian::<f64>(3 * rows, m, 1.0, &mut g);
    let loss = |p: &ParamBuf<f64>, h: MatRef<'_, f64>, zp: MatRef<'_, f64>, z: MatRef<'_, f64>| {
        let mut ws = EquivariantUpdateWorkspace::new(&update, rows);
        let mut out = Mat::<f64>::zeros(3 * rows, m);
        update.forward(p, &mut ws, h, zp, z, out.as_mut(), SEQ);
        weighted_sum(c.as_ref(), out.as_ref())
    };
    let mut grads = params.zeros_like();
    let mut dh = Mat::<f64>::zeros(rows, hidden);
    let mut dzp = Mat::<f64>::zeros(3 * rows, k);
    let mut dz = Mat::<f64>::zeros(3 * rows, m);
    update.backward(
        &params,
        &mut grads,
        &mut ws,
        h.as_ref(),
        zp.as_ref(),
        c.as_ref(),
        InputGrad::Write(dh.as_mut()),
        InputGrad::Write(dzp.as_mut()),
        InputGrad::Write(dz.as_mut()),
        SEQ,
    );
    let opts = GradCheck::default();
    check_params(&mut params, &grads, opts, |p| {
        loss(p, h.as_ref(), zp.as_ref(), z.as_ref())
    })
    .assert_ok("EquivariantUpdate params");
    check_input(&mut h.clone(), dh.as_ref(), "h", opts, |h| {
        loss(&params, h, zp.as_ref(), z.as_ref())
    })
    .assert_ok("EquivariantUpdate h");
    check_input(&mut zp.clone(), dzp.as_ref(), "z_prime", opts, |zp| {
        loss(&params, h.as_ref(), zp, z.as_ref())
    })
    .assert_ok("EquivariantUpdate z_prime");
    check_input(&mut z.clone(), dz.as_ref(), "z", opts, |z| {
        loss(&params, h.as_ref(), zp.as_ref(), z)
    })
    .assert_ok("EquivariantUpdate z");
}

#[test]
fn equivariant_update_is_equivariant() {
    let (update, params) = update_setup(10);
    let rows = 7;
    let mut g = init::rng(11);
    let h = init::gaussian::<f64>(rows, 5, 1.0, &mut g);
    let zp = init::gaussian::<f64>(3 * rows, 4, 1.0, &mut g);
    let z = init::gaussian::<f64>(3 * rows, 3, 1.0, &mut g);
    let mut ws = EquivariantUpdateWorkspace::new(&update, rows);
    let m = orthogonal_map(12);
    let mut plain = Mat::<f64>::zeros(3 * rows, 3);
    let mut moved = Mat::<f64>::zeros(3 * rows, 3);
    update.forward(
        &params,
        &mut ws,
        h.as_ref(),
        zp.as_ref(),
        z.as_ref(),
        plain.as_mut(),
        SEQ,
    );
    let (zpm, zm) = (transform(&m, zp.as_ref()), transform(&m, z.as_ref()));
    update.forward(
        &params,
        &mut ws,
        h.as_ref(),
        zpm.as_ref(),
        zm.as_ref(),
        moved.as_mut(),
        SEQ,
    );
    assert!(max_abs_diff(moved.as_ref(), transform(&m, plain.as_ref()).as_ref()) < 1e-12);
}

#[test]
fn axis_torque_is_the_dot_product_with_the_axis_and_checks_gradients() {
    let (total, k) = (7, 3);
    let rows = 2..6;
    let head = AxisTorque::new(k);
    let mut g = init::rng(13);
    let zp = init::gaussian::<f64>(3 * total, k, 1.0, &mut g);
    let axis = init::gaussian::<f64>(3 * total, 1, 1.0, &mut g);
    let w = init::gaussian::<f64>(rows.len(), k, 1.0, &mut g);
    let mut torque = Mat::<f64>::zeros(rows.len(), 1);
    head.forward(
        zp.as_ref(),
        axis.as_ref(),
        rows.clone(),
        w.as_ref(),
        torque.as_mut(),
    );
    for (t, r) in rows.clone().enumerate() {
        // u = Z'_r w_r, then ⟨u, axis_r⟩, written out.
        let u: Vec<f64> = (0..3)
            .map(|a| (0..k).map(|i| zp[(a * total + r, i)] * w[(t, i)]).sum())
            .collect();
        let dot: f64 = (0..3).map(|a| u[a] * axis[(a * total + r, 0)]).sum();
        assert!((torque[(t, 0)] - dot).abs() < 1e-13);
    }
    let m = orthogonal_map(14);
    let mut moved = Mat::<f64>::zeros(rows.len(), 1);
    let (zpm, axm) = (transform(&m, zp.as_ref()), transform(&m, axis.as_ref()));
    head.forward(
        zpm.as_ref(),
        axm.as_ref(),
        rows.clone(),
        w.as_ref(),
        moved.as_mut(),
    );
    assert!(
        max_abs_diff(moved.as_ref(), torque.as_ref()) < 1e-13,
        "invariant"
    );

    let c = init::gaussian::<f64>(rows.len(), 1, 1.0, &mut g);
    let loss = |zp: MatRef<'_, f64>, w: MatRef<'_, f64>| {
        let mut out = Mat::<f64>::zeros(rows.len(), 1);
        head.forward(zp, axis.as_ref(), rows.clone(), w, out.as_mut());
        weighted_sum(c.as_ref(), out.as_ref())
    };
    let mut dw = Mat::<f64>::zeros(rows.len(), k);
    let mut dzp = Mat::<f64>::from_fn(3 * total, k, |_, _| 5.0);
    head.backward(
        zp.as_ref(),
        axis.as_ref(),
        rows.clone(),
        w.as_ref(),
        c.as_ref(),
        InputGrad::Write(dw.as_mut()),
        InputGrad::Write(dzp.as_mut()),
    );
    for a in 0..3 {
        for r in (0..total).filter(|r| !rows.contains(r)) {
            assert!(
                (0..k).all(|i| dzp[(a * total + r, i)] == 0.0),
                "rows outside the range"
            );
        }
    }
    let opts = GradCheck::default();
    check_input(&mut zp.clone(), dzp.as_ref(), "z_prime", opts, |zp| {
        loss(zp, w.as_ref())
    })
    .assert_ok("AxisTorque z_prime");
    check_input(&mut w.clone(), dw.as_ref(), "w", opts, |w| {
        loss(zp.as_ref(), w)
    })
    .assert_ok("AxisTorque w");
}

/// `forward_raw` is `P = Z'ᵀZ'` itself, with the scales `1/(‖P‖_F + 1)` kept; `backward_raw` is checked on a loss
/// that reads both, `L = Σ c ⊙ vech(P) + Σ_r e_r s_r`, as `gram_norm: output` does.
#[test]
fn raw_gram_matches_definition_and_checks_gradients_through_its_scale() {
    let (rows, k) = (5, 4);
    let gram = NormalizedGram::new(k);
    let packed = gram.output();
    let mut g = init::rng(16);
    let zp = init::gaussian::<f64>(3 * rows, k, 1.0, &mut g);
    let mut ws = GramWorkspace::new(rows);
    let mut p = Mat::<f64>::zeros(rows, packed);
    gram.forward_raw(zp.as_ref(), p.as_mut(), &mut ws);
    let mut norm_sum = 0.0;
    for r in 0..rows {
        let q = naive_gram(zp.as_ref(), r);
        // naive_gram is P/(‖P‖ + 1); recover ‖P‖ from it and check P entry by entry.
        let qn = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        let norm = qn / (1.0 - qn);
        norm_sum += norm;
        assert!((ws.norms()[r] - norm).abs() < 1e-11 * norm.max(1.0));
        assert!((ws.scales()[r] - 1.0 / (norm + 1.0)).abs() < 1e-13);
        for j in 0..k {
            for i in 0..=j {
                let want = q[i + j * k] * (norm + 1.0);
                assert!((p[(r, packed_index(i, j))] - want).abs() < 1e-11 * want.abs().max(1.0));
            }
        }
    }
    assert!((ws.mean_norm() - norm_sum / rows as f64).abs() < 1e-11);
    let mut moved = Mat::<f64>::zeros(rows, packed);
    gram.forward_raw(
        transform(&orthogonal_map(17), zp.as_ref()).as_ref(),
        moved.as_mut(),
        &mut ws,
    );
    assert!(max_abs_diff(moved.as_ref(), p.as_ref()) < 1e-12);

    let c = init::gaussian::<f64>(rows, packed, 1.0, &mut g);
    let e: Vec<f64> = (0..rows).map(|r| 3.0 * (r as f64 - 1.5)).collect();
    let loss = |z: MatRef<'_, f64>, with_scale: bool| {
        let mut ws = GramWorkspace::new(rows);
        let mut out = Mat::<f64>::zeros(rows, packed);
        gram.forward_raw(z, out.as_mut(), &mut ws);
        let scale_term: f64 = if with_scale {
            ws.scales().iter().zip(&e).map(|(s, e)| s * e).sum()
        } else {
            0.0
        };
        weighted_sum(c.as_ref(), out.as_ref()) + scale_term
    };
    for with_scale in [false, true] {
        gram.forward_raw(zp.as_ref(), p.as_mut(), &mut ws);
        let mut dz = Mat::<f64>::zeros(3 * rows, k);
        gram.backward_raw(
            zp.as_ref(),
            p.as_ref(),
            c.as_ref(),
            with_scale.then_some(e.as_slice()),
            &mut ws,
            InputGrad::Write(dz.as_mut()),
        );
        check_input(
            &mut zp.clone(),
            dz.as_ref(),
            "z_prime",
            GradCheck::default(),
            |z| loss(z, with_scale),
        )
        .assert_ok(&format!("raw Gram input (scale term {with_scale})"));
    }
}

/// `forward_scaled` multiplies row r's coefficients by `s_r`; `backward_scaled` returns dL/ds besides the rest.
#[test]
fn scaled_equivariant_update_checks_gradients() {
    let (update, mut params) = update_setup(18);
    let (rows, hidden, k, m) = (6, 5, 4, 3);
    let mut g = init::rng(19);
    let h = init::gaussian::<f64>(rows, hidden, 1.0, &mut g);
    let zp = init::gaussian::<f64>(3 * rows, k, 1.0, &mut g);
    let z = init::gaussian::<f64>(3 * rows, m, 1.0, &mut g);
    let s = Mat::<f64>::from_fn(rows, 1, |r, _| 0.2 + 0.13 * r as f64);
    let c = init::gaussian::<f64>(3 * rows, m, 1.0, &mut g);
    let loss = |p: &ParamBuf<f64>,
                h: MatRef<'_, f64>,
                zp: MatRef<'_, f64>,
                z: MatRef<'_, f64>,
                s: MatRef<'_, f64>| {
        let scale: Vec<f64> = (0..rows).map(|r| s[(r, 0)]).collect();
        let mut ws = EquivariantUpdateWorkspace::new(&update, rows);
        let mut out = Mat::<f64>::zeros(3 * rows, m);
        update.forward_scaled(p, &mut ws, h, zp, z, Some(&scale), out.as_mut(), SEQ);
        weighted_sum(c.as_ref(), out.as_ref())
    };
    // Against the unscaled update: Z + Z'(sC) = Z + s(Z'C), row by row.
    let scale: Vec<f64> = (0..rows).map(|r| s[(r, 0)]).collect();
    let mut ws = EquivariantUpdateWorkspace::new(&update, rows);
    let (mut plain, mut scaled) = (
        Mat::<f64>::zeros(3 * rows, m),
        Mat::<f64>::zeros(3 * rows, m),
    );
    update.forward(
        &params,
        &mut ws,
        h.as_ref(),
        zp.as_ref(),
        z.as_ref(),
        plain.as_mut(),
        SEQ,
    );
    update.forward_scaled(
        &params,
        &mut ws,
        h.as_ref(),
        zp.as_ref(),
        z.as_ref(),
        Some(&scale),
        scaled.as_mut(),
        SEQ,
    );
    for a in 0..3 {
        for (r, &s) in scale.iter().enumerate().take(rows) {
            let i = a * rows + r;
            for ch in 0..m {
                let want = z[(i, ch)] + s * (plain[(i, ch)] - z[(i, ch)]);
                assert!((scaled[(i, ch)] - want).abs() < 1e-12);
            }
        }
    }

    let mut grads = params.zeros_like();
    let mut dh = Mat::<f64>::zeros(rows, hidden);
    let mut dzp = Mat::<f64>::zeros(3 * rows, k);
    let mut dz = Mat::<f64>::zeros(3 * rows, m);
    let mut ds = vec![0.5; rows];
    update.backward_scaled(
        &params,
        &mut grads,
        &mut ws,
        h.as_ref(),
        zp.as_ref(),
        c.as_ref(),
        Some((&scale, &mut ds)),
        InputGrad::Write(dh.as_mut()),
        InputGrad::Write(dzp.as_mut()),
        InputGrad::Write(dz.as_mut()),
        SEQ,
    );
    // dscale accumulates onto what was there.
    let ds = Mat::<f64>::from_fn(rows, 1, |r, _| ds[r] - 0.5);
    let opts = GradCheck::default();
    check_params(&mut params, &grads, opts, |p| {
        loss(p, h.as_ref(), zp.as_ref(), z.as_ref(), s.as_ref())
    })
    .assert_ok("scaled EquivariantUpdate params");
    check_input(&mut h.clone(), dh.as_ref(), "h", opts, |h| {
        loss(&params, h, zp.as_ref(), z.as_ref(), s.as_ref())
    })
    .assert_ok("scaled EquivariantUpdate h");
    check_input(&mut zp.clone(), dzp.as_ref(), "z_prime", opts, |zp| {
        loss(&params, h.as_ref(), zp, z.as_ref(), s.as_ref())
    })
    .assert_ok("scaled EquivariantUpdate z_prime");
    check_input(&mut z.clone(), dz.as_ref(), "z", opts, |z| {
        loss(&params, h.as_ref(), zp.as_ref(), z, s.as_ref())
    })
    .assert_ok("scaled EquivariantUpdate z");
    check_input(&mut s.clone(), ds.as_ref(), "scale", opts, |s| {
        loss(&params, h.as_ref(), zp.as_ref(), z.as_ref(), s)
    })
    .assert_ok("scaled EquivariantUpdate scale");
}
