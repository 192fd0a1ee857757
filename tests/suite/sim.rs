//! The safe MuJoCo layer (`coordigraph::sim`): loading and MuJoCo's own error texts, the run-time version check,
//! size checks, moving state between threads, warnings and MuJoCo's auto-reset, `mj_rnePostConstraint`, names and
//! joint layout, and the raw timing loop.

use crate::common;

use std::sync::Arc;
use std::time::Duration;

use common::repo_path;
use coordigraph::sim::{
    check_library_version, library_version, library_version_string, take_last_warning,
    time_raw_steps, warnings_reported, Data, JointType, Model, ObjectKind, SimError, Warnings,
    HEADER_VERSION,
};

/// A 2 kg box on a plane (free joint), its bottom face exactly at the floor.
const BOX_ON_FLOOR: &str = r#"
<mujoco model="box">
  <option timestep="0.002"/>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <body name="box" pos="0 0 0.1">
      <freejoint name="root"/>
      <geom name="box_geom" type="box" size="0.1 0.1 0.1" mass="2"/>
    </body>
  </worldbody>
</mujoco>"#;

/// A 1 mg ball on a slide joint, driven by a motor of gear 1e12: any control makes the acceleration non-finite.
const TINY_MASS_HUGE_FORCE: &str = r#"
<mujoco model="unstable">
  <worldbody>
    <body name="ball">
      <joint name="slide" type="slide" axis="1 0 0"/>
      <geom type="sphere" size="0.1" mass="1e-6"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="slide" gear="1e12" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>"#;

fn load_str(xml: &str) -> Arc<Model> {
    Arc::new(Model::from_xml_str(xml).unwrap_or_else(|e| panic!("test model must load: {e}")))
}

fn hopper() -> Arc<Model> {
    Arc::new(Model::from_xml_path(repo_path("models/hopper.xml")).expect("models/hopper.xml"))
}

/// MuJoCo's message from a failed load, checking that it is a `Load` error about `origin`.
fn load_error(result: Result<Model, SimError>, origin: &str) -> String {
    match result {
        Err(SimError::Load {
            origin: got_origin,
            message,
        }) => {
            assert!(
                got_origin.contains(origin),
                "origin {got_origin:?} should name {origin:?}"
            );
            message
        }
        Err(other) => panic!("expected a Load error, got {other:?}"),
        Ok(model) => panic!("expected a Load error, the model loaded: {model:?}"),
    }
}

#[test]
fn loads_from_a_path_and_from_a_string_to_the_same_model() {
    let path = repo_path("models/hopper.xml");
    let from_path = Model::from_xml_path(&path).expect("load from path");
    let text = std::fs::read_to_string(&path).unwrap();
    let from_str = Model::from_xml_str(&text).expect("load from string");
    assert_eq!(from_path.sizes(), from_str.sizes());
    let sizes = from_path.sizes();
    assert_eq!(
        (
            sizes.nq,
            sizes.nv,
            sizes.nu,
            sizes.nbody,
            sizes.njnt,
            sizes.ngeom
        ),
        (6, 6, 3, 5, 6, 5),
        "hopper's sizes"
    );
    assert_eq!(from_path.timestep(), 0.002);
    assert_eq!(from_path.gravity(), [0.0, 0.0, -9.81]);
    assert_eq!(from_path.qpos0(), from_str.qpos0());
    assert_eq!(from_path.qpos0(), &[0.0, 1.25, 0.0, 0.0, 0.0, 0.0]);
    assert_eq!(from_path.body_mass(), from_str.body_mass());

    // The two compiled models simulate identically.
    let (a, b) = (Arc::new(from_path), Arc::new(from_str));
    let (mut da, mut db) = (Data::new(a).unwrap(), Data::new(b).unwrap());
    for d in [&mut da, &mut db] {
        d.set_ctrl(&[0.3, -0.2, 0.5]).unwrap();
        for _ in 0..200 {
            d.step();
        }
    }
    assert_eq!(da.qpos(), db.qpos());
    assert_eq!(da.qvel(), db.qvel());
    assert!((da.time() - 0.4).abs() < 1e-12, "time {}", da.time());
}

#[test]
fn a_missing_file_is_an_io_error_naming_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("no_such_model.xml");
    match Model::from_xml_path(&path) {
        Err(SimError::Io {
            path: got,
            ref source,
        }) => {
            assert_eq!(got, path);
            assert_eq!(source.kind(), std::io::ErrorKind::NotFound);
        }
        other => panic!("expected an Io error, got {:?}", other.err()),
    }
    let text = Model::from_xml_path(&path).unwrap_err().to_string();
    assert!(
        text.contains(&path.display().to_string()),
        "message should name the path: {text}"
    );
}

#[test]
fn malformed_xml_gives_mujocos_parse_error() {
    let unclosed = "<mujoco><worldbody><body></worldbody></mujoco>";
    let message = load_error(Model::from_xml_str(unclosed), "string");
    assert!(
        message.contains("XML parse error") && message.contains("XML_ERROR_MISMATCHED_ELEMENT"),
        "MuJoCo's tinyxml text expected: {message}"
    );
    assert!(
        message.contains("name=body"),
        "the message names the unclosed element: {message}"
    );

    // From a file: the error names the file as well as MuJoCo's text.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("unclosed.xml");
    std::fs::write(&path, unclosed).unwrap();
    let file_message = load_error(Model::from_xml_path(&path), "unclosed.xml");
    assert_eq!(
        file_message, message,
        "same MuJoCo text from file and string"
    );
    let shown = Model::from_xml_path(&path).unwrap_err().to_string();
    assert!(
        shown.contains("unclosed.xml") && shown.contains("XML_ERROR_MISMATCHED_ELEMENT"),
        "{shown}"
    );

    let message = load_error(Model::from_xml_str("this is not xml"), "string");
    assert!(message.contains("XML_ERROR_PARSING_TEXT"), "{message}");
    let message = load_error(Model::from_xml_str(""), "string");
    assert!(message.contains("XML_ERROR_EMPTY_DOCUMENT"), "{message}");
}

#[test]
fn bad_attributes_give_mujocos_message() {
    let unparsable = r#"<mujoco><worldbody><geom type="sphere" size="abc"/></worldbody></mujoco>"#;
    let message = load_error(Model::from_xml_str(unparsable), "string");
    assert!(
        message.contains("problem reading attribute 'size'") && message.contains("Element 'geom'"),
        "{message}"
    );

    let unknown =
        r#"<mujoco><worldbody><geom type="sphere" size="1" bogus="2"/></worldbody></mujoco>"#;
    let message = load_error(Model::from_xml_str(unknown), "string");
    assert!(
        message.contains("Schema violation") && message.contains("unrecognized attribute: 'bogus'"),
        "{message}"
    );

    let keyword = r#"<mujoco><worldbody><geom type="spheroid" size="1"/></worldbody></mujoco>"#;
    let message = load_error(Model::from_xml_str(keyword), "string");
    assert!(message.contains("invalid keyword: 'spheroid'"), "{message}");

    // A compiler (not parser) error: 2.2.2 wants ctrllimited next to ctrlrange.
    let compiler = TINY_MASS_HUGE_FORCE.replace(r#"ctrllimited="true" "#, "");
    let message = load_error(Model::from_xml_str(&compiler), "string");
    assert!(
        message.contains("ctrlrange") && message.contains("ctrllimited"),
        "{message}"
    );

    // Failed loads leave the loader usable.
    assert_eq!(load_str(BOX_ON_FLOOR).nbody(), 2);
}

#[test]
fn the_library_is_the_version_of_the_headers() {
    assert_eq!(HEADER_VERSION, 222);
    assert_eq!(library_version(), 222);
    assert_eq!(library_version(), HEADER_VERSION);
    assert_eq!(library_version_string(), "2.2.2");
    check_library_version().expect("run-time version check");
    assert_eq!(coordigraph::build_info::MUJOCO_HEADER_VERSION, "222");
    let shown = SimError::Version {
        library: 231,
        header: 222,
    }
    .to_string();
    assert!(
        shown.contains("231") && shown.contains("222") && shown.contains("2.2.2"),
        "{shown}"
    );
}

#[test]
fn wrong_lengths_are_shape_errors_and_change_nothing() {
    let model = hopper();
    let mut data = Data::new(model.clone()).unwrap();
    let qpos0 = model.qpos0().to_vec();

    let error = data.set_state(&[0.0; 5], &[0.0; 6]).unwrap_err();
    assert!(
        matches!(
            error,
            SimError::Shape {
                what: "qpos",
                expected: 6,
                got: 5
            }
        ),
        "{error:?}"
    );
    let text = error.to_string();
    assert!(
        text.contains("qpos") && text.contains('5') && text.contains('6'),
        "{text}"
    );

    let mut moved = qpos0.clone();
    moved[1] = 2.0;
    let error = data.set_state(&moved, &[0.0; 7]).unwrap_err();
    assert!(
        matches!(
            error,
            SimError::Shape {
                what: "qvel",
                expected: 6,
                got: 7
            }
        ),
        "{error:?}"
    );
    assert_eq!(
        data.qpos(),
        &qpos0[..],
        "a rejected set_state writes nothing"
    );

    let error = data.set_ctrl(&[0.0; 4]).unwrap_err();
    assert!(
        matches!(
            error,
            SimError::Shape {
                what: "ctrl",
                expected: 3,
                got: 4
            }
        ),
        "{error:?}"
    );
    assert!(error.to_string().contains("ctrl"), "{error}");

    // The right lengths work, and forward() has run: body positions follow qpos.
    data.set_state(&moved, &[0.0; 6]).unwrap();
    assert_eq!(data.qpos(), &moved[..]);
    let torso = model.id(ObjectKind::Body, "torso").unwrap();
    assert!(
        (data.xpos()[3 * torso + 2] - 2.0).abs() < 1e-12,
        "torso z {}",
        data.xpos()[3 * torso + 2]
    );
}

#[test]
fn data_can_move_to_other_threads_and_share_one_model() {
    let model = hopper();
    let run = |mut data: Data| {
        data.set_ctrl(&[0.5, -0.5, 0.25]).unwrap();
        for _ in 0..300 {
            data.step();
        }
        data
    };
    let here = run(Data::new(model.clone()).unwrap());
    // Two workers, each with its own Data, stepping concurrently on one shared model.
    let handles: Vec<_> = (0..2)
        .map(|_| {
            let data = Data::new(model.clone()).unwrap();
            std::thread::spawn(move || run(data))
        })
        .collect();
    for handle in handles {
        let there = handle.join().expect("worker");
        assert_eq!(
            there.qpos(),
            here.qpos(),
            "same trajectory on another thread"
        );
        assert_eq!(there.qvel(), here.qvel());
        assert_eq!(there.time(), here.time());
    }
    // The Data keeps its model alive after the caller's handle is gone.
    let data = Data::new(hopper()).unwrap();
    let moved = std::thread::spawn(move || data).join().unwrap();
    assert_eq!(moved.model().nq(), 6);
}

#[test]
fn a_huge_velocity_is_warned_about_and_auto_reset() {
    let model = load_str(BOX_ON_FLOOR);
    let mut data = Data::new(model.clone()).unwrap();
    for _ in 0..50 {
        data.step();
    }
    assert!((data.time() - 0.1).abs() < 1e-9);
    assert_eq!(data.warnings(), Warnings::default());
    let reported = warnings_reported();
    take_last_warning();

    data.qvel_mut()[0] = 1e11;
    data.step();
    let warnings = data.warnings();
    assert_eq!(warnings.bad_state, 1, "{warnings:?}");
    assert_eq!(warnings.total(), 1, "{warnings:?}");
    // MuJoCo reset the state, then took one step: time restarts and the velocity is gone.
    assert!(
        (data.time() - model.timestep()).abs() < 1e-12,
        "auto-reset restarts time, got {}",
        data.time()
    );
    assert!(data.qvel()[0].abs() < 1e-9, "qvel {:?}", data.qvel());
    assert!(
        warnings_reported() > reported,
        "the handler counted the warning"
    );
    let text = take_last_warning().expect("the warning's text is kept");
    assert!(
        text.contains("QVEL") && text.contains("unstable"),
        "MuJoCo's text: {text}"
    );

    data.reset();
    assert_eq!(
        data.warnings(),
        Warnings::default(),
        "reset clears the counters"
    );
}

#[test]
fn a_nan_position_is_warned_about_and_auto_reset() {
    let model = load_str(BOX_ON_FLOOR);
    let mut data = Data::new(model.clone()).unwrap();
    for _ in 0..20 {
        data.step();
    }
    take_last_warning();
    data.qpos_mut()[2] = f64::NAN;
    data.step();
    assert_eq!(data.warnings().bad_state, 1, "{:?}", data.warnings());
    assert!(
        data.qpos().iter().all(|q| q.is_finite()),
        "{:?}",
        data.qpos()
    );
    // Back at the reference pose after one step from rest (it has fallen only g·dt² ≈ 4e-5).
    assert!((data.qpos()[2] - 0.1).abs() < 1e-3, "z {}", data.qpos()[2]);
    assert!((data.time() - model.timestep()).abs() < 1e-12);
    let text = take_last_warning().expect("warning text");
    assert!(text.contains("QPOS"), "{text}");
}

#[test]
fn a_tiny_mass_under_a_huge_force_is_unstable_and_auto_reset() {
    let model = load_str(TINY_MASS_HUGE_FORCE);
    let mut data = Data::new(model).unwrap();
    take_last_warning();
    data.set_ctrl(&[1.0]).unwrap();
    data.step();
    let warnings = data.warnings();
    assert_eq!(warnings.unstable, 1, "{warnings:?}");
    assert_eq!(warnings.bad_state, 0, "{warnings:?}");
    assert_eq!(data.qpos(), &[0.0], "the reset state, not a huge position");
    assert_eq!(data.qvel(), &[0.0]);
    assert_eq!(
        data.ctrl(),
        &[0.0],
        "MuJoCo's reset zeroes the controls too"
    );
    let text = take_last_warning().expect("warning text");
    assert!(text.contains("QACC"), "{text}");
}

#[test]
fn take_warnings_counts_every_auto_reset_and_zeroes_the_counters() {
    let model = load_str(TINY_MASS_HUGE_FORCE);
    let mut data = Data::new(model).unwrap();
    // MuJoCo's auto-reset clears the counters, then sets the one that caused it to 1: a second instability
    // still reads 1, which is why `warnings()` alone cannot count repeated instabilities.
    for _ in 0..2 {
        data.set_ctrl(&[1.0]).unwrap();
        data.step();
    }
    assert_eq!(data.warnings().unstable, 1, "{:?}", data.warnings());
    let taken = data.take_warnings();
    assert_eq!(taken.unstable, 1, "{taken:?}");
    assert_eq!(
        data.warnings(),
        Warnings::default(),
        "take_warnings zeroes the counters"
    );
    assert_eq!(data.take_warnings(), Warnings::default(), "nothing new");
    for round in 0..3 {
        data.set_ctrl(&[1.0]).unwrap();
        data.step();
        let taken = data.take_warnings();
        assert_eq!(taken.unstable, 1, "round {round}: {taken:?}");
        assert_eq!(taken.total(), 1, "round {round}: {taken:?}");
    }
    take_last_warning();
}

#[test]
fn rne_post_constraint_fills_the_contact_force_of_a_resting_body() {
    let model = load_str(BOX_ON_FLOOR);
    let box_body = model.id(ObjectKind::Body, "box").unwrap();
    let mut data = Data::new(model.clone()).unwrap();
    for _ in 0..500 {
        data.step();
    }
    assert!(
        data.cfrc_ext().iter().all(|&f| f == 0.0),
        "mj_step leaves cfrc_ext at zero: {:?}",
        data.cfrc_ext()
    );
    data.rne_post_constraint();
    let f = &data.cfrc_ext()[6 * box_body..6 * box_body + 6];
    let weight = model.body_mass()[box_body] * 9.81;
    assert!((weight - 19.62).abs() < 1e-12);
    assert!(
        (f[5] - weight).abs() < 1e-3 * weight,
        "the floor carries the box's weight: {f:?}"
    );
    assert!(
        f[..5].iter().all(|c| c.abs() < 1e-6),
        "no torque or horizontal force: {f:?}"
    );
    assert!(data.cfrc_ext()[..6].iter().all(|&c| c == 0.0), "world body");

    // A box in free fall has no external force.
    let mut falling = Data::new(model).unwrap();
    let mut qpos = falling.qpos().to_vec();
    qpos[2] = 2.0;
    falling.set_state(&qpos, &[0.0; 6]).unwrap();
    falling.step();
    falling.rne_post_constraint();
    assert!(
        falling.cfrc_ext().iter().all(|c| c.abs() < 1e-9),
        "{:?}",
        falling.cfrc_ext()
    );
}

#[test]
fn names_and_ids_round_trip() {
    let model = hopper();
    for (kind, count) in [
        (ObjectKind::Body, model.nbody()),
        (ObjectKind::Joint, model.njnt()),
        (ObjectKind::Geom, model.ngeom()),
        (ObjectKind::Actuator, model.nu()),
    ] {
        for id in 0..count {
            if let Some(name) = model.name(kind, id) {
                assert_eq!(model.id(kind, name).unwrap(), id, "{kind:?} {name}");
            }
        }
        assert_eq!(model.name(kind, count), None, "{kind:?} out of range");
    }
    let bodies: Vec<_> = (0..5).map(|b| model.name(ObjectKind::Body, b)).collect();
    assert_eq!(
        bodies,
        [
            Some("world"),
            Some("torso"),
            Some("thigh"),
            Some("leg"),
            Some("foot")
        ]
    );
    assert_eq!(model.id(ObjectKind::Joint, "foot_joint").unwrap(), 5);
    assert_eq!(model.id(ObjectKind::Geom, "floor").unwrap(), 0);
    assert_eq!(
        model.name(ObjectKind::Actuator, 0),
        None,
        "hopper's motors are unnamed"
    );

    match model.id(ObjectKind::Joint, "knee") {
        Err(error @ SimError::UnknownName { .. }) => {
            let text = error.to_string();
            assert!(text.contains("joint") && text.contains("knee"), "{text}");
        }
        other => panic!("expected UnknownName, got {other:?}"),
    }
    // A body name is not a joint name, and a name with a NUL byte is simply unknown.
    assert!(model.id(ObjectKind::Joint, "torso").is_err());
    assert!(model.id(ObjectKind::Body, "tor\0so").is_err());
}

#[test]
fn joint_types_and_layout_of_hopper_and_centipede() {
    let model = hopper();
    let types: Vec<_> = (0..model.njnt()).map(|j| model.joint_type(j)).collect();
    use JointType::{Free, Hinge, Slide};
    assert_eq!(types, [Slide, Slide, Hinge, Hinge, Hinge, Hinge]);
    assert_eq!(
        types.iter().map(|t| t.qpos_len()).sum::<usize>(),
        model.nq()
    );

    let centipede = Model::from_xml_path(repo_path("models/centipede_four.xml")).unwrap();
    let (nq, nv, nbody) = (centipede.nq(), centipede.nv(), centipede.nbody());
    assert_eq!((nq, nv, nbody), (17, 16, 11), "docs/sources.md §3 sizes");
    let types: Vec<_> = (0..centipede.njnt())
        .map(|j| centipede.joint_type(j))
        .collect();
    assert_eq!(types[0], Free);
    assert!(
        types[1..].iter().all(|&t| t == Hinge),
        "every other joint is a hinge: {types:?}"
    );
    assert_eq!((Free.qpos_len(), Free.dof_len()), (7, 6));
    assert_eq!(
        (JointType::Ball.qpos_len(), JointType::Ball.dof_len()),
        (4, 3)
    );
    assert_eq!((Hinge.qpos_len(), Hinge.dof_len()), (1, 1));
    // qpos and dof addresses are the running sums of the joints' sizes.
    let (mut qadr, mut dadr) = (0, 0);
    for (j, t) in types.iter().enumerate() {
        assert_eq!(
            centipede.jnt_qposadr()[j] as usize,
            qadr,
            "joint {j} qposadr"
        );
        assert_eq!(centipede.jnt_dofadr()[j] as usize, dadr, "joint {j} dofadr");
        qadr += t.qpos_len();
        dadr += t.dof_len();
    }
    assert_eq!((qadr, dadr), (nq, nv));
    // The free joint's quaternion starts as the identity.
    assert_eq!(&centipede.qpos0()[3..7], &[1.0, 0.0, 0.0, 0.0]);
}

#[test]
fn time_raw_steps_runs_the_simulator() {
    let model = hopper();
    let (qpos, qvel) = (model.qpos0().to_vec(), vec![0.0; model.nv()]);
    let start = (&qpos[..], &qvel[..]);
    let short = time_raw_steps(&model, start, 10, 4, 100, 0).expect("timing");
    let long = time_raw_steps(&model, start, 5_000, 4, 400, 0).expect("timing");
    assert!(long > Duration::ZERO);
    assert!(
        long > short,
        "5000 steps take longer than 10: {long:?} vs {short:?}"
    );
    // Hopper's raw step is ~15 µs here; far under a second even on a slow machine.
    assert!(long < Duration::from_secs(5), "{long:?}");
    // Zero steps and zero periods (clamped to 1) are allowed.
    assert!(time_raw_steps(&model, start, 0, 0, 0, 0).unwrap() < Duration::from_millis(10));
    // The start state is checked like any other state.
    match time_raw_steps(&model, (&qpos[1..], &qvel[..]), 10, 4, 100, 0) {
        Err(SimError::Shape {
            what: "qpos",
            expected: 6,
            got: 5,
        }) => {}
        other => panic!("expected a qpos Shape error, got {other:?}"),
    }
    match time_raw_steps(&model, (&qpos[..], &qvel[..2]), 10, 4, 100, 0) {
        Err(SimError::Shape { what: "qvel", .. }) => {}
        other => panic!("expected a qvel Shape error, got {other:?}"),
    }
}
