//! Reward regression: the shipped configs meet the shipped reference (CI runs this), and the check fails, naming
//! the cell, when learning is broken on purpose against a reference the working config meets.

mod sweep_common;

use std::path::Path;

use sweep_common::*;

#[test]
fn the_regression_configs_meet_the_reference() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("runs");
    let output = coordigraph(&["regress", "--out", out.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&output.stdout);
    // Ours beside the reference, whatever the verdict: CI's log shows the table.
    println!("{stdout}");
    let stdout = ok(&output);
    assert!(stdout.contains("regression passed"), "{stdout}");
    let expected: serde_json::Value =
        serde_json::from_str(&read(&repo("tests/regression/expected.json"))).unwrap();
    for cell in expected["cells"].as_object().unwrap().keys() {
        assert!(
            stdout.contains(cell.as_str()),
            "{cell} missing from\n{stdout}"
        );
    }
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

#[test]
fn a_broken_policy_fails_against_a_reference_the_working_one_meets() {
    let tmp = tempfile::tempdir().unwrap();
    let configs = tiny_regression(tmp.path());
    let expected = tmp.path().join("expected.json");
    let regress = |out: &str, extra: &[&str]| {
        let mut args = vec![
            "regress",
            "--dir",
            configs.to_str().unwrap(),
            "--expected",
            expected.to_str().unwrap(),
        ];
        let out = tmp.path().join(out);
        args.extend(["--out", out.to_str().unwrap()]);
        args.extend(extra);
        coordigraph(&args)
    };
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
