//! The training hot path allocates nothing once warmed up: forward/backward of Linear, Mlp and Gru,
//! gradient zeroing, clipping, the finite check and Adam, all with `Par::Seq`.
//!
//! Counted with dhat's heap-testing mode as this test binary's global allocator; a single #[test] so no other
//! test thread allocates during the measurement.

use std::sync::Arc;

use coordigraph::nn::check::check_params_and_grads;
use coordigraph::nn::clip::clip_grad_norm;
use coordigraph::nn::{
    init, Activation, Adam, AdamConfig, Gru, GruWorkspace, InputGrad, Linear, Mlp, MlpConfig,
    MlpWorkspace, ParamBuf, ParamLayout,
};
use faer::{Mat, Par};

#[global_allocator]
static ALLOC: dhat::Alloc = dhat::Alloc;

#[test]
fn hot_path_is_allocation_free() {
    let _profiler = dhat::Profiler::builder().testing().build();

    let (batch, obs, hidden) = (64, 17, 32);
    let mut layout = ParamLayout::new();
    let lin = Linear::new(&mut layout, "lin", obs, hidden);
    let mlp = Mlp::new(
        &mut layout,
        "mlp",
        &MlpConfig::new(hidden, &[64, 64], 6).with_activation(Activation::ELU),
    );
    let gru = Gru::new(&mut layout, "gru", 6, hidden);
    let layout = Arc::new(layout);
    let mut params = ParamBuf::<f32>::zeros(&layout);
    let mut rng = init::rng(1);
    lin.init_orthogonal(&mut params, 1.0, &mut rng);
    mlp.init_orthogonal(&mut params, 2f64.sqrt(), 0.01, &mut rng);
    gru.init_orthogonal(&mut params, 1.0, &mut rng);
    let mut grads = params.zeros_like();
    let mut adam = Adam::new(&params, AdamConfig::default());

    let x = init::gaussian::<f32>(batch, obs, 1.0, &mut rng);
    let h = init::gaussian::<f32>(batch, hidden, 1.0, &mut rng);
    let dh = init::gaussian::<f32>(batch, hidden, 1.0, &mut rng);
    let mut y = Mat::<f32>::zeros(batch, hidden);
    let mut dy = Mat::<f32>::zeros(batch, hidden);
    let mut dlin = Mat::<f32>::zeros(batch, hidden);
    let mut dx = Mat::<f32>::zeros(batch, obs);
    let mut dh_prev = Mat::<f32>::zeros(batch, hidden);
    let mut mlp_ws = MlpWorkspace::new(&mlp, batch);
    let mut gru_ws = GruWorkspace::new(&gru, batch);
    let par = Par::Seq;

    let mut step = |sub: usize| {
        grads.fill_zero();
        lin.forward(
            &params,
            x.as_ref().subrows(0, sub),
            y.as_mut().subrows_mut(0, sub),
            par,
        );
        let out = mlp.forward(&params, &mut mlp_ws, y.as_ref().subrows(0, sub), par);
        let _ = gru.forward(&params, &mut gru_ws, out, h.as_ref().subrows(0, sub), par);
        gru.backward(
            &params,
            &mut grads,
            &mut gru_ws,
            mlp_ws.output(),
            h.as_ref().subrows(0, sub),
            dh.as_ref().subrows(0, sub),
            InputGrad::Skip,
            InputGrad::Write(dh_prev.as_mut().subrows_mut(0, sub)),
            par,
        );
        // Reuse dh_prev's columns as an arbitrary upstream gradient for the MLP output (6 wide).
        dy.as_mut()
            .subrows_mut(0, sub)
            .subcols_mut(0, 6)
            .copy_from(dh_prev.as_ref().subrows(0, sub).subcols(0, 6));
        mlp.backward(
            &params,
            &mut grads,
            &mut mlp_ws,
            y.as_ref().subrows(0, sub),
            dy.as_ref().subrows(0, sub).subcols(0, 6),
            InputGrad::Write(dlin.as_mut().subrows_mut(0, sub)),
            par,
        );
        lin.backward(
            &params,
            &mut grads,
            x.as_ref().subrows(0, sub),
            dlin.as_ref().subrows(0, sub),
            InputGrad::Write(dx.as_mut().subrows_mut(0, sub)),
            par,
        );
        check_params_and_grads(&params, &grads).unwrap();
        let norm = clip_grad_norm(&mut grads, 0.5);
        adam.step(&mut params, &grads);
        norm
    };

    // The counter works: one Vec is one block.
    let probe = dhat::HeapStats::get();
    drop(std::hint::black_box(vec![0u8; 16]));
    assert_eq!(dhat::HeapStats::get().total_blocks, probe.total_blocks + 1);

    // Warm up at the largest batch, then measure full and partial batches.
    step(batch);
    let before = dhat::HeapStats::get();
    let mut total = 0.0;
    for sub in [batch, 17, 1, batch, 40] {
        total += step(sub);
    }
    let after = dhat::HeapStats::get();
    assert!(total.is_finite() && total > 0.0);
    assert_eq!(
        after.total_blocks - before.total_blocks,
        0,
        "the hot path allocated {} blocks ({} bytes)",
        after.total_blocks - before.total_blocks,
        after.total_bytes - before.total_bytes
    );
}
