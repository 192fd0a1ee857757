//! NervenetPolicy on synthetic Centipede-like graphs: whole-policy gradients against f64 finite differences for
//! every option, permutation equivariance, one parameter layout for the whole family, workspace reuse,
//! thread-count determinism, checkpoints, rejected inputs, and the expected failure of rotation invariance.
//! Timing (ignored): forward + backward + Adam on a CentipedeSix-sized batch of 512.

use crate::synthetic_graphs;

use std::sync::Arc;
use std::time::Instant;

use coordigraph::graph::Morphology;
use coordigraph::nn::gradcheck::{check_params, weighted_sum, GradCheck};
use coordigraph::nn::init::{gaussian, rng};
use coordigraph::nn::{Adam, AdamConfig, ParamBuf};
use coordigraph::policy::config::{CriticNetwork, NervenetConfig, OutputNetworks};
use coordigraph::policy::{
    load_policy, save_policy, ActivationName, NervenetPolicy, OutputGrads, Policy, PolicyError,
};
use faer::{Mat, MatRef, Par};
use synthetic_graphs::{
    assert_checkpoint_round_trip, assert_workspaces_reusable, centipede, features,
    permute_features, permuted, rotate_about_z,
};

fn small_config(
    output: OutputNetworks,
    root_skip: bool,
    activation: ActivationName,
) -> NervenetConfig {
    NervenetConfig {
        hidden: 6,
        type_embedding: 2,
        node_hidden: 5,
        network: vec![4],
        output,
        root_skip,
        propagation_steps: 2,
        activation,
        critic: CriticNetwork::Shared,
    }
}

fn policy(config: &NervenetConfig, m: &Morphology) -> NervenetPolicy {
    NervenetPolicy::new(config, Arc::new(m.clone()), -0.3).unwrap()
}

/// Initial parameters plus noise: the 0.01 action heads would make actor gradients hard to judge.
fn random_params(p: &NervenetPolicy, seed: u64) -> ParamBuf<f64> {
    let mut params = p.new_params::<f64>(&mut rng(seed));
    let noise = gaussian::<f64>(params.len(), 1, 0.3, &mut rng(seed + 1));
    for (v, n) in params.as_mut_slice().iter_mut().zip(noise.col(0).iter()) {
        *v += n;
    }
    params
}

/// (mean, value) of one forward pass, owned.
fn run(p: &NervenetPolicy, params: &ParamBuf<f64>, x: MatRef<'_, f64>) -> (Mat<f64>, Mat<f64>) {
    let mut ws = p.workspace::<f64>(x.nrows());
    let out = p.forward(params, &mut ws, x, Par::Seq);
    (out.mean.to_owned(), out.value.to_owned())
}

fn max_abs(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
    assert_eq!(a.shape(), b.shape());
    let mut m = 0.0f64;
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            m = m.max((a[(i, j)] - b[(i, j)]).abs());
        }
    }
    m
}

#[test]
fn backward_matches_finite_differences_for_every_option() {
    let m = centipede(4);
    for (output, root_skip, activation, fold) in [
        (OutputNetworks::Shared, false, ActivationName::Tanh, true),
        (OutputNetworks::Shared, false, ActivationName::Tanh, false),
        (OutputNetworks::Separate, false, ActivationName::Tanh, true),
        (OutputNetworks::Shared, true, ActivationName::Tanh, true),
        (OutputNetworks::Separate, true, ActivationName::Elu, true),
    ] {
        let config = small_config(output, root_skip, activation);
        let p = policy(&config, &m).with_folded_messages(fold);
        // Folding needs a single edge kind; with root-skip edges the literal evaluation runs.
        assert_eq!(p.folds_messages(), fold && !root_skip);
        let mut params = random_params(&p, 3);
        let batch = 3;
        let x = gaussian::<f64>(batch, p.input_dim(), 1.0, &mut rng(4));
        let mut g = rng(5);
        let c_mean = gaussian::<f64>(batch, p.action_dim(), 1.0, &mut g);
        let c_ls = gaussian::<f64>(1, p.action_dim(), 1.0, &mut g);
        let c_value = gaussian::<f64>(batch, 1, 1.0, &mut g);
        let mut ws = p.workspace::<f64>(batch);
        p.forward(&params, &mut ws, x.as_ref(), Par::Seq);
        let mut grads = params.zeros_like();
        let dout = OutputGrads {
            mean: c_mean.as_ref(),
            log_std: c_ls.as_ref(),
            value: c_value.as_ref(),
        };
        p.backward(&params, &mut grads, &mut ws, x.as_ref(), dout, Par::Seq);
        let opts = GradCheck {
            tol: 1e-5,
            ..GradCheck::default()
        };
        let report = check_params(&mut params, &grads, opts, |theta| {
            let out = p.forward(theta, &mut ws, x.as_ref(), Par::Seq);
            weighted_sum(c_mean.as_ref(), out.mean)
                + weighted_sum(c_ls.as_ref(), out.log_std)
                + weighted_sum(c_value.as_ref(), out.value)
        });
        let what = format!(
            "NerveNet ({output:?}, root_skip {root_skip}, {activation:?}, folded {})",
            p.folds_messages()
        );
        eprintln!("{what}: {report}");
        report.assert_ok(&what);
        assert_eq!(report.checked, p.num_params());
        // Every parameter group receives gradient (the root_skip network only when enabled).
        for e in p.layout().entries() {
            let s = grads.slice(p.layout().find(&e.name).unwrap());
            assert!(
                s.iter().any(|&v| v != 0.0),
                "{what}: no gradient reaches `{}`",
                e.name
            );
        }
    }
}

/// The folded evaluation (message output layer inside the GRU input maps) is the same function with the same
/// gradients as the literal one, on graphs whose nodes all receive messages.
#[test]
fn folded_messages_compute_the_literal_outputs_and_gradients() {
    for (legs, output) in [(2, OutputNetworks::Shared), (4, OutputNetworks::Separate)] {
        let m = centipede(legs);
        let config = small_config(output, false, ActivationName::Tanh);
        let folded = policy(&config, &m);
        assert!(
            folded.folds_messages(),
            "folding is the default where it applies"
        );
        let literal = policy(&config, &m).with_folded_messages(false);
        assert!(!literal.folds_messages());
        let params = random_params(&folded, 11);
        let batch = 5;
        let x = gaussian::<f64>(batch, folded.input_dim(), 1.0, &mut rng(12));
        let mut g = rng(13);
        let c_mean = gaussian::<f64>(batch, folded.action_dim(), 1.0, &mut g);
        let c_ls = gaussian::<f64>(1, folded.action_dim(), 1.0, &mut g);
        let c_value = gaussian::<f64>(batch, 1, 1.0, &mut g);
        let dout = OutputGrads {
            mean: c_mean.as_ref(),
            log_std: c_ls.as_ref(),
            value: c_value.as_ref(),
        };
        let mut results = Vec::new();
        for p in [&folded, &literal] {
            let mut ws = p.workspace::<f64>(batch);
            let out = p.forward(&params, &mut ws, x.as_ref(), Par::Seq);
            let (mean, value) = (out.mean.to_owned(), out.value.to_owned());
            let mut grads = params.zeros_like();
            p.backward(&params, &mut grads, &mut ws, x.as_ref(), dout, Par::Seq);
            results.push((mean, value, grads));
        }
        let (fm, fv, fg) = &results[0];
        let (lm, lv, lg) = &results[1];
        assert!(
            max_abs(fm.as_ref(), lm.as_ref()) < 1e-12,
            "{legs} legs: means differ"
        );
        assert!(
            max_abs(fv.as_ref(), lv.as_ref()) < 1e-12,
            "{legs} legs: values differ"
        );
        for (i, (a, b)) in fg.as_slice().iter().zip(lg.as_slice()).enumerate() {
            assert!(
                (a - b).abs() <= 1e-12 * (1.0 + b.abs()),
                "{legs} legs: gradient of {} is {a} folded, {b} literal",
                folded.layout().label(i)
            );
        }
    }
}

#[test]
fn parameter_names_follow_types_and_edge_kinds() {
    let config = small_config(OutputNetworks::Separate, true, ActivationName::Tanh);
    let p = policy(&config, &centipede(4));
    let names: Vec<&str> = p
        .layout()
        .entries()
        .iter()
        .map(|e| e.name.as_str())
        .collect();
    for want in [
        "input.root.l0.weight",
        "input.hip.l0.bias",
        "embedding.ankle",
        "message.tree.l1.weight",
        "message.root_skip.l0.weight",
        "gru.bodyupdown.ih.weight",
        "gru.root.hh.bias",
        "output.hip.l1.weight",
        "value.l0.weight",
        "log_std",
    ] {
        assert!(names.contains(&want), "`{want}` missing from {names:?}");
    }
    assert!(
        !names.iter().any(|n| n.starts_with("output.root")),
        "the root drives no action"
    );
    // Input widths: the root's 1 scalar, a joint's 2, plus 3·7 vector coordinates; embeddings 1 × E.
    let shape = |n: &str| {
        let e = p.layout().entries().iter().find(|e| e.name == n).unwrap();
        (e.rows, e.cols)
    };
    assert_eq!(shape("input.root.l0.weight"), (22, 4));
    assert_eq!(shape("input.hip.l0.weight"), (23, 4));
    assert_eq!(shape("embedding.hip"), (1, 2));
    assert_eq!(shape("gru.hip.ih.weight"), (6, 18));
    let shared = policy(
        &small_config(OutputNetworks::Shared, false, ActivationName::Tanh),
        &centipede(4),
    );
    let names: Vec<&str> = shared
        .layout()
        .entries()
        .iter()
        .map(|e| e.name.as_str())
        .collect();
    assert!(names.contains(&"output.l0.weight") && !names.iter().any(|n| n.contains("root_skip")));
}

/// Every parameter but log σ (one per action, as the MLP policy's) is named by type or edge kind and has the
/// same shape and offset on every Centipede; log σ comes last.
#[test]
fn one_layout_for_centipedes_of_any_length() {
    for output in [OutputNetworks::Shared, OutputNetworks::Separate] {
        let config = small_config(output, true, ActivationName::Tanh);
        let policies: Vec<NervenetPolicy> = [4, 6, 10]
            .iter()
            .map(|&legs| policy(&config, &centipede(legs)))
            .collect();
        let four = &policies[0];
        let dims: Vec<usize> = policies.iter().map(|p| p.action_dim()).collect();
        assert_eq!(dims, [10, 16, 28]);
        // log σ is per joint type, so no parameter depends on the number of legs.
        let log_std = four.layout().entry(four.log_std());
        assert_eq!((log_std.rows, log_std.cols), (1, 4), "{output:?}");
        let params4 = random_params(four, 1);
        for p in &policies[1..] {
            assert_eq!(**p.layout(), **four.layout(), "{output:?}");
            assert_ne!(four.input_dim(), p.input_dim());
            // Parameters trained on one Centipede run unchanged on another.
            let x = gaussian::<f64>(2, p.input_dim(), 1.0, &mut rng(2));
            let mut ws = p.workspace::<f64>(2);
            let out = p.forward(&params4, &mut ws, x.as_ref(), Par::Seq);
            assert!(out.mean.is_all_finite() && out.value.is_all_finite());
            assert_eq!(out.mean.shape(), (2, p.action_dim()));
            // Every action of one joint type shares its type's log σ.
            let ls = params4.slice(four.log_std());
            for (a, node) in p
                .morphology()
                .nodes
                .iter()
                .filter_map(|n| n.action.map(|a| (a, n)))
            {
                assert_eq!(out.log_std[(0, a)], ls[node.node_type - 1]);
            }
        }
    }
}

#[test]
fn permuting_nodes_permutes_outputs() {
    let m = centipede(6);
    // Reverse all joints: nodes of one type change their relative order, so the slots change too.
    let order: Vec<usize> = std::iter::once(0).chain((1..m.num_nodes()).rev()).collect();
    for renumber in [false, true] {
        let pm = permuted(&m, &order, renumber);
        for config in [
            small_config(OutputNetworks::Separate, true, ActivationName::Tanh),
            small_config(OutputNetworks::Shared, false, ActivationName::Elu),
        ] {
            let (p, pp) = (policy(&config, &m), policy(&config, &pm));
            assert_eq!(**p.layout(), **pp.layout());
            let params = random_params(&p, 7);
            let x = features(&m.feature_layout(), 5, 8);
            let px = permute_features(&x, &m.feature_layout(), &pm.feature_layout(), &order);
            let (mean, value) = run(&p, &params, x.as_ref());
            let (pmean, pvalue) = run(&pp, &params, px.as_ref());
            assert!(max_abs(value.as_ref(), pvalue.as_ref()) < 1e-10);
            // Each joint's action mean follows it to its new action index.
            for (new, &old) in order.iter().enumerate().skip(1) {
                let (a_old, a_new) = (m.nodes[old].action.unwrap(), pm.nodes[new].action.unwrap());
                for i in 0..5 {
                    let d = (mean[(i, a_old)] - pmean[(i, a_new)]).abs();
                    assert!(
                        d < 1e-10,
                        "joint {} (renumber {renumber}): {d}",
                        m.nodes[old].name
                    );
                }
            }
            if renumber {
                assert!(
                    max_abs(mean.as_ref(), pmean.as_ref()) > 1e-3,
                    "the permutation must move columns"
                );
            }
            // f32 to 1e-5 as well.
            let params32 = params.cast::<f32>();
            let mut ws = p.workspace::<f32>(5);
            let mut pws = pp.workspace::<f32>(5);
            let x32 = x.as_ref().map(|&v| v as f32);
            let px32 = px.as_ref().map(|&v| v as f32);
            let out = p.forward(&params32, &mut ws, x32.as_ref(), Par::Seq);
            let pout = pp.forward(&params32, &mut pws, px32.as_ref(), Par::Seq);
            for (new, &old) in order.iter().enumerate().skip(1) {
                let (a_old, a_new) = (m.nodes[old].action.unwrap(), pm.nodes[new].action.unwrap());
                for i in 0..5 {
                    assert!((out.mean[(i, a_old)] - pout.mean[(i, a_new)]).abs() < 1e-5);
                }
            }
            for i in 0..5 {
                assert!((out.value[(i, 0)] - pout.value[(i, 0)]).abs() < 1e-5);
            }
        }
    }
}

/// NerveNet reads vectors as raw world-frame numbers: rotating the world about gravity changes its outputs
/// (CoordiGraph's invariance is tested in tests/suite/graph_symmetry.rs).
#[test]
fn rotation_about_gravity_changes_outputs() {
    let m = centipede(6);
    let p = policy(
        &small_config(OutputNetworks::Shared, true, ActivationName::Tanh),
        &m,
    );
    let params = random_params(&p, 11);
    let x = features(&m.feature_layout(), 4, 12);
    let (mean, value) = run(&p, &params, x.as_ref());
    for angle in [0.3, std::f64::consts::FRAC_PI_2, 2.5] {
        let rx = rotate_about_z(&x, &m.feature_layout(), angle);
        let (rmean, rvalue) = run(&p, &params, rx.as_ref());
        assert!(
            max_abs(mean.as_ref(), rmean.as_ref()) > 1e-3,
            "angle {angle}: means unchanged"
        );
        assert!(
            max_abs(value.as_ref(), rvalue.as_ref()) > 1e-3,
            "angle {angle}: value unchanged"
        );
    }
    // The rotation itself is sound: a full turn gives the same outputs back.
    let full = rotate_about_z(&x, &m.feature_layout(), 2.0 * std::f64::consts::PI);
    let (fmean, fvalue) = run(&p, &params, full.as_ref());
    assert!(
        max_abs(mean.as_ref(), fmean.as_ref()) < 1e-9
            && max_abs(value.as_ref(), fvalue.as_ref()) < 1e-9
    );
}

#[test]
fn workspaces_are_reusable_across_batch_sizes_and_threads() {
    let m = centipede(6);
    let p = policy(
        &small_config(OutputNetworks::Separate, true, ActivationName::Tanh),
        &m,
    );
    let params = random_params(&p, 2);
    let x = features(&m.feature_layout(), 9, 3);
    assert_workspaces_reusable(&p, &params, &x);
}

#[test]
fn checkpoints_round_trip_and_specs_rebuild() {
    let m = Arc::new(centipede(6));
    let config = small_config(OutputNetworks::Separate, true, ActivationName::Tanh);
    let p = NervenetPolicy::new(&config, m.clone(), -0.3).unwrap();
    let params = p.new_params::<f32>(&mut rng(1));
    assert!(params.slice(p.log_std()).iter().all(|&v| v == -0.3));
    // A spec for another morphology, another kind or a broken config is refused.
    assert_checkpoint_round_trip(
        &p,
        "nervenet",
        "mlp",
        serde_json::json!({ "hidden": "wide" }),
        NervenetPolicy::from_spec,
    );
    let bytes = save_policy(&p, &params);
    // Same layout, different root_skip: the checkpoint of a policy with a different config does not load.
    let shared = NervenetPolicy::new(
        &small_config(OutputNetworks::Shared, true, ActivationName::Tanh),
        m,
        -0.3,
    )
    .unwrap();
    let mut buf = ParamBuf::<f32>::zeros(shared.layout());
    assert!(matches!(
        load_policy(&shared, &mut buf, &bytes),
        Err(PolicyError::ArchitectureMismatch { .. })
    ));
}

#[test]
fn invalid_configs_and_morphologies_are_rejected() {
    let m = centipede(4);
    let config = NervenetConfig {
        type_embedding: NervenetConfig::default().hidden,
        ..NervenetConfig::default()
    };
    let err = NervenetPolicy::new(&config, Arc::new(m.clone()), 0.0).unwrap_err();
    assert!(err.to_string().contains("type_embedding"), "{err}");
    assert!(
        NervenetPolicy::new(&NervenetConfig::default(), Arc::new(m.clone()), f64::NAN).is_err()
    );

    let broken = |edit: &dyn Fn(&mut Morphology), needle: &str| {
        let mut bad = m.clone();
        edit(&mut bad);
        let err = NervenetPolicy::new(&NervenetConfig::default(), Arc::new(bad), 0.0).unwrap_err();
        assert!(matches!(err, PolicyError::InvalidConfig(_)), "{err}");
        assert!(err.to_string().contains(needle), "`{needle}` not in: {err}");
    };
    broken(
        &|m| m.nodes[3].action = None,
        "node 3 (`righthip_0`) drives no action",
    );
    broken(
        &|m| m.nodes[2].action = Some(0),
        "action 0 is driven by two nodes",
    );
    broken(&|m| m.nodes[4].node_type = 9, "has type 9 of 5");
    broken(&|m| m.nodes[5].node_type = 0, "has the root's type 0");
    broken(
        &|m| m.node_types[2].name = "hip".into(),
        "`hip` appears twice",
    );
    broken(&|m| m.tree_edges[0].to = 40, "tree edge 1 → 40");
    broken(
        &|m| {
            m.shape.pop();
        },
        "10 shape rows for 11 nodes",
    );
    broken(&|m| m.action_dim = 3, "11 nodes for 3 actions");
}

/// Nanoseconds the calling thread has spent on a CPU (Linux): with other jobs sharing the cores this is closer
/// to the time on an idle machine than the wall clock.
fn thread_cpu_ns() -> Option<u64> {
    let stat = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    stat.split_whitespace().next()?.parse().ok()
}

/// Forward + backward + Adam on CentipedeSix-sized input (17 nodes, hidden 64, 4 steps, batch 512), f32.
fn bench_centipede_six_batch_512(par: Par, threads: &str) {
    let m = centipede(6);
    assert_eq!(m.num_nodes(), 17);
    for root_skip in [false, true] {
        let config = NervenetConfig {
            hidden: 64,
            type_embedding: 32,
            node_hidden: 64,
            network: vec![64, 64],
            output: OutputNetworks::Shared,
            root_skip,
            propagation_steps: 4,
            activation: ActivationName::Tanh,
            critic: CriticNetwork::Shared,
        };
        let p = policy(&config, &m);
        let batch = 512;
        let mut params = p.new_params::<f32>(&mut rng(1));
        let mut grads = params.zeros_like();
        let mut adam = Adam::new(&params, AdamConfig::default());
        let x = features(&m.feature_layout(), batch, 2)
            .as_ref()
            .map(|&v| v as f32);
        let c_mean = gaussian::<f32>(batch, p.action_dim(), 1.0, &mut rng(3));
        let c_value = gaussian::<f32>(batch, 1, 1.0, &mut rng(4));
        let c_ls = gaussian::<f32>(1, p.action_dim(), 1.0, &mut rng(5));
        let mut ws = p.workspace::<f32>(batch);
        let mut step = || {
            p.forward(&params, &mut ws, x.as_ref(), par);
            grads.fill_zero();
            let dout = OutputGrads {
                mean: c_mean.as_ref(),
                log_std: c_ls.as_ref(),
                value: c_value.as_ref(),
            };
            p.backward(&params, &mut grads, &mut ws, x.as_ref(), dout, par);
            adam.step(&mut params, &grads);
        };
        step();
        let reps = 10;
        let mut times = Vec::with_capacity(reps);
        let mut cpu = Vec::with_capacity(reps);
        for _ in 0..reps {
            let (t, c) = (Instant::now(), thread_cpu_ns());
            step();
            times.push(t.elapsed().as_secs_f64() * 1e3);
            if let (Some(c0), Some(c1)) = (c, thread_cpu_ns()) {
                cpu.push((c1 - c0) as f64 * 1e-6);
            }
        }
        times.sort_by(f64::total_cmp);
        cpu.sort_by(f64::total_cmp);
        // With one thread, the calling thread's CPU time is the step's; with two, only the caller's share.
        let cpu_note = match cpu.get(reps / 2) {
            Some(c) if matches!(par, Par::Seq) => format!(", on-CPU median {c:.1} ms"),
            _ => String::new(),
        };
        eprintln!(
            "NerveNet CentipedeSix (root_skip {root_skip}), batch {batch}, {threads}: forward+backward+Adam \
             wall median {:.1} ms, min {:.1} ms{cpu_note}",
            times[reps / 2],
            times[0]
        );
    }
}

/// `cargo test --release --test suite policy_nervenet::bench -- --ignored --nocapture --test-threads 1`
#[test]
#[ignore]
fn bench_one_thread() {
    bench_centipede_six_batch_512(Par::Seq, "1 thread");
}

#[test]
#[ignore]
fn bench_two_threads() {
    bench_centipede_six_batch_512(Par::rayon(2), "2 threads");
}
