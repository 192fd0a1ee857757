//! Adam, gradient clipping and finite-value checks.

use std::sync::Arc;

use coordigraph::nn::check::{check_finite, check_params_and_grads};
use coordigraph::nn::clip::{clip_grad_norm, grad_norm};
use coordigraph::nn::{Adam, AdamConfig, NnError, ParamBuf, ParamLayout};

fn layout_2_1() -> Arc<ParamLayout> {
    let mut l = ParamLayout::new();
    l.add("w", 2, 1);
    l.add("b", 1, 1);
    Arc::new(l)
}

#[test]
fn adam_defaults_are_cleanrl() {
    let c = AdamConfig::default();
    assert_eq!((c.lr, c.beta1, c.beta2, c.eps), (3e-4, 0.9, 0.999, 1e-5));
}

#[test]
fn adam_two_steps_match_hand_computation() {
    // Textbook Adam, m̂ / (√v̂ + eps), evaluated by hand for lr 0.1, betas (0.9, 0.999), eps 1e-5:
    // step 1 moves each entry by lr·g/(|g| + eps), e.g. 1 - 0.1·0.5/0.50001 = 0.900002.
    let layout = layout_2_1();
    let mut p = ParamBuf::from_vec(&layout, vec![1.0f64, -2.0, 0.3]);
    let mut adam = Adam::new(
        &p,
        AdamConfig {
            lr: 0.1,
            ..AdamConfig::default()
        },
    );
    let g1 = ParamBuf::from_vec(&layout, vec![0.5, -1.0, 0.0]);
    let g2 = ParamBuf::from_vec(&layout, vec![-0.25, 2.0, 1e-3]);
    adam.step(&mut p, &g1);
    let after1 = [0.9000019999600007, -1.90000099999, 0.3];
    for (a, e) in p.as_slice().iter().zip(after1) {
        assert!((a - e).abs() < 1e-12, "{a} vs {e}");
    }
    adam.step(&mut p, &g2);
    let after2 = [0.873368969863388, -1.9366111211855885, 0.2266237549950832];
    for (a, e) in p.as_slice().iter().zip(after2) {
        assert!((a - e).abs() < 1e-12, "{a} vs {e}");
    }
    assert_eq!(adam.step_count(), 2);
    let m_expect = [0.02, 0.11, 1e-4];
    let v_expect = [0.00031225, 0.004999, 1e-9];
    for k in 0..3 {
        assert!((adam.first_moment().as_slice()[k] - m_expect[k]).abs() < 1e-15);
        assert!((adam.second_moment().as_slice()[k] - v_expect[k]).abs() < 1e-15);
    }
}

#[test]
fn adam_in_f32_tracks_f64() {
    let layout = layout_2_1();
    let mut p64 = ParamBuf::from_vec(&layout, vec![1.0f64, -2.0, 0.3]);
    let mut p32 = p64.cast::<f32>();
    let mut a64 = Adam::new(&p64, AdamConfig::default());
    let mut a32 = Adam::new(&p32, AdamConfig::default());
    for t in 0..50 {
        let g: Vec<f64> = (0..3).map(|k| ((t * 3 + k) as f64).sin()).collect();
        let g64 = ParamBuf::from_vec(&layout, g.clone());
        a64.step(&mut p64, &g64);
        a32.step(&mut p32, &g64.cast());
    }
    for (a, b) in p32.as_slice().iter().zip(p64.as_slice()) {
        assert!((*a as f64 - b).abs() < 1e-5);
    }
}

#[test]
fn adam_lr_is_settable_per_step() {
    let layout = layout_2_1();
    let g = ParamBuf::from_vec(&layout, vec![1.0f64, 1.0, 1.0]);
    let mut p = ParamBuf::<f64>::zeros(&layout);
    let mut adam = Adam::new(&p, AdamConfig::default());
    adam.set_lr(0.0);
    adam.step(&mut p, &g);
    assert!(p.as_slice().iter().all(|&v| v == 0.0));
    assert_eq!(adam.step_count(), 1);
    adam.set_lr(0.5);
    assert_eq!(adam.lr(), 0.5);
    adam.step(&mut p, &g);
    // Constant gradient: m̂ = g, v̂ = g², so the step is lr·g/(|g| + eps).
    for &v in p.as_slice() {
        assert!((v + 0.5 / (1.0 + 1e-5)).abs() < 1e-12);
    }
}

#[test]
fn adam_state_round_trip_resumes_identically() {
    let layout = layout_2_1();
    let grads = |t: usize| {
        ParamBuf::from_vec(
            &layout,
            (0..3).map(|k| ((t + 7 * k) as f32).cos()).collect(),
        )
    };
    let mut p = ParamBuf::from_vec(&layout, vec![0.1f32, 0.2, 0.3]);
    let mut adam = Adam::new(&p, AdamConfig::default());
    adam.set_lr(1e-2);
    for t in 0..5 {
        adam.step(&mut p, &grads(t));
    }
    let saved_p = p.to_bytes();
    let saved_adam = adam.to_bytes();

    // Continue the original run.
    for t in 5..10 {
        adam.step(&mut p, &grads(t));
    }

    // Resume from the checkpoint into fresh state.
    let mut p2 = ParamBuf::<f32>::zeros(&layout);
    p2.load_bytes(&saved_p).unwrap();
    let mut adam2 = Adam::new(&p2, AdamConfig::default());
    adam2.load_bytes(&saved_adam).unwrap();
    assert_eq!(adam2.step_count(), 5);
    assert_eq!(adam2.lr(), 1e-2);
    for t in 5..10 {
        adam2.step(&mut p2, &grads(t));
    }
    assert_eq!(p.as_slice(), p2.as_slice());
    assert_eq!(adam.to_bytes(), adam2.to_bytes());
}

#[test]
fn adam_state_load_rejects_mismatch() {
    let layout = layout_2_1();
    let p = ParamBuf::<f32>::zeros(&layout);
    let adam = Adam::new(&p, AdamConfig::default());
    let bytes = adam.to_bytes();

    let mut other = ParamLayout::new();
    other.add("w", 3, 1);
    other.add("b", 1, 1);
    let other = Arc::new(other);
    let mut wrong = Adam::new(&ParamBuf::<f32>::zeros(&other), AdamConfig::default());
    let err = wrong.load_bytes(&bytes).unwrap_err();
    assert!(
        matches!(err, NnError::EntryMismatch { index: 0, .. }),
        "{err}"
    );
    assert_eq!(wrong.step_count(), 0);

    // Parameter bytes are not Adam bytes.
    let mut fresh = Adam::new(&p, AdamConfig::default());
    assert!(matches!(
        fresh.load_bytes(&p.to_bytes()),
        Err(NnError::BadMagic { .. })
    ));
    // Truncated.
    assert!(matches!(
        fresh.load_bytes(&bytes[..bytes.len() - 1]),
        Err(NnError::Truncated { .. })
    ));
}

#[test]
fn clip_scales_to_max_norm_and_returns_pre_clip_norm() {
    let layout = layout_2_1();
    let mut g = ParamBuf::from_vec(&layout, vec![3.0f32, 0.0, 4.0]);
    assert!((grad_norm(&g) - 5.0).abs() < 1e-12);
    let norm = clip_grad_norm(&mut g, 0.5);
    assert!((norm - 5.0).abs() < 1e-12);
    assert!((grad_norm(&g) - 0.5).abs() < 1e-6);
    // Direction kept.
    assert!((g.as_slice()[0] / g.as_slice()[2] - 0.75).abs() < 1e-6);

    // Below the threshold: untouched.
    let mut small = ParamBuf::from_vec(&layout, vec![0.3f32, 0.0, 0.4]);
    let before = small.clone();
    let norm = clip_grad_norm(&mut small, 1.0);
    assert!((norm - 0.5).abs() < 1e-6);
    assert_eq!(small.as_slice(), before.as_slice());

    // Non-finite: reported, untouched.
    let mut bad = ParamBuf::from_vec(&layout, vec![1.0f32, f32::INFINITY, 0.0]);
    let norm = clip_grad_norm(&mut bad, 0.5);
    assert!(!norm.is_finite());
    assert_eq!(bad.as_slice()[0], 1.0);
}

#[test]
fn check_finite_names_the_first_bad_value() {
    let mut l = ParamLayout::new();
    l.add("actor.l0.weight", 3, 2);
    l.add("actor.l0.bias", 1, 2);
    let l = Arc::new(l);
    let mut p = ParamBuf::<f32>::zeros(&l);
    let g = p.zeros_like();
    assert!(check_params_and_grads(&p, &g).is_ok());

    // Column-major: flat index 4 of a 3×2 matrix is (1, 1).
    p.as_mut_slice()[4] = f32::NAN;
    p.as_mut_slice()[7] = f32::INFINITY;
    let err = check_finite(&p, "parameter").unwrap_err();
    match &err {
        NnError::NonFinite {
            kind,
            name,
            row,
            col,
            index,
            value,
        } => {
            assert_eq!(
                (*kind, name.as_str(), *row, *col, *index),
                ("parameter", "actor.l0.weight", 1, 1, 4)
            );
            assert!(value.is_nan());
        }
        other => panic!("unexpected {other:?}"),
    }
    let msg = err.to_string();
    assert!(
        msg.contains("actor.l0.weight") && msg.contains("(1, 1)"),
        "{msg}"
    );

    let mut g = p.zeros_like();
    g.as_mut_slice()[7] = f32::NEG_INFINITY;
    p.fill_zero();
    let err = check_params_and_grads(&p, &g).unwrap_err();
    assert!(
        matches!(&err, NnError::NonFinite { kind: "gradient", name, col: 1, .. } if name == "actor.l0.bias"),
        "{err}"
    );
}
