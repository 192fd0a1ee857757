//! The morphology graph of every agent (`graph::build`): nodes, types, tree edges and shape features, checked by hand
//! against the MJCF for Hopper and CentipedeFour, by counts for the others and generated Centipedes, and the errors
//! for models a graph cannot represent.

use std::collections::{BTreeSet, VecDeque};

use coordigraph::envs::{make_env, PAPER_ENVS};
use coordigraph::graph::{
    joint_type_name, EdgeKind, GraphError, GraphObserver, Morphology, SHAPE_DIM,
};
use coordigraph::sim::{Model, ObjectKind};
use serde_json::Value;

fn morphology(env: &str) -> Morphology {
    Morphology::for_env(env, &Value::Null).unwrap_or_else(|e| panic!("{env}: {e}"))
}

fn model_of(env: &str) -> std::sync::Arc<Model> {
    make_env(env, &Value::Null).unwrap().data().model().clone()
}

/// The undirected links of the tree edges, as sorted (low, high) pairs; also checks both directions are present.
fn links(m: &Morphology) -> Vec<(usize, usize)> {
    let directed: BTreeSet<(usize, usize)> = m.tree_edges.iter().map(|e| (e.from, e.to)).collect();
    assert_eq!(directed.len(), m.tree_edges.len(), "duplicate edges");
    for &(a, b) in &directed {
        assert!(directed.contains(&(b, a)), "{a}→{b} has no reverse");
        assert_ne!(a, b, "self loop");
    }
    assert!(m.tree_edges.iter().all(|e| e.kind == EdgeKind::Tree));
    directed.into_iter().filter(|(a, b)| a < b).collect()
}

fn type_names(m: &Morphology) -> Vec<&str> {
    m.node_types.iter().map(|t| t.name.as_str()).collect()
}

fn body(model: &Model, name: &str) -> usize {
    model.id(ObjectKind::Body, name).unwrap()
}

fn joint(model: &Model, name: &str) -> usize {
    model.id(ObjectKind::Joint, name).unwrap()
}

/// Node name, type name, body name, action.
fn node_rows(m: &Morphology, model: &Model) -> Vec<(String, String, String, Option<usize>)> {
    m.nodes
        .iter()
        .map(|n| {
            (
                n.name.clone(),
                m.node_types[n.node_type].name.clone(),
                model.name(ObjectKind::Body, n.body).unwrap().to_string(),
                n.action,
            )
        })
        .collect()
}

#[test]
fn hopper_graph_matches_its_mjcf() {
    let m = morphology("hopper");
    let model = model_of("hopper");
    assert_eq!(m.env_name, "hopper");
    assert_eq!(
        type_names(&m),
        ["root", "foot_joint", "leg_joint", "thigh_joint"]
    );
    assert_eq!(
        m.node_types
            .iter()
            .map(|t| t.scalar_dim)
            .collect::<Vec<_>>(),
        [1, 2, 2, 2]
    );
    let s = |x: &str| x.to_string();
    assert_eq!(
        node_rows(&m, &model),
        [
            (s("torso"), s("root"), s("torso"), None),
            (s("thigh_joint"), s("thigh_joint"), s("thigh"), Some(0)),
            (s("leg_joint"), s("leg_joint"), s("leg"), Some(1)),
            (s("foot_joint"), s("foot_joint"), s("foot"), Some(2)),
        ]
    );
    assert_eq!(m.nodes[0].joint, None);
    assert_eq!(m.nodes[1].joint, Some(joint(&model, "thigh_joint")));
    assert_eq!(m.nodes[3].joint, Some(joint(&model, "foot_joint")));
    // torso ⊃ thigh ⊃ leg ⊃ foot: a chain.
    assert_eq!(links(&m), [(0, 1), (1, 2), (2, 3)]);
    assert_eq!(m.tree_edges.len(), 6);
    assert_eq!(m.action_dim, 3);
    assert_eq!(m.action_nodes(), [1, 2, 3]);
    // Shape of the torso: one capsule of size (0.05, 0.19999999999999996) and the model's mass.
    let torso = body(&model, "torso");
    let mass = model.body_mass()[torso];
    assert!(mass > 1.0);
    assert_eq!(
        m.shape[0],
        [
            mass.ln_1p(),
            1.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.05,
            0.19999999999999996,
            0.0
        ]
    );
    assert_eq!(m.shape[3][1..6], [1.0, 0.0, 0.0, 0.0, 0.0]);
    assert_eq!(m.shape[3][6..8], [0.06, 0.195]);
}

#[test]
fn centipede_four_graph_matches_its_mjcf() {
    let m = morphology("centipede_four");
    let model = model_of("centipede_four");
    assert_eq!(
        type_names(&m),
        ["root", "ankle", "body", "bodyupdown", "hip"]
    );
    let s = |x: &str| x.to_string();
    // Nodes follow the actuator order of the file: the legs, then the body joints of torso_1.
    assert_eq!(
        node_rows(&m, &model),
        [
            (s("torso_0"), s("root"), s("torso_0"), None),
            (s("lefthip_0"), s("hip"), s("legbody_0"), Some(0)),
            (s("ankle_0"), s("ankle"), s("frontFoot_0"), Some(1)),
            (s("righthip_1"), s("hip"), s("legbody_1"), Some(2)),
            (s("ankle_1"), s("ankle"), s("frontFoot_1"), Some(3)),
            (s("lefthip_2"), s("hip"), s("legbody_2"), Some(4)),
            (s("ankle_2"), s("ankle"), s("frontFoot_2"), Some(5)),
            (s("righthip_3"), s("hip"), s("legbody_3"), Some(6)),
            (s("ankle_3"), s("ankle"), s("frontFoot_3"), Some(7)),
            (s("body_1"), s("body"), s("torso_1"), Some(8)),
            (s("bodyupdown_1"), s("bodyupdown"), s("torso_1"), Some(9)),
        ]
    );
    // By hand from the nesting: hips of torso_0 hang from the root, ankles from their hips; body_1 and
    // bodyupdown_1 share torso_1 (linked to each other) and hang from the root; the hips of torso_1 hang from both.
    assert_eq!(
        links(&m),
        [
            (0, 1),
            (0, 3),
            (0, 9),
            (0, 10),
            (1, 2),
            (3, 4),
            (5, 6),
            (5, 9),
            (5, 10),
            (7, 8),
            (7, 9),
            (7, 10),
            (9, 10)
        ]
    );
    // Shapes: torso spheres of radius 0.25, leg capsules of radius 0.08.
    assert_eq!(m.shape[0][1..7], [0.0, 1.0, 0.0, 0.0, 0.0, 0.25]);
    assert_eq!(m.shape[9], m.shape[10], "nodes on one body share its shape");
    assert_eq!(m.shape[1][1..7], [1.0, 0.0, 0.0, 0.0, 0.0, 0.08]);
    // Root skip edges link the root to every node not already linked to it, both ways.
    let with_skip = m.edges(true);
    let skip: Vec<(usize, usize)> = with_skip
        .iter()
        .filter(|e| e.kind == EdgeKind::RootSkip)
        .map(|e| (e.from, e.to))
        .collect();
    let expected: Vec<(usize, usize)> = [2, 4, 5, 6, 7, 8]
        .iter()
        .flat_map(|&n| [(0, n), (n, 0)])
        .collect();
    assert_eq!(skip, expected);
}

/// Every node reachable from the root through tree edges.
fn connected(m: &Morphology) -> bool {
    let mut seen = vec![false; m.num_nodes()];
    let mut queue = VecDeque::from([0]);
    seen[0] = true;
    while let Some(n) = queue.pop_front() {
        for e in m.tree_edges.iter().filter(|e| e.from == n) {
            if !seen[e.to] {
                seen[e.to] = true;
                queue.push_back(e.to);
            }
        }
    }
    seen.into_iter().all(|s| s)
}

/// Invariants every graph must satisfy.
fn check_well_formed(m: &Morphology, model: &Model) {
    let env = &m.env_name;
    assert_eq!(
        m.num_nodes(),
        model.nu() + 1,
        "{env}: root plus one node per actuator"
    );
    assert_eq!(m.shape.len(), m.num_nodes());
    assert_eq!(m.node_types[0].name, "root");
    let names = type_names(m);
    let mut sorted = names[1..].to_vec();
    sorted.sort();
    sorted.dedup();
    assert_eq!(sorted, names[1..], "{env}: types sorted and distinct");
    for (i, node) in m.nodes.iter().enumerate() {
        assert_eq!(
            node.node_type == 0,
            i == 0,
            "{env}: only the root has type 0"
        );
        assert_eq!(node.joint.is_none(), i == 0);
        if let Some(j) = node.joint {
            assert_eq!(model.jnt_bodyid()[j] as usize, node.body);
            assert_eq!(model.actuator_joint(node.action.unwrap()), Some(j));
            assert_eq!(
                m.node_types[node.node_type].name,
                joint_type_name(&node.name)
            );
        }
    }
    let mut actions = m.action_nodes();
    actions.sort();
    assert_eq!(actions, (1..m.num_nodes()).collect::<Vec<_>>());
    for t in 0..m.node_types.len() {
        assert!(
            m.nodes.iter().any(|n| n.node_type == t),
            "{env}: type {t} unused"
        );
    }
    assert!(connected(m), "{env}: graph is connected");
    assert!(m.shape.iter().flatten().all(|x| x.is_finite()));
    let layout = m.feature_layout();
    assert_eq!(layout.dim, 1 + 2 * model.nu() + m.num_nodes() * 21 + 6);
    let json = serde_json::to_string(m).unwrap();
    assert_eq!(&serde_json::from_str::<Morphology>(&json).unwrap(), m);
}

#[test]
fn every_paper_agent_has_a_well_formed_graph() {
    // (nodes, undirected tree links, types)
    let expected: [(&str, usize, usize, &[&str]); 7] = [
        (
            "hopper",
            4,
            3,
            &["root", "foot_joint", "leg_joint", "thigh_joint"],
        ),
        (
            "walker2d",
            7,
            6,
            &["root", "foot_joint", "leg_joint", "thigh_joint"],
        ),
        (
            "half_cheetah",
            7,
            6,
            &[
                "root", "bfoot", "bshin", "bthigh", "ffoot", "fshin", "fthigh",
            ],
        ),
        (
            "humanoid",
            18,
            33,
            &[
                "root",
                "abdomen_x",
                "abdomen_y",
                "abdomen_z",
                "elbow",
                "hip_x",
                "hip_y",
                "hip_z",
                "knee",
                "shoulder",
            ],
        ),
        (
            "centipede_four",
            11,
            13,
            &["root", "ankle", "body", "bodyupdown", "hip"],
        ),
        (
            "centipede_six",
            17,
            24,
            &["root", "ankle", "body", "bodyupdown", "hip"],
        ),
        (
            "centipede_ten",
            29,
            46,
            &["root", "ankle", "body", "bodyupdown", "hip"],
        ),
    ];
    assert_eq!(expected.map(|e| e.0), PAPER_ENVS);
    for (env, nodes, link_count, types) in expected {
        let m = morphology(env);
        check_well_formed(&m, &model_of(env));
        assert_eq!(m.num_nodes(), nodes, "{env}");
        assert_eq!(links(&m).len(), link_count, "{env}");
        assert_eq!(type_names(&m), types, "{env}");
    }
}

#[test]
fn walker2d_legs_share_hoppers_types_and_mirror_each_other() {
    let m = morphology("walker2d");
    let types: Vec<usize> = m.nodes.iter().map(|n| n.node_type).collect();
    // thigh, leg, foot; thigh_left, leg_left, foot_left.
    assert_eq!(types, [0, 3, 2, 1, 3, 2, 1]);
    assert_eq!(links(&m), [(0, 1), (0, 4), (1, 2), (2, 3), (4, 5), (5, 6)]);
}

#[test]
fn humanoid_joints_on_one_body_are_linked_to_each_other_and_to_the_body_above() {
    let m = morphology("humanoid");
    let index = |name: &str| m.nodes.iter().position(|n| n.name == name).unwrap();
    let l = links(&m);
    let linked = |a: &str, b: &str| {
        let (a, b) = (index(a), index(b));
        l.contains(&(a.min(b), a.max(b)))
    };
    assert!(linked("abdomen_z", "abdomen_y"));
    assert!(linked("torso", "abdomen_z") && linked("torso", "abdomen_y"));
    assert!(linked("abdomen_x", "abdomen_z") && linked("abdomen_x", "abdomen_y"));
    assert!(!linked("torso", "abdomen_x"));
    for hip in ["right_hip_x", "right_hip_y", "right_hip_z"] {
        assert!(linked(hip, "abdomen_x") && linked(hip, "right_knee"));
    }
    assert!(linked("right_hip_x", "right_hip_z"));
    assert!(!linked("right_knee", "abdomen_x"));
    assert!(linked("left_elbow", "left_shoulder1") && linked("left_elbow", "left_shoulder2"));
    assert!(linked("torso", "right_shoulder1"));
}

#[test]
fn generated_centipedes_share_one_type_list() {
    // Centipede-N: N legs of 2 joints, N/2 − 1 body segments of 2 joints; links as counted by hand.
    for (legs, nodes, link_count) in [(8, 23, 35), (12, 35, 57)] {
        let env = format!("centipede_{legs}");
        let m = morphology(&env);
        check_well_formed(&m, &model_of(&env));
        assert_eq!(m.num_nodes(), nodes, "{env}");
        assert_eq!(links(&m).len(), link_count, "{env}");
        assert_eq!(
            m.node_types,
            morphology("centipede_four").node_types,
            "{env}: same type indices and sizes as CentipedeFour"
        );
    }
}

#[test]
fn shape_rows_have_the_documented_width() {
    assert_eq!(SHAPE_DIM, coordigraph::graph::SHAPE_FEATURES.len());
    let m = morphology("humanoid");
    let model = model_of("humanoid");
    let torso = body(&model, "torso");
    // Every geom of the torso body (its capsules and the head sphere) is counted once, by type.
    let geoms = (0..model.ngeom())
        .filter(|&g| model.geom_bodyid()[g] as usize == torso)
        .count();
    assert_eq!(m.shape[0][1..6].iter().sum::<f64>(), geoms as f64);
}

const ARM: &str = r#"
<mujoco>
  <worldbody>
    <body name="base" pos="0 0 1">
      <joint name="slide" type="slide" axis="1 0 0"/>
      <geom type="box" size="0.1 0.1 0.1"/>
      <body name="arm">
        JOINT
        <geom type="capsule" size="0.05 0.3"/>
      </body>
    </body>
    EXTRA_BODY
  </worldbody>
  ACTUATORS
</mujoco>"#;

fn arm_model(joint: &str, extra_body: &str, actuators: &str) -> Model {
    let xml = ARM
        .replace("JOINT", joint)
        .replace("EXTRA_BODY", extra_body)
        .replace("ACTUATORS", actuators);
    Model::from_xml_str(&xml).unwrap_or_else(|e| panic!("{e}\n{xml}"))
}

fn build_error(model: &Model) -> GraphError {
    Morphology::from_model("test", model).expect_err("the graph must be refused")
}

#[test]
fn the_arm_model_itself_is_accepted() {
    let model = arm_model(
        r#"<joint name="elbow_1" type="hinge" axis="0 1 0"/>"#,
        "",
        r#"<actuator><motor joint="elbow_1"/></actuator>"#,
    );
    let m = Morphology::from_model("arm", &model).unwrap();
    assert_eq!(type_names(&m), ["root", "elbow"]);
    assert_eq!(links(&m), [(0, 1)]);
    assert_eq!(m.shape[0][3], 1.0, "one box on the base");
}

#[test]
fn models_a_graph_cannot_represent_are_refused_with_their_reason() {
    let hinge = r#"<joint name="elbow" type="hinge" axis="0 1 0"/>"#;
    let motor = r#"<actuator><motor joint="elbow"/></actuator>"#;

    let empty = Model::from_xml_str("<mujoco><worldbody/></mujoco>").unwrap();
    assert!(matches!(build_error(&empty), GraphError::NoBodies { .. }));

    let two = arm_model(
        hinge,
        r#"<body name="crate"><geom type="box" size="1 1 1"/></body>"#,
        motor,
    );
    let e = build_error(&two);
    assert!(
        matches!(&e, GraphError::SeveralTopBodies { count: 2, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("base, crate"), "{e}");

    let e = build_error(&arm_model(hinge, "", ""));
    assert!(matches!(e, GraphError::NoActuators { .. }), "{e}");

    let ball = arm_model(r#"<joint name="elbow" type="ball"/>"#, "", motor);
    let e = build_error(&ball);
    assert!(
        matches!(&e, GraphError::ActuatorJointType { joint, .. } if joint == "elbow"),
        "{e}"
    );

    let tendon = arm_model(
        hinge,
        "",
        r#"<tendon><fixed name="cable"><joint joint="elbow" coef="1"/></fixed></tendon>
           <actuator><motor name="pull" tendon="cable"/></actuator>"#,
    );
    let e = build_error(&tendon);
    assert!(
        matches!(&e, GraphError::ActuatorNotOnJoint { actuator, .. } if actuator == "pull"),
        "{e}"
    );

    let shared = arm_model(
        hinge,
        "",
        r#"<actuator><motor name="a" joint="elbow"/><motor name="b" joint="elbow"/></actuator>"#,
    );
    let e = build_error(&shared);
    assert!(
        matches!(&e, GraphError::SharedJoint { first, second, .. } if first == "a" && second == "b"),
        "{e}"
    );

    let passive = arm_model(
        r#"<joint name="elbow" type="hinge" axis="0 1 0"/><joint name="wrist" type="hinge" axis="1 0 0"/>"#,
        "",
        motor,
    );
    let e = build_error(&passive);
    assert!(
        matches!(&e, GraphError::UnobservedJoint { joint, body, .. } if joint == "wrist" && body == "arm"),
        "{e}"
    );

    let e = build_error(&arm_model(
        r#"<joint name="left_1" type="hinge"/>"#,
        "",
        r#"<actuator><motor joint="left_1"/></actuator>"#,
    ));
    assert!(
        matches!(&e, GraphError::EmptyTypeName { joint, .. } if joint == "left_1"),
        "{e}"
    );

    let e = build_error(&arm_model(
        r#"<joint name="root_2" type="hinge"/>"#,
        "",
        r#"<actuator><motor joint="root_2"/></actuator>"#,
    ));
    assert!(
        matches!(&e, GraphError::ReservedTypeName { joint, .. } if joint == "root_2"),
        "{e}"
    );

    let unnamed_top = Model::from_xml_str(
        r#"<mujoco><worldbody><body><joint name="j" type="hinge"/><geom size="0.1"/></body></worldbody>
           <actuator><motor joint="j"/></actuator></mujoco>"#,
    )
    .unwrap();
    let e = build_error(&unnamed_top);
    assert!(
        matches!(
            e,
            GraphError::Unnamed {
                what: "body",
                id: 1,
                ..
            }
        ),
        "{e}"
    );

    let e = Morphology::for_env("centipede_5", &Value::Null).unwrap_err();
    assert!(matches!(e, GraphError::Env(_)), "{e}");
    let e = Morphology::for_env("hopper", &serde_json::json!({"no_such_key": 1})).unwrap_err();
    assert!(e.to_string().contains("no_such_key"), "{e}");
}

#[test]
fn an_observer_refuses_a_model_that_is_not_its_graphs() {
    let arm = arm_model(
        r#"<joint name="elbow" type="hinge" axis="0 1 0"/>"#,
        "",
        r#"<actuator><motor joint="elbow"/></actuator>"#,
    );
    let xml_zero = r#"<mujoco><option gravity="0 0 0"/><worldbody><body name="b"><joint name="j" type="hinge"/>
        <geom size="0.1"/></body></worldbody><actuator><motor joint="j"/></actuator></mujoco>"#;
    let zero = Model::from_xml_str(xml_zero).unwrap();
    let e = GraphObserver::from_model("zero", &zero).unwrap_err();
    assert!(matches!(e, GraphError::ZeroGravity { .. }), "{e}");

    let hopper = std::sync::Arc::new(morphology("hopper"));
    let e = GraphObserver::new(hopper.clone(), &arm).unwrap_err();
    assert!(matches!(e, GraphError::ModelMismatch { .. }), "{e}");
    let e = GraphObserver::new(hopper, &model_of("walker2d")).unwrap_err();
    assert!(matches!(e, GraphError::ModelMismatch { .. }), "{e}");
}
