//! Our seven MJCF models against the originals in `shared/models-original` (gymnasium's four agents and
//! NerveNet's three centipedes): the same compiled structure and parameters, and the same trajectory bit for bit.

use std::path::PathBuf;
use std::sync::Arc;

use coordigraph::sim::{Data, Model, ObjectKind};
use rand::{Rng, SeedableRng};

/// (ours under `models/`, the original's file name).
const PAIRS: [(&str, &str); 7] = [
    ("hopper.xml", "hopper.xml"),
    ("walker2d.xml", "walker2d.xml"),
    ("half_cheetah.xml", "half_cheetah.xml"),
    ("humanoid.xml", "humanoid.xml"),
    ("centipede_four.xml", "CentipedeFour.xml"),
    ("centipede_six.xml", "CentipedeSix.xml"),
    ("centipede_ten.xml", "CentipedeTen.xml"),
];

const STEPS: usize = 300;

fn manifest_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The originals sit in `shared/` beside the repository, here and in CI (which clones the repository next to it).
fn originals_dir() -> PathBuf {
    let dir = manifest_dir().join("../shared/models-original");
    assert!(
        dir.is_dir(),
        "the original models are missing: expected them in {} (shared/models-original beside the repository)",
        dir.display()
    );
    dir
}

fn load_pair(ours: &str, original: &str) -> (Arc<Model>, Arc<Model>) {
    let ours =
        Model::from_xml_path(manifest_dir().join("models").join(ours)).expect("load our model");
    let original = Model::from_xml_path(originals_dir().join(original)).expect("load the original");
    (Arc::new(ours), Arc::new(original))
}

/// Asserts two arrays are equal entry by entry (the compiler must produce the same doubles), naming the entry.
fn same<T: PartialEq + std::fmt::Debug>(model: &str, what: &str, ours: &[T], original: &[T]) {
    assert_eq!(ours.len(), original.len(), "{model}: {what} lengths");
    if let Some(i) = ours.iter().zip(original).position(|(a, b)| a != b) {
        panic!(
            "{model}: {what}[{i}] is {:?}, the original has {:?}",
            ours[i], original[i]
        );
    }
}

fn names(model: &Model, kind: ObjectKind, count: usize) -> Vec<Option<String>> {
    (0..count)
        .map(|i| model.name(kind, i).map(str::to_string))
        .collect()
}

#[test]
fn models_compile_to_the_originals() {
    for (file, original_file) in PAIRS {
        let (ours, original) = load_pair(file, original_file);
        let (a, b) = (ours.as_ref(), original.as_ref());
        assert_eq!(a.sizes(), b.sizes(), "{file}: sizes");
        assert_eq!(a.timestep(), b.timestep(), "{file}: timestep");
        assert_eq!(a.integrator(), b.integrator(), "{file}: integrator");
        assert_eq!(a.gravity(), b.gravity(), "{file}: gravity");
        same(file, "qpos0", a.qpos0(), b.qpos0());
        same(file, "body_parentid", a.body_parentid(), b.body_parentid());
        same(file, "body_pos", a.body_pos(), b.body_pos());
        same(file, "body_quat", a.body_quat(), b.body_quat());
        same(file, "body_mass", a.body_mass(), b.body_mass());
        same(file, "body_inertia", a.body_inertia(), b.body_inertia());
        same(file, "body_jntadr", a.body_jntadr(), b.body_jntadr());
        same(file, "body_geomadr", a.body_geomadr(), b.body_geomadr());
        same(file, "jnt_bodyid", a.jnt_bodyid(), b.jnt_bodyid());
        same(file, "jnt_qposadr", a.jnt_qposadr(), b.jnt_qposadr());
        same(file, "jnt_limited", a.jnt_limited(), b.jnt_limited());
        same(file, "jnt_range", a.jnt_range(), b.jnt_range());
        same(file, "jnt_axis", a.jnt_axis(), b.jnt_axis());
        same(file, "jnt_pos", a.jnt_pos(), b.jnt_pos());
        same(file, "geom_bodyid", a.geom_bodyid(), b.geom_bodyid());
        same(file, "geom_size", a.geom_size(), b.geom_size());
        same(file, "geom_pos", a.geom_pos(), b.geom_pos());
        same(file, "geom_rbound", a.geom_rbound(), b.geom_rbound());
        same(
            file,
            "actuator_trnid",
            a.actuator_trnid(),
            b.actuator_trnid(),
        );
        same(file, "actuator_gear", a.actuator_gear(), b.actuator_gear());
        same(
            file,
            "actuator_ctrllimited",
            a.actuator_ctrllimited(),
            b.actuator_ctrllimited(),
        );
        same(
            file,
            "actuator_ctrlrange",
            a.actuator_ctrlrange(),
            b.actuator_ctrlrange(),
        );
        for (kind, count) in [
            (ObjectKind::Body, a.nbody()),
            (ObjectKind::Joint, a.njnt()),
            (ObjectKind::Geom, a.ngeom()),
            (ObjectKind::Actuator, a.nu()),
        ] {
            same(
                file,
                &format!("{kind:?} names"),
                &names(a, kind, count),
                &names(b, kind, count),
            );
        }
        for j in 0..a.njnt() {
            assert_eq!(
                a.joint_type(j),
                b.joint_type(j),
                "{file}: type of joint {j}"
            );
        }
        for g in 0..a.ngeom() {
            assert_eq!(a.geom_type(g), b.geom_type(g), "{file}: type of geom {g}");
        }
    }
}

/// Steps both models from the same perturbed start under the same random controls (within ctrlrange, so that
/// the legs swing and hit the floor) and compares the full state after every step.
#[test]
fn models_follow_the_originals_trajectories() {
    for (k, (file, original_file)) in PAIRS.into_iter().enumerate() {
        let (ours, original) = load_pair(file, original_file);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(k as u64);
        let mut qpos = ours.qpos0().to_vec();
        qpos.iter_mut()
            .for_each(|q| *q += rng.random_range(-0.05..0.05));
        let qvel: Vec<f64> = (0..ours.nv())
            .map(|_| rng.random_range(-0.1..0.1))
            .collect();
        let (mut a, mut b) = (
            Data::new(ours.clone()).unwrap(),
            Data::new(original.clone()).unwrap(),
        );
        a.set_state(&qpos, &qvel).unwrap();
        b.set_state(&qpos, &qvel).unwrap();
        let range = ours.actuator_ctrlrange().to_vec();
        let mut ctrl = vec![0.0; ours.nu()];
        for step in 0..STEPS {
            for (i, c) in ctrl.iter_mut().enumerate() {
                *c = rng.random_range(range[2 * i]..range[2 * i + 1]);
            }
            a.set_ctrl(&ctrl).unwrap();
            b.set_ctrl(&ctrl).unwrap();
            a.step();
            b.step();
            same(file, &format!("qpos after step {step}"), a.qpos(), b.qpos());
            same(file, &format!("qvel after step {step}"), a.qvel(), b.qvel());
        }
        assert!(
            a.qpos().iter().chain(a.qvel()).all(|x| x.is_finite()),
            "{file}: the run stayed finite"
        );
        assert_eq!(a.warnings().total(), 0, "{file}: no simulator warnings");
        let moved = a
            .qpos()
            .iter()
            .zip(&qpos)
            .map(|(x, x0)| (x - x0).abs())
            .fold(0.0, f64::max);
        assert!(
            moved > 0.1,
            "{file}: the controls moved the model (max |Δqpos| {moved})"
        );
    }
}
