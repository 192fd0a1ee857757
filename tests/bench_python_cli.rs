//! The Python side of `coordigraph bench train --compare-sb3`: what it passes to the script, how it reads the
//! result and prints the ratio, and the errors for a missing venv, a failing script and an unsupported setup.
//! A stand-in script run by `/bin/sh` plays the Python benchmark, so no venv is needed.

use std::path::Path;
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_coordigraph");

/// One tiny PPO iteration on Hopper: 2 envs × 64 steps.
const TINY: [&str; 8] = [
    "--set",
    "ppo.num_envs=2",
    "--set",
    "ppo.num_steps=64",
    "--set",
    "ppo.num_minibatches=2",
    "--set",
    "ppo.update_epochs=1",
];

fn bench_train(extra: &[&str]) -> Output {
    Command::new(BIN)
        .args(["bench", "train", "--iterations", "1"])
        .args(TINY)
        .args(extra)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run coordigraph")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// A scripts folder whose `sb3_ppo_bench.py` is a shell script with `body`.
fn stand_in_scripts(body: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("sb3_ppo_bench.py"), body).unwrap();
    dir
}

fn python_args(dir: &Path) -> Vec<String> {
    vec![
        "--compare-sb3".into(),
        "--python".into(),
        "/bin/sh".into(),
        "--python-scripts".into(),
        dir.to_str().unwrap().into(),
    ]
}

#[test]
fn compare_sb3_passes_the_same_setup_and_prints_the_ratio() {
    let dir = tempfile::tempdir().unwrap();
    let args_file = dir.path().join("args.txt");
    std::fs::write(
        dir.path().join("sb3_ppo_bench.py"),
        format!(
            "echo \"$@\" > '{}'\necho 'some progress text'\n\
             echo '{{\"implementation\": \"stand-in PPO\", \"env\": \"Hopper-v4\", \"steps\": 128, \
             \"steps_per_second\": 1000.0, \"collect_fraction\": 0.25, \"threads\": 2, \"n_envs\": 1, \
             \"n_steps\": 2048, \"batch_size\": 64, \"n_epochs\": 10}}'\n",
            args_file.display()
        ),
    )
    .unwrap();
    let extra = python_args(dir.path());
    let output = bench_train(&extra.iter().map(String::as_str).collect::<Vec<_>>());
    let stdout = text(&output.stdout);
    assert!(
        output.status.success(),
        "failed:\n{stdout}\n{}",
        text(&output.stderr)
    );

    let passed = std::fs::read_to_string(&args_file).unwrap();
    for expected in [
        "--env Hopper-v4",
        "--actor-hidden 64,64",
        "--critic-hidden 64,64",
        "--activation tanh",
        "--steps 128",
        "--seed 0",
    ] {
        assert!(
            passed.contains(expected),
            "script got `{passed}`, missing `{expected}`"
        );
    }

    let ours: f64 = stdout
        .split("training ")
        .nth(1)
        .and_then(|rest| rest.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no training rate of ours in:\n{stdout}"));
    assert!(
        stdout.contains("stand-in PPO on Hopper-v4")
            && stdout.contains("training 1000 steps/s")
            && stdout.contains("25% of training time collecting rollouts"),
        "SB3 line missing:\n{stdout}"
    );
    let ratio: f64 = stdout
        .split("ours / Stable-Baselines3 = ")
        .nth(1)
        .and_then(|rest| rest.trim().parse().ok())
        .unwrap_or_else(|| panic!("no ratio in:\n{stdout}"));
    // Ours is printed rounded to a whole step/s, the ratio to 2 decimals.
    assert!(
        (ratio - ours / 1000.0).abs() < 0.01,
        "ratio {ratio} vs ours {ours}"
    );
}

#[test]
fn compare_sb3_without_the_venv_names_the_setup_command_before_timing() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("no-venv/bin/python");
    let output = bench_train(&["--compare-sb3", "--python", missing.to_str().unwrap()]);
    assert!(!output.status.success());
    let stderr = text(&output.stderr);
    assert!(
        stderr.contains("scripts/bench/setup-python.sh") && stderr.contains("no-venv/bin/python"),
        "{stderr}"
    );
    assert!(
        text(&output.stdout).is_empty(),
        "ours must not be timed when the comparison cannot run"
    );
}

#[test]
fn compare_sb3_reports_a_failing_script_with_its_stderr() {
    let dir = stand_in_scripts("echo 'ModuleNotFoundError: torch' >&2\nexit 3\n");
    let extra = python_args(dir.path());
    let output = bench_train(&extra.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!output.status.success());
    let stderr = text(&output.stderr);
    assert!(
        stderr.contains("ModuleNotFoundError: torch") && stderr.contains("sb3_ppo_bench.py"),
        "{stderr}"
    );
}

#[test]
fn compare_sb3_rejects_a_result_that_is_not_json() {
    let dir = stand_in_scripts("echo 'steps per second: 1000'\n");
    let extra = python_args(dir.path());
    let output = bench_train(&extra.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!output.status.success());
    let stderr = text(&output.stderr);
    assert!(stderr.contains("printed no JSON result line"), "{stderr}");
}

#[test]
fn compare_sb3_rejects_envs_and_policies_sb3_cannot_run() {
    let dir = stand_in_scripts("exit 1\n");
    let mut extra = python_args(dir.path());
    extra.extend(["--set".into(), "env.name=centipede_four".into()]);
    let output = bench_train(&extra.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!output.status.success());
    let stderr = text(&output.stderr);
    assert!(
        stderr.contains("`centipede_four` has no gymnasium twin"),
        "{stderr}"
    );

    let config = dir.path().join("nervenet.json");
    std::fs::write(
        &config,
        r#"{"env": {"name": "hopper"}, "policy": {"kind": "nervenet"}}"#,
    )
    .unwrap();
    let mut extra = python_args(dir.path());
    extra.extend(["--config".into(), config.to_str().unwrap().into()]);
    let output = bench_train(&extra.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!output.status.success());
    let stderr = text(&output.stderr);
    assert!(stderr.contains("policy.kind is `nervenet`"), "{stderr}");
}
