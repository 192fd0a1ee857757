//! Our seven MJCF models against the originals they reproduce (gymnasium's four agents and NerveNet's three
//! Centipedes, docs/sources.md §9): the same compiled structure and parameters, and the same trajectory bit for
//! bit.
//!
//! The originals are not part of the repository. `tests/fixtures/originals/<model>.json` holds what MuJoCo made
//! of each one (the arrays below, and a CRC-32 of the state after every step of the run below), and
//! `tests/fixtures/originals/SHA256SUMS` the digests of the files they were made from. The ignored test
//! `write_original_facts` writes them; `scripts/originals/make_facts.sh DIR` runs it on a folder of originals.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use coordigraph::sim::{Data, Model, ObjectKind};
use rand::{Rng, SeedableRng};
use serde_json::{Map, Value};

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

/// The folder of originals `write_original_facts` reads.
const ORIGINALS_VAR: &str = "COORDIGRAPH_ORIGINALS";

fn manifest_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn facts_dir() -> PathBuf {
    manifest_dir().join("tests/fixtures/originals")
}

/// `tests/fixtures/originals/<our file's stem>.json`.
fn facts_path(ours: &str) -> PathBuf {
    facts_dir().join(Path::new(ours).with_extension("json"))
}

fn load(path: &Path) -> Arc<Model> {
    Arc::new(Model::from_xml_path(path).unwrap_or_else(|e| panic!("load {}: {e}", path.display())))
}

fn ours(file: &str) -> Arc<Model> {
    load(&manifest_dir().join("models").join(file))
}

fn array<T: Into<Value> + Copy>(values: &[T]) -> Value {
    Value::Array(values.iter().map(|&v| v.into()).collect())
}

fn names(model: &Model, kind: ObjectKind, count: usize) -> Value {
    Value::Array(
        (0..count)
            .map(|i| model.name(kind, i).map_or(Value::Null, |n| n.into()))
            .collect(),
    )
}

/// The compiled model as named arrays: everything an MJCF file decides that the tasks and graphs depend on.
fn compiled(model: &Model) -> Vec<(&'static str, Value)> {
    let m = model;
    vec![
        ("sizes", format!("{:?}", m.sizes()).into()),
        ("timestep", m.timestep().into()),
        ("integrator", m.integrator().into()),
        ("gravity", array(&m.gravity()[..])),
        ("qpos0", array(m.qpos0())),
        ("body_parentid", array(m.body_parentid())),
        ("body_pos", array(m.body_pos())),
        ("body_quat", array(m.body_quat())),
        ("body_mass", array(m.body_mass())),
        ("body_inertia", array(m.body_inertia())),
        ("body_jntadr", array(m.body_jntadr())),
        ("body_geomadr", array(m.body_geomadr())),
        ("jnt_bodyid", array(m.jnt_bodyid())),
        ("jnt_qposadr", array(m.jnt_qposadr())),
        ("jnt_limited", array(m.jnt_limited())),
        ("jnt_range", array(m.jnt_range())),
        ("jnt_axis", array(m.jnt_axis())),
        ("jnt_pos", array(m.jnt_pos())),
        ("geom_bodyid", array(m.geom_bodyid())),
        ("geom_size", array(m.geom_size())),
        ("geom_pos", array(m.geom_pos())),
        ("geom_rbound", array(m.geom_rbound())),
        ("actuator_trnid", array(m.actuator_trnid())),
        ("actuator_gear", array(m.actuator_gear())),
        ("actuator_ctrllimited", array(m.actuator_ctrllimited())),
        ("actuator_ctrlrange", array(m.actuator_ctrlrange())),
        ("body_names", names(m, ObjectKind::Body, m.nbody())),
        ("joint_names", names(m, ObjectKind::Joint, m.njnt())),
        ("geom_names", names(m, ObjectKind::Geom, m.ngeom())),
        ("actuator_names", names(m, ObjectKind::Actuator, m.nu())),
        (
            "joint_types",
            Value::Array(
                (0..m.njnt())
                    .map(|j| format!("{:?}", m.joint_type(j)).into())
                    .collect(),
            ),
        ),
        (
            "geom_types",
            Value::Array(
                (0..m.ngeom())
                    .map(|g| format!("{:?}", m.geom_type(g)).into())
                    .collect(),
            ),
        ),
    ]
}

/// CRC-32 of the bytes of a state.
fn state_crc(qpos: &[f64], qvel: &[f64]) -> String {
    let mut hasher = crc32fast::Hasher::new();
    for x in qpos.iter().chain(qvel) {
        hasher.update(&x.to_le_bytes());
    }
    format!("{:08x}", hasher.finalize())
}

/// Steps `model` from a perturbed start under random controls within ctrlrange (so that the legs swing and hit
/// the floor), both drawn from seed `seed`. Returns the CRC of the state after every step, and the final data.
fn trajectory(model: Arc<Model>, seed: u64) -> (Vec<String>, Data, Vec<f64>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut qpos = model.qpos0().to_vec();
    qpos.iter_mut()
        .for_each(|q| *q += rng.random_range(-0.05..0.05));
    let qvel: Vec<f64> = (0..model.nv())
        .map(|_| rng.random_range(-0.1..0.1))
        .collect();
    let range = model.actuator_ctrlrange().to_vec();
    let mut data = Data::new(model.clone()).unwrap();
    data.set_state(&qpos, &qvel).unwrap();
    let mut ctrl = vec![0.0; model.nu()];
    let mut crcs = Vec::with_capacity(STEPS);
    for _ in 0..STEPS {
        for (i, c) in ctrl.iter_mut().enumerate() {
            *c = rng.random_range(range[2 * i]..range[2 * i + 1]);
        }
        data.set_ctrl(&ctrl).unwrap();
        data.step();
        crcs.push(state_crc(data.qpos(), data.qvel()));
    }
    (crcs, data, qpos)
}

/// The committed facts of the original behind `ours`.
fn facts(ours: &str) -> Map<String, Value> {
    let path = facts_path(ours);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "cannot read {} ({e}): regenerate it with scripts/originals/make_facts.sh",
            path.display()
        )
    });
    match serde_json::from_str(&text) {
        Ok(Value::Object(map)) => map,
        other => panic!("{} is not a JSON object: {other:?}", path.display()),
    }
}

/// Asserts `ours` equals `original` (the compiler must produce the same doubles), naming the first entry that
/// differs.
fn same(model: &str, what: &str, ours: &Value, original: Option<&Value>) {
    let Some(original) = original else {
        panic!("{model}: the facts of the original have no `{what}`");
    };
    if let (Value::Array(a), Value::Array(b)) = (ours, original) {
        assert_eq!(a.len(), b.len(), "{model}: {what} lengths");
        if let Some(i) = a.iter().zip(b).position(|(x, y)| x != y) {
            panic!(
                "{model}: {what}[{i}] is {}, the original has {}",
                a[i], b[i]
            );
        }
    } else {
        assert_eq!(ours, original, "{model}: {what}");
    }
}

#[test]
fn models_compile_to_the_originals() {
    for (file, _) in PAIRS {
        let facts = facts(file);
        for (key, value) in compiled(&ours(file)) {
            same(file, key, &value, facts.get(key));
        }
    }
}

/// Runs our models from the same perturbed start under the same random controls as the originals were, and
/// compares the full state after every step.
#[test]
fn models_follow_the_originals_trajectories() {
    for (k, (file, _)) in PAIRS.into_iter().enumerate() {
        let facts = facts(file);
        let original = facts
            .get("trajectory_crc32")
            .and_then(Value::as_array)
            .unwrap_or_else(|| panic!("{file}: the facts have no trajectory_crc32 list"));
        assert_eq!(original.len(), STEPS, "{file}: steps in the facts");
        let (crcs, data, start) = trajectory(ours(file), k as u64);
        if let Some(step) = crcs
            .iter()
            .zip(original)
            .position(|(a, b)| b.as_str() != Some(a.as_str()))
        {
            panic!(
                "{file}: the state after step {step} differs from the original's (CRC {} against {})",
                crcs[step], original[step]
            );
        }
        assert!(
            data.qpos().iter().chain(data.qvel()).all(|x| x.is_finite()),
            "{file}: the run stayed finite"
        );
        assert_eq!(data.warnings().total(), 0, "{file}: no simulator warnings");
        let moved = data
            .qpos()
            .iter()
            .zip(&start)
            .map(|(x, x0)| (x - x0).abs())
            .fold(0.0, f64::max);
        assert!(
            moved > 0.1,
            "{file}: the controls moved the model (max |Δqpos| {moved})"
        );
    }
}

/// Each original the facts were made from has its sha256 recorded.
#[test]
fn every_original_has_a_recorded_digest() {
    let path = facts_dir().join("SHA256SUMS");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    for (_, original) in PAIRS {
        let line = text
            .lines()
            .find(|line| line.split_whitespace().nth(1) == Some(original))
            .unwrap_or_else(|| panic!("{} has no line for {original}", path.display()));
        let digest = line.split_whitespace().next().unwrap_or("");
        assert!(
            digest.len() == 64 && digest.chars().all(|c| c.is_ascii_hexdigit()),
            "{original}: `{digest}` is not a sha256"
        );
    }
}

/// Writes `tests/fixtures/originals/<model>.json` from the originals in `$COORDIGRAPH_ORIGINALS` (run by
/// `scripts/originals/make_facts.sh`, which also writes `SHA256SUMS`).
#[test]
#[ignore = "regenerates the facts from a folder of originals: scripts/originals/make_facts.sh DIR"]
fn write_original_facts() {
    let dir = std::env::var_os(ORIGINALS_VAR).map(PathBuf::from).unwrap_or_else(|| {
        panic!("set {ORIGINALS_VAR} to a folder holding the seven originals (scripts/originals/make_facts.sh does)")
    });
    for (k, (file, original_file)) in PAIRS.into_iter().enumerate() {
        let original = load(&dir.join(original_file));
        let mut entries = vec![("original", Value::from(original_file))];
        entries.extend(compiled(&original));
        let (crcs, _, _) = trajectory(original, k as u64);
        entries.push((
            "trajectory_crc32",
            Value::Array(crcs.into_iter().map(Value::from).collect()),
        ));
        // One key per line, each value on one line: readable diffs when a fact changes.
        let lines: Vec<String> = entries
            .iter()
            .map(|(key, value)| format!("  {}: {value}", Value::from(*key)))
            .collect();
        let path = facts_path(file);
        std::fs::create_dir_all(facts_dir()).unwrap();
        std::fs::write(&path, format!("{{\n{}\n}}\n", lines.join(",\n")))
            .unwrap_or_else(|e| panic!("cannot write {}: {e}", path.display()));
        eprintln!("wrote {}", path.display());
    }
}
