//! The subequivariant layers (`nn::subequivariant`): f64 finite-difference checks of every backward pass, each
//! layer against a naive per-row computation, and the symmetry each one promises (rotations and reflections of
//! the coordinates).

use crate::nn_common;

use std::sync::Arc;

use coordigraph::nn::gradcheck::{check_input, check_params, weighted_sum, GradCheck};
use coordigraph::nn::subequivariant::{
    packed_index, AxisTorque, ChannelMix, EquivariantUpdate, EquivariantUpdateWorkspace, GramFold,
    GramFoldWorkspace, GramWorkspace, NormalizedGram,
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

/// `P_r = Z'_rᵀ Z'_r` by the definition, one row at a time: the full k × k matrix, entry (i, j) at `i + j·k`.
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
    p
}

/// `norms` is ‖P_r‖_F of `P_r = Z'_rᵀ Z'_r` (computed through the 3 × 3 `Z'_r Z'_rᵀ`) with its scale
/// `1/(‖P_r‖_F + 1)`, unchanged by an orthogonal map; `norms_backward` is the gradient of a loss on the scales;
/// a zero stack has norm 0 and a zero gradient.
#[test]
fn gram_norms_match_the_definition_are_invariant_and_check_gradients() {
    let (rows, k) = (5, 4);
    let gram = NormalizedGram::new(k);
    assert_eq!(gram.output(), k * (k + 1) / 2);
    let order: Vec<(usize, usize)> = (0..k).flat_map(|j| (0..=j).map(move |i| (i, j))).collect();
    assert!(order
        .iter()
        .enumerate()
        .all(|(c, &(i, j))| packed_index(i, j) == c));
    let mut g = init::rng(6);
    let zp = init::gaussian::<f64>(3 * rows, k, 1.0, &mut g);
    let mut ws = GramWorkspace::new(2);
    gram.norms(zp.as_ref(), &mut ws);
    let mut norm_sum = 0.0;
    for r in 0..rows {
        let norm = naive_gram(zp.as_ref(), r)
            .iter()
            .map(|v| v * v)
            .sum::<f64>()
            .sqrt();
        norm_sum += norm;
        assert!(
            (ws.norms()[r] - norm).abs() < 1e-12 * norm.max(1.0),
            "row {r}"
        );
        assert!(
            (ws.scales()[r] - 1.0 / (norm + 1.0)).abs() < 1e-13,
            "row {r}"
        );
    }
    assert!((ws.mean_norm() - norm_sum / rows as f64).abs() < 1e-11);
    let norms = ws.norms().to_vec();
    gram.norms(transform(&orthogonal_map(7), zp.as_ref()).as_ref(), &mut ws);
    assert!(ws
        .norms()
        .iter()
        .zip(&norms)
        .all(|(a, b)| (a - b).abs() < 1e-12));

    let e: Vec<f64> = (0..rows).map(|r| 3.0 * (r as f64 - 1.5)).collect();
    gram.norms(zp.as_ref(), &mut ws);
    let mut dz = Mat::<f64>::zeros(3 * rows, k);
    gram.norms_backward(zp.as_ref(), &e, &mut ws, dz.as_mut());
    check_input(
        &mut zp.clone(),
        dz.as_ref(),
        "z_prime",
        GradCheck::default(),
        |z| {
            let mut ws = GramWorkspace::new(rows);
            gram.norms(z, &mut ws);
            ws.scales().iter().zip(&e).map(|(s, e)| s * e).sum()
        },
    )
    .assert_ok("NormalizedGram norms");

    let zero = Mat::<f64>::zeros(3 * rows, k);
    gram.norms(zero.as_ref(), &mut ws);
    assert!(ws.norms().iter().all(|&n| n == 0.0));
    assert!(ws.scales().iter().all(|&s| s == 1.0));
    let mut dz = Mat::<f64>::zeros(3 * rows, k);
    gram.norms_backward(zero.as_ref(), &e, &mut ws, dz.as_mut());
    assert!(dz.as_ref().col_iter().all(|c| c.iter().all(|&v| v == 0.0)));
}

/// `features` times `fold_weight` is `s_r vech(P_r) W_P` with `P_r` the Gram matrix of `Z'_r = [Z_r W_z, G]`,
/// scaled or not, and the backward passes (`features_backward`, `fold_weight_backward`, `fold_matrix_backward`)
/// are its gradient in Z, the scales, W_z and W_P.
#[test]
fn gram_fold_is_the_gram_matrix_read_by_the_layer_and_checks_gradients() {
    let (batch, nodes, m, globals_n, k, n) = (2, 3, 3, 2, 6, 4);
    let rows = batch * nodes;
    let fold = GramFold::new(m, k, globals_n);
    let (q, fw) = (fold.gram_width(), fold.width());
    assert_eq!((q, fw), (k * (k + 1) / 2, 15));
    let mut g = init::rng(21);
    let z = init::gaussian::<f64>(3 * rows, m, 1.0, &mut g);
    let globals = init::gaussian::<f64>(3 * batch, globals_n, 1.0, &mut g);
    let wz = init::gaussian::<f64>(m, k - globals_n, 1.0, &mut g);
    let wp = init::gaussian::<f64>(q, n, 1.0, &mut g);
    let scales = Mat::<f64>::from_fn(rows, 1, |r, _| 0.3 + 0.1 * r as f64);
    let s_of = |s: MatRef<'_, f64>| (0..rows).map(|r| s[(r, 0)]).collect::<Vec<_>>();

    // The definition: Z' = [Z W_z, G], then vech(P) W_P row by row.
    let literal =
        |z: MatRef<'_, f64>, wz: MatRef<'_, f64>, wp: MatRef<'_, f64>, s: Option<&[f64]>| {
            let zp = Mat::<f64>::from_fn(3 * rows, k, |i, c| {
                let (a, r) = (i / rows, i % rows);
                if c < k - globals_n {
                    (0..m).map(|ch| z[(i, ch)] * wz[(ch, c)]).sum()
                } else {
                    globals[(a * batch + r % batch, c - (k - globals_n))]
                }
            });
            Mat::<f64>::from_fn(rows, n, |r, o| {
                let p = naive_gram(zp.as_ref(), r);
                let u: f64 = (0..k)
                    .flat_map(|j| (0..=j).map(move |i| (i, j)))
                    .map(|(i, j)| p[i + j * k] * wp[(packed_index(i, j), o)])
                    .sum();
                s.map_or(1.0, |s| s[r]) * u
            })
        };
    let mut ws = GramFoldWorkspace::new(&fold, rows);
    let mut folded =
        |z: MatRef<'_, f64>, wz: MatRef<'_, f64>, wp: MatRef<'_, f64>, s: Option<&[f64]>| {
            let mut f = Mat::<f64>::zeros(rows, fw);
            fold.features(z, globals.as_ref(), s, f.as_mut(), &mut ws);
            let mut lt = Mat::<f64>::zeros(q, fw);
            fold.fold_matrix(wz, lt.as_mut(), &mut ws);
            let mut b = Mat::<f64>::zeros(fw, n);
            fold.fold_weight(lt.as_ref(), wp, b.as_mut(), SEQ);
            (&f * &b, f, lt, b)
        };
    let s = s_of(scales.as_ref());
    for scaled in [None, Some(s.as_slice())] {
        let (u, ..) = folded(z.as_ref(), wz.as_ref(), wp.as_ref(), scaled);
        let want = literal(z.as_ref(), wz.as_ref(), wp.as_ref(), scaled);
        assert!(
            max_abs_diff(u.as_ref(), want.as_ref()) < 1e-12,
            "scaled {}",
            scaled.is_some()
        );
    }

    let c = init::gaussian::<f64>(rows, n, 1.0, &mut g);
    let (_, f, lt, b) = folded(z.as_ref(), wz.as_ref(), wp.as_ref(), Some(&s));
    let (db, df) = (f.transpose() * &c, &c * b.transpose());
    let mut dz = Mat::<f64>::zeros(3 * rows, m);
    let mut dscale = vec![0.0; rows];
    fold.features_backward(
        Some(&s),
        df.as_ref(),
        InputGrad::Write(dz.as_mut()),
        Some(&mut dscale),
        &ws,
    );
    let (mut dwp, mut dlt, mut dwz) = (
        Mat::<f64>::zeros(q, n),
        Mat::<f64>::zeros(q, fw),
        Mat::<f64>::zeros(m, k - globals_n),
    );
    fold.fold_weight_backward(
        lt.as_ref(),
        wp.as_ref(),
        db.as_ref(),
        dwp.as_mut(),
        dlt.as_mut(),
        faer::Accum::Replace,
        SEQ,
    );
    fold.fold_matrix_backward(wz.as_ref(), dlt.as_ref(), dwz.as_mut(), &mut ws);
    let loss = |z: MatRef<'_, f64>, wz: MatRef<'_, f64>, wp: MatRef<'_, f64>, s: &[f64]| {
        weighted_sum(c.as_ref(), literal(z, wz, wp, Some(s)).as_ref())
    };
    let opts = GradCheck::default();
    check_input(&mut z.clone(), dz.as_ref(), "z", opts, |z| {
        loss(z, wz.as_ref(), wp.as_ref(), &s)
    })
    .assert_ok("GramFold z");
    check_input(&mut wz.clone(), dwz.as_ref(), "W_z", opts, |wz| {
        loss(z.as_ref(), wz, wp.as_ref(), &s)
    })
    .assert_ok("GramFold W_z");
    check_input(&mut wp.clone(), dwp.as_ref(), "W_P", opts, |wp| {
        loss(z.as_ref(), wz.as_ref(), wp, &s)
    })
    .assert_ok("GramFold W_P");
    let ds = Mat::<f64>::from_fn(rows, 1, |r, _| dscale[r]);
    check_input(&mut scales.clone(), ds.as_ref(), "scales", opts, |sc| {
        loss(z.as_ref(), wz.as_ref(), wp.as_ref(), &s_of(sc))
    })
    .assert_ok("GramFold scales");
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
