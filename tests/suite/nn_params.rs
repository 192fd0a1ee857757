//! Parameter layout, views, checkpoints and initialisation.

use std::sync::Arc;

use coordigraph::nn::{init, Gru, Linear, Mlp, MlpConfig, NnError, ParamBuf, ParamLayout, Scratch};
use faer::{Mat, MatRef};

fn gram(w: MatRef<'_, f64>) -> Mat<f64> {
    w.transpose() * w
}

fn max_dev_from_scaled_identity(g: &Mat<f64>, scale: f64) -> f64 {
    let mut m = 0.0f64;
    for j in 0..g.ncols() {
        for i in 0..g.nrows() {
            let e = if i == j { scale } else { 0.0 };
            m = m.max((g[(i, j)] - e).abs());
        }
    }
    m
}

#[test]
fn layout_is_contiguous_and_views_are_column_major() {
    let mut layout = ParamLayout::new();
    let a = layout.add("a", 2, 3);
    let b = layout.add("b", 1, 4);
    assert_eq!((a.offset(), a.len(), b.offset(), b.len()), (0, 6, 6, 4));
    assert_eq!(layout.len(), 10);
    assert_eq!(layout.find("b"), Some(b));
    assert_eq!(layout.find("c"), None);
    assert_eq!(layout.entry(a).name, "a");
    let layout = Arc::new(layout);
    let mut p = ParamBuf::from_vec(&layout, (0..10).map(|v| v as f32).collect());
    let va = p.view(a);
    assert_eq!((va.nrows(), va.ncols()), (2, 3));
    assert_eq!(va[(1, 0)], 1.0);
    assert_eq!(va[(0, 1)], 2.0);
    assert_eq!(p.view(b)[(0, 3)], 9.0);
    p.view_mut(a)[(1, 2)] = -1.0;
    assert_eq!(p.as_slice()[5], -1.0);
    assert_eq!(layout.label(5), "a[(1, 2)]");
}

#[test]
#[should_panic(expected = "already in the layout")]
fn duplicate_names_are_rejected() {
    let mut layout = ParamLayout::new();
    Linear::new(&mut layout, "head", 3, 2);
    Linear::new(&mut layout, "head", 3, 2);
}

#[test]
#[should_panic(expected = "does not belong to this layout")]
fn foreign_handles_are_rejected() {
    let mut small = ParamLayout::new();
    small.add("a", 1, 1);
    let mut big = ParamLayout::new();
    big.add("x", 2, 2);
    let foreign = big.add("y", 3, 3);
    let p = ParamBuf::<f32>::zeros(&Arc::new(small));
    let _ = p.view(foreign);
}

#[test]
fn layer_parameter_names() {
    let mut layout = ParamLayout::new();
    Mlp::new(&mut layout, "actor", &MlpConfig::new(4, &[8], 2));
    Gru::new(&mut layout, "node_update", 3, 5);
    Linear::new_no_bias(&mut layout, "mix", 6, 4);
    let names: Vec<_> = layout
        .entries()
        .iter()
        .map(|e| (e.name.as_str(), e.rows, e.cols))
        .collect();
    assert_eq!(
        names,
        [
            ("actor.l0.weight", 4, 8),
            ("actor.l0.bias", 1, 8),
            ("actor.l1.weight", 8, 2),
            ("actor.l1.bias", 1, 2),
            ("node_update.ih.weight", 3, 15),
            ("node_update.ih.bias", 1, 15),
            ("node_update.hh.weight", 5, 15),
            ("node_update.hh.bias", 1, 15),
            ("mix.weight", 6, 4),
        ]
    );
}

fn model() -> (Arc<ParamLayout>, Mlp) {
    let mut layout = ParamLayout::new();
    let mlp = Mlp::new(&mut layout, "mlp", &MlpConfig::new(3, &[5], 2));
    (Arc::new(layout), mlp)
}

#[test]
fn save_load_round_trip() {
    let (layout, mlp) = model();
    let mut p = ParamBuf::<f32>::zeros(&layout);
    mlp.init_orthogonal(&mut p, 1.3, 0.7, &mut init::rng(1));
    p.as_mut_slice()[0] = f32::MIN_POSITIVE; // exact bits survive
    let bytes = p.to_bytes();
    assert!(bytes.starts_with(b"CGNNPAR\0"));
    let mut q = p.zeros_like();
    q.load_bytes(&bytes).unwrap();
    assert_eq!(
        p.as_slice().iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        q.as_slice().iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );

    // f64 too, into a layout rebuilt from scratch (equal, not the same Arc).
    let (layout2, _) = model();
    let p64 = p.cast::<f64>();
    let mut r = ParamBuf::<f64>::zeros(&layout2);
    r.load_bytes(&p64.to_bytes()).unwrap();
    assert_eq!(r.as_slice(), p64.as_slice());
}

#[test]
fn load_mismatches_are_clear_errors() {
    let (layout, _) = model();
    let p = ParamBuf::<f32>::zeros(&layout);
    let bytes = p.to_bytes();

    // Different hidden width: the first differing parameter is named with both shapes.
    let mut other = ParamLayout::new();
    Mlp::new(&mut other, "mlp", &MlpConfig::new(3, &[6], 2));
    let mut q = ParamBuf::<f32>::zeros(&Arc::new(other));
    q.as_mut_slice().fill(7.0);
    let err = q.load_bytes(&bytes).unwrap_err();
    assert_eq!(
        err,
        NnError::EntryMismatch {
            index: 0,
            expected: "`mlp.l0.weight` [3×6]".into(),
            found: "`mlp.l0.weight` [3×5]".into(),
        }
    );
    assert!(err.to_string().contains("mlp.l0.weight"), "{err}");
    assert!(
        q.as_slice().iter().all(|&v| v == 7.0),
        "a failed load must not modify the buffer"
    );

    // Different name.
    let mut renamed = ParamLayout::new();
    Mlp::new(&mut renamed, "critic", &MlpConfig::new(3, &[5], 2));
    let err = ParamBuf::<f32>::zeros(&Arc::new(renamed))
        .load_bytes(&bytes)
        .unwrap_err();
    assert!(matches!(err, NnError::EntryMismatch { index: 0, .. }));

    // Different number of parameters.
    let mut more = ParamLayout::new();
    Mlp::new(&mut more, "mlp", &MlpConfig::new(3, &[5, 5], 2));
    let err = ParamBuf::<f32>::zeros(&Arc::new(more))
        .load_bytes(&bytes)
        .unwrap_err();
    assert_eq!(
        err,
        NnError::EntryCountMismatch {
            expected: 6,
            found: 4
        }
    );

    // Different precision.
    let err = ParamBuf::<f64>::zeros(&layout)
        .load_bytes(&bytes)
        .unwrap_err();
    assert!(matches!(err, NnError::DtypeMismatch { .. }), "{err}");

    // Not a checkpoint, truncated, trailing garbage, unknown version.
    let mut q = p.zeros_like();
    assert!(matches!(
        q.load_bytes(b"hello world"),
        Err(NnError::BadMagic { .. })
    ));
    assert!(matches!(
        q.load_bytes(&bytes[..bytes.len() - 3]),
        Err(NnError::Truncated { .. })
    ));
    let mut longer = bytes.clone();
    longer.push(0);
    assert_eq!(
        q.load_bytes(&longer),
        Err(NnError::TrailingBytes { count: 1 })
    );
    let mut v2 = bytes.clone();
    v2[8] = 2;
    assert!(matches!(
        q.load_bytes(&v2),
        Err(NnError::UnsupportedVersion { found: 2, .. })
    ));
}

#[test]
fn orthogonal_init_is_orthogonal_and_seeded() {
    let mut rng = init::rng(3);
    for &(rows, cols) in &[(64usize, 64usize), (40, 7), (7, 40), (1, 5), (5, 1)] {
        let gain = 1.7;
        let w = init::orthogonal::<f64>(rows, cols, gain, &mut rng);
        // Tall: orthonormal columns, WᵀW = gain² I. Wide: orthonormal rows, WWᵀ = gain² I.
        let g = if rows >= cols {
            gram(w.as_ref())
        } else {
            gram(w.transpose())
        };
        assert!(
            max_dev_from_scaled_identity(&g, gain * gain) < 1e-12,
            "{rows}×{cols}"
        );
    }
    // f32 rounding keeps it orthogonal to f32 accuracy.
    let w32 = init::orthogonal::<f32>(32, 16, 1.0, &mut rng);
    let w = Mat::<f64>::from_fn(32, 16, |i, j| w32[(i, j)] as f64);
    assert!(max_dev_from_scaled_identity(&gram(w.as_ref()), 1.0) < 1e-6);

    let a = init::orthogonal::<f32>(8, 8, 1.0, &mut init::rng(42));
    let b = init::orthogonal::<f32>(8, 8, 1.0, &mut init::rng(42));
    let c = init::orthogonal::<f32>(8, 8, 1.0, &mut init::rng(43));
    assert_eq!(a, b);
    assert_ne!(a, c);
}

#[test]
fn orthogonal_is_not_biased_by_qr_signs() {
    // Without PyTorch's sign correction, faer's Householder QR yields Q[(0, 0)] < 0 for every draw (checked:
    // 0 of 400); with it W[(0, 0)] is positive about half the time, as for a Haar-distributed matrix.
    let mut rng = init::rng(9);
    let positive = (0..400)
        .filter(|_| init::orthogonal::<f64>(6, 6, 1.0, &mut rng)[(0, 0)] > 0.0)
        .count();
    assert!((140..=260).contains(&positive), "{positive}");
}

#[test]
fn layer_inits_zero_biases_and_scale_weights() {
    let mut layout = ParamLayout::new();
    let mlp = Mlp::new(&mut layout, "mlp", &MlpConfig::new(10, &[16, 16], 4));
    let gru = Gru::new(&mut layout, "gru", 8, 6);
    let layout = Arc::new(layout);
    let mut p = ParamBuf::<f64>::zeros(&layout);
    p.as_mut_slice().fill(9.0);
    let mut rng = init::rng(5);
    mlp.init_orthogonal(&mut p, 2f64.sqrt(), 0.01, &mut rng);
    gru.init_orthogonal(&mut p, 1.0, &mut rng);
    for e in layout.entries() {
        let vals = &p.as_slice()[e.offset..e.offset + e.rows * e.cols];
        if e.name.ends_with("bias") {
            assert!(vals.iter().all(|&v| v == 0.0), "{}", e.name);
        }
    }
    let layers = mlp.layers();
    let g0 = gram(p.view(layers[0].weight()).transpose()); // 10×16 is wide: rows orthonormal
    assert!(max_dev_from_scaled_identity(&g0, 2.0) < 1e-12);
    let g2 = gram(p.view(layers[2].weight())); // 16×4 tall
    assert!(max_dev_from_scaled_identity(&g2, 1e-4) < 1e-12);
    // Each GRU gate block of the hidden weight is an orthogonal 6×6 matrix.
    let wh = p.view(gru.hidden_map().weight());
    for gate in 0..3 {
        let g = gram(wh.subcols(gate * 6, 6));
        assert!(max_dev_from_scaled_identity(&g, 1.0) < 1e-12, "gate {gate}");
    }
}

#[test]
fn gaussian_has_requested_scale() {
    let m = init::gaussian::<f64>(200, 50, 2.0, &mut init::rng(11));
    let n = (m.nrows() * m.ncols()) as f64;
    let mut mean = 0.0;
    let mut sq = 0.0;
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            mean += m[(i, j)];
            sq += m[(i, j)] * m[(i, j)];
        }
    }
    mean /= n;
    let std = (sq / n - mean * mean).sqrt();
    assert!(mean.abs() < 0.1 && (std - 2.0).abs() < 0.1, "{mean} {std}");
}

#[test]
fn buffer_arithmetic() {
    let (layout, _) = model();
    let mut a = ParamBuf::from_vec(&layout, (0..layout.len()).map(|v| v as f64).collect());
    let b = a.clone();
    a.add_assign(&b);
    a.scale(0.5);
    assert_eq!(a.as_slice(), b.as_slice());
    a.fill_zero();
    assert_eq!(a.norm_l2(), 0.0);
    a.copy_from(&b);
    assert_eq!(a.as_slice(), b.as_slice());
}

#[test]
fn scratch_grows_only_when_needed() {
    let mut s = Scratch::<f32>::new(4, 3);
    assert_eq!(s.capacity(), 12);
    s.resize(2, 5);
    assert_eq!((s.nrows(), s.ncols(), s.capacity()), (2, 5, 12));
    s.view_mut()[(1, 4)] = 3.0;
    assert_eq!(s.as_slice()[9], 3.0);
    s.resize(5, 5);
    assert_eq!(s.capacity(), 25);
}
