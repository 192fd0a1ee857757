//! The Python side of `coordigraph bench train --compare-sb3` and `coordigraph bench policy`: what they pass to
//! the script, how they read its result and print the ratio, and the errors for a missing venv, a failing script,
//! a result that is not JSON, a PyTorch network that differs from ours, and an unsupported setup. A stand-in
//! script run by `/bin/sh` plays the Python benchmark, so no venv is needed.

use std::path::Path;
use std::process::{Command, Output};
use std::sync::Arc;

use coordigraph::graph::Morphology;
use coordigraph::policy::config::NervenetConfig;
use coordigraph::policy::{NervenetPolicy, Policy};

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

/// A small `bench policy` run: batch 16, one propagation step, three timed steps on one thread.
fn bench_policy(extra: &[&str]) -> Output {
    Command::new(BIN)
        .args([
            "bench",
            "policy",
            "--batch",
            "16",
            "--propagation-steps",
            "1",
        ])
        .args(["--warmup", "0", "--iterations", "3", "--threads", "1"])
        .args(extra)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run coordigraph")
}

/// Parameters of our NerveNet as `bench policy` builds it above (hidden 64, one step, the other keys default).
fn nervenet_params(morphology: &Morphology) -> usize {
    let config = NervenetConfig {
        propagation_steps: 1,
        ..NervenetConfig::default()
    };
    NervenetPolicy::new(&config, Arc::new(morphology.clone()), 0.0)
        .unwrap()
        .num_params()
}

/// A scripts folder whose `nervenet_bench.py` saves its stdin and its timing arguments, reports `params`, and
/// answers the twin check (`--check`) with a largest difference of `diff`.
fn stand_in_pytorch(dir: &Path, params: usize, diff: f64) -> Vec<String> {
    std::fs::write(
        dir.join("nervenet_bench.py"),
        format!(
            "cat > '{graph}'\n\
             case \"$*\" in *--check*) echo '{{\"max_abs_mean_diff\": {diff}, \"max_abs_value_diff\": 0.0}}'; \
             exit 0;; esac\n\
             echo \"$@\" > '{args}'\n\
             echo '{{\"implementation\": \"stand-in torch\", \"params\": {params}, \"median_ms\": 100.0, \
             \"min_ms\": 90.0}}'\n",
            graph = dir.join("graph.json").display(),
            args = dir.join("args.txt").display(),
        ),
    )
    .unwrap();
    vec![
        "--python".into(),
        "/bin/sh".into(),
        "--python-scripts".into(),
        dir.to_str().unwrap().into(),
    ]
}

#[test]
fn bench_policy_sends_our_graph_and_network_and_prints_the_ratio() {
    let morphology = Morphology::for_env("centipede_six", &serde_json::Value::Null).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let extra = stand_in_pytorch(dir.path(), nervenet_params(&morphology), 0.0);
    let output = bench_policy(&extra.iter().map(String::as_str).collect::<Vec<_>>());
    let stdout = text(&output.stdout);
    assert!(
        output.status.success(),
        "failed:\n{stdout}\n{}",
        text(&output.stderr)
    );

    let sent: Morphology =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("graph.json")).unwrap())
            .expect("the script gets the morphology as JSON on stdin");
    assert_eq!(sent, morphology);
    let passed = std::fs::read_to_string(dir.path().join("args.txt")).unwrap();
    for expected in [
        "--graph -",
        "--batch 16",
        "--hidden 64",
        "--type-embedding 32",
        "--node-hidden 64",
        "--network 64,64",
        "--output shared",
        "--propagation-steps 1",
        "--activation tanh",
        "--threads 1",
        "--warmup 0",
        "--iterations 3",
    ] {
        assert!(
            passed.contains(expected),
            "script got `{passed}`, missing `{expected}`"
        );
    }
    assert!(!passed.contains("--root-skip"), "{passed}");

    let median_of = |label: &str| -> f64 {
        let line = stdout
            .lines()
            .find(|l| l.starts_with(label))
            .unwrap_or_else(|| panic!("no `{label}` row in:\n{stdout}"));
        line.split_whitespace()
            .rev()
            .nth(1)
            .unwrap()
            .parse()
            .unwrap()
    };
    let ours = median_of("nervenet (ours)");
    assert!(median_of("coordigraph (ours)") > 0.0);
    assert_eq!(median_of("nervenet (stand-in torch)"), 100.0);
    let ratio: f64 = stdout
        .split("PyTorch / ours (NerveNet, median) = ")
        .nth(1)
        .and_then(|rest| rest.trim().parse().ok())
        .unwrap_or_else(|| panic!("no ratio in:\n{stdout}"));
    // Ours is printed to 0.01 ms and the ratio to 0.01: compare loosely.
    assert!(
        (ratio - 100.0 / ours).abs() <= 0.01 + 0.02 * ratio,
        "ratio {ratio}, ours {ours} ms:\n{stdout}"
    );
}

#[test]
fn bench_policy_refuses_a_pytorch_network_with_other_parameters() {
    let morphology = Morphology::for_env("centipede_six", &serde_json::Value::Null).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let extra = stand_in_pytorch(dir.path(), nervenet_params(&morphology) + 1, 0.0);
    let output = bench_policy(&extra.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!output.status.success());
    let stderr = text(&output.stderr);
    assert!(stderr.contains("the two networks differ"), "{stderr}");
}

#[test]
fn bench_policy_refuses_a_pytorch_network_that_computes_other_outputs() {
    let morphology = Morphology::for_env("centipede_six", &serde_json::Value::Null).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let extra = stand_in_pytorch(dir.path(), nervenet_params(&morphology), 1e-3);
    let output = bench_policy(&extra.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!output.status.success());
    let stderr = text(&output.stderr);
    assert!(
        stderr.contains("computes other outputs than ours"),
        "{stderr}"
    );
    assert!(
        !dir.path().join("args.txt").exists(),
        "timed although the check failed"
    );
}

/// The real PyTorch twin (target/bench-venv) against ours, through the benchmark's own check, for the shared and
/// the separate output networks with and without root skip edges.
#[test]
#[ignore = "needs the Python venv: scripts/bench/setup-python.sh"]
fn pytorch_twin_computes_our_nervenet() {
    for (output, root_skip) in [("shared", "false"), ("separate", "true")] {
        let run = bench_policy(&["--output", output, "--root-skip", root_skip]);
        let stdout = text(&run.stdout);
        assert!(
            run.status.success(),
            "{output}, root skip {root_skip}:\n{stdout}\n{}",
            text(&run.stderr)
        );
        assert!(stdout.contains("equal ours to"), "{stdout}");
    }
}

#[test]
fn bench_policy_without_the_venv_names_the_setup_command_before_timing() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("no-venv/bin/python");
    let output = bench_policy(&["--python", missing.to_str().unwrap()]);
    assert!(!output.status.success());
    let stderr = text(&output.stderr);
    assert!(stderr.contains("scripts/bench/setup-python.sh"), "{stderr}");
    assert!(text(&output.stdout).is_empty(), "{}", text(&output.stdout));

    let output = bench_policy(&["--python", missing.to_str().unwrap(), "--skip-pytorch"]);
    let stdout = text(&output.stdout);
    assert!(output.status.success(), "{}", text(&output.stderr));
    assert!(
        stdout.contains("nervenet (ours)")
            && stdout.contains("coordigraph (ours)")
            && !stdout.contains("PyTorch"),
        "{stdout}"
    );
}

#[test]
fn bench_policy_rejects_an_unknown_env() {
    let output = bench_policy(&["--env", "no_such_agent", "--skip-pytorch"]);
    assert!(!output.status.success());
    let stderr = text(&output.stderr);
    assert!(stderr.contains("no_such_agent"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}
