//! Helpers shared by the integration tests: reference fixtures and tolerant comparisons.
#![allow(dead_code)]

use std::path::PathBuf;

use serde_json::Value;

use coordigraph::envs::Env;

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

/// Replays every case of `fixture` on `env`: initial observation, then per step observation, reward and
/// termination, then the final state. `reward_offset(case, step)` is added to the reference reward (for variants).
pub fn replay_fixture(
    env: &mut dyn Env,
    fixture: &Value,
    tol: f64,
    reward_offset: &dyn Fn(&Value, usize) -> f64,
) {
    let cases = fixture["cases"].as_array().expect("cases");
    assert!(!cases.is_empty(), "fixture has no cases");
    let name = env.spec().name.clone();
    let mut obs = vec![0.0; env.spec().obs_dim];
    let mut steps = 0;
    for (c, case) in cases.iter().enumerate() {
        env.set_state(&floats(&case["qpos"]), &floats(&case["qvel"]), &mut obs)
            .expect("set_state");
        assert_close(
            &format!("{name} case {c} initial obs"),
            &obs,
            &floats(&case["initial_obs"]),
            tol,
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
            assert_close(&format!("{at} obs"), &obs, &want_obs[t], tol);
            let want_reward = rewards[t] + reward_offset(case, t);
            assert_close(
                &format!("{at} reward"),
                &[transition.reward],
                &[want_reward],
                tol,
            );
            assert_eq!(transition.terminated, terminated[t], "{at} terminated");
            assert!(
                !transition.truncated,
                "{at}: truncated before the time limit"
            );
            steps += 1;
        }
        assert_close(
            &format!("{name} case {c} final qpos"),
            env.data().qpos(),
            &floats(&case["final_qpos"]),
            tol,
        );
        assert_close(
            &format!("{name} case {c} final qvel"),
            env.data().qvel(),
            &floats(&case["final_qvel"]),
            tol,
        );
    }
    assert!(steps >= 100, "{name}: only {steps} steps compared");
}
