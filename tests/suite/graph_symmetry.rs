//! CoordiGraph's symmetry claims (docs/graph-policies.md, docs/sources.md §5), on synthetic Centipedes and on the
//! morphologies of all seven agents:
//!
//! - rotating every vector input and d about the gravity axis (random angles), or reflecting them through a
//!   vertical plane, leaves actions and value unchanged (f64 and f32), for every torque head and option;
//! - the same check fails for `subequivariant: false` (proof the check can fail);
//! - tilting g relative to the body changes them (while turning everything, g included, changes nothing:
//!   gravity is the only thing that breaks the full O(3) symmetry);
//! - `directionality: false` ignores d; `true` does not;
//! - permuting node order permutes the per-node outputs;
//! - all of the above for `gram_norm` `input` and `output` (`invariant_configs`);
//! - end to end on a simulated Centipede: turning its whole state about the vertical and shifting it
//!   horizontally (and turning d with it) leaves the policy's outputs on the observed features unchanged.
//!
//! The maps act on every vector channel alike, as the network reads them.

use crate::synthetic_graphs;

use std::sync::Arc;

use coordigraph::envs::make_env;
use coordigraph::graph::{FeatureLayout, GraphObserver, Morphology, NUM_VECTOR_CHANNELS};
use coordigraph::nn::init::{gaussian, rng};
use coordigraph::nn::ParamBuf;
use coordigraph::policy::config::{
    CoordigraphConfig, CriticNetwork, GramNorm, OutputNetworks, TorqueHead, TorqueScale,
};
use coordigraph::policy::{ActivationName, CoordigraphPolicy, Policy};
use faer::{Mat, MatRef, Par};
use rand::Rng;
use serde_json::Value;
use synthetic_graphs::{centipede, features, permute_features, permuted};

type Matrix3 = [[f64; 3]; 3];

/// Which 3-vectors of a feature row a map moves.
#[derive(Clone, Copy, Debug)]
struct Moved {
    nodes: bool,
    gravity: bool,
    direction: bool,
}

const ALL: Moved = Moved {
    nodes: true,
    gravity: true,
    direction: true,
};

fn rotation_about_z(angle: f64) -> Matrix3 {
    let (s, c) = angle.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

fn rotation_about_x(angle: f64) -> Matrix3 {
    let (s, c) = angle.sin_cos();
    [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
}

/// Reflection through the vertical plane with horizontal normal (cos φ, sin φ, 0): `v − 2 (v·n) n`.
fn vertical_reflection(phi: f64) -> Matrix3 {
    let n = [phi.cos(), phi.sin(), 0.0];
    core::array::from_fn(|a| {
        core::array::from_fn(|b| f64::from(u8::from(a == b)) - 2.0 * n[a] * n[b])
    })
}

/// `x` with the selected 3-vectors of every row mapped by `m`.
fn map_vectors(x: &Mat<f64>, layout: &FeatureLayout, m: &Matrix3, moved: Moved) -> Mat<f64> {
    let mut starts = Vec::new();
    if moved.nodes {
        for n in 0..layout.num_nodes() {
            starts.extend((0..NUM_VECTOR_CHANNELS).map(|c| layout.vector(n, c)));
        }
    }
    if moved.gravity {
        starts.push(layout.gravity());
    }
    if moved.direction {
        starts.push(layout.direction());
    }
    let mut y = x.clone();
    for r in 0..x.nrows() {
        for &o in &starts {
            for a in 0..3 {
                y[(r, o + a)] = (0..3).map(|b| m[a][b] * x[(r, o + b)]).sum();
            }
        }
    }
    y
}

fn small(
    torque: TorqueHead,
    output: OutputNetworks,
    root_skip: bool,
    directionality: bool,
) -> CoordigraphConfig {
    CoordigraphConfig {
        hidden: 8,
        node_hidden: 6,
        network: vec![8],
        output,
        root_skip,
        propagation_steps: 3,
        // The least k that keeps all 7 input vector channels beside g and d.
        matrix_embedding: 9,
        subequivariant: true,
        directionality,
        torque,
        gram_norm: GramNorm::Input,
        torque_scale: TorqueScale::Raw,
        activation: ActivationName::Tanh,
        critic: CriticNetwork::Shared,
    }
}

/// The configurations whose invariance is claimed: both torque heads, both output kinds, with and without
/// root-skip edges and d, and the defaults (H 64, k 32, 4 steps); each of `gram_norm` `input` and `output`,
/// and `output` with `torque_scale: gram`.
fn invariant_configs() -> Vec<CoordigraphConfig> {
    use OutputNetworks::{Separate, Shared};
    use TorqueHead::{Axis, Invariant};
    let output = |c: CoordigraphConfig| CoordigraphConfig {
        gram_norm: GramNorm::Output,
        ..c
    };
    let scaled = |c: CoordigraphConfig| CoordigraphConfig {
        torque_scale: TorqueScale::Gram,
        ..output(c)
    };
    vec![
        small(Invariant, Separate, true, true),
        small(Invariant, Shared, false, false),
        small(Axis, Shared, true, true),
        small(Axis, Separate, false, false),
        CoordigraphConfig::default(),
        output(small(Invariant, Separate, true, true)),
        output(small(Axis, Separate, false, false)),
        output(CoordigraphConfig::default()),
        scaled(small(Invariant, Shared, true, true)),
        scaled(small(Axis, Separate, true, false)),
    ]
}

fn morphologies() -> Vec<Morphology> {
    let mut all = vec![centipede(6)];
    all.extend(
        coordigraph::envs::PAPER_ENVS
            .iter()
            .map(|name| Morphology::for_env(name, &Value::Null).unwrap()),
    );
    all
}

fn policy(config: &CoordigraphConfig, m: &Morphology) -> CoordigraphPolicy {
    CoordigraphPolicy::new(config, Arc::new(m.clone()), -0.5).unwrap()
}

/// Initial parameters plus noise, so the action means are O(1) rather than the 0.01 heads' O(0.01): an
/// invariance violation cannot hide in small outputs.
fn random_params(p: &CoordigraphPolicy, seed: u64) -> ParamBuf<f64> {
    let mut params = p.new_params::<f64>(&mut rng(seed));
    let noise = gaussian::<f64>(params.len(), 1, 0.3, &mut rng(seed + 1));
    for (v, n) in params.as_mut_slice().iter_mut().zip(noise.col(0).iter()) {
        *v += n;
    }
    params
}

/// (mean, value) of a forward pass in precision `T`, widened to f64.
fn run<T: coordigraph::nn::Scalar>(
    p: &CoordigraphPolicy,
    params: &ParamBuf<f64>,
    x: &Mat<f64>,
) -> (Mat<f64>, Mat<f64>) {
    let params = params.cast::<T>();
    let x = x.as_ref().map(|&v| T::from_f64(v));
    let mut ws = p.workspace::<T>(x.nrows());
    let out = p.forward(&params, &mut ws, x.as_ref(), Par::Seq);
    (out.mean.map(|v| v.to_f64()), out.value.map(|v| v.to_f64()))
}

fn max_abs_diff(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
    assert_eq!(a.shape(), b.shape());
    let mut m = 0.0f64;
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            m = m.max((a[(i, j)] - b[(i, j)]).abs());
        }
    }
    m
}

fn max_abs(a: MatRef<'_, f64>) -> f64 {
    let mut m = 0.0f64;
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            m = m.max(a[(i, j)].abs());
        }
    }
    m
}

/// Largest change of the actions and of the value between feature rows `x` and `y`, in precision `T`.
fn change<T: coordigraph::nn::Scalar>(
    p: &CoordigraphPolicy,
    params: &ParamBuf<f64>,
    x: &Mat<f64>,
    y: &Mat<f64>,
) -> (f64, f64) {
    let (mx, vx) = run::<T>(p, params, x);
    let (my, vy) = run::<T>(p, params, y);
    (
        max_abs_diff(mx.as_ref(), my.as_ref()),
        max_abs_diff(vx.as_ref(), vy.as_ref()),
    )
}

/// The maps that fix gravity: rotations about the vertical axis and reflections through vertical planes, at
/// random angles.
fn subgroup_maps(seed: u64) -> Vec<(String, Matrix3)> {
    let mut g = rng(seed);
    let mut maps = Vec::new();
    for _ in 0..3 {
        let angle = g.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        maps.push((
            format!("rotation about z by {angle:.3}"),
            rotation_about_z(angle),
        ));
        let phi = g.random_range(0.0..std::f64::consts::PI);
        maps.push((
            format!("reflection through the vertical plane at {phi:.3}"),
            vertical_reflection(phi),
        ));
    }
    maps
}

#[test]
fn rotations_about_gravity_and_vertical_reflections_leave_outputs_unchanged() {
    for (mi, m) in morphologies().iter().enumerate() {
        let layout = m.feature_layout();
        let x = features(&layout, 4, 100 + mi as u64);
        for (ci, config) in invariant_configs().iter().enumerate() {
            let p = policy(config, m);
            let params = random_params(&p, 7 + ci as u64);
            let (mean, value) = run::<f64>(&p, &params, &x);
            assert!(
                max_abs(mean.as_ref()) > 0.05,
                "{}: outputs too small to judge",
                m.env_name
            );
            // Changes are judged relative to the outputs' scale (at least 1): f32 rounds at ~1e-7 of it.
            let (mean_scale, value_scale) = (
                max_abs(mean.as_ref()).max(1.0),
                max_abs(value.as_ref()).max(1.0),
            );
            for (name, map) in subgroup_maps(mi as u64 * 10 + ci as u64) {
                let y = map_vectors(&x, &layout, &map, ALL);
                let what = format!(
                    "{} / {:?} torque, directionality {}, gram_norm {:?} / {name}",
                    m.env_name, config.torque, config.directionality, config.gram_norm
                );
                let (dm, dv) = change::<f64>(&p, &params, &x, &y);
                assert!(
                    dm < 1e-10 * mean_scale && dv < 1e-10 * value_scale,
                    "f64 {what}: actions moved {dm:.2e} (scale {mean_scale:.1}), value {dv:.2e}"
                );
                let (dm, dv) = change::<f32>(&p, &params, &x, &y);
                // f32 rounds at ~1e-7 per operation; the raw Gram entries of `gram_norm: output` (O(‖P‖)) and
                // k = 9 channels amplify that to ~1e-5 of the outputs' scale (the f64 check is the exact claim).
                assert!(
                    dm < 1e-4 * mean_scale && dv < 1e-4 * value_scale,
                    "f32 {what}: actions moved {dm:.2e} (scale {mean_scale:.1}), value {dv:.2e}"
                );
            }
            // The f64 reference itself is what the f32 runs approximate.
            let (m32, v32) = run::<f32>(&p, &params, &x);
            assert!(
                max_abs_diff(m32.as_ref(), mean.as_ref()) < 1e-3
                    && max_abs_diff(v32.as_ref(), value.as_ref()) < 1e-3
            );
        }
    }
}

/// Proof the invariance check can fail: the ablation reads raw world-frame coordinates.
#[test]
fn without_subequivariance_the_rotation_check_fails() {
    for m in [
        centipede(6),
        Morphology::for_env("hopper", &Value::Null).unwrap(),
    ] {
        let layout = m.feature_layout();
        let x = features(&layout, 4, 3);
        let config = CoordigraphConfig {
            subequivariant: false,
            ..small(TorqueHead::Invariant, OutputNetworks::Separate, true, true)
        };
        let p = policy(&config, &m);
        let params = random_params(&p, 4);
        for (name, map) in subgroup_maps(5) {
            let y = map_vectors(&x, &layout, &map, ALL);
            let (dm, dv) = change::<f64>(&p, &params, &x, &y);
            assert!(
                dm > 1e-3 && dv > 1e-3,
                "{} / {name}: actions moved only {dm:.2e}, value {dv:.2e}",
                m.env_name
            );
        }
    }
}

#[test]
fn tilting_gravity_relative_to_the_body_changes_outputs() {
    for m in morphologies() {
        let layout = m.feature_layout();
        let x = features(&layout, 4, 11);
        for config in invariant_configs() {
            let p = policy(&config, &m);
            let params = random_params(&p, 12);
            let what = format!(
                "{} / {:?} torque, gram_norm {:?}",
                m.env_name, config.torque, config.gram_norm
            );
            for angle in [0.2, 0.7] {
                let tilt = rotation_about_x(angle);
                // g tilted, the body not; and the body tilted, g not.
                let only_g = Moved {
                    nodes: false,
                    gravity: true,
                    direction: false,
                };
                let all_but_g = Moved {
                    nodes: true,
                    gravity: false,
                    direction: true,
                };
                for moved in [only_g, all_but_g] {
                    let (dm, dv) =
                        change::<f64>(&p, &params, &x, &map_vectors(&x, &layout, &tilt, moved));
                    assert!(dm > 1e-4 && dv > 1e-4, "{what}, tilt {angle} of {moved:?}: actions moved only {dm:.2e}, value {dv:.2e}");
                }
                // Tilting everything, gravity included, is a rotation of the whole input: no change.
                let (dm, dv) =
                    change::<f64>(&p, &params, &x, &map_vectors(&x, &layout, &tilt, ALL));
                assert!(
                    dm < 1e-10 && dv < 1e-10,
                    "{what}: a rigid tilt of all inputs moved {dm:.2e}, {dv:.2e}"
                );
            }
        }
    }
}

#[test]
fn directionality_decides_whether_d_is_read() {
    let only_d = Moved {
        nodes: false,
        gravity: false,
        direction: true,
    };
    for m in [
        centipede(6),
        Morphology::for_env("centipede_four", &Value::Null).unwrap(),
    ] {
        let layout = m.feature_layout();
        let x = features(&layout, 4, 21);
        for torque in [TorqueHead::Invariant, TorqueHead::Axis] {
            for subequivariant in [true, false] {
                if torque == TorqueHead::Axis && !subequivariant {
                    continue;
                }
                for directionality in [false, true] {
                    let config = CoordigraphConfig {
                        subequivariant,
                        ..small(torque, OutputNetworks::Separate, true, directionality)
                    };
                    let p = policy(&config, &m);
                    let params = random_params(&p, 22);
                    let y = map_vectors(&x, &layout, &rotation_about_z(1.1), only_d);
                    let (dm, dv) = change::<f64>(&p, &params, &x, &y);
                    let what = format!("{} / {torque:?}, subequivariant {subequivariant}, directionality {directionality}", m.env_name);
                    if directionality {
                        assert!(
                            dm > 1e-4 && dv > 1e-4,
                            "{what}: turning d moved only {dm:.2e}, {dv:.2e}"
                        );
                    } else {
                        assert!(
                            dm == 0.0 && dv == 0.0,
                            "{what}: d must not be read, moved {dm:.2e}, {dv:.2e}"
                        );
                    }
                }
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
        let mut configs = invariant_configs();
        configs.push(CoordigraphConfig {
            subequivariant: false,
            ..small(TorqueHead::Invariant, OutputNetworks::Shared, true, true)
        });
        for config in configs {
            let (p, pp) = (policy(&config, &m), policy(&config, &pm));
            assert_eq!(**p.layout(), **pp.layout());
            let params = random_params(&p, 7);
            let x = features(&m.feature_layout(), 5, 8);
            let px = permute_features(&x, &m.feature_layout(), &pm.feature_layout(), &order);
            for (tol, (mean, value), (pmean, pvalue)) in [
                (
                    1e-10,
                    run::<f64>(&p, &params, &x),
                    run::<f64>(&pp, &params, &px),
                ),
                (
                    // f32 sums in another node order round differently: ~1e-5 of outputs of O(1) after 3
                    // layers with k = 9 (the f64 line above is the exact claim).
                    1e-4,
                    run::<f32>(&p, &params, &x),
                    run::<f32>(&pp, &params, &px),
                ),
            ] {
                assert!(max_abs_diff(value.as_ref(), pvalue.as_ref()) < tol);
                // Each joint's action mean follows it to its new action index.
                for (new, &old) in order.iter().enumerate().skip(1) {
                    let (a_old, a_new) =
                        (m.nodes[old].action.unwrap(), pm.nodes[new].action.unwrap());
                    for i in 0..5 {
                        let d = (mean[(i, a_old)] - pmean[(i, a_new)]).abs();
                        assert!(
                            d < tol,
                            "{:?} torque, gram_norm {:?}, joint {} (renumber {renumber}): {d}",
                            config.torque,
                            config.gram_norm,
                            m.nodes[old].name
                        );
                    }
                }
                if renumber {
                    assert!(
                        max_abs_diff(mean.as_ref(), pmean.as_ref()) > 1e-3,
                        "the permutation must move columns"
                    );
                }
            }
        }
    }
}

/// The observed features of `env`'s state `(qpos, qvel)`, after MuJoCo recomputes everything derived from it.
fn observe(
    env: &mut Box<dyn coordigraph::envs::Env>,
    observer: &GraphObserver,
    qpos: &[f64],
    qvel: &[f64],
) -> Vec<f64> {
    let mut obs = vec![0.0; env.spec().obs_dim];
    env.set_state(qpos, qvel, &mut obs).unwrap();
    let mut row = vec![0.0; observer.layout().dim];
    observer.write_features(env.data(), &mut row).unwrap();
    row
}

/// `q_z(θ) ⊗ q` for a MuJoCo quaternion (w, x, y, z).
fn turn_quaternion(q: &[f64], angle: f64) -> [f64; 4] {
    let (s, c) = (0.5 * angle).sin_cos();
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    [c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w]
}

#[test]
fn turning_and_shifting_a_simulated_centipede_leaves_outputs_unchanged() {
    let name = "centipede_four";
    let observer = GraphObserver::for_env(name, &Value::Null).unwrap();
    let m = observer.morphology().clone();
    let mut env = make_env(name, &Value::Null).unwrap();
    env.reset_with_seed(5).unwrap();
    let mut obs = vec![0.0; env.spec().obs_dim];
    for t in 0..30 {
        let action: Vec<f64> = (0..m.action_dim)
            .map(|a| (0.3 * t as f64 + a as f64).sin())
            .collect();
        env.step(&action, &mut obs).unwrap();
    }
    let (mut qpos, qvel) = (env.data().qpos().to_vec(), env.data().qvel().to_vec());
    // Lifted off the floor: MuJoCo's contact solver is iterative, and its iterates are not exactly
    // rotation-equivariant (contact forces of a turned state differ by ~0.2%), so compare a state in flight.
    qpos[2] += 2.0;
    let layout = observer.layout().clone();
    let x = Mat::from_fn(1, layout.dim, {
        let row = observe(&mut env, &observer, &qpos, &qvel);
        move |_, j| row[j]
    });
    for (angle, shift) in [(0.9, [3.0, -2.0]), (-2.4, [-0.5, 7.0])] {
        // The free joint: position turned and shifted, orientation turned, linear velocity (world frame) turned,
        // angular velocity (body frame) as it is; the hinges unchanged.
        let rot = rotation_about_z(angle);
        let (mut qp, mut qv) = (qpos.clone(), qvel.clone());
        for a in 0..3 {
            qp[a] = (0..3).map(|b| rot[a][b] * qpos[b]).sum::<f64>()
                + if a < 2 { shift[a] } else { 0.0 };
            qv[a] = (0..3).map(|b| rot[a][b] * qvel[b]).sum();
        }
        qp[3..7].copy_from_slice(&turn_quaternion(&qpos[3..7], angle));
        let row = observe(&mut env, &observer, &qp, &qv);
        // The task direction turns with the world.
        let mut y = Mat::from_fn(1, layout.dim, |_, j| row[j]);
        let d = layout.direction();
        let turned_d = map_vectors(
            &x,
            &layout,
            &rot,
            Moved {
                nodes: false,
                gravity: false,
                direction: true,
            },
        );
        for a in 0..3 {
            y[(0, d + a)] = turned_d[(0, d + a)];
        }
        // The observed vectors are those of x turned (the simulation is deterministic up to rounding).
        let expected = map_vectors(&x, &layout, &rot, ALL);
        let moved = max_abs_diff(y.as_ref(), x.as_ref());
        let residual = max_abs_diff(y.as_ref(), expected.as_ref());
        assert!(
            moved > 0.1 && residual < 1e-6 * moved,
            "observer: moved {moved:.2e}, residual {residual:.2e}"
        );
        for config in invariant_configs() {
            let p = policy(&config, &m);
            let params = random_params(&p, 31);
            let (mean, value) = run::<f64>(&p, &params, &x);
            let (dm, dv) = change::<f64>(&p, &params, &x, &y);
            let scale = max_abs(mean.as_ref()).max(max_abs(value.as_ref())).max(1.0);
            assert!(
                dm < 1e-6 * scale && dv < 1e-6 * scale,
                "{:?} torque, turn {angle}: actions moved {dm:.2e}, value {dv:.2e}",
                config.torque
            );
        }
    }
}
