//! CoordigraphPolicy computes, in f64, the same action means, log σ, values and parameter gradients as the
//! implementation before its speed work (commit 728dc26, whose outputs are in
//! tests/fixtures/coordigraph_reference.json), to 1e-10 relative: every reordering of the passes (fused loops,
//! the Gram matrix's symmetry, batched products) must leave the function and its gradient unchanged up to
//! rounding.
//!
//! Regenerate the fixture only from a build whose computation is the reference:
//! `COORDIGRAPH_WRITE_REFERENCE=tests/fixtures/coordigraph_reference.json cargo test --release --test
//! suite coordigraph_reference::`.

use crate::synthetic_graphs;

use std::sync::Arc;

use coordigraph::graph::Morphology;
use coordigraph::nn::init::{gaussian, rng};
use coordigraph::nn::ParamBuf;
use coordigraph::policy::config::{
    CoordigraphConfig, CriticNetwork, GramNorm, OutputNetworks, TorqueHead,
};
use coordigraph::policy::{ActivationName, CoordigraphPolicy, OutputGrads, Policy};
use faer::{Mat, Par};
use serde_json::{json, Value};
use synthetic_graphs::{centipede, features};

const FIXTURE: &str = "tests/fixtures/coordigraph_reference.json";
/// Allowed difference relative to max(1, |reference|).
const TOLERANCE: f64 = 1e-10;

#[allow(clippy::too_many_arguments)]
fn config(
    subequivariant: bool,
    torque: TorqueHead,
    output: OutputNetworks,
    root_skip: bool,
    directionality: bool,
    propagation_steps: usize,
    activation: ActivationName,
    gram_norm: GramNorm,
    critic: CriticNetwork,
) -> CoordigraphConfig {
    CoordigraphConfig {
        hidden: 6,
        node_hidden: 5,
        network: vec![4, 3],
        output,
        root_skip,
        propagation_steps,
        matrix_embedding: 11,
        subequivariant,
        directionality,
        torque,
        gram_norm,
        torque_scale: Default::default(),
        activation,
        critic,
    }
}

/// Every option that changes the graph of computation, on a synthetic CentipedeFour, plus the benchmark
/// shapes (k = 16) on a synthetic CentipedeSix and on Hopper's own graph.
fn cases() -> Vec<(String, Morphology, CoordigraphConfig)> {
    use ActivationName::{Elu, Tanh};
    use CriticNetwork::{Separate as Critic, Shared as OneTrunk};
    use GramNorm::{Input, Output as Raw};
    use OutputNetworks::{Separate, Shared};
    use TorqueHead::{Axis, Invariant};
    let four = centipede(4);
    let mut out: Vec<(String, Morphology, CoordigraphConfig)> = [
        config(
            true, Invariant, Shared, false, true, 2, Tanh, Input, OneTrunk,
        ),
        config(
            true, Invariant, Separate, true, true, 3, Tanh, Input, OneTrunk,
        ),
        config(
            true, Invariant, Shared, true, false, 1, Tanh, Input, OneTrunk,
        ),
        config(true, Axis, Shared, true, false, 2, Tanh, Input, OneTrunk),
        config(true, Axis, Separate, false, true, 3, Elu, Input, OneTrunk),
        config(
            false, Invariant, Separate, true, true, 2, Tanh, Input, OneTrunk,
        ),
        config(
            false, Invariant, Shared, false, false, 1, Elu, Input, OneTrunk,
        ),
        config(
            true, Invariant, Separate, true, true, 2, Tanh, Input, Critic,
        ),
        config(true, Axis, Shared, false, false, 2, Elu, Input, Critic),
        config(true, Invariant, Shared, false, true, 2, Tanh, Raw, OneTrunk),
        config(
            true, Invariant, Separate, true, false, 1, Tanh, Raw, OneTrunk,
        ),
        config(true, Axis, Separate, false, true, 3, Elu, Raw, Critic),
    ]
    .into_iter()
    .enumerate()
    .map(|(i, c)| (format!("centipede_four case {i}"), four.clone(), c))
    .collect();
    let bench = CoordigraphConfig {
        hidden: 8,
        node_hidden: 6,
        network: vec![7, 5],
        output: OutputNetworks::Separate,
        root_skip: true,
        propagation_steps: 4,
        matrix_embedding: 16,
        ..CoordigraphConfig::default()
    };
    out.push(("centipede_six k 16".into(), centipede(6), bench.clone()));
    let hopper = Morphology::for_env("hopper", &Value::Null).expect("Hopper's graph");
    out.push(("hopper k 16".into(), hopper.clone(), bench.clone()));
    out.push((
        "hopper k 16 gram_norm output".into(),
        hopper,
        CoordigraphConfig {
            gram_norm: GramNorm::Output,
            ..bench
        },
    ));
    out
}

/// Parameters of order one (initialisation plus noise), so every term of the gradient is exercised.
fn params(p: &CoordigraphPolicy, seed: u64) -> ParamBuf<f64> {
    let mut params = p.new_params::<f64>(&mut rng(seed));
    let noise = gaussian::<f64>(params.len(), 1, 0.3, &mut rng(seed + 1));
    for (v, n) in params.as_mut_slice().iter_mut().zip(noise.col(0).iter()) {
        *v += n;
    }
    params
}

fn flat(m: faer::MatRef<'_, f64>) -> Vec<f64> {
    (0..m.nrows())
        .flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)]))
        .collect()
}

/// Means, log σ, values and gradients of one forward and backward pass of every case.
fn compute() -> Vec<(String, Value)> {
    cases()
        .into_iter()
        .map(|(name, m, config)| {
            let p = CoordigraphPolicy::new(&config, Arc::new(m.clone()), -0.3).unwrap();
            let params = params(&p, 7);
            let batch = 5;
            let x: Mat<f64> = features(&m.feature_layout(), batch, 8);
            let mut g = rng(9);
            let c_mean = gaussian::<f64>(batch, p.action_dim(), 1.0, &mut g);
            let c_ls = gaussian::<f64>(1, p.action_dim(), 1.0, &mut g);
            let c_value = gaussian::<f64>(batch, 1, 1.0, &mut g);
            let mut ws = p.workspace::<f64>(batch);
            let out = p.forward(&params, &mut ws, x.as_ref(), Par::Seq);
            let (mean, log_std, value) = (flat(out.mean), flat(out.log_std), flat(out.value));
            let mut grads = params.zeros_like();
            let dout = OutputGrads {
                mean: c_mean.as_ref(),
                log_std: c_ls.as_ref(),
                value: c_value.as_ref(),
            };
            p.backward(&params, &mut grads, &mut ws, x.as_ref(), dout, Par::Seq);
            let record = json!({
                "mean": mean,
                "log_std": log_std,
                "value": value,
                "grads": grads.as_slice(),
            });
            (name, record)
        })
        .collect()
}

fn numbers(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("an array")
        .iter()
        .map(|x| x.as_f64().expect("a number"))
        .collect()
}

#[test]
fn outputs_and_gradients_equal_the_reference_implementation() {
    let computed = compute();
    if let Ok(path) = std::env::var("COORDIGRAPH_WRITE_REFERENCE") {
        let cases: serde_json::Map<String, Value> = computed.into_iter().collect();
        std::fs::write(&path, json!({ "cases": cases }).to_string()).unwrap();
        eprintln!("wrote {path}");
        return;
    }
    let fixture: Value =
        serde_json::from_str(&std::fs::read_to_string(FIXTURE).expect("the reference fixture"))
            .unwrap();
    let cases = fixture["cases"].as_object().expect("cases");
    assert_eq!(cases.len(), computed.len(), "one reference per case");
    for (name, record) in &computed {
        let reference = &cases[name];
        for key in ["mean", "log_std", "value", "grads"] {
            let (ours, theirs) = (numbers(&record[key]), numbers(&reference[key]));
            assert_eq!(ours.len(), theirs.len(), "{name}: {key} length");
            let worst = ours
                .iter()
                .zip(&theirs)
                .map(|(a, b)| (a - b).abs() / b.abs().max(1.0))
                .fold(0.0, f64::max);
            assert!(
                worst <= TOLERANCE,
                "{name}: {key} differs from the reference by {worst:e} (allowed {TOLERANCE:e})"
            );
            // The comparison can fail: the reference is not trivially zero.
            assert!(
                theirs.iter().any(|&v| v != 0.0),
                "{name}: {key} is all zero"
            );
        }
    }
}
