//! Graph features (`graph::GraphObserver`): symmetry (translation invariance, equivariance under rotations about
//! the vertical, gravity tilts), velocities against a hand computation and finite differences of positions, the
//! normalisation groups, and the observation plumbing (`ObservedEnv`, `EnvMaker::with_observer`, `VecEnv`, PPO's
//! grouped normaliser and its checkpoint sections).

use crate::common;

use std::f64::consts::FRAC_PI_2;
use std::sync::Arc;

use common::mlp_trainer;
use coordigraph::envs::models::builtin_xml;
use coordigraph::envs::{
    make_env, Env, EnvError, EnvMaker, GroupKind, ObservedEnv, Observer, VecEnv,
};
use coordigraph::graph::{GraphObserver, Morphology, NUM_VECTOR_CHANNELS};
use coordigraph::policy::MlpPolicy;
use coordigraph::ppo::config::PpoConfig;
use coordigraph::ppo::{PpoError, Trainer};
use coordigraph::sim::{Data, JointType, Model};
use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use serde_json::Value;

type Rng64 = rand_chacha::ChaCha8Rng;

fn env_and_observer(name: &str) -> (Box<dyn Env>, GraphObserver) {
    let env = make_env(name, &Value::Null).unwrap();
    let observer = GraphObserver::from_model(name, env.data().model()).unwrap();
    (env, observer)
}

/// Sets the state and returns the graph features.
fn features(env: &mut dyn Env, observer: &GraphObserver, qpos: &[f64], qvel: &[f64]) -> Vec<f64> {
    let mut obs = vec![0.0; env.spec().obs_dim];
    env.set_state(qpos, qvel, &mut obs).unwrap();
    let mut out = vec![0.0; observer.layout().dim];
    observer.write_features(env.data(), &mut out).unwrap();
    out
}

/// A random state: joints near qpos0, the free root (if any) lifted to `height` with a random orientation.
fn random_state(model: &Model, seed: u64, height: f64) -> (Vec<f64>, Vec<f64>) {
    let mut rng = Rng64::seed_from_u64(seed);
    let mut qpos = model.qpos0().to_vec();
    for q in qpos.iter_mut() {
        *q += rng.random_range(-0.3..0.3);
    }
    if model.joint_type(0) == JointType::Free {
        qpos[2] = height;
        let axis = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            1.0,
        );
        let q = UnitQuaternion::from_scaled_axis(axis.normalize() * 0.4);
        qpos[3..7].copy_from_slice(&[q.w, q.i, q.j, q.k]);
    }
    let qvel = (0..model.nv())
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    (qpos, qvel)
}

fn vector(features: &[f64], observer: &GraphObserver, node: usize, channel: usize) -> Vector3<f64> {
    let at = observer.layout().vector(node, channel);
    Vector3::new(features[at], features[at + 1], features[at + 2])
}

fn assert_close(a: &[f64], b: &[f64], tol: f64, what: &str) {
    assert_eq!(a.len(), b.len());
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= tol * x.abs().max(1.0),
            "{what}: entry {i}: {x} vs {y}"
        );
    }
}

#[test]
fn shifting_the_root_horizontally_changes_no_feature() {
    for (env_name, shift) in [
        ("centipede_four", [3.7, -1.2]),
        ("humanoid", [-5.0, 2.5]),
        ("hopper", [2.5, 0.0]),
    ] {
        let (mut env, observer) = env_and_observer(env_name);
        let model = env.data().model().clone();
        let (qpos, qvel) = random_state(&model, 1, 1.5);
        let before = features(env.as_mut(), &observer, &qpos, &qvel);
        let mut shifted = qpos.clone();
        shifted[0] += shift[0];
        if model.joint_type(0) == JointType::Free {
            shifted[1] += shift[1];
        }
        let after = features(env.as_mut(), &observer, &shifted, &qvel);
        assert_close(&before, &after, 1e-9, env_name);
        // The features are not trivially constant: positions relative to the centroid sum to zero but are not zero.
        let layout = observer.layout();
        let mut sum = Vector3::zeros();
        for n in 0..layout.num_nodes() {
            sum += vector(&before, &observer, n, 0);
        }
        assert!(
            sum.norm() < 1e-12,
            "{env_name}: positions are relative to their centroid"
        );
        assert!(vector(&before, &observer, 1, 0).norm() > 0.01);
    }
}

/// Rotates a free-root state about the world z axis: root position and orientation, the world-frame linear
/// velocity. The free joint's angular velocity is in the body frame (MuJoCo's convention), so it stays.
fn rotate_state(qpos: &[f64], qvel: &[f64], angle: f64) -> (Vec<f64>, Vec<f64>) {
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle);
    let (mut qpos, mut qvel) = (qpos.to_vec(), qvel.to_vec());
    let p = turn * Vector3::new(qpos[0], qpos[1], qpos[2]);
    qpos[..3].copy_from_slice(p.as_slice());
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        qpos[3], qpos[4], qpos[5], qpos[6],
    ));
    let q = turn * q;
    qpos[3..7].copy_from_slice(&[q.w, q.i, q.j, q.k]);
    let v = turn * Vector3::new(qvel[0], qvel[1], qvel[2]);
    qvel[..3].copy_from_slice(v.as_slice());
    (qpos, qvel)
}

#[test]
fn rotating_a_free_agent_about_the_vertical_rotates_its_vectors_and_keeps_its_scalars() {
    for env_name in ["centipede_four", "humanoid"] {
        let (mut env, observer) = env_and_observer(env_name);
        let model = env.data().model().clone();
        // In the air: no contacts, so the contact-force channel is zero in both states (the floor's pyramidal
        // friction cones are not rotation-invariant, so contact forces would rotate only approximately).
        let (qpos, qvel) = random_state(&model, 2, 3.0);
        let before = features(env.as_mut(), &observer, &qpos, &qvel);
        for angle in [0.3, FRAC_PI_2, 2.5] {
            let (rq, rv) = rotate_state(&qpos, &qvel, angle);
            let after = features(env.as_mut(), &observer, &rq, &rv);
            let layout = observer.layout();
            assert_close(
                &before[..layout.vector_offset],
                &after[..layout.vector_offset],
                1e-9,
                &format!("{env_name}: scalars"),
            );
            let rotation = Rotation3::from_axis_angle(&Vector3::z_axis(), angle);
            for n in 0..layout.num_nodes() {
                for c in 0..NUM_VECTOR_CHANNELS {
                    let expected = rotation * vector(&before, &observer, n, c);
                    let got = vector(&after, &observer, n, c);
                    assert!(
                        (expected - got).norm() < 1e-9 * expected.norm().max(1.0),
                        "{env_name}: node {n} channel {c}: {got} vs {expected}"
                    );
                }
            }
            assert_eq!(
                before[layout.globals_offset..],
                after[layout.globals_offset..]
            );
            // Something did move: the velocities of the rotated state differ from the original ones.
            assert!(
                (vector(&before, &observer, 0, 1) - vector(&after, &observer, 0, 1)).norm() > 1e-3
            );
        }
    }
}

#[test]
fn tilting_gravity_changes_g_and_nothing_else() {
    let xml = builtin_xml("centipede_four.xml").unwrap();
    let option = r#"<option integrator="RK4" timestep="0.01"/>"#;
    assert!(xml.contains(option));
    // Gravity tilted by 30° towards −y.
    let tilted_xml = xml.replace(
        option,
        r#"<option integrator="RK4" timestep="0.01" gravity="0 -4.905 -8.49571"/>"#,
    );
    let upright = Arc::new(Model::from_xml_str(xml).unwrap());
    let tilted = Arc::new(Model::from_xml_str(&tilted_xml).unwrap());
    let (qpos, qvel) = random_state(&upright, 3, 3.0);
    let features_of = |model: &Arc<Model>| {
        let observer = GraphObserver::from_model("centipede_four", model).unwrap();
        let mut data = Data::new(model.clone()).unwrap();
        data.set_state(&qpos, &qvel).unwrap();
        data.rne_post_constraint();
        let mut out = vec![0.0; observer.layout().dim];
        observer.write_features(&data, &mut out).unwrap();
        (out, observer.layout().gravity())
    };
    let (a, g) = features_of(&upright);
    let (b, _) = features_of(&tilted);
    assert_eq!(a[g..g + 3], [0.0, 0.0, -1.0]);
    let norm = (4.905f64.powi(2) + 8.49571f64.powi(2)).sqrt();
    assert_close(
        &b[g..g + 3],
        &[0.0, -4.905 / norm, -8.49571 / norm],
        1e-15,
        "tilted g",
    );
    assert!((b[g + 1] + 0.5).abs() < 1e-5, "30° tilt");
    assert_eq!(
        a[..g],
        b[..g],
        "the kinematics of a state do not depend on gravity"
    );
    assert_eq!(a[g + 3..], b[g + 3..]);
}

/// A one-hinge arm whose top body is driven: root = the arm, one joint node at the hinge anchor.
const SWING: &str = r#"
<mujoco>
  <worldbody>
    <body name="arm" pos="0 0 1">
      <joint name="swing" type="hinge" axis="0 0 1" pos="-0.5 0 0"/>
      <geom type="capsule" pos="0.2 0 0" size="0.05 0.2" euler="0 90 0"/>
    </body>
  </worldbody>
  <actuator><motor joint="swing"/></actuator>
</mujoco>"#;

#[test]
fn velocities_match_a_hand_computation() {
    let model = Arc::new(Model::from_xml_str(SWING).unwrap());
    let observer = GraphObserver::from_model("swing", &model).unwrap();
    let mut data = Data::new(model.clone()).unwrap();
    let mut out = vec![0.0; observer.layout().dim];
    let v = |out: &[f64], node, channel| vector(out, &observer, node, channel);

    // At angle 0 with ω = 2 about z: the body origin is 0.5 from the axis, so it moves at ω × r = (0, 1, 0);
    // the anchor is on the axis and does not move. The centre of mass (0.2 in front of the origin) is where MuJoCo
    // states cvel, so the shift to each point matters.
    data.set_state(&[0.0], &[2.0]).unwrap();
    observer.write_features(&data, &mut out).unwrap();
    let tol = 1e-12;
    assert!(
        (v(&out, 0, 1) - Vector3::new(0.0, 1.0, 0.0)).norm() < tol,
        "{}",
        v(&out, 0, 1)
    );
    assert!(v(&out, 1, 1).norm() < tol, "{}", v(&out, 1, 1));
    for node in 0..2 {
        assert!((v(&out, node, 2) - Vector3::new(0.0, 0.0, 2.0)).norm() < tol);
    }
    // Points (0, 0, 1) and (−0.5, 0, 1) about their centroid (−0.25, 0, 1).
    assert!((v(&out, 0, 0) - Vector3::new(0.25, 0.0, 0.0)).norm() < tol);
    assert!((v(&out, 1, 0) - Vector3::new(-0.25, 0.0, 0.0)).norm() < tol);
    assert_eq!(
        v(&out, 0, 3),
        Vector3::zeros(),
        "the root has no joint axis"
    );
    assert!((v(&out, 1, 3) - Vector3::z()).norm() < tol);
    assert_eq!(
        out[..3],
        [1.0, 0.0, 2.0],
        "root height; joint angle and speed"
    );

    // A quarter turn: the origin sits at (−0.5, 0.5, 1) and moves at (0, 0, 2) × (0, 0.5, 0) = (−1, 0, 0); the
    // body's x axis now points along +y.
    data.set_state(&[FRAC_PI_2], &[2.0]).unwrap();
    observer.write_features(&data, &mut out).unwrap();
    assert!(
        (v(&out, 0, 1) - Vector3::new(-1.0, 0.0, 0.0)).norm() < tol,
        "{}",
        v(&out, 0, 1)
    );
    assert!((v(&out, 0, 4) - Vector3::y()).norm() < tol);
    assert!((v(&out, 0, 5) - Vector3::z()).norm() < tol);
}

/// Raw world positions of every node's point (body origin or joint anchor) and the body axes, for a state.
fn points_and_axes(
    data: &mut Data,
    morphology: &Morphology,
    qpos: &[f64],
    qvel: &[f64],
) -> Vec<[Vector3<f64>; 3]> {
    data.set_state(qpos, qvel).unwrap();
    morphology
        .nodes
        .iter()
        .map(|node| {
            let (b, xmat) = (node.body, data.xmat());
            let point = match node.joint {
                None => &data.xpos()[3 * b..3 * b + 3],
                Some(j) => &data.xanchor()[3 * j..3 * j + 3],
            };
            let m = &xmat[9 * b..9 * b + 9];
            [
                Vector3::from_column_slice(point),
                Vector3::new(m[0], m[3], m[6]),
                Vector3::new(m[2], m[5], m[8]),
            ]
        })
        .collect()
}

#[test]
fn velocities_match_finite_differences_of_positions() {
    for env_name in ["humanoid", "centipede_four", "hopper"] {
        let (env, observer) = env_and_observer(env_name);
        let model = env.data().model().clone();
        let morphology = observer.morphology().clone();
        let (qpos, qvel) = random_state(&model, 4, 3.0);
        let mut data = Data::new(model.clone()).unwrap();
        data.set_state(&qpos, &qvel).unwrap();
        let mut out = vec![0.0; observer.layout().dim];
        observer.write_features(&data, &mut out).unwrap();

        // Positions along the velocity, h seconds either way (quaternions integrated on the sphere).
        let h = 1e-6;
        let shifted = |dt: f64| {
            let mut q = qpos.clone();
            model.integrate_pos(&mut q, &qvel, dt).unwrap();
            q
        };
        let mut scratch = Data::new(model.clone()).unwrap();
        let ahead = points_and_axes(&mut scratch, &morphology, &shifted(h), &qvel);
        let behind = points_and_axes(&mut scratch, &morphology, &shifted(-h), &qvel);
        for n in 0..morphology.num_nodes() {
            let omega = vector(&out, &observer, n, 2);
            let rates: Vec<Vector3<f64>> = (0..3)
                .map(|k| (ahead[n][k] - behind[n][k]) / (2.0 * h))
                .collect();
            let now = points_and_axes(&mut scratch, &morphology, &qpos, &qvel);
            let checks = [
                ("linear velocity", rates[0], vector(&out, &observer, n, 1)),
                // The body's axes turn at ω: d/dt x = ω × x.
                ("x axis rate", rates[1], omega.cross(&now[n][1])),
                ("z axis rate", rates[2], omega.cross(&now[n][2])),
            ];
            for (what, fd, got) in checks {
                assert!(
                    (fd - got).norm() < 1e-6 * got.norm().max(1.0),
                    "{env_name} node {n} {what}: finite difference {fd} vs feature {got}"
                );
            }
        }
    }
}

#[test]
fn contact_forces_are_the_bodies_external_forces() {
    let (mut env, observer) = env_and_observer("centipede_four");
    let mut obs = vec![0.0; env.spec().obs_dim];
    env.reset(&mut coordigraph::envs::env_rng(0, 0), &mut obs)
        .unwrap();
    let zero = vec![0.0; env.spec().action_dim];
    for _ in 0..20 {
        env.step(&zero, &mut obs).unwrap();
    }
    let mut out = vec![0.0; observer.layout().dim];
    observer.write_features(env.data(), &mut out).unwrap();
    let cfrc = env.data().cfrc_ext();
    let mut touching = 0;
    for (n, node) in observer.morphology().nodes.iter().enumerate() {
        let force = vector(&out, &observer, n, 6);
        assert_eq!(
            force.as_slice(),
            &cfrc[6 * node.body + 3..6 * node.body + 6]
        );
        touching += usize::from(force.norm() > 0.0);
    }
    assert!(touching > 0, "the standing centipede touches the floor");
}

#[test]
fn groups_pool_scalars_per_type_and_vectors_per_channel_independent_of_node_count() {
    let (_, four) = env_and_observer("centipede_four");
    let (_, six) = env_and_observer("centipede_six");
    let (g4, g6) = (four.obs_groups(), six.obs_groups());
    assert_eq!(g4.check_dim(four.obs_dim()), Ok(()));
    // root z; 4 joint types × (qpos, qvel); 7 vector channels; g and d.
    let mut kinds = vec![GroupKind::Centered; 9];
    kinds.extend([GroupKind::Vector3; 7]);
    kinds.extend([GroupKind::Raw; 2]);
    assert_eq!(g4.kinds, kinds);
    assert_eq!(g6.kinds, kinds, "the same statistics fit every Centipede");

    let m = four.morphology();
    let layout = four.layout();
    let hip_type = m.node_types.iter().position(|t| t.name == "hip").unwrap();
    let hips: Vec<usize> = (0..m.num_nodes())
        .filter(|&n| m.nodes[n].node_type == hip_type)
        .collect();
    assert_eq!(hips.len(), 4);
    let group = |i: usize| g4.group_of[i];
    let qpos_group = group(layout.scalar_offsets[hips[0]]);
    for &n in &hips {
        assert_eq!(group(layout.scalar_offsets[n]), qpos_group);
        assert_ne!(
            group(layout.scalar_offsets[n] + 1),
            qpos_group,
            "qpos and qvel have their own groups"
        );
    }
    let ankle = m.nodes.iter().position(|n| n.name == "ankle_0").unwrap();
    assert_ne!(
        group(layout.scalar_offsets[ankle]),
        qpos_group,
        "types have their own groups"
    );
    for c in 0..NUM_VECTOR_CHANNELS {
        let first = group(layout.vector(0, c));
        assert_eq!(g4.kinds[first], GroupKind::Vector3);
        for n in 0..m.num_nodes() {
            assert_eq!(&g4.group_of[layout.vector(n, c)..][..3], &[first; 3]);
        }
    }
    assert_eq!(g4.kinds[group(layout.gravity())], GroupKind::Raw);
    assert_ne!(group(layout.gravity()), group(layout.direction()));
}

fn observed_maker(env: &str) -> (EnvMaker, Arc<GraphObserver>) {
    let plain = EnvMaker::new(env);
    let observer = Arc::new(GraphObserver::for_maker(&plain).unwrap());
    (plain.with_observer(observer.clone()), observer)
}

#[test]
fn an_observed_env_steps_like_its_inner_env_and_emits_graph_features() {
    let (maker, observer) = observed_maker("centipede_four");
    let mut observed = maker.build().unwrap();
    let mut plain = EnvMaker::new("centipede_four").build().unwrap();
    let spec = observed.spec().clone();
    assert_eq!(spec.obs_dim, observer.layout().dim);
    assert_eq!(spec.obs_groups, Some(observer.obs_groups()));
    assert_eq!(plain.spec().obs_groups, None);
    assert_eq!(spec.action_dim, plain.spec().action_dim);
    assert_eq!(spec.dt, plain.spec().dt);

    let mut rng = Rng64::seed_from_u64(9);
    let (mut obs, mut base) = (vec![0.0; spec.obs_dim], vec![0.0; plain.spec().obs_dim]);
    observed
        .reset(&mut coordigraph::envs::env_rng(1, 0), &mut obs)
        .unwrap();
    plain
        .reset(&mut coordigraph::envs::env_rng(1, 0), &mut base)
        .unwrap();
    let mut expected = vec![0.0; spec.obs_dim];
    for _ in 0..30 {
        let action: Vec<f64> = (0..spec.action_dim)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let a = observed.step(&action, &mut obs).unwrap();
        let b = plain.step(&action, &mut base).unwrap();
        assert_eq!(a, b, "the transition is the inner env's");
        observer
            .write_features(observed.data(), &mut expected)
            .unwrap();
        assert_eq!(obs, expected);
    }
    let mut short = vec![0.0; spec.obs_dim - 1];
    let e = observed
        .step(&vec![0.0; spec.action_dim], &mut short)
        .unwrap_err();
    assert!(matches!(e, EnvError::ObservationLength { .. }), "{e}");
}

#[test]
fn a_vec_env_of_observed_envs_writes_each_slots_features_and_restores_exactly() {
    let (maker, observer) = observed_maker("hopper");
    let mut envs = VecEnv::new(&maker, 3, 7, 2).unwrap();
    let dim = observer.layout().dim;
    assert_eq!(envs.spec().obs_dim, dim);
    let mut rng = Rng64::seed_from_u64(1);
    let mut actions = vec![0.0; 3 * envs.spec().action_dim];
    let mut expected = vec![0.0; dim];
    for _ in 0..40 {
        envs.spec().clone().random_actions(&mut rng, &mut actions);
        envs.step(&actions).unwrap();
        for i in 0..3 {
            observer
                .write_features(envs.env(i).data(), &mut expected)
                .unwrap();
            let row = &envs.observations()[i * dim..(i + 1) * dim];
            if envs.final_observation(i).is_none() {
                assert_eq!(row, expected.as_slice());
            }
        }
    }
    let snapshot = envs.snapshot();
    let mut continue_from = |envs: &mut VecEnv| {
        let mut rng = Rng64::seed_from_u64(2);
        let mut out = Vec::new();
        for _ in 0..10 {
            envs.spec().clone().random_actions(&mut rng, &mut actions);
            envs.step(&actions).unwrap();
            out.extend_from_slice(envs.observations());
        }
        out
    };
    let first = continue_from(&mut envs);
    envs.restore(&snapshot).unwrap();
    assert_eq!(continue_from(&mut envs), first);
}

#[test]
fn makers_compare_observers_by_description() {
    let (a, observer) = observed_maker("centipede_four");
    let (b, _) = observed_maker("centipede_four");
    let (c, _) = observed_maker("centipede_six");
    assert_eq!(a, b, "observers of the same graph are equal");
    assert_ne!(a, c);
    assert_ne!(a, EnvMaker::new("centipede_four"));
    assert_eq!(EnvMaker::new("hopper"), EnvMaker::new("hopper"));
    assert!(format!("{a:?}").contains(&observer.describe()));
    assert!(
        observer
            .describe()
            .contains("centipede_four (11 nodes, 5 types"),
        "{}",
        observer.describe()
    );
}

#[test]
fn an_observer_of_another_model_is_refused_when_the_env_is_built() {
    let (_, hopper_observer) = observed_maker("hopper");
    let walker = make_env("walker2d", &Value::Null).unwrap();
    let e = ObservedEnv::new(walker, hopper_observer.clone())
        .err()
        .expect("refused");
    assert!(
        matches!(&e, EnvError::Observer { env, .. } if env == "walker2d"),
        "{e}"
    );
    assert!(e.to_string().contains("sizes"), "{e}");
    let e = EnvMaker::new("walker2d")
        .with_observer(hopper_observer)
        .build()
        .err()
        .expect("refused");
    assert!(matches!(e, EnvError::Observer { .. }));
}

fn graph_trainer(maker: EnvMaker, seed: u64) -> Trainer<MlpPolicy> {
    let config = PpoConfig {
        total_steps: 4 * 128,
        num_envs: 2,
        num_steps: 64,
        num_minibatches: 2,
        update_epochs: 2,
        ..PpoConfig::default()
    };
    mlp_trainer(maker, config, seed, 1)
}

#[test]
fn ppo_normalises_graph_features_by_group_and_saves_the_groups() {
    let (maker, observer) = observed_maker("hopper");
    let mut trainer = graph_trainer(maker.clone(), 3);
    assert_eq!(trainer.state().obs_norm.groups, Some(observer.obs_groups()));
    trainer.iteration().unwrap();
    let norm = &trainer.state().obs_norm;
    assert_eq!(norm.stats.dim(), observer.obs_groups().num_groups());
    assert_eq!(norm.dim(), observer.obs_dim());
    assert!(norm.stats.count > 60.0, "statistics were updated");
    let sections = trainer.save_sections().unwrap();
    let section = |name: &str| {
        sections
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, b)| b.clone())
    };

    let mut resumed = graph_trainer(maker, 99);
    resumed.load_sections(&section).unwrap();
    assert_eq!(resumed.state(), trainer.state());
    assert_eq!(
        resumed.iteration().unwrap().values,
        trainer.iteration().unwrap().values
    );

    // A trainer on the env's own observation refuses the graph checkpoint, and a checkpoint whose normaliser
    // groups differ from the environment's (same sizes) is refused by name.
    let mut plain = graph_trainer(EnvMaker::new("hopper"), 3);
    assert_eq!(plain.state().obs_norm.groups, None);
    assert!(plain.load_sections(&section).is_err());
    let plain_sections = plain.save_sections().unwrap();
    let dim = plain.state().obs_norm.dim();
    let mut tampered = plain_sections.clone();
    let trainer_section = tampered.iter_mut().find(|(n, _)| n == "trainer").unwrap();
    let mut state: Value = serde_json::from_slice(&trainer_section.1).unwrap();
    state["obs_norm"]["groups"] = serde_json::json!({
        "kinds": vec!["centered"; dim],
        "group_of": (0..dim).collect::<Vec<_>>(),
    });
    trainer_section.1 = serde_json::to_vec(&state).unwrap();
    let e = plain
        .load_sections(&|name| {
            tampered
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, b)| b.clone())
        })
        .unwrap_err();
    assert!(
        matches!(e, PpoError::State(_)) && e.to_string().contains("observation groups"),
        "{e}"
    );
    plain
        .load_sections(&|name| {
            plain_sections
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, b)| b.clone())
        })
        .unwrap();
}
