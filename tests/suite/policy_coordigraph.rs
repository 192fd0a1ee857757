//! CoordigraphPolicy: whole-policy gradients against f64 finite differences for every option combination that
//! changes the graph of computation, parameter names and shapes, the axis torque head by hand, one parameter
//! set for every Centipede (synthetic and the real agents), workspace reuse, thread-count determinism,
//! checkpoints and rejected inputs. Timing (ignored): forward + backward + Adam on a CentipedeSix-sized batch.
//! The symmetry claims are tested in tests/suite/graph_symmetry.rs.

use crate::synthetic_graphs;

use std::sync::Arc;
use std::time::Instant;

use coordigraph::graph::{Morphology, JOINT_AXIS_CHANNEL, NUM_VECTOR_CHANNELS};
use coordigraph::nn::gradcheck::{check_params, weighted_sum, GradCheck};
use coordigraph::nn::init::{gaussian, rng};
use coordigraph::nn::{Adam, AdamConfig, ParamBuf};
use coordigraph::policy::config::{
    CoordigraphConfig, CriticNetwork, GramNorm, OutputNetworks, TorqueHead, TorqueScale,
};
use coordigraph::policy::{
    load_policy, save_policy, ActivationName, CoordigraphPolicy, OutputGrads, Policy, PolicyError,
};
use faer::{Mat, MatRef, Par};
use serde_json::Value;
use synthetic_graphs::{
    assert_checkpoint_round_trip, assert_workspaces_reusable, centipede, features,
};

/// A small CoordiGraph: H 5, node_hidden 4, network [3], k 9.
fn small(
    subequivariant: bool,
    torque: TorqueHead,
    output: OutputNetworks,
    root_skip: bool,
    directionality: bool,
    propagation_steps: usize,
    activation: ActivationName,
) -> CoordigraphConfig {
    CoordigraphConfig {
        hidden: 5,
        node_hidden: 4,
        network: vec![3],
        output,
        root_skip,
        propagation_steps,
        // The least k that keeps every vector channel: 7 input channels plus g and d.
        matrix_embedding: 9,
        subequivariant,
        directionality,
        torque,
        gram_norm: GramNorm::Input,
        torque_scale: TorqueScale::Raw,
        activation,
        critic: CriticNetwork::Shared,
    }
}

/// `config` with a separate critic network.
fn with_separate_critic(config: CoordigraphConfig) -> CoordigraphConfig {
    CoordigraphConfig {
        critic: CriticNetwork::Separate,
        ..config
    }
}

/// `config` with `gram_norm: output`.
fn output_norm(config: CoordigraphConfig) -> CoordigraphConfig {
    CoordigraphConfig {
        gram_norm: GramNorm::Output,
        ..config
    }
}

/// `config` with `gram_norm: output` and the action means divided by the last layer's ‖P‖_F + 1.
fn scaled_torque(config: CoordigraphConfig) -> CoordigraphConfig {
    CoordigraphConfig {
        torque_scale: TorqueScale::Gram,
        ..output_norm(config)
    }
}

fn default_small() -> CoordigraphConfig {
    small(
        true,
        TorqueHead::Invariant,
        OutputNetworks::Separate,
        true,
        true,
        2,
        ActivationName::Tanh,
    )
}

fn policy(config: &CoordigraphConfig, m: &Morphology) -> CoordigraphPolicy {
    CoordigraphPolicy::new(config, Arc::new(m.clone()), -0.3).unwrap()
}

/// Initial parameters plus noise: the 0.01 action heads would make actor gradients hard to judge.
fn random_params(p: &CoordigraphPolicy, seed: u64) -> ParamBuf<f64> {
    let mut params = p.new_params::<f64>(&mut rng(seed));
    let noise = gaussian::<f64>(params.len(), 1, 0.3, &mut rng(seed + 1));
    for (v, n) in params.as_mut_slice().iter_mut().zip(noise.col(0).iter()) {
        *v += n;
    }
    params
}

/// (mean, value) of one forward pass, owned.
fn run(p: &CoordigraphPolicy, params: &ParamBuf<f64>, x: MatRef<'_, f64>) -> (Mat<f64>, Mat<f64>) {
    let mut ws = p.workspace::<f64>(x.nrows());
    let out = p.forward(params, &mut ws, x, Par::Seq);
    (out.mean.to_owned(), out.value.to_owned())
}

fn names(p: &CoordigraphPolicy) -> Vec<String> {
    p.layout()
        .entries()
        .iter()
        .map(|e| e.name.clone())
        .collect()
}

#[test]
fn backward_matches_finite_differences_for_every_option() {
    use ActivationName::{Elu, Tanh};
    use OutputNetworks::{Separate, Shared};
    use TorqueHead::{Axis, Invariant};
    let m = centipede(4);
    // Each line changes what is computed: torque head, output networks, root-skip edges, |G|, the vector
    // updates (absent with one layer), the ablation's raw-vector inputs, the activation, `gram_norm: output`
    // (raw P, scaled updates, residual + LayerNorm) with either head and with and without vector updates.
    let cases = [
        small(true, Invariant, Shared, false, true, 2, Tanh),
        small(true, Invariant, Separate, true, true, 2, Tanh),
        small(true, Invariant, Shared, true, false, 1, Tanh),
        small(true, Axis, Shared, true, false, 2, Tanh),
        small(true, Axis, Separate, false, true, 3, Elu),
        small(false, Invariant, Separate, true, true, 2, Tanh),
        small(false, Invariant, Shared, false, false, 1, Elu),
        with_separate_critic(small(true, Invariant, Separate, true, true, 2, Tanh)),
        with_separate_critic(small(true, Axis, Shared, false, false, 2, Elu)),
        with_separate_critic(small(false, Invariant, Shared, true, true, 1, Tanh)),
        output_norm(small(true, Invariant, Shared, false, true, 2, Tanh)),
        output_norm(small(true, Invariant, Separate, true, false, 1, Tanh)),
        output_norm(small(true, Axis, Shared, true, false, 2, Tanh)),
        output_norm(small(true, Axis, Separate, false, true, 3, Elu)),
        scaled_torque(small(true, Invariant, Separate, true, true, 2, Tanh)),
        scaled_torque(small(true, Axis, Shared, false, false, 1, Tanh)),
        with_separate_critic(scaled_torque(small(
            true, Invariant, Shared, true, false, 3, Elu,
        ))),
    ];
    for config in cases {
        let p = policy(&config, &m);
        let mut params = random_params(&p, 3);
        let batch = 2;
        let x = features(&m.feature_layout(), batch, 4);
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
        // Central differences of this deep a network carry ~1e-10 absolute rounding error (ε·|L|/h, reduced by
        // a larger h), so entries below 1e-4 are judged by absolute error (1e-9); a wrong term is off by O(1)
        // relative. The layers' own checks (tests/suite/nn_subequivariant.rs, tests/suite/nn_graph_ops.rs) are tighter.
        let opts = GradCheck {
            h: 3e-5,
            tol: 1e-5,
            floor: 1e-4,
        };
        let report = check_params(&mut params, &grads, opts, |theta| {
            let out = p.forward(theta, &mut ws, x.as_ref(), Par::Seq);
            weighted_sum(c_mean.as_ref(), out.mean)
                + weighted_sum(c_ls.as_ref(), out.log_std)
                + weighted_sum(c_value.as_ref(), out.value)
        });
        let what = format!(
            "CoordiGraph (subequivariant {}, gram_norm {:?}, torque_scale {:?}, {:?}, {:?}, root_skip {}, \
             directionality {}, {} steps, {:?}, critic {:?})",
            config.subequivariant,
            config.gram_norm,
            config.torque_scale,
            config.torque,
            config.output,
            config.root_skip,
            config.directionality,
            config.propagation_steps,
            config.activation,
            config.critic
        );
        eprintln!("{what}: {report}");
        report.assert_ok(&what);
        assert_eq!(report.checked, p.num_params());
        for e in p.layout().entries() {
            let s = grads.slice(p.layout().find(&e.name).unwrap());
            assert!(
                s.iter().any(|&v| v != 0.0),
                "{what}: no gradient reaches `{}`",
                e.name
            );
        }

        // Backward accumulates: a second call doubles the gradient.
        let mut twice = grads.clone();
        p.forward(&params, &mut ws, x.as_ref(), Par::Seq);
        p.backward(&params, &mut twice, &mut ws, x.as_ref(), dout, Par::Seq);
        for (t, g) in twice.as_slice().iter().zip(grads.as_slice()) {
            assert!((t - 2.0 * g).abs() <= 1e-12 * g.abs().max(1.0));
        }
    }
}

#[test]
fn parameters_are_named_by_type_and_layer() {
    let p = policy(&default_small(), &centipede(4));
    let all = names(&p);
    for want in [
        "input.root.l0.weight",
        "input.hip.l0.bias",
        "layer0.mix.weight",
        "layer1.mix.weight",
        "layer0.invariant.weight",
        "layer0.message.weight",
        "layer1.message.bias",
        "layer0.gru.ih.weight",
        "layer0.update.weight",
        "output.ankle.l1.weight",
        "value.l0.weight",
        "log_std",
    ] {
        assert!(
            all.iter().any(|n| n == want),
            "`{want}` missing from {all:?}"
        );
    }
    assert!(
        !all.iter().any(|n| n.starts_with("layer1.update")),
        "the last layer's vectors feed nothing, so it has no update"
    );
    assert!(
        !all.iter().any(|n| n.starts_with("output.root")),
        "the root drives no action"
    );
    let shape = |n: &str| {
        let e = p.layout().entries().iter().find(|e| e.name == n).unwrap();
        (e.rows, e.cols)
    };
    // Scalars + 9 shape features; 7 channels mixed into k − |G| = 7; [vech(Q) (45), h (5), s (9)] → 4;
    // [W_s | W_r]; W_c: H → k·m; one log σ per joint type.
    assert_eq!(shape("input.root.l0.weight"), (1 + 9, 5));
    assert_eq!(shape("input.hip.l0.weight"), (2 + 9, 5));
    assert_eq!(shape("layer0.mix.weight"), (NUM_VECTOR_CHANNELS, 7));
    assert_eq!(shape("layer0.invariant.weight"), (45 + 5 + 9, 4));
    assert_eq!(shape("layer0.message.weight"), (4, 10));
    assert_eq!(shape("layer0.message.bias"), (1, 5));
    assert_eq!(shape("layer0.update.weight"), (5, 9 * NUM_VECTOR_CHANNELS));
    assert_eq!(shape("output.hip.l0.weight"), (45 + 5, 3));
    assert_eq!(shape("log_std"), (1, 4));

    // Without directionality one more mixed channel; the ablation feeds raw vectors and G to the input.
    let no_d = policy(
        &CoordigraphConfig {
            directionality: false,
            ..default_small()
        },
        &centipede(4),
    );
    let shape_of = |p: &CoordigraphPolicy, n: &str| {
        let e = p.layout().entries().iter().find(|e| e.name == n).unwrap();
        (e.rows, e.cols)
    };
    assert_eq!(
        shape_of(&no_d, "layer0.mix.weight"),
        (NUM_VECTOR_CHANNELS, 8)
    );
    let ablation = policy(
        &CoordigraphConfig {
            subequivariant: false,
            ..default_small()
        },
        &centipede(4),
    );
    assert_eq!(
        shape_of(&ablation, "input.hip.l0.weight"),
        (2 + 21 + 6 + 9, 5)
    );
    assert_eq!(shape_of(&ablation, "layer0.invariant.weight"), (5 + 9, 4));
    assert_eq!(shape_of(&ablation, "output.hip.l0.weight"), (5, 3));
    assert!(!names(&ablation)
        .iter()
        .any(|n| n.contains("mix") || n.contains("update")));
    let axis = policy(
        &CoordigraphConfig {
            torque: TorqueHead::Axis,
            output: OutputNetworks::Shared,
            ..default_small()
        },
        &centipede(4),
    );
    assert_eq!(shape_of(&axis, "output.l0.weight"), (5, 3));
    assert_eq!(
        shape_of(&axis, "output.l1.weight"),
        (3, 9),
        "w has k entries"
    );

    // `gram_norm: output` adds one LayerNorm per layer and changes no other shape; `input` has none.
    assert!(!all.iter().any(|n| n.contains(".norm.")));
    let out = policy(&output_norm(default_small()), &centipede(4));
    for l in 0..2 {
        assert_eq!(shape_of(&out, &format!("layer{l}.norm.gain")), (1, 5));
        assert_eq!(shape_of(&out, &format!("layer{l}.norm.bias")), (1, 5));
    }
    let mut without_norm: Vec<_> = out
        .layout()
        .entries()
        .iter()
        .filter(|e| !e.name.contains(".norm."))
        .map(|e| (e.name.clone(), e.rows, e.cols))
        .collect();
    let mut input_entries: Vec<_> = p
        .layout()
        .entries()
        .iter()
        .map(|e| (e.name.clone(), e.rows, e.cols))
        .collect();
    without_norm.sort();
    input_entries.sort();
    assert_eq!(without_norm, input_entries);
    // LayerNorm starts as the identity affine map: gain 1, bias 0.
    let params = out.new_params::<f64>(&mut rng(1));
    assert!(params
        .slice(out.layout().find("layer1.norm.gain").unwrap())
        .iter()
        .all(|&g| g == 1.0));
    assert!(params
        .slice(out.layout().find("layer1.norm.bias").unwrap())
        .iter()
        .all(|&b| b == 0.0));
}

/// `gram_norm_means` is the mean ‖P‖_F of `P = Z'ᵀZ'` per layer, computed here by hand: with layer 0's vector
/// update zeroed, `Z¹ = Z⁰` (the input vectors), so each layer's `Z' = [Z⁰ W_z^l, g, d]`. The same in both
/// modes; empty without `subequivariant`.
#[test]
fn gram_norm_means_are_the_mean_frobenius_norm_per_layer() {
    let m = centipede(4);
    let layout = m.feature_layout();
    let batch = 3;
    let x = features(&layout, batch, 9);
    for gram_norm in [GramNorm::Input, GramNorm::Output] {
        let config = CoordigraphConfig {
            gram_norm,
            ..default_small()
        };
        let p = policy(&config, &m);
        let mut params = random_params(&p, 2);
        for name in ["layer0.update.weight", "layer0.update.bias"] {
            params.slice_mut(p.layout().find(name).unwrap()).fill(0.0);
        }
        let mut ws = p.workspace::<f64>(batch);
        assert_eq!(
            ws.gram_norm_means(),
            &[0.0, 0.0],
            "zeros before a forward pass"
        );
        p.forward(&params, &mut ws, x.as_ref(), Par::Seq);
        let got = ws.gram_norm_means().to_vec();
        assert_eq!(got.len(), config.propagation_steps);
        let k = config.matrix_embedding;
        for (l, &got) in got.iter().enumerate() {
            let w = params.view(p.layout().find(&format!("layer{l}.mix.weight")).unwrap());
            let mut sum = 0.0;
            for r in 0..batch {
                for n in 0..m.num_nodes() {
                    // Z' (3 × k): mixed channels, then g and d.
                    let mut zp = vec![[0.0f64; 3]; k];
                    for (j, col) in zp.iter_mut().enumerate().take(k - 2) {
                        for c in 0..NUM_VECTOR_CHANNELS {
                            for a in 0..3 {
                                col[a] += x[(r, layout.vector(n, c) + a)] * w[(c, j)];
                            }
                        }
                    }
                    for a in 0..3 {
                        zp[k - 2][a] = x[(r, layout.gravity() + a)];
                        zp[k - 1][a] = x[(r, layout.direction() + a)];
                    }
                    let mut norm2 = 0.0;
                    for i in 0..k {
                        for j in 0..k {
                            let pij: f64 = (0..3).map(|a| zp[i][a] * zp[j][a]).sum();
                            norm2 += pij * pij;
                        }
                    }
                    sum += norm2.sqrt();
                }
            }
            let want = sum / (batch * m.num_nodes()) as f64;
            assert!(
                (got - want).abs() <= 1e-10 * want,
                "{gram_norm:?}, layer {l}: {got} against {want}"
            );
        }
        assert!((got[0] - got[1]).abs() > 1e-6, "layers differ: {got:?}");
    }
    let ablation = policy(
        &CoordigraphConfig {
            subequivariant: false,
            ..default_small()
        },
        &m,
    );
    let params = random_params(&ablation, 2);
    let mut ws = ablation.workspace::<f64>(batch);
    ablation.forward(&params, &mut ws, x.as_ref(), Par::Seq);
    assert!(ws.gram_norm_means().is_empty());
}

/// `gram_norm: input` is the default, and `output` a different function of the same parameters (its LayerNorms
/// aside).
#[test]
fn gram_norm_output_changes_the_function_and_input_is_the_default() {
    assert_eq!(CoordigraphConfig::default().gram_norm, GramNorm::Input);
    let m = centipede(4);
    let x = features(&m.feature_layout(), 2, 4);
    let config = default_small();
    let (pi, po) = (policy(&config, &m), policy(&output_norm(config), &m));
    let params_o = random_params(&po, 3);
    // The input-mode parameters: every entry of the output-mode buffer but the LayerNorms.
    let mut params_i = pi.new_params::<f64>(&mut rng(0));
    for e in pi.layout().entries() {
        let (src, dst) = (
            po.layout().find(&e.name).unwrap(),
            pi.layout().find(&e.name).unwrap(),
        );
        params_i.slice_mut(dst).copy_from_slice(params_o.slice(src));
    }
    let (mi, vi) = run(&pi, &params_i, x.as_ref());
    let (mo, vo) = run(&po, &params_o, x.as_ref());
    let diff = |a: &Mat<f64>, b: &Mat<f64>| {
        let mut d = 0.0f64;
        for j in 0..a.ncols() {
            for i in 0..a.nrows() {
                d = d.max((a[(i, j)] - b[(i, j)]).abs());
            }
        }
        d
    };
    assert!(diff(&mi, &mo) > 1e-6 && diff(&vi, &vo) > 1e-6);
}

/// With the weight network's last layer zeroed and its bias β, `w = β` for every node, so each torque is
/// `Σ_i β_i ⟨Z'_i, axis⟩` with `Z' = [Z W_z, g, d]` of the input vectors: computed here by hand.
#[test]
fn axis_torque_is_the_dot_product_with_the_joint_axis() {
    let m = centipede(4);
    for (steps, directionality) in [(1, true), (2, false)] {
        let config = CoordigraphConfig {
            torque: TorqueHead::Axis,
            output: OutputNetworks::Separate,
            propagation_steps: steps,
            directionality,
            ..default_small()
        };
        let p = policy(&config, &m);
        let mut params = random_params(&p, 21);
        let layout = p.layout().clone();
        let k = config.matrix_embedding;
        let beta: Vec<f64> = (0..k).map(|i| 0.5 - 0.3 * i as f64).collect();
        let heads: Vec<String> = names(&p)
            .into_iter()
            .filter(|n| n.starts_with("output.") && n.ends_with(".l1.weight"))
            .collect();
        assert_eq!(heads.len(), 4);
        for w in &heads {
            params.slice_mut(layout.find(w).unwrap()).fill(0.0);
            let b = layout.find(&w.replace("weight", "bias")).unwrap();
            params.slice_mut(b).copy_from_slice(&beta);
        }
        // Z entering the last layer is the input's: with two layers, zero layer 0's vector update.
        if steps == 2 {
            for n in ["layer0.update.weight", "layer0.update.bias"] {
                params.slice_mut(layout.find(n).unwrap()).fill(0.0);
            }
        }
        let mix = params.view(
            layout
                .find(&format!("layer{}.mix.weight", steps - 1))
                .unwrap(),
        );
        let x = features(&m.feature_layout(), 3, 22);
        let (mean, _) = run(&p, &params, x.as_ref());
        let f = m.feature_layout();
        let globals = if directionality { 2 } else { 1 };
        for (n, node) in m.nodes.iter().enumerate().skip(1) {
            let vec3 = |off: usize, r: usize| [x[(r, off)], x[(r, off + 1)], x[(r, off + 2)]];
            for r in 0..3 {
                let axis = vec3(f.vector(n, JOINT_AXIS_CHANNEL), r);
                let mut u = [0.0; 3];
                for (i, &bi) in beta.iter().enumerate() {
                    let zi: [f64; 3] = if i < k - globals {
                        core::array::from_fn(|a| {
                            (0..NUM_VECTOR_CHANNELS)
                                .map(|c| vec3(f.vector(n, c), r)[a] * mix[(c, i)])
                                .sum()
                        })
                    } else if i == k - globals {
                        vec3(f.gravity(), r)
                    } else {
                        vec3(f.direction(), r)
                    };
                    for a in 0..3 {
                        u[a] += bi * zi[a];
                    }
                }
                let torque: f64 = (0..3).map(|a| u[a] * axis[a]).sum();
                let got = mean[(r, node.action.unwrap())];
                assert!(
                    (got - torque).abs() < 1e-12 * torque.abs().max(1.0),
                    "{steps} steps, node {}: {got} vs {torque}",
                    node.name
                );
            }
        }
    }
}

/// One config gives one layout on every Centipede (log σ is per joint type), so parameters initialised for
/// CentipedeFour run unchanged on CentipedeSix and CentipedeTen.
fn check_transfer(morphologies: &[Morphology]) {
    for config in [
        default_small(),
        CoordigraphConfig {
            torque: TorqueHead::Axis,
            output: OutputNetworks::Shared,
            ..default_small()
        },
        CoordigraphConfig {
            subequivariant: false,
            directionality: false,
            ..default_small()
        },
        CoordigraphConfig::default(),
    ] {
        let policies: Vec<CoordigraphPolicy> =
            morphologies.iter().map(|m| policy(&config, m)).collect();
        let four = &policies[0];
        let params = four.new_params::<f32>(&mut rng(1));
        for (p, m) in policies.iter().zip(morphologies) {
            assert_eq!(**p.layout(), **four.layout(), "{}", m.env_name);
            let x = features(&m.feature_layout(), 3, 2)
                .as_ref()
                .map(|&v| v as f32);
            let mut ws = p.workspace::<f32>(3);
            let out = p.forward(&params, &mut ws, x.as_ref(), Par::Seq);
            assert_eq!(out.mean.shape(), (3, m.action_dim), "{}", m.env_name);
            assert!(
                out.mean.is_all_finite()
                    && out.value.is_all_finite()
                    && out.log_std.is_all_finite(),
                "{}",
                m.env_name
            );
            assert!(out.log_std.col_iter().all(|c| c[0] == -0.3));
        }
        let dims: Vec<usize> = policies.iter().map(|p| p.action_dim()).collect();
        assert!(dims[0] < dims[1] && dims[1] < dims[2], "{dims:?}");
    }
}

#[test]
fn one_parameter_set_for_synthetic_centipedes() {
    check_transfer(&[centipede(4), centipede(6), centipede(10)]);
}

#[test]
fn one_parameter_set_for_the_real_centipedes() {
    let real: Vec<Morphology> = ["centipede_four", "centipede_six", "centipede_ten"]
        .iter()
        .map(|name| Morphology::for_env(name, &Value::Null).unwrap())
        .collect();
    assert_eq!(
        real[1].num_nodes(),
        17,
        "CentipedeSix: the benchmark's graph size"
    );
    check_transfer(&real);
}

#[test]
fn runs_on_every_agent() {
    for name in coordigraph::envs::PAPER_ENVS {
        let m = Morphology::for_env(name, &Value::Null).unwrap();
        for config in [
            CoordigraphConfig::default(),
            CoordigraphConfig {
                torque: TorqueHead::Axis,
                output: OutputNetworks::Separate,
                ..default_small()
            },
        ] {
            let p = policy(&config, &m);
            let params = p.new_params::<f32>(&mut rng(3));
            let x = features(&m.feature_layout(), 4, 5)
                .as_ref()
                .map(|&v| v as f32);
            let mut ws = p.workspace::<f32>(4);
            let out = p.forward(&params, &mut ws, x.as_ref(), Par::Seq);
            assert_eq!(out.mean.shape(), (4, m.action_dim), "{name}");
            assert!(
                out.mean.is_all_finite() && out.value.is_all_finite(),
                "{name}"
            );
            let mut grads = params.zeros_like();
            let ones_mean = Mat::<f32>::from_fn(4, m.action_dim, |_, _| 1.0);
            let ones_ls = Mat::<f32>::from_fn(1, m.action_dim, |_, _| 1.0);
            let ones_value = Mat::<f32>::from_fn(4, 1, |_, _| 1.0);
            let dout = OutputGrads {
                mean: ones_mean.as_ref(),
                log_std: ones_ls.as_ref(),
                value: ones_value.as_ref(),
            };
            p.backward(&params, &mut grads, &mut ws, x.as_ref(), dout, Par::Seq);
            assert!(grads.as_slice().iter().all(|g| g.is_finite()), "{name}");
        }
    }
}

#[test]
fn workspaces_are_reusable_across_batch_sizes_and_threads() {
    let m = centipede(6);
    for config in [
        default_small(),
        CoordigraphConfig {
            torque: TorqueHead::Axis,
            ..default_small()
        },
    ] {
        let p = policy(&config, &m);
        let params = random_params(&p, 2);
        let x = features(&m.feature_layout(), 9, 3);
        assert_workspaces_reusable(&p, &params, &x);
    }
}

#[test]
fn f32_agrees_with_f64() {
    let m = centipede(6);
    let p = policy(&CoordigraphConfig::default(), &m);
    let params = random_params(&p, 8);
    let x = features(&m.feature_layout(), 6, 9);
    let (mean, value) = run(&p, &params, x.as_ref());
    let params32 = params.cast::<f32>();
    let x32 = x.as_ref().map(|&v| v as f32);
    let mut ws = p.workspace::<f32>(6);
    let out = p.forward(&params32, &mut ws, x32.as_ref(), Par::Seq);
    for (a, b) in [(out.mean, mean.as_ref()), (out.value, value.as_ref())] {
        for j in 0..b.ncols() {
            for i in 0..b.nrows() {
                let (a, b) = (f64::from(a[(i, j)]), b[(i, j)]);
                assert!((a - b).abs() < 1e-4 * b.abs().max(1.0), "{a} vs {b}");
            }
        }
    }
}

#[test]
fn checkpoints_round_trip_and_specs_rebuild() {
    let m = Arc::new(centipede(6));
    let config = default_small();
    let p = CoordigraphPolicy::new(&config, m.clone(), -0.3).unwrap();
    let params = p.new_params::<f32>(&mut rng(1));
    assert!(params.slice(p.log_std()).iter().all(|&v| v == -0.3));
    assert_checkpoint_round_trip(
        &p,
        "coordigraph",
        "nervenet",
        serde_json::json!({ "matrix_embedding": "large" }),
        CoordigraphPolicy::from_spec,
    );
    let bytes = save_policy(&p, &params);
    // root_skip changes no parameter shape: only the spec tells the two architectures apart.
    let no_skip = CoordigraphPolicy::new(
        &CoordigraphConfig {
            root_skip: false,
            ..config
        },
        m,
        -0.3,
    )
    .unwrap();
    assert_eq!(**no_skip.layout(), **p.layout());
    let mut buf = ParamBuf::<f32>::zeros(no_skip.layout());
    assert!(matches!(
        load_policy(&no_skip, &mut buf, &bytes),
        Err(PolicyError::ArchitectureMismatch { .. })
    ));
}

#[test]
fn invalid_configs_and_morphologies_are_rejected() {
    let m = centipede(4);
    let err_of = |config: CoordigraphConfig, m: &Morphology| {
        CoordigraphPolicy::new(&config, Arc::new(m.clone()), 0.0).unwrap_err()
    };
    let err = err_of(
        CoordigraphConfig {
            matrix_embedding: 2,
            ..default_small()
        },
        &m,
    );
    assert!(err.to_string().contains("matrix_embedding"), "{err}");
    // k = 8 with g and d leaves 6 mixed channels for 7 input channels: rejected, naming both numbers.
    let err = err_of(
        CoordigraphConfig {
            matrix_embedding: 8,
            ..default_small()
        },
        &m,
    )
    .to_string();
    assert!(
        err.contains("leaves 6 mixed channels") && err.contains("7 input vector channels"),
        "{err}"
    );
    // Without d one global is appended, so k = 8 keeps all 7; and the ablation has no mixing at all.
    for ok in [
        CoordigraphConfig {
            matrix_embedding: 8,
            directionality: false,
            ..default_small()
        },
        CoordigraphConfig {
            matrix_embedding: 4,
            subequivariant: false,
            ..default_small()
        },
    ] {
        CoordigraphPolicy::new(&ok, Arc::new(m.clone()), 0.0).unwrap();
    }
    let err = err_of(
        CoordigraphConfig {
            subequivariant: false,
            torque: TorqueHead::Axis,
            ..default_small()
        },
        &m,
    );
    assert!(err.to_string().contains("policy.torque"), "{err}");
    let err = err_of(
        CoordigraphConfig {
            subequivariant: false,
            gram_norm: GramNorm::Output,
            ..default_small()
        },
        &m,
    );
    assert!(
        err.to_string().contains("policy.gram_norm")
            && err.to_string().contains("policy.subequivariant"),
        "{err}"
    );
    // The torque scale is the raw Gram matrix's: `input` hands the heads Q, not P.
    let err = err_of(
        CoordigraphConfig {
            torque_scale: TorqueScale::Gram,
            ..default_small()
        },
        &m,
    )
    .to_string();
    assert!(
        err.contains("policy.torque_scale") && err.contains("policy.gram_norm"),
        "{err}"
    );
    CoordigraphPolicy::new(&scaled_torque(default_small()), Arc::new(m.clone()), 0.0).unwrap();
    let err = err_of(
        CoordigraphConfig {
            propagation_steps: 0,
            ..default_small()
        },
        &m,
    );
    assert!(err.to_string().contains("propagation_steps"), "{err}");
    assert!(CoordigraphPolicy::new(&default_small(), Arc::new(m.clone()), f64::INFINITY).is_err());

    let mut one_way = m.clone();
    let e = one_way.tree_edges.remove(1);
    let err = err_of(default_small(), &one_way);
    assert!(matches!(err, PolicyError::InvalidConfig(_)), "{err}");
    assert!(
        err.to_string()
            .contains(&format!("tree edge {} → {} has no reverse", e.to, e.from)),
        "{err}"
    );
    let mut no_root = m.clone();
    no_root.nodes[0].node_type = 1;
    assert!(matches!(
        err_of(default_small(), &no_root),
        PolicyError::InvalidConfig(_)
    ));
}

/// Forward + backward + Adam, f32, CentipedeSix-sized graph (17 nodes), hidden 64, 4 steps, k = 32, batch 512.
///
/// `cargo test --release --test suite policy_coordigraph::bench -- --ignored --nocapture --test-threads 1`
#[test]
#[ignore]
fn bench_centipede_six_batch_512() {
    let m = Morphology::for_env("centipede_six", &Value::Null).unwrap();
    assert_eq!(m.num_nodes(), 17);
    let base = CoordigraphConfig {
        hidden: 64,
        node_hidden: 64,
        network: vec![64, 64],
        output: OutputNetworks::Shared,
        root_skip: true,
        propagation_steps: 4,
        matrix_embedding: 32,
        subequivariant: true,
        directionality: true,
        torque: TorqueHead::Invariant,
        activation: ActivationName::Tanh,
        gram_norm: GramNorm::Input,
        torque_scale: TorqueScale::Raw,
        critic: CriticNetwork::Shared,
    };
    for config in [
        base.clone(),
        CoordigraphConfig {
            torque: TorqueHead::Axis,
            ..base.clone()
        },
        CoordigraphConfig {
            subequivariant: false,
            ..base
        },
    ] {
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
        for (name, par) in [("1 thread", Par::Seq), ("2 threads", Par::rayon(2))] {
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
            let cpu_start = thread_cpu_seconds();
            for _ in 0..reps {
                let t = Instant::now();
                step();
                times.push(t.elapsed().as_secs_f64() * 1e3);
            }
            let cpu_ms = (thread_cpu_seconds() - cpu_start) * 1e3 / reps as f64;
            times.sort_by(f64::total_cmp);
            // With one thread, this thread's CPU time per step is what it costs on an idle core (wall-clock
            // time includes waiting for a busy machine's cores).
            let cpu = if matches!(par, Par::Seq) {
                format!(", thread CPU {cpu_ms:.0} ms")
            } else {
                String::new()
            };
            eprintln!(
                "CoordiGraph CentipedeSix (subequivariant {}, torque {:?}), {} params, batch {batch}, {name}: \
                 forward+backward+Adam median {:.1} ms, min {:.1} ms{cpu}",
                config.subequivariant,
                config.torque,
                p.num_params(),
                times[reps / 2],
                times[0]
            );
        }
    }
}

/// CPU time this thread has used (user + system), from `/proc/thread-self/stat` (Linux, 1/100 s ticks).
fn thread_cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").expect("/proc/thread-self/stat");
    // Fields after the command name's closing parenthesis: state is field 3, utime 14, stime 15.
    let fields: Vec<&str> = stat[stat.rfind(')').unwrap() + 2..]
        .split_whitespace()
        .collect();
    let ticks: f64 = fields[11].parse::<f64>().unwrap() + fields[12].parse::<f64>().unwrap();
    ticks / 100.0
}
