//! The four gym agents replay gymnasium v4's reference trajectories (same states and actions) to 1e-6.

use crate::common;

use common::{parity_fixture, replay_fixture};
use coordigraph::envs::make_env;
use serde_json::json;

const TOL: f64 = 1e-6;

fn check(name: &str) {
    let mut env = make_env(name, &serde_json::Value::Null).unwrap();
    let diffs = replay_fixture(
        env.as_mut(),
        &parity_fixture(name),
        TOL,
        &|_, _| 0.0,
        &mut |_, _, _, _| {},
    );
    // Same library, same model, same call sequence: the simulation matches bit for bit.
    assert_eq!(
        diffs.state, 0.0,
        "{name}: observations and states are bit-identical"
    );
}

#[test]
fn hopper_matches_gymnasium_v4() {
    check("hopper");
}

#[test]
fn walker2d_matches_gymnasium_v4() {
    check("walker2d");
}

#[test]
fn half_cheetah_matches_gymnasium_v4() {
    check("half_cheetah");
}

#[test]
fn humanoid_matches_gymnasium_v4() {
    check("humanoid");
}

/// With the -v2 contact cost switched on, the reward is v4's minus the clipped contact cost the fixture recorded.
#[test]
fn humanoid_v2_contact_cost_variant() {
    let fixture = parity_fixture("humanoid");
    let mut env = make_env("humanoid", &json!({"contact_cost_weight": 5e-7})).unwrap();
    let offset =
        |case: &serde_json::Value, t: usize| -case["contact_cost_clipped"][t].as_f64().unwrap();
    replay_fixture(env.as_mut(), &fixture, TOL, &offset, &mut |_, _, _, _| {});
    let any_contact = fixture["cases"].as_array().unwrap().iter().any(|case| {
        case["contact_cost_clipped"]
            .as_array()
            .unwrap()
            .iter()
            .any(|c| c.as_f64().unwrap() > 1e-3)
    });
    assert!(
        any_contact,
        "the fixture must exercise a non-zero contact cost for this test to mean anything"
    );
}
