//! Helpers shared by the integration tests: reference fixtures, tolerant comparisons, and the binary run in a
//! scratch working directory (so it must find its models without the repository around it).
#![allow(dead_code)]

use std::path::PathBuf;

use serde_json::Value;

use coordigraph::envs::{Env, EnvMaker, Transition};
use coordigraph::policy::{MlpPolicy, MlpPolicyConfig};
use coordigraph::ppo::config::PpoConfig;
use coordigraph::ppo::Trainer;

/// `--set` arguments that shrink a training run to one tiny PPO iteration (32 steps of 2 environments, one
/// epoch, 50-step episodes, one final evaluation episode) while keeping the config's policy.
pub const TINY_TRAINING: [&str; 16] = [
    "--set",
    "ppo.total_steps=32",
    "--set",
    "ppo.num_envs=2",
    "--set",
    "ppo.num_steps=16",
    "--set",
    "ppo.num_minibatches=2",
    "--set",
    "ppo.update_epochs=1",
    "--set",
    "run.eval_every=0",
    "--set",
    "run.final_eval_episodes=1",
    "--set",
    "env.settings.max_episode_steps=50",
];

/// The arguments of `coordigraph train --config CONFIG --out OUT` with the `size` overrides (e.g.
/// [`TINY_TRAINING`]) and then `extra`; `config` is relative to the repository.
pub fn train_args(
    config: &str,
    out: &std::path::Path,
    size: &[&str],
    extra: &[&str],
) -> Vec<String> {
    let mut args: Vec<String> = vec![
        "train".into(),
        "--config".into(),
        repo_path(config).to_str().unwrap().into(),
        "--out".into(),
        out.to_str().unwrap().into(),
    ];
    args.extend(size.iter().chain(extra).map(|a| a.to_string()));
    args
}

/// Trains [`train_args`]; panics with the output if training fails.
pub fn train_config(config: &str, out: &std::path::Path, size: &[&str], extra: &[&str]) -> CliRun {
    cli_ok(&train_args(config, out, size, extra))
}

pub fn repo_path(relative: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(relative)
}

/// Loads `tests/fixtures/parity/<env>.json`.
pub fn parity_fixture(env: &str) -> Value {
    let path = repo_path(&format!("tests/fixtures/parity/{env}.json"));
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{} is not JSON: {e}", path.display()))
}

pub fn floats(value: &Value) -> Vec<f64> {
    value
        .as_array()
        .expect("array")
        .iter()
        .map(|v| v.as_f64().expect("number"))
        .collect()
}

pub fn rows(value: &Value) -> Vec<Vec<f64>> {
    value
        .as_array()
        .expect("array of arrays")
        .iter()
        .map(floats)
        .collect()
}

/// Asserts `|got - want| <= tol · max(1, |want|)` element-wise, naming the first mismatch.
pub fn assert_close(what: &str, got: &[f64], want: &[f64], tol: f64) {
    assert_eq!(
        got.len(),
        want.len(),
        "{what}: length {} vs reference {}",
        got.len(),
        want.len()
    );
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let bound = tol * w.abs().max(1.0);
        assert!(
            (g - w).abs() <= bound,
            "{what}[{i}]: got {g}, reference {w} (diff {:e} > {bound:e})",
            (g - w).abs()
        );
    }
}

/// The largest absolute differences a replay saw: observations and states, and rewards.
#[derive(Debug, Clone, Copy, Default)]
pub struct ReplayDiffs {
    pub state: f64,
    pub reward: f64,
}

fn max_diff(got: &[f64], want: &[f64]) -> f64 {
    got.iter()
        .zip(want)
        .map(|(g, w)| (g - w).abs())
        .fold(0.0, f64::max)
}

/// Replays every case of `fixture` on `env`: initial observation, then per step observation, reward and
/// termination, then the final state, all to `tol`. `reward_offset(case, step)` is added to the reference reward
/// (for variants); `per_step(at, case, step, transition)` adds checks of its own (e.g. reward terms).
pub fn replay_fixture(
    env: &mut dyn Env,
    fixture: &Value,
    tol: f64,
    reward_offset: &dyn Fn(&Value, usize) -> f64,
    per_step: &mut dyn FnMut(&str, &Value, usize, &Transition),
) -> ReplayDiffs {
    let cases = fixture["cases"].as_array().expect("cases");
    assert!(!cases.is_empty(), "fixture has no cases");
    let name = env.spec().name.clone();
    let mut obs = vec![0.0; env.spec().obs_dim];
    let (mut steps, mut diffs) = (0, ReplayDiffs::default());
    let state = |what: &str, got: &[f64], want: &[f64], diffs: &mut ReplayDiffs| {
        assert_close(what, got, want, tol);
        diffs.state = diffs.state.max(max_diff(got, want));
    };
    for (c, case) in cases.iter().enumerate() {
        env.set_state(&floats(&case["qpos"]), &floats(&case["qvel"]), &mut obs)
            .expect("set_state");
        state(
            &format!("{name} case {c} initial obs"),
            &obs,
            &floats(&case["initial_obs"]),
            &mut diffs,
        );
        let (actions, want_obs) = (rows(&case["actions"]), rows(&case["obs"]));
        let rewards = floats(&case["rewards"]);
        let terminated: Vec<bool> = case["terminated"]
            .as_array()
            .unwrap()
            .iter()
            .map(|b| b.as_bool().unwrap())
            .collect();
        for (t, action) in actions.iter().enumerate() {
            let transition = env.step(action, &mut obs).expect("step");
            let at = format!("{name} case {c} step {t}");
            state(&format!("{at} obs"), &obs, &want_obs[t], &mut diffs);
            let want_reward = rewards[t] + reward_offset(case, t);
            assert_close(
                &format!("{at} reward"),
                &[transition.reward],
                &[want_reward],
                tol,
            );
            diffs.reward = diffs.reward.max((transition.reward - want_reward).abs());
            assert_eq!(transition.terminated, terminated[t], "{at} terminated");
            assert!(
                !transition.truncated,
                "{at}: truncated before the time limit"
            );
            per_step(&at, case, t, &transition);
            steps += 1;
        }
        state(
            &format!("{name} case {c} final qpos"),
            env.data().qpos(),
            &floats(&case["final_qpos"]),
            &mut diffs,
        );
        state(
            &format!("{name} case {c} final qvel"),
            env.data().qvel(),
            &floats(&case["final_qvel"]),
            &mut diffs,
        );
    }
    assert!(steps >= 100, "{name}: only {steps} steps compared");
    diffs
}

/// What one run of the `coordigraph` binary printed.
pub struct CliRun {
    pub success: bool,
    pub stdout: String,
    pub stderr: String,
}

/// Runs the `coordigraph` binary with `args` (`&str`s or `String`s) in a fresh scratch working directory.
pub fn coordigraph<S: AsRef<std::ffi::OsStr> + std::fmt::Debug>(args: &[S]) -> CliRun {
    let cwd = tempfile::tempdir().unwrap();
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_coordigraph"))
        .args(args)
        .current_dir(cwd.path())
        .output()
        .expect("run the coordigraph binary");
    CliRun {
        success: output.status.success(),
        stdout: String::from_utf8(output.stdout).expect("stdout is UTF-8"),
        stderr: String::from_utf8(output.stderr).expect("stderr is UTF-8"),
    }
}

/// Runs a command that must succeed.
pub fn cli_ok<S: AsRef<std::ffi::OsStr> + std::fmt::Debug>(args: &[S]) -> CliRun {
    let run = coordigraph(args);
    assert!(
        run.success,
        "coordigraph {args:?} failed:\n{}\n{}",
        run.stdout, run.stderr
    );
    run
}

/// Runs a command that must fail with an error message, not a panic.
pub fn cli_fails<S: AsRef<std::ffi::OsStr> + std::fmt::Debug>(args: &[S]) -> CliRun {
    let run = coordigraph(args);
    assert!(
        !run.success,
        "coordigraph {args:?} should fail, printed:\n{}",
        run.stdout
    );
    assert!(
        !run.stderr.contains("panicked"),
        "coordigraph {args:?} panicked:\n{}",
        run.stderr
    );
    run
}

/// A PPO trainer of the default MLP policy (sized from `maker`'s environment) with `config`.
pub fn mlp_trainer(
    maker: EnvMaker,
    config: PpoConfig,
    seed: u64,
    threads: usize,
) -> Trainer<MlpPolicy> {
    let spec = maker.build().unwrap().spec().clone();
    let policy = MlpPolicy::new(
        &MlpPolicyConfig::default(),
        spec.obs_dim,
        spec.action_dim,
        config.init_log_std,
    )
    .unwrap();
    Trainer::new(config, policy, maker, seed, threads).unwrap()
}
