//! `coordigraph graph`: the table, DOT and JSON views of a morphology graph, env settings through `--set`, and the
//! errors of bad invocations. Runs the binary in a scratch working directory, as tests/suite/cli.rs does.

use crate::common;

use coordigraph::graph::Morphology;
use serde_json::Value;

fn ok(args: &[&str]) -> String {
    common::cli_ok(args).stdout
}

fn fails(args: &[&str]) -> String {
    common::cli_fails(args).stderr
}

#[test]
fn the_table_lists_nodes_types_links_and_feature_sizes() {
    let out = ok(&["graph", "--env", "hopper"]);
    assert!(
        out.starts_with(
            "hopper: 4 nodes (root + 3 joint nodes), 4 node types, 3 tree links (6 directed edges), 3 actions\n\
             model: models/hopper.xml\n"
        ),
        "{out}"
    );
    let lines: Vec<&str> = out.lines().collect();
    let row = |index: &str| {
        lines
            .iter()
            .find(|l| {
                l.split_whitespace().next() == Some(index) && l.split_whitespace().count() == 6
            })
            .map(|l| l.split_whitespace().collect::<Vec<_>>())
            .unwrap_or_else(|| panic!("no node row {index} in\n{out}"))
    };
    assert_eq!(row("0"), ["0", "torso", "root", "torso", "-", "-"]);
    assert_eq!(
        row("1"),
        [
            "1",
            "thigh_joint",
            "thigh_joint",
            "thigh",
            "thigh_joint",
            "0"
        ]
    );
    assert_eq!(
        row("3"),
        ["3", "foot_joint", "foot_joint", "foot", "foot_joint", "2"]
    );
    assert!(
        out.contains("    1 -- 2     thigh_joint -- leg_joint\n"),
        "{out}"
    );
    assert!(
        out.contains("root_skip adds root links to 2 more nodes"),
        "{out}"
    );
    // 1 + 3 × 2 scalars, 4 × 7 × 3 vector entries, 6 globals.
    assert!(
        out.contains("features per sample: 97 = scalars 7 + vectors 84 (4 nodes × 7 channels × 3) + globals 6 (g, d)"),
        "{out}"
    );
    assert!(
        out.contains("vector channels: position, linear_velocity,"),
        "{out}"
    );

    let centipede = ok(&["graph", "--env", "centipede_8"]);
    assert!(centipede
        .starts_with("centipede_8: 23 nodes (root + 22 joint nodes), 5 node types, 35 tree links"));
    for name in ["root", "ankle", "body", "bodyupdown", "hip"] {
        assert!(
            centipede
                .lines()
                .any(|l| l.split_whitespace().nth(1) == Some(name)),
            "type {name}"
        );
    }
}

#[test]
fn json_is_the_morphology_and_dot_is_a_graphviz_graph() {
    let json = ok(&["graph", "--env", "centipede_four", "--json"]);
    let m: Morphology = serde_json::from_str(&json).expect("the JSON is a Morphology");
    assert_eq!(
        m,
        Morphology::for_env("centipede_four", &Value::Null).unwrap()
    );

    let dot = ok(&["graph", "--env", "centipede_four", "--dot"]);
    assert!(dot.starts_with("graph \"centipede_four\" {\n"), "{dot}");
    assert!(dot.trim_end().ends_with('}'));
    assert_eq!(dot.matches(" -- ").count(), 13, "{dot}");
    assert_eq!(dot.matches("[label=").count(), 11);
    assert!(dot.contains("  n0 [label=\"0: torso_0\\nroot\"];"), "{dot}");
    assert!(dot.contains("  n9 -- n10;"), "{dot}");
}

#[test]
fn settings_choose_the_model_and_bad_invocations_fail_with_a_message() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("arm.xml");
    std::fs::write(
        &path,
        r#"<mujoco><worldbody><body name="base" pos="0 0 1"><joint name="rootx" type="slide" axis="1 0 0"/>
           <geom type="box" size="0.1 0.1 0.1"/><body name="arm"><joint name="left_elbow" type="hinge" axis="0 1 0"/>
           <geom type="capsule" size="0.05 0.3"/></body></body></worldbody>
           <actuator><motor joint="left_elbow"/></actuator></mujoco>"#,
    )
    .unwrap();
    // The graph is that of the given file (HalfCheetah's task reads only qpos[0] and sizes, so it takes the arm).
    let set = format!("model={}", path.display());
    let m: Morphology = serde_json::from_str(&ok(&[
        "graph",
        "--env",
        "half_cheetah",
        "--set",
        &set,
        "--json",
    ]))
    .unwrap();
    let names: Vec<&str> = m.nodes.iter().map(|n| n.name.as_str()).collect();
    assert_eq!(names, ["base", "left_elbow"]);
    assert_eq!(m.node_types[1].name, "elbow");
    let table = ok(&["graph", "--env", "half_cheetah", "--set", &set]);
    assert!(
        table.contains(&format!("model: {}", path.display())),
        "{table}"
    );

    let stderr = fails(&["graph", "--env", "hopper", "--set", "no_such_setting=1"]);
    assert!(stderr.contains("no_such_setting"), "{stderr}");
    let stderr = fails(&["graph", "--env", "hopper", "--set", "model"]);
    assert!(
        stderr.contains("--set model: expected KEY.PATH=VALUE"),
        "{stderr}"
    );
    let stderr = fails(&["graph", "--env", "spider"]);
    assert!(
        stderr.contains("unknown environment \"spider\""),
        "{stderr}"
    );
    let stderr = fails(&[
        "graph",
        "--env",
        "hopper",
        "--set",
        "model=/no/such/file.xml",
    ]);
    assert!(stderr.contains("/no/such/file.xml"), "{stderr}");
    let stderr = fails(&["graph", "--env", "hopper", "--dot", "--json"]);
    assert!(stderr.contains("cannot be used with"), "{stderr}");
}
