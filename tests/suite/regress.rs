//! Reward regression: the shipped configs meet the shipped reference (CI runs this), and the check fails, naming
//! the cell, when learning is broken on purpose against a reference the working config meets.

use crate::sweep_common;

use std::path::Path;

use sweep_common::*;

/// The cells `./test.sh` trains: each model and six of the seven agents, chosen among the 16 cells that a broken
/// learner fails (tests/regression/expected.json's notes) and the cheapest of those, about 285 s of one-thread
/// training, 2.5 min on 2 cores. The full 21 cells (about 8 min) are [`all_regression_configs_meet_the_reference`].
const CI_CELLS: [&str; 8] = [
    "hopper/mlp",
    "hopper/nervenet",
    "walker2d/mlp",
    "half_cheetah/nervenet",
    "humanoid/nervenet",
    "humanoid/coordigraph",
    "centipede_six/coordigraph",
    "centipede_ten/coordigraph",
];

/// Runs `coordigraph regress` (with `extra`) and checks that it passes and shows each of `cells`.
fn regression_passes(extra: &[&str], cells: &[String]) {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("runs");
    let mut args = vec!["regress", "--out", out.to_str().unwrap()];
    args.extend(extra);
    let output = coordigraph(&args);
    let stdout = String::from_utf8_lossy(&output.stdout);
    // Ours beside the reference, whatever the verdict: CI's log shows the table.
    println!("{stdout}");
    let stdout = ok(&output);
    assert!(stdout.contains("regression passed"), "{stdout}");
    for cell in cells {
        assert!(
            stdout.contains(cell.as_str()),
            "{cell} missing from\n{stdout}"
        );
    }
}

fn expected_cells() -> Vec<String> {
    let expected: serde_json::Value =
        serde_json::from_str(&read(&repo("tests/regression/expected.json"))).unwrap();
    expected["cells"]
        .as_object()
        .unwrap()
        .keys()
        .cloned()
        .collect()
}

#[test]
fn the_ci_cells_meet_their_reference() {
    let all = expected_cells();
    for cell in CI_CELLS {
        assert!(all.iter().any(|c| c == cell), "{cell} has no reference");
    }
    let cells: Vec<String> = CI_CELLS.iter().map(|c| c.to_string()).collect();
    regression_passes(&["--cells", &CI_CELLS.join(",")], &cells);
}

#[test]
#[ignore = "the full 21-cell regression, about 8 min on 2 cores: cargo test --release --test suite regress:: -- --ignored"]
fn all_regression_configs_meet_the_reference() {
    regression_passes(&[], &expected_cells());
}

/// A one-cell regression folder: Walker2d's MLP at a tiny budget (16,384 steps), where its seeds agree closely
/// (250–317 when measured) and a policy that cannot learn stays far below (49–96 with lr 1e-9).
fn tiny_regression(dir: &Path) -> std::path::PathBuf {
    let configs = dir.join("configs");
    std::fs::create_dir_all(&configs).unwrap();
    let mut config: serde_json::Value =
        serde_json::from_str(&read(&repo("configs/regression/walker2d-mlp.json"))).unwrap();
    config["ppo"]["total_steps"] = 16384.into();
    config["ppo"]["num_envs"] = 4.into();
    config["ppo"]["num_steps"] = 512.into();
    std::fs::write(configs.join("walker2d-mlp.json"), config.to_string()).unwrap();
    configs
}

/// `coordigraph regress` on a config folder and reference of a test's own, into `out`.
fn regress_in(configs: &Path, expected: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "regress",
        "--dir",
        configs.to_str().unwrap(),
        "--expected",
        expected.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(extra);
    coordigraph(&args)
}

#[test]
fn a_broken_policy_fails_against_a_reference_the_working_one_meets() {
    let tmp = tempfile::tempdir().unwrap();
    let configs = tiny_regression(tmp.path());
    let expected = tmp.path().join("expected.json");
    let regress =
        |out: &str, extra: &[&str]| regress_in(&configs, &expected, &tmp.path().join(out), extra);
    // The reference: the working config, tolerance from its spread over seeds 0, 1, 2.
    let update = ok(&regress("update", &["--update", "--spread-seeds", "1,2"]));
    assert!(update.contains("+ walker2d/mlp: reference"), "{update}");
    let reference: serde_json::Value = serde_json::from_str(&read(&expected)).unwrap();
    let cell = &reference["cells"]["walker2d/mlp"];
    assert_eq!(cell["spread"]["seeds"], serde_json::json!([0, 1, 2]));
    assert!(reference["tolerance_rule"]
        .as_str()
        .unwrap()
        .contains("sample std"));

    // The working config meets it (same seed, same result)...
    let passed = ok(&regress("working", &[]));
    assert!(passed.contains("regression passed"), "{passed}");

    // ...a policy that cannot learn (learning rate 1e-9, as good as 0, which the config check refuses) does not.
    let broken = regress("broken", &["--set", "ppo.lr=1e-9"]);
    let stderr = fails(&broken);
    let stdout = String::from_utf8_lossy(&broken.stdout);
    assert!(stdout.contains("BELOW"), "{stdout}");
    assert!(
        stderr.contains("reward regression in 1 cell(s)")
            && stderr.contains("walker2d/mlp: average reward"),
        "{stderr}"
    );
    assert!(
        stderr.contains(&format!(
            "{:.1}",
            cell["reference"].as_f64().unwrap() - cell["tolerance"].as_f64().unwrap()
        )),
        "{stderr}"
    );
}

#[test]
fn chosen_cells_are_measured_alone_and_the_others_keep_their_reference() {
    let tmp = tempfile::tempdir().unwrap();
    let configs = tiny_regression(tmp.path());
    // A second cell in the folder that `--cells` leaves out: it is never trained here.
    std::fs::copy(
        repo("configs/regression/hopper-mlp.json"),
        configs.join("hopper-mlp.json"),
    )
    .unwrap();
    let expected = tmp.path().join("expected.json");
    let hopper =
        serde_json::json!({"config": "hopper-mlp.json", "reference": 123.0, "tolerance": 1.0});
    std::fs::write(
        &expected,
        serde_json::json!({"notes": ["kept"], "tolerance_rule": "", "cells": {"hopper/mlp": hopper}})
            .to_string(),
    )
    .unwrap();
    let regress =
        |out: &str, extra: &[&str]| regress_in(&configs, &expected, &tmp.path().join(out), extra);
    let unknown = fails(&regress("unknown", &["--cells", "ant/mlp"]));
    assert!(
        unknown
            .contains("no config makes the cell ant/mlp; the cells are hopper/mlp, walker2d/mlp"),
        "{unknown}"
    );
    let update = ok(&regress(
        "update",
        &[
            "--update",
            "--spread-seeds",
            "1,2",
            "--cells",
            "walker2d/mlp",
        ],
    ));
    assert!(update.contains("+ walker2d/mlp: reference"), "{update}");
    assert!(!update.contains("hopper/mlp"), "{update}");
    let reference: serde_json::Value = serde_json::from_str(&read(&expected)).unwrap();
    assert_eq!(reference["cells"]["hopper/mlp"], hopper, "not chosen: kept");
    assert_eq!(reference["notes"], serde_json::json!(["kept"]));
    // Checking one cell does not call the other a stale reference.
    let checked = ok(&regress("check", &["--cells", "walker2d/mlp"]));
    assert!(checked.contains("regression passed"), "{checked}");
}
