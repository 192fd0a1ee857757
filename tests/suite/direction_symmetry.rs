//! CoordiGraph's symmetry on a real task (issue 20): a simulated CentipedeFour state turned about the vertical
//! through its root, observed by an environment whose `heading_deg` is turned alike, leaves CoordiGraph's action
//! means and value unchanged, while NerveNet's and the MLP's change. Likewise for reflections through a vertical
//! plane.
//!
//! What reflections promise (tests/suite/graph_symmetry.rs, tests/suite/nn_subequivariant.rs): CoordiGraph's
//! outputs are invariant when every vector input (and g, d) is reflected and every node keeps its identity and
//! scalars. That input is the observation of the mirror-image robot (left legs where the right ones were, under
//! the same names), not a state of the same model: mirroring a CentipedeFour state within its own model swaps left and
//! right legs, negates the hip and torso-yaw angles, flips the ankle axes and turns angular velocities (pseudo-
//! vectors) the other way, so which action maps to which — and with what sign — is a property of the model, and
//! CoordiGraph is not claimed to respect it. The reflection checks below therefore use the reflected features
//! for the graph policies, and the physically mirrored state of the same model for the MLP (where the check is
//! that its actions are not the mirrored ones, with the mirror map itself verified by simulation).
//!
//! The state is lifted off the floor, as in graph_symmetry.rs: MuJoCo's iterative contact solver is not exactly
//! rotation-equivariant (contact forces of a turned state differ by ~0.2%), and "to float precision" needs the
//! simulation itself to be exact.

use std::sync::Arc;

use coordigraph::envs::direction::turn_free_root;
use coordigraph::envs::{make_env, Env, EnvMaker};
use coordigraph::graph::{FeatureLayout, GraphObserver, NUM_VECTOR_CHANNELS};
use coordigraph::nn::init::{gaussian, rng};
use coordigraph::nn::ParamBuf;
use coordigraph::policy::config::{CoordigraphConfig, NervenetConfig};
use coordigraph::policy::{CoordigraphPolicy, MlpPolicy, MlpPolicyConfig, NervenetPolicy, Policy};
use coordigraph::sim::ObjectKind;
use faer::{Mat, Par};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde_json::{json, Value};

const ENV: &str = "centipede_four";

/// A CentipedeFour state after 30 steps of a fixed gait, lifted 2 m (see the module note).
fn real_state() -> (Vec<f64>, Vec<f64>) {
    let mut env = make_env(ENV, &Value::Null).unwrap();
    env.reset_with_seed(5).unwrap();
    let mut obs = vec![0.0; env.spec().obs_dim];
    let nu = env.spec().action_dim;
    for t in 0..30 {
        let action: Vec<f64> = (0..nu).map(|a| (0.3 * t as f64 + a as f64).sin()).collect();
        env.step(&action, &mut obs).unwrap();
    }
    let (mut qpos, qvel) = (env.data().qpos().to_vec(), env.data().qvel().to_vec());
    qpos[2] += 2.0;
    (qpos, qvel)
}

fn heading_settings(heading_deg: f64) -> Value {
    json!({ "heading_deg": heading_deg })
}

/// The graph features of `(qpos, qvel)` as an environment with `settings` observes them (d included).
fn graph_features(settings: &Value, qpos: &[f64], qvel: &[f64]) -> (Vec<f64>, GraphObserver) {
    let observer = GraphObserver::for_env(ENV, settings).unwrap();
    let maker = EnvMaker::new(ENV)
        .with_overrides(settings.clone())
        .with_observer(Arc::new(observer.clone()));
    let mut env = maker.build().unwrap();
    let mut obs = vec![0.0; env.spec().obs_dim];
    env.set_state(qpos, qvel, &mut obs).unwrap();
    (obs, observer)
}

/// The environment's own (flat) observation of `(qpos, qvel)`.
fn flat_observation(settings: &Value, qpos: &[f64], qvel: &[f64]) -> Vec<f64> {
    let mut env = make_env(ENV, settings).unwrap();
    let mut obs = vec![0.0; env.spec().obs_dim];
    env.set_state(qpos, qvel, &mut obs).unwrap();
    obs
}

/// Initial parameters plus noise, so outputs are O(1) and a violation cannot hide in small heads.
fn noisy_params<P: Policy>(p: &P, seed: u64) -> ParamBuf<f64> {
    let mut params = p.new_params::<f64>(&mut rng(seed));
    let noise = gaussian::<f64>(params.len(), 1, 0.3, &mut rng(seed + 1));
    for (v, n) in params.as_mut_slice().iter_mut().zip(noise.col(0).iter()) {
        *v += n;
    }
    params
}

/// (action means, value) of one feature row.
fn outputs<P: Policy>(p: &P, params: &ParamBuf<f64>, row: &[f64]) -> (Vec<f64>, f64) {
    let x = Mat::from_fn(1, row.len(), |_, j| row[j]);
    let mut ws = p.workspace::<f64>(1);
    let out = p.forward(params, &mut ws, x.as_ref(), Par::Seq);
    let mean = (0..out.mean.ncols()).map(|j| out.mean[(0, j)]).collect();
    (mean, out.value[(0, 0)])
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn scale(mean: &[f64], value: f64) -> f64 {
    mean.iter()
        .fold(value.abs(), |m, v| m.max(v.abs()))
        .max(1.0)
}

/// `row` with every 3-vector (each node's channels, g and d) mapped by `m`.
fn map_vectors(row: &[f64], layout: &FeatureLayout, m: &Matrix3<f64>) -> Vec<f64> {
    let mut starts: Vec<usize> = (0..layout.num_nodes())
        .flat_map(|n| (0..NUM_VECTOR_CHANNELS).map(move |c| layout.vector(n, c)))
        .collect();
    starts.extend([layout.gravity(), layout.direction()]);
    let mut out = row.to_vec();
    for o in starts {
        let v = m * Vector3::new(row[o], row[o + 1], row[o + 2]);
        out[o..o + 3].copy_from_slice(v.as_slice());
    }
    out
}

fn rotation_about_z(angle: f64) -> Matrix3<f64> {
    *Rotation3::from_axis_angle(&Vector3::z_axis(), angle).matrix()
}

/// Reflection through the vertical plane with horizontal normal (cos ψ, sin ψ, 0).
fn vertical_reflection(psi: f64) -> Matrix3<f64> {
    let n = Vector3::new(psi.cos(), psi.sin(), 0.0);
    Matrix3::identity() - 2.0 * n * n.transpose()
}

fn policies(m: &Arc<coordigraph::graph::Morphology>) -> (CoordigraphPolicy, NervenetPolicy) {
    let config = CoordigraphConfig::default();
    assert!(config.directionality, "the default CoordiGraph reads d");
    (
        CoordigraphPolicy::new(&config, m.clone(), -0.5).unwrap(),
        NervenetPolicy::new(&NervenetConfig::default(), m.clone(), -0.5).unwrap(),
    )
}

#[test]
fn turning_a_real_state_and_its_heading_leaves_only_coordigraph_unchanged() {
    let (qpos, qvel) = real_state();
    let (x, observer) = graph_features(&heading_settings(0.0), &qpos, &qvel);
    let m = observer.morphology().clone();
    let (coordigraph, nervenet) = policies(&m);
    let (cg_params, nn_params) = (noisy_params(&coordigraph, 7), noisy_params(&nervenet, 8));
    let flat = flat_observation(&Value::Null, &qpos, &qvel);
    let mlp = MlpPolicy::new(&MlpPolicyConfig::default(), flat.len(), m.action_dim, -0.5).unwrap();
    let mlp_params = noisy_params(&mlp, 9);

    let (cg_mean, cg_value) = outputs(&coordigraph, &cg_params, &x);
    let (nn_mean, nn_value) = outputs(&nervenet, &nn_params, &x);
    let (mlp_mean, mlp_value) = outputs(&mlp, &mlp_params, &flat);
    assert!(
        cg_mean.iter().any(|v| v.abs() > 0.05),
        "outputs too small to judge"
    );

    for angle in [0.9f64, -2.4, std::f64::consts::PI] {
        let (mut qp, mut qv) = (qpos.clone(), qvel.clone());
        turn_free_root(&mut qp, &mut qv, 0, 0, angle);
        let settings = heading_settings(angle.to_degrees());
        let (y, _) = graph_features(&settings, &qp, &qv);
        // The environment observes the turned world: every vector of x turned, d included.
        let expected = map_vectors(&x, observer.layout(), &rotation_about_z(angle));
        let (moved, residual) = (max_diff(&x, &y), max_diff(&y, &expected));
        assert!(
            moved > 0.1 && residual < 1e-6 * moved,
            "turn {angle}: features moved {moved:.2e}, residual {residual:.2e}"
        );

        let (mean, value) = outputs(&coordigraph, &cg_params, &y);
        let s = scale(&cg_mean, cg_value);
        let (dm, dv) = (max_diff(&mean, &cg_mean), (value - cg_value).abs());
        assert!(
            dm < 1e-6 * s && dv < 1e-6 * s,
            "CoordiGraph, turn {angle}: actions moved {dm:.2e}, value {dv:.2e}"
        );

        let (mean, value) = outputs(&nervenet, &nn_params, &y);
        let (dm, dv) = (max_diff(&mean, &nn_mean), (value - nn_value).abs());
        assert!(
            dm > 1e-3 && dv > 1e-4,
            "NerveNet, turn {angle}: actions moved only {dm:.2e}, value {dv:.2e}"
        );

        let turned_flat = flat_observation(&settings, &qp, &qv);
        let (mean, value) = outputs(&mlp, &mlp_params, &turned_flat);
        let (dm, dv) = (max_diff(&mean, &mlp_mean), (value - mlp_value).abs());
        assert!(
            dm > 1e-3 && dv > 1e-4,
            "MLP, turn {angle}: actions moved only {dm:.2e}, value {dv:.2e}"
        );
    }
}

#[test]
fn reflecting_real_features_and_the_heading_leaves_coordigraph_unchanged_but_not_nervenet() {
    let (qpos, qvel) = real_state();
    let theta = 20f64.to_radians();
    let (x, observer) = graph_features(&heading_settings(theta.to_degrees()), &qpos, &qvel);
    let layout = observer.layout().clone();
    let m = observer.morphology().clone();
    let (coordigraph, nervenet) = policies(&m);
    let (cg_params, nn_params) = (noisy_params(&coordigraph, 17), noisy_params(&nervenet, 18));
    let (cg_mean, cg_value) = outputs(&coordigraph, &cg_params, &x);
    let (nn_mean, nn_value) = outputs(&nervenet, &nn_params, &x);
    for psi in [0.0f64, 0.7, 2.0] {
        let reflection = vertical_reflection(psi);
        let y = map_vectors(&x, &layout, &reflection);
        // The reflected heading, 2ψ + π − θ, is what an environment turned alike observes as d.
        let reflected_heading = (2.0 * psi + std::f64::consts::PI - theta).to_degrees();
        let (z, _) = graph_features(&heading_settings(reflected_heading), &qpos, &qvel);
        let d = layout.direction();
        assert!(
            max_diff(&y[d..d + 3], &z[d..d + 3]) < 1e-12,
            "reflected d {:?} vs the environment's {:?}",
            &y[d..d + 3],
            &z[d..d + 3]
        );

        let (mean, value) = outputs(&coordigraph, &cg_params, &y);
        let s = scale(&cg_mean, cg_value);
        let (dm, dv) = (max_diff(&mean, &cg_mean), (value - cg_value).abs());
        assert!(
            dm < 1e-9 * s && dv < 1e-9 * s,
            "CoordiGraph, reflection {psi}: actions moved {dm:.2e}, value {dv:.2e}"
        );
        let (mean, value) = outputs(&nervenet, &nn_params, &y);
        let (dm, dv) = (max_diff(&mean, &nn_mean), (value - nn_value).abs());
        assert!(
            dm > 1e-3 && dv > 1e-4,
            "NerveNet, reflection {psi}: actions moved only {dm:.2e}, value {dv:.2e}"
        );
    }
}

/// The mirror of joint `name` in CentipedeFour (left and right legs swap) and the sign its angle takes: hips and
/// torso yaw hinges (about z) turn the other way, ankles (about ±x, mirrored axes) and torso pitch (about y) not.
fn mirror_joint(name: &str) -> (String, f64) {
    let (kind, index) = name.rsplit_once('_').expect("indexed joint name");
    let index: usize = index.parse().unwrap();
    match kind {
        "lefthip" => (format!("righthip_{}", index + 1), -1.0),
        "righthip" => (format!("lefthip_{}", index - 1), -1.0),
        "ankle" => (format!("ankle_{}", index ^ 1), 1.0),
        "body" => (name.to_string(), -1.0),
        "bodyupdown" => (name.to_string(), 1.0),
        other => panic!("unexpected joint kind {other}"),
    }
}

/// Per hinge joint (qpos address, dof address, mirror's qpos address, mirror's dof address, sign).
type JointMap = Vec<(usize, usize, usize, usize, f64)>;

fn joint_map(env: &dyn Env) -> JointMap {
    let model = env.data().model();
    let (qadr, dadr) = (model.jnt_qposadr(), model.jnt_dofadr());
    (1..model.njnt())
        .map(|j| {
            let name = model.name(ObjectKind::Joint, j).unwrap();
            let (partner, sign) = mirror_joint(name);
            let p = model.id(ObjectKind::Joint, &partner).unwrap();
            (
                qadr[j] as usize,
                dadr[j] as usize,
                qadr[p] as usize,
                dadr[p] as usize,
                sign,
            )
        })
        .collect()
}

/// The state mirrored through the vertical plane through the root with normal (cos ψ, sin ψ, 0), within the same
/// model: every body pose (R, p) becomes (M R S, M p) with M the world reflection and S the reflection of the
/// torso's own sagittal plane (y → −y), so the root's orientation is M R S, its linear velocity M v, its body-
/// frame angular velocity −S ω, and joints take their mirror's angle (signed as `mirror_joint` says).
fn mirror_state(map: &JointMap, qpos: &[f64], qvel: &[f64], psi: f64) -> (Vec<f64>, Vec<f64>) {
    let reflection = vertical_reflection(psi);
    let s = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, 1.0));
    let (mut qp, mut qv) = (qpos.to_vec(), qvel.to_vec());
    let q = nalgebra::Quaternion::new(qpos[3], qpos[4], qpos[5], qpos[6]);
    let r = UnitQuaternion::from_quaternion(q).to_rotation_matrix();
    let mirrored = Rotation3::from_matrix_unchecked(reflection * r.matrix() * s);
    let mq = UnitQuaternion::from_rotation_matrix(&mirrored);
    qp[3..7].copy_from_slice(&[mq.w, mq.i, mq.j, mq.k]);
    let v = reflection * Vector3::new(qvel[0], qvel[1], qvel[2]);
    let w = -(s * Vector3::new(qvel[3], qvel[4], qvel[5]));
    qv[0..3].copy_from_slice(v.as_slice());
    qv[3..6].copy_from_slice(w.as_slice());
    for &(q, d, pq, pd, sign) in map {
        qp[pq] = sign * qpos[q];
        qv[pd] = sign * qvel[d];
    }
    (qp, qv)
}

/// The mirrored action: each actuator takes its mirror joint's torque, signed alike.
fn mirror_action(env: &dyn Env, map: &JointMap, action: &[f64]) -> Vec<f64> {
    let model = env.data().model();
    let qadr = model.jnt_qposadr();
    let actuator_of_qpos = |adr: usize| {
        (0..model.nu())
            .find(|&a| {
                model
                    .actuator_joint(a)
                    .is_some_and(|j| qadr[j] as usize == adr)
            })
            .expect("every joint is actuated")
    };
    let mut out = vec![0.0; action.len()];
    for &(q, _, pq, _, sign) in map {
        out[actuator_of_qpos(pq)] = sign * action[actuator_of_qpos(q)];
    }
    out
}

#[test]
fn a_physically_mirrored_state_is_not_mirrored_by_the_mlp() {
    let (qpos, qvel) = real_state();
    let theta = 20f64.to_radians();
    let psi = 0.7f64;
    let reflected_heading = (2.0 * psi + std::f64::consts::PI - theta).to_degrees();
    let (settings, mirrored_settings) = (
        heading_settings(theta.to_degrees()),
        heading_settings(reflected_heading),
    );
    let mut env = make_env(ENV, &settings).unwrap();
    let mut mirror_env = make_env(ENV, &mirrored_settings).unwrap();
    let map = joint_map(env.as_ref());
    let (mq, mv) = mirror_state(&map, &qpos, &qvel, psi);

    // The mirror map is right: the mirrored state under mirrored actions stays the mirror, with equal rewards.
    let dim = env.spec().obs_dim;
    let (mut obs, mut mirror_obs) = (vec![0.0; dim], vec![0.0; dim]);
    env.set_state(&qpos, &qvel, &mut obs).unwrap();
    mirror_env.set_state(&mq, &mv, &mut mirror_obs).unwrap();
    let flat = obs.clone();
    let mirror_flat = mirror_obs.clone();
    for t in 0..10 {
        let action: Vec<f64> = (0..env.spec().action_dim)
            .map(|a| 0.5 * (0.7 * t as f64 + 1.3 * a as f64).cos())
            .collect();
        let a = env.step(&action, &mut obs).unwrap();
        let b = mirror_env
            .step(&mirror_action(env.as_ref(), &map, &action), &mut mirror_obs)
            .unwrap();
        assert!(
            (a.reward - b.reward).abs() < 1e-8 * a.reward.abs().max(1.0),
            "step {t}: reward {} vs mirrored {}",
            a.reward,
            b.reward
        );
        let (expect_q, expect_v) = mirror_state(&map, env.data().qpos(), env.data().qvel(), psi);
        let diff = max_diff(&expect_q[2..], &mirror_env.data().qpos()[2..])
            .max(max_diff(&expect_v, mirror_env.data().qvel()));
        assert!(
            diff < 1e-7,
            "step {t}: the mirrored run left the mirror by {diff:.2e}"
        );
    }

    let mlp = MlpPolicy::new(&MlpPolicyConfig::default(), dim, map.len(), -0.5).unwrap();
    let params = noisy_params(&mlp, 21);
    let (mean, _) = outputs(&mlp, &params, &flat);
    let (mirrored_mean, _) = outputs(&mlp, &params, &mirror_flat);
    let expected = mirror_action(env.as_ref(), &map, &mean);
    let off = max_diff(&mirrored_mean, &expected);
    assert!(off > 1e-3, "the MLP's actions are mirrored to {off:.2e}");
}
