//! The Centipede generator: it reproduces the committed models, scales to other leg counts with the expected
//! structure, and rejects leg counts it cannot build.
//!
//! After a deliberate change to the generator, rewrite the committed files with
//! `COORDIGRAPH_REGENERATE_MODELS=1 cargo test --test suite centipede_generator::` (or `coordigraph gen centipede`).

use std::path::PathBuf;

use coordigraph::envs::centipede::{
    centipede_xml, write_centipede_xml, CentipedeShape, COMMITTED_MODELS,
};
use coordigraph::envs::EnvError;
use coordigraph::sim::{JointType, Model, ModelSizes, ObjectKind};

fn repo_path(relative: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(relative)
}

#[test]
fn committed_models_are_the_generator_output() {
    let regenerate = std::env::var_os("COORDIGRAPH_REGENERATE_MODELS").is_some();
    for (legs, relative) in COMMITTED_MODELS {
        let path = repo_path(relative);
        if regenerate {
            write_centipede_xml(legs, &path)
                .unwrap_or_else(|e| panic!("cannot write {}: {e}", path.display()));
        }
        let committed = std::fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
        let generated = centipede_xml(legs).expect("generate");
        if committed != generated {
            let line = committed
                .lines()
                .zip(generated.lines())
                .position(|(a, b)| a != b);
            panic!(
                "{relative} differs from centipede_xml({legs}) (first differing line: {}); regenerate it with \
                 COORDIGRAPH_REGENERATE_MODELS=1 cargo test --test suite centipede_generator::",
                line.map_or("past the shorter file's end".to_string(), |l| (l + 1).to_string())
            );
        }
    }
}

/// The sizes follow from the structure: per leg two bodies, two hinges, two capsules and two motors; per segment
/// after the first one body and two motorised hinges; plus the free root (7 qpos, 6 dofs) and the floor geom.
fn expected_sizes(legs: usize) -> ModelSizes {
    let segments = legs / 2;
    let hinges = 2 * legs + 2 * (segments - 1);
    ModelSizes {
        nq: 7 + hinges,
        nv: 6 + hinges,
        nu: hinges,
        nbody: 1 + segments + 2 * legs,
        njnt: 1 + hinges,
        ngeom: 1 + segments + 2 * legs,
    }
}

#[test]
fn sizes_follow_the_leg_count() {
    // docs/sources.md §3's numbers for the paper's three, written out rather than derived.
    for (legs, nq, nv, nbody, nu) in [
        (4, 17, 16, 11, 10),
        (6, 23, 22, 16, 16),
        (10, 35, 34, 26, 28),
    ] {
        let sizes = expected_sizes(legs);
        assert_eq!(
            (sizes.nq, sizes.nv, sizes.nbody, sizes.nu),
            (nq, nv, nbody, nu),
            "formula for {legs} legs"
        );
    }
    for legs in [2, 4, 6, 8, 10, 12, 20] {
        let model = Model::from_xml_str(&centipede_xml(legs).unwrap()).unwrap();
        assert_eq!(model.sizes(), expected_sizes(legs), "centipede_xml({legs})");
        assert_eq!(
            CentipedeShape::new(legs).unwrap().sizes(),
            expected_sizes(legs),
            "CentipedeShape({legs})"
        );
    }
}

#[test]
fn larger_centipedes_keep_nervenets_layout() {
    for legs in [8, 12] {
        let model = Model::from_xml_str(&centipede_xml(legs).unwrap()).unwrap();
        let segments = legs / 2;
        assert_eq!(model.joint_type(0), JointType::Free);
        assert_eq!(model.timestep(), 0.01);
        // NerveNet finds the torso spheres at geom ids 1 + 5k (floor first, then per segment a sphere and 4 capsules).
        for k in 0..segments {
            assert_eq!(
                model
                    .id(ObjectKind::Geom, &format!("torsoGeom_{k}"))
                    .unwrap(),
                1 + 5 * k
            );
        }
        // Actuators: per segment its legs' hip and ankle, then (from segment 1) body_k and bodyupdown_k.
        let mut expected = Vec::new();
        for k in 0..segments {
            for leg in [2 * k, 2 * k + 1] {
                let side = if leg % 2 == 0 { "left" } else { "right" };
                expected.push((format!("{side}hip_{leg}"), 150.0));
                expected.push((format!("ankle_{leg}"), 150.0));
            }
            if k > 0 {
                expected.push((format!("body_{k}"), 100.0));
                expected.push((format!("bodyupdown_{k}"), 100.0));
            }
        }
        let gears = model.actuator_gear();
        let actual: Vec<(String, f64)> = (0..model.nu())
            .map(|a| {
                let joint = model.actuator_joint(a).expect("joint actuator");
                (
                    model.name(ObjectKind::Joint, joint).unwrap().to_string(),
                    gears[6 * a],
                )
            })
            .collect();
        assert_eq!(actual, expected, "{legs} legs: actuator order");
        // The last segment is the deepest body chain: torso_{k} is the parent of torso_{k+1}.
        for k in 1..segments {
            let body = model.id(ObjectKind::Body, &format!("torso_{k}")).unwrap();
            let parent = model
                .id(ObjectKind::Body, &format!("torso_{}", k - 1))
                .unwrap();
            assert_eq!(
                model.body_parentid()[body] as usize,
                parent,
                "torso_{k}'s parent"
            );
        }
    }
}

#[test]
fn odd_or_zero_legs_are_config_errors() {
    for legs in [0, 1, 3, 5, 11] {
        match centipede_xml(legs) {
            Err(EnvError::Config { message, .. }) => {
                assert!(
                    message.contains("even") && message.contains(&legs.to_string()),
                    "message: {message}"
                )
            }
            other => panic!(
                "centipede_xml({legs}) gave {:?}",
                other.map(|xml| xml.len())
            ),
        }
    }
}

#[test]
fn writes_the_generated_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("centipede_8.xml");
    write_centipede_xml(8, &path).unwrap();
    assert_eq!(
        std::fs::read_to_string(&path).unwrap(),
        centipede_xml(8).unwrap()
    );
    let missing_dir = dir.path().join("no/such/dir/centipede.xml");
    let error = write_centipede_xml(8, &missing_dir)
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("no/such/dir"),
        "error names the path: {error}"
    );
    assert!(matches!(
        write_centipede_xml(7, &path),
        Err(EnvError::Config { .. })
    ));
}
