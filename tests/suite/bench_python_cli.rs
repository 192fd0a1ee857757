//! The Python side of `coordigraph bench train --compare-sb3` and `coordigraph bench policy`: what they pass to
//! the script, how they read its result and print the ratio, and the errors for a missing venv, a failing script,
//! a result that is not JSON, a PyTorch network that differs from ours, and an unsupported setup. A stand-in
//! script run by `/bin/sh` plays the Python benchmark, so no venv is needed.

use std::path::Path;
use std::process::{Command, Output};
use std::sync::Arc;

use coordigraph::graph::Morphology;
use coordigraph::policy::config::{CoordigraphConfig, NervenetConfig};
use coordigraph::policy::{CoordigraphPolicy, NervenetPolicy, Policy};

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

/// `bench train --compare-sb3` against the stand-in scripts in `dir` with `extra` arguments, which must fail:
/// its stderr.
fn compare_sb3_fails(dir: &Path, extra: &[&str]) -> String {
    let mut args = python_args(dir);
    args.extend(extra.iter().map(|a| a.to_string()));
    let output = bench_train(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!output.status.success(), "{}", text(&output.stdout));
    text(&output.stderr)
}

#[test]
fn compare_sb3_reports_a_failing_script_with_its_stderr() {
    let dir = stand_in_scripts("echo 'ModuleNotFoundError: torch' >&2\nexit 3\n");
    let stderr = compare_sb3_fails(dir.path(), &[]);
    assert!(
        stderr.contains("ModuleNotFoundError: torch") && stderr.contains("sb3_ppo_bench.py"),
        "{stderr}"
    );
}

#[test]
fn compare_sb3_rejects_a_result_that_is_not_json() {
    let dir = stand_in_scripts("echo 'steps per second: 1000'\n");
    let stderr = compare_sb3_fails(dir.path(), &[]);
    assert!(stderr.contains("printed no JSON result line"), "{stderr}");
}

#[test]
fn compare_sb3_rejects_envs_and_policies_sb3_cannot_run() {
    let dir = stand_in_scripts("exit 1\n");
    let stderr = compare_sb3_fails(dir.path(), &["--set", "env.name=centipede_four"]);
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
    let stderr = compare_sb3_fails(dir.path(), &["--config", config.to_str().unwrap()]);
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
    stand_in_coordigraph(dir, default_coordigraph_params(), "0.0");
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
        "--critic shared",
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
        .and_then(|rest| rest.lines().next()?.trim().parse().ok())
        .unwrap_or_else(|| panic!("no ratio in:\n{stdout}"));
    assert_ratio_of_printed_median(ratio, 100.0, ours, &stdout);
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
/// the separate output networks with and without root skip edges, and with a separate critic.
#[test]
#[ignore = "needs the Python venv: scripts/bench/setup-python.sh"]
fn pytorch_twin_computes_our_nervenet() {
    let dir = tempfile::tempdir().unwrap();
    let separate_critic = dir.path().join("nervenet.json");
    std::fs::write(
        &separate_critic,
        r#"{"env": {"name": "centipede_six"}, "policy": {"kind": "nervenet", "critic": "separate"}}"#,
    )
    .unwrap();
    let config = separate_critic.to_str().unwrap();
    for (output, root_skip, critic) in [
        ("shared", "false", None),
        ("separate", "true", None),
        ("separate", "false", Some(config)),
    ] {
        let mut extra = vec!["--output", output, "--root-skip", root_skip];
        if let Some(config) = critic {
            extra.extend(["--nervenet-config", config]);
        }
        let run = bench_policy(&extra);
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

/// Parameters of our CoordiGraph for `config` on `env`.
fn coordigraph_params(env: &str, config: &CoordigraphConfig) -> usize {
    let morphology = Morphology::for_env(env, &serde_json::Value::Null).unwrap();
    CoordigraphPolicy::new(config, Arc::new(morphology), 0.0)
        .unwrap()
        .num_params()
}

/// Parameters of our CoordiGraph as `bench policy` builds it above without a config (one step, defaults).
fn default_coordigraph_params() -> usize {
    let config = CoordigraphConfig {
        propagation_steps: 1,
        ..CoordigraphConfig::default()
    };
    coordigraph_params("centipede_six", &config)
}

/// Writes `coordigraph_bench.py` into `dir`: it saves its stdin and timing arguments (`coordigraph-graph.json`,
/// `coordigraph-args.txt`), reports `params`, and answers the twin check with the fields of `check` (JSON
/// members, e.g. `"max_abs_mean_diff": 0.0, "max_abs_value_diff": 0.0`; a bare number is the mean's difference).
fn stand_in_coordigraph(dir: &Path, params: usize, check: &str) {
    let check = if check.contains(':') {
        check.to_string()
    } else {
        format!("\"max_abs_mean_diff\": {check}, \"max_abs_value_diff\": 0.0")
    };
    std::fs::write(
        dir.join("coordigraph_bench.py"),
        format!(
            "cat > '{graph}'\n\
             case \"$*\" in *--check*) echo '{{{check}}}'; exit 0;; esac\n\
             echo \"$@\" > '{args}'\n\
             echo '{{\"implementation\": \"stand-in torch\", \"params\": {params}, \"median_ms\": 200.0, \
             \"min_ms\": 180.0}}'\n",
            graph = dir.join("coordigraph-graph.json").display(),
            args = dir.join("coordigraph-args.txt").display(),
        ),
    )
    .unwrap();
}

/// A training config file in `dir` with this CoordiGraph `policy` section (JSON members after `kind`) on `env`.
fn coordigraph_config_file(dir: &Path, name: &str, env: &str, policy: &str) -> std::path::PathBuf {
    let path = dir.join(name);
    std::fs::write(
        &path,
        format!(r#"{{"env": {{"name": "{env}"}}, "policy": {{"kind": "coordigraph"{policy}}}}}"#),
    )
    .unwrap();
    path
}

/// The config `coordigraph_config_file` writes, as ours reads it.
fn read_coordigraph_config(path: &Path) -> CoordigraphConfig {
    let value: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let mut policy = value["policy"].clone();
    policy.as_object_mut().unwrap().remove("kind");
    serde_json::from_value(policy).unwrap()
}

/// A CoordiGraph unlike the defaults in every key the twin takes.
const COORDIGRAPH_POLICY: &str = r#", "hidden": 24, "node_hidden": 16, "network": [32, 16],
    "output": "separate", "root_skip": false, "propagation_steps": 2, "matrix_embedding": 11,
    "directionality": false, "torque": "axis", "gram_norm": "output", "torque_scale": "gram",
    "critic": "separate", "activation": "elu""#;

#[test]
fn bench_policy_sends_the_coordigraph_config_and_prints_its_ratio() {
    let dir = tempfile::tempdir().unwrap();
    let config = coordigraph_config_file(dir.path(), "cg.json", "hopper", COORDIGRAPH_POLICY);
    let ours = CoordigraphConfig {
        propagation_steps: 1, // bench_policy's --propagation-steps overrides the config's
        ..read_coordigraph_config(&config)
    };
    // The NerveNet stand-in needs our NerveNet's count on the same env (hopper, from the config).
    let morphology = Morphology::for_env("hopper", &serde_json::Value::Null).unwrap();
    let mut extra = stand_in_pytorch(dir.path(), nervenet_params(&morphology), 0.0);
    stand_in_coordigraph(dir.path(), coordigraph_params("hopper", &ours), "0.0");
    extra.extend([
        "--coordigraph-config".to_string(),
        config.to_str().unwrap().to_string(),
    ]);
    let output = bench_policy(&extra.iter().map(String::as_str).collect::<Vec<_>>());
    let stdout = text(&output.stdout);
    assert!(
        output.status.success(),
        "failed:\n{stdout}\n{}",
        text(&output.stderr)
    );
    assert!(stdout.starts_with("hopper graph"), "{stdout}");

    let sent: Morphology = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("coordigraph-graph.json")).unwrap(),
    )
    .expect("the script gets the morphology as JSON on stdin");
    assert_eq!(sent, morphology);
    let passed = std::fs::read_to_string(dir.path().join("coordigraph-args.txt")).unwrap();
    for expected in [
        "--graph -",
        "--batch 16",
        "--hidden 24",
        "--node-hidden 16",
        "--network 32,16",
        "--output separate",
        "--no-root-skip",
        "--propagation-steps 1",
        "--matrix-embedding 11",
        "--no-directionality",
        "--subequivariant",
        "--torque axis",
        "--gram-norm output",
        "--torque-scale gram",
        "--critic separate",
        "--activation elu",
        "--threads 1",
        "--warmup 0",
        "--iterations 3",
    ] {
        assert!(
            passed.contains(expected),
            "script got `{passed}`, missing `{expected}`"
        );
    }
    assert!(
        stdout.contains("coordigraph (6 edges): hidden 24, node hidden 16, k 11"),
        "{stdout}"
    );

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
    let ours_ms = median_of("coordigraph (ours)");
    assert_eq!(median_of("coordigraph (stand-in torch)"), 200.0);
    assert!(
        stdout.contains("PyTorch / ours (NerveNet, median) = "),
        "{stdout}"
    );
    let ratio: f64 = stdout
        .split("PyTorch / ours (CoordiGraph, median) = ")
        .nth(1)
        .and_then(|rest| rest.trim().parse().ok())
        .unwrap_or_else(|| panic!("no CoordiGraph ratio in:\n{stdout}"));
    assert_ratio_of_printed_median(ratio, 200.0, ours_ms, &stdout);
}

#[test]
fn bench_policy_refuses_a_coordigraph_twin_with_other_parameters() {
    let dir = tempfile::tempdir().unwrap();
    let extra = stand_in_pytorch(dir.path(), nervenet_params_c6(), 0.0);
    stand_in_coordigraph(dir.path(), default_coordigraph_params() + 1, "0.0");
    let output = bench_policy(&extra.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!output.status.success());
    let stderr = text(&output.stderr);
    assert!(
        stderr.contains("the PyTorch CoordiGraph has")
            && stderr.contains("the two networks differ"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn bench_policy_refuses_a_coordigraph_twin_that_computes_other_outputs() {
    // 5e-10 passed NerveNet's old 1e-9 but not CoordiGraph's 1e-10; the log σ difference counts as well.
    for check in [
        "5e-10",
        r#""max_abs_mean_diff": 0.0, "max_abs_value_diff": 1e-3"#,
        r#""max_abs_mean_diff": 0.0, "max_abs_value_diff": 0.0, "max_abs_log_std_diff": 1e-6"#,
    ] {
        let dir = tempfile::tempdir().unwrap();
        let extra = stand_in_pytorch(dir.path(), nervenet_params_c6(), 0.0);
        stand_in_coordigraph(dir.path(), default_coordigraph_params(), check);
        let output = bench_policy(&extra.iter().map(String::as_str).collect::<Vec<_>>());
        assert!(!output.status.success(), "{check}");
        let stderr = text(&output.stderr);
        assert!(
            stderr.contains("the PyTorch CoordiGraph computes other outputs than ours"),
            "{check}: {stderr}"
        );
        assert!(
            !dir.path().join("coordigraph-args.txt").exists(),
            "{check}: timed although the check failed"
        );
    }
}

fn nervenet_params_c6() -> usize {
    nervenet_params(&Morphology::for_env("centipede_six", &serde_json::Value::Null).unwrap())
}

#[test]
fn bench_policy_runs_at_the_shipped_configs_sizes() {
    let output = bench_policy(&[
        "--nervenet-config",
        "configs/nervenet/centipede_six.json",
        "--coordigraph-config",
        "configs/coordigraph/centipede_six.json",
        "--skip-pytorch",
    ]);
    let stdout = text(&output.stdout);
    assert!(output.status.success(), "{}", text(&output.stderr));
    assert!(
        stdout.starts_with("centipede_six graph")
            && stdout.contains(
                "nervenet (48 edges): hidden 256, type embedding 32, node hidden 64, network [512, 512], \
                 output separate, root skip off, 1 propagation steps"
            )
            && stdout.contains(
                "coordigraph (72 edges): hidden 128, node hidden 64, k 32, network [256, 256], \
                 output separate, root skip on, 1 propagation steps"
            ),
        "{stdout}"
    );
}

#[test]
fn bench_policy_rejects_bad_configs_with_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let hopper = coordigraph_config_file(dir.path(), "hopper.json", "hopper", "");
    let nervenet = dir.path().join("nervenet.json");
    std::fs::write(
        &nervenet,
        r#"{"env": {"name": "walker2d"}, "policy": {"kind": "nervenet", "critic": "separate"}}"#,
    )
    .unwrap();
    let missing = dir.path().join("missing.json");
    let path = |p: &Path| p.to_str().unwrap().to_string();
    for (args, expected) in [
        (
            vec!["--coordigraph-config".into(), path(&missing)],
            "missing.json".to_string(),
        ),
        (
            vec!["--nervenet-config".into(), path(&hopper)],
            "its policy.kind is `coordigraph`, not `nervenet`".into(),
        ),
        (
            vec![
                "--coordigraph-config".into(),
                path(&hopper),
                "--nervenet-config".into(),
                path(&nervenet),
            ],
            "the configs name different envs".into(),
        ),
        (
            vec!["--matrix-embedding".into(), "4".into()],
            "policy.matrix_embedding".into(),
        ),
        (
            vec!["--node-hidden".into(), "0".into()],
            "policy.node_hidden".into(),
        ),
    ] {
        let output = bench_policy(&args.iter().map(String::as_str).collect::<Vec<_>>());
        let stderr = text(&output.stderr);
        assert!(!output.status.success(), "{args:?} succeeded");
        assert!(
            stderr.contains(&expected) && !stderr.contains("panicked"),
            "{args:?}: expected `{expected}` in {stderr}"
        );
        assert!(text(&output.stdout).is_empty(), "{args:?}: timed anyway");
    }
}

/// The real PyTorch CoordiGraph (target/bench-venv) against ours, through the benchmark's own check at 1e-10,
/// in configurations that between them switch every option the twin implements.
#[test]
#[ignore = "needs the Python venv: scripts/bench/setup-python.sh"]
fn pytorch_twin_computes_our_coordigraph() {
    let dir = tempfile::tempdir().unwrap();
    let small = r#", "hidden": 24, "node_hidden": 16, "network": [32], "propagation_steps": 3,
        "matrix_embedding": 10"#;
    let configs = [
        ("centipede_six", ""), // the defaults: gram_norm input, shared output and critic, root skip, invariant
        ("centipede_six", r#", "gram_norm": "output""#),
        (
            "centipede_six",
            r#", "gram_norm": "output", "output": "separate", "critic": "separate", "root_skip": false,
            "torque": "axis""#,
        ),
        (
            "centipede_six",
            r#", "output": "separate", "critic": "separate", "torque": "axis", "directionality": false"#,
        ),
        (
            "centipede_six",
            r#", "gram_norm": "output", "directionality": false, "matrix_embedding": 9, "activation": "relu""#,
        ),
        (
            "centipede_six",
            r#", "output": "separate", "root_skip": false, "activation": "elu""#,
        ),
        (
            "centipede_six",
            r#", "subequivariant": false, "output": "separate", "critic": "separate""#,
        ),
        (
            "hopper",
            r#", "gram_norm": "output", "torque": "axis", "critic": "separate""#,
        ),
        (
            "centipede_six",
            r#", "gram_norm": "output", "torque_scale": "gram", "output": "separate""#,
        ),
        (
            "hopper",
            r#", "gram_norm": "output", "torque_scale": "gram", "torque": "axis""#,
        ),
    ];
    for (i, (env, policy)) in configs.iter().enumerate() {
        let config = coordigraph_config_file(
            dir.path(),
            &format!("cg{i}.json"),
            env,
            &format!("{small}{policy}"),
        );
        let run = Command::new(BIN)
            .args(["bench", "policy", "--batch", "8", "--warmup", "0"])
            .args([
                "--iterations",
                "1",
                "--threads",
                "1",
                "--coordigraph-config",
            ])
            .arg(&config)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .expect("run coordigraph");
        let stdout = text(&run.stdout);
        assert!(
            run.status.success(),
            "{env} {policy}:\n{stdout}\n{}",
            text(&run.stderr)
        );
        let diff: f64 = stdout
            .split("the PyTorch CoordiGraph's action means and values equal ours to ")
            .nth(1)
            .and_then(|rest| rest.split(' ').next())
            .and_then(|d| d.parse().ok())
            .unwrap_or_else(|| panic!("{env} {policy}: no check line in\n{stdout}"));
        assert!(diff <= 1e-10, "{env} {policy}: {diff}");
        println!("{env} {policy}: largest difference {diff:.1e}");
    }
}

/// A printed `PyTorch / ours` ratio is `torch_ms` (the stand-in's exact median) over our median, which the table
/// prints to 0.01 ms: the true median is within half a unit of `ours_ms`, so the ratio lies between `torch_ms` over
/// its two ends (itself printed to 0.01). A fixed relative tolerance would not hold on a fast machine, where a
/// median of 0.14 ms is rounded by up to 3.6%.
fn assert_ratio_of_printed_median(ratio: f64, torch_ms: f64, ours_ms: f64, stdout: &str) {
    let low = torch_ms / (ours_ms + 0.005) - 0.005;
    let high = match ours_ms > 0.005 {
        true => torch_ms / (ours_ms - 0.005) + 0.005,
        false => f64::INFINITY,
    };
    assert!(
        (low..=high).contains(&ratio),
        "ratio {ratio} outside [{low}, {high}] for ours {ours_ms} ms:\n{stdout}"
    );
}
