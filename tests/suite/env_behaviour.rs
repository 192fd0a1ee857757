//! Behaviour of the seven paper environments through the `Env` trait: bad input, clipping, truncation versus
//! termination, resets, spec facts (docs/sources.md §2, §3), the gym agents' health rules and rewards computed by hand,
//! and MuJoCo warnings surfacing in `StepInfo`.

use std::sync::Arc;

use coordigraph::envs::core::MujocoCore;
use coordigraph::envs::gym::{
    half_cheetah, hopper, humanoid, walker2d, HalfCheetahConfig, HumanoidConfig, PlanarConfig,
};
use coordigraph::envs::task::Task;
use coordigraph::envs::{make_env, Env, EnvError, RewardTerms, Transition, PAPER_ENVS};
use coordigraph::sim::{Model, SimError};
use serde_json::{json, Value};

const GYM_ENVS: [&str; 4] = ["hopper", "walker2d", "half_cheetah", "humanoid"];

fn env(name: &str) -> Box<dyn Env> {
    make_env(name, &Value::Null).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// The words of an error message (numbers like `-inf` or `0.4` stay whole).
fn words(text: &str) -> Vec<&str> {
    text.split(|c: char| !(c.is_alphanumeric() || "_.-".contains(c)))
        .map(|w| w.trim_end_matches('.'))
        .filter(|w| !w.is_empty())
        .collect()
}

fn assert_mentions(text: &str, wanted: &[&str]) {
    let found = words(text);
    for w in wanted {
        assert!(found.contains(w), "message should mention {w:?}: {text}");
    }
}

fn bits(values: &[f64]) -> Vec<u64> {
    values.iter().map(|v| v.to_bits()).collect()
}

fn config_error(name: &str, overrides: Value) -> String {
    match make_env(name, &overrides) {
        Err(EnvError::Config { env, message }) => {
            assert_eq!(env, name, "the error names the environment");
            message
        }
        Err(other) => panic!("{name} {overrides}: expected a config error, got {other:?}"),
        Ok(_) => panic!("{name} {overrides}: expected a config error, the env was built"),
    }
}

#[test]
fn specs_match_the_reference() {
    // name, obs_dim, action_dim, dt, frame_skip, |action bound|
    let expected: [(&str, usize, usize, f64, usize, f64); 7] = [
        ("hopper", 11, 3, 0.008, 4, 1.0),
        ("walker2d", 17, 6, 0.008, 4, 1.0),
        ("half_cheetah", 17, 6, 0.05, 5, 1.0),
        ("humanoid", 376, 17, 0.015, 5, 0.4),
        // Centipede: qpos[2..] + qvel + 6 × nbody, with nq/nv/nbody 17/16/11, 23/22/16, 35/34/26.
        ("centipede_four", 15 + 16 + 66, 10, 0.05, 5, 1.0),
        ("centipede_six", 21 + 22 + 96, 16, 0.05, 5, 1.0),
        ("centipede_ten", 33 + 34 + 156, 28, 0.05, 5, 1.0),
    ];
    assert_eq!(
        PAPER_ENVS.to_vec(),
        expected.iter().map(|e| e.0).collect::<Vec<_>>()
    );
    for (name, obs_dim, action_dim, dt, frame_skip, bound) in expected {
        let env = env(name);
        let spec = env.spec();
        assert_eq!(spec.name, name);
        assert_eq!(
            (spec.obs_dim, spec.action_dim, spec.frame_skip),
            (obs_dim, action_dim, frame_skip),
            "{name}: obs, action, frame_skip"
        );
        assert!((spec.dt - dt).abs() < 1e-12, "{name}: dt {}", spec.dt);
        let timestep = env.data().model().timestep();
        assert!(
            (spec.dt - timestep * frame_skip as f64).abs() < 1e-15,
            "{name}: dt = frame_skip × timestep"
        );
        assert_eq!(spec.max_episode_steps, 1000, "{name}");
        assert_eq!(spec.action_low, vec![-bound; action_dim], "{name} low");
        assert_eq!(spec.action_high, vec![bound; action_dim], "{name} high");
        assert_eq!(spec.model_source, format!("models/{name}.xml"), "{name}");
    }
}

#[test]
fn wrong_action_lengths_name_the_env_and_both_sizes() {
    for name in PAPER_ENVS {
        let mut env = env(name);
        let dim = env.spec().action_dim;
        let mut obs = env.reset_with_seed(0).unwrap();
        for got in [0, dim - 1, dim + 1, 2 * dim] {
            let error = env.step(&vec![0.0; got], &mut obs).unwrap_err();
            match &error {
                EnvError::ActionLength {
                    env: e,
                    expected,
                    got: g,
                } => assert_eq!((e.as_str(), *expected, *g), (name, dim, got)),
                other => panic!("{name}: expected ActionLength, got {other:?}"),
            }
            assert_mentions(
                &error.to_string(),
                &[name, &dim.to_string(), &got.to_string()],
            );
        }
        assert_eq!(
            env.elapsed_steps(),
            0,
            "{name}: rejected steps do not count"
        );
    }
}

#[test]
fn non_finite_actions_name_the_index_and_change_nothing() {
    for name in PAPER_ENVS {
        let mut env = env(name);
        let dim = env.spec().action_dim;
        let first = env.reset_with_seed(1).unwrap();
        let mut obs = first.clone();
        let before = (
            env.data().qpos().to_vec(),
            env.data().qvel().to_vec(),
            env.data().ctrl().to_vec(),
            env.data().time(),
        );
        for (index, value) in [
            (dim - 1, f64::NAN),
            (0, f64::INFINITY),
            (dim / 2, f64::NEG_INFINITY),
        ] {
            let mut action = vec![0.1; dim];
            action[index] = value;
            let error = env.step(&action, &mut obs).unwrap_err();
            match &error {
                EnvError::NonFiniteAction { index: i, value: v } => {
                    assert_eq!(*i, index, "{name}");
                    assert_eq!(v.to_bits(), value.to_bits(), "{name}: the offending value");
                }
                other => panic!("{name}: expected NonFiniteAction, got {other:?}"),
            }
            let text = error.to_string();
            assert_mentions(&text, &[&index.to_string(), &value.to_string()]);
            assert!(text.contains("finite"), "{text}");
        }
        let after = (
            env.data().qpos().to_vec(),
            env.data().qvel().to_vec(),
            env.data().ctrl().to_vec(),
            env.data().time(),
        );
        assert_eq!(after, before, "{name}: a rejected action touches no state");
        assert_eq!(bits(&obs), bits(&first), "{name}: nor the observation");
        assert_eq!(env.elapsed_steps(), 0, "{name}");
    }
}

/// Resets `env` with `seed`, steps once with `action`; returns the observation, transition and applied controls.
fn one_step(env: &mut dyn Env, seed: u64, action: &[f64]) -> (Vec<f64>, Transition, Vec<f64>) {
    let mut obs = env.reset_with_seed(seed).unwrap();
    let transition = env.step(action, &mut obs).unwrap();
    (obs, transition, env.data().ctrl().to_vec())
}

#[test]
fn out_of_range_actions_are_clipped_to_the_control_range() {
    for name in PAPER_ENVS {
        let mut env = env(name);
        let spec = env.spec().clone();
        // Alternate the upper and the lower bound so that both sides are exercised.
        let bound: Vec<f64> = (0..spec.action_dim)
            .map(|i| {
                if i % 2 == 0 {
                    spec.action_high[i]
                } else {
                    spec.action_low[i]
                }
            })
            .collect();
        let beyond: Vec<f64> = bound.iter().map(|b| 10.0 * b).collect();
        let (obs_bound, t_bound, ctrl_bound) = one_step(env.as_mut(), 3, &bound);
        let (obs_beyond, t_beyond, ctrl_beyond) = one_step(env.as_mut(), 3, &beyond);
        assert_eq!(ctrl_bound, bound, "{name}: the bound is applied as is");
        assert_eq!(ctrl_beyond, bound, "{name}: 10× the bound is clipped to it");
        assert_eq!(
            bits(&obs_beyond),
            bits(&obs_bound),
            "{name}: same observation"
        );
        assert_eq!(
            t_beyond.reward.to_bits(),
            t_bound.reward.to_bits(),
            "{name}: same reward (the control cost is of the clipped action)"
        );
        assert_eq!(t_beyond, t_bound, "{name}: same transition");

        // Inside the range nothing is changed, and the action does matter.
        let half: Vec<f64> = bound.iter().map(|b| 0.5 * b).collect();
        let (obs_half, _, ctrl_half) = one_step(env.as_mut(), 3, &half);
        assert_eq!(ctrl_half, half, "{name}");
        assert_ne!(
            bits(&obs_half),
            bits(&obs_bound),
            "{name}: actions move the agent"
        );
    }
}

#[test]
fn a_custom_step_limit_truncates_without_terminating() {
    for name in PAPER_ENVS {
        let mut env = make_env(name, &json!({"max_episode_steps": 5})).unwrap();
        assert_eq!(env.spec().max_episode_steps, 5, "{name}");
        let zero = vec![0.0; env.spec().action_dim];
        for episode in 0..2 {
            let mut obs = env.reset_with_seed(2 + episode).unwrap();
            assert_eq!(env.elapsed_steps(), 0, "{name}: reset restarts the count");
            for step in 1..=5 {
                let t = env.step(&zero, &mut obs).unwrap();
                assert_eq!(env.elapsed_steps(), step, "{name}");
                assert!(!t.terminated, "{name} step {step}: terminated at rest");
                assert_eq!(t.truncated, step == 5, "{name} step {step}: truncated");
                assert_eq!(t.done(), step == 5);
            }
        }
    }
}

#[test]
fn half_cheetah_is_truncated_at_step_1000_and_never_terminates() {
    let mut env = env("half_cheetah");
    let mut obs = env.reset_with_seed(4).unwrap();
    let mut action = vec![0.0; 6];
    for step in 1..=1000 {
        // A lively deterministic gait, so that the cheetah flips and tumbles at times: it still never terminates.
        for (j, a) in action.iter_mut().enumerate() {
            *a = (0.37 * step as f64 + 1.7 * j as f64).sin() * 1.5;
        }
        let t = env.step(&action, &mut obs).unwrap();
        assert!(!t.terminated, "step {step}: HalfCheetah never terminates");
        assert_eq!(t.truncated, step == 1000, "step {step}");
        if step == 999 {
            assert!(!t.done(), "step 999 is not the last");
        }
    }
    assert_eq!(env.elapsed_steps(), 1000);
    let mut obs = env.reset_with_seed(5).unwrap();
    let t = env.step(&action, &mut obs).unwrap();
    assert!(!t.truncated, "a new episode starts counting again");
}

#[test]
fn termination_and_truncation_are_told_apart() {
    // Hopper tilted past its healthy angle: the step terminates, and truncation is a separate flag.
    let mut env = make_env("hopper", &json!({"max_episode_steps": 3})).unwrap();
    let mut qpos = env.data().model().qpos0().to_vec();
    qpos[2] = 0.5;
    let mut obs = vec![0.0; 11];
    env.set_state(&qpos, &[0.0; 6], &mut obs).unwrap();
    let t = env.step(&[0.0; 3], &mut obs).unwrap();
    assert!(t.terminated && !t.truncated, "{t:?}");
    assert_eq!(
        t.info.terms.alive, 1.0,
        "gym pays the healthy reward on the last step too"
    );
    // Stepping on after termination is allowed (as in gym); the limit then truncates as well.
    let t = env.step(&[0.0; 3], &mut obs).unwrap();
    assert!(t.terminated && !t.truncated, "{t:?}");
    let t = env.step(&[0.0; 3], &mut obs).unwrap();
    assert!(t.terminated && t.truncated, "both flags at once: {t:?}");
}

#[test]
fn resets_are_deterministic_per_seed_and_differ_across_seeds() {
    for name in PAPER_ENVS {
        let mut env = env(name);
        let a = env.reset_with_seed(11).unwrap();
        let state = (env.data().qpos().to_vec(), env.data().qvel().to_vec());
        // Step away, then reset with the same seed: no trace of the previous episode.
        let mut obs = a.clone();
        let action = env.spec().action_high.clone();
        for _ in 0..5 {
            env.step(&action, &mut obs).unwrap();
        }
        let b = env.reset_with_seed(11).unwrap();
        assert_eq!(
            bits(&b),
            bits(&a),
            "{name}: same seed, same first observation"
        );
        assert_eq!(
            (env.data().qpos().to_vec(), env.data().qvel().to_vec()),
            state,
            "{name}: same state"
        );
        assert_eq!(env.elapsed_steps(), 0, "{name}");
        let c = env.reset_with_seed(12).unwrap();
        assert_ne!(bits(&c), bits(&a), "{name}: another seed, another start");
        // The same seed in a second instance gives the same start too.
        let d = make_env(name, &Value::Null)
            .unwrap()
            .reset_with_seed(11)
            .unwrap();
        assert_eq!(bits(&d), bits(&a), "{name}: independent of the instance");
    }
}

#[test]
fn reset_noise_stays_within_its_bounds() {
    // name, qpos half-width, qvel half-width (None: normal noise, unbounded)
    let cases: [(&str, f64, Option<f64>); 4] = [
        ("hopper", 5e-3, Some(5e-3)),
        ("walker2d", 5e-3, Some(5e-3)),
        ("humanoid", 1e-2, Some(1e-2)),
        ("half_cheetah", 0.1, None),
    ];
    for (name, qpos_scale, qvel_scale) in cases {
        let mut env = env(name);
        let qpos0 = env.data().model().qpos0().to_vec();
        let (mut max_qpos, mut max_qvel) = (0.0f64, 0.0f64);
        for seed in 0..30 {
            env.reset_with_seed(seed).unwrap();
            for (i, (q, q0)) in env.data().qpos().iter().zip(&qpos0).enumerate() {
                let d = (q - q0).abs();
                assert!(d <= qpos_scale, "{name} seed {seed}: qpos[{i}] off by {d}");
                max_qpos = max_qpos.max(d);
            }
            for (i, v) in env.data().qvel().iter().enumerate() {
                if let Some(scale) = qvel_scale {
                    assert!(v.abs() <= scale, "{name} seed {seed}: qvel[{i}] = {v}");
                }
                max_qvel = max_qvel.max(v.abs());
            }
        }
        // The noise is really drawn, at its full width.
        assert!(
            max_qpos > 0.8 * qpos_scale,
            "{name}: qpos noise only reached {max_qpos}"
        );
        match qvel_scale {
            Some(scale) => assert!(
                max_qvel > 0.8 * scale,
                "{name}: qvel noise only reached {max_qvel}"
            ),
            // 0.1 · N(0, 1) over 30 × 9 draws exceeds 0.2 with near certainty.
            None => assert!(max_qvel > 0.2, "{name}: qvel noise only reached {max_qvel}"),
        }
    }
}

#[test]
fn observation_buffers_of_the_wrong_length_are_errors() {
    for name in PAPER_ENVS {
        let mut env = env(name);
        let (dim, adim) = (env.spec().obs_dim, env.spec().action_dim);
        let check = |error: EnvError, got: usize| {
            match &error {
                EnvError::ObservationLength {
                    env: e,
                    expected,
                    got: g,
                } => assert_eq!((e.as_str(), *expected, *g), (name, dim, got)),
                other => panic!("{name}: expected ObservationLength, got {other:?}"),
            }
            assert_mentions(
                &error.to_string(),
                &[name, &dim.to_string(), &got.to_string()],
            );
        };
        let mut short = vec![0.0; dim - 1];
        let mut long = vec![0.0; dim + 3];
        check(
            env.reset(&mut coordigraph::envs::env_rng(0, 0), &mut short)
                .unwrap_err(),
            dim - 1,
        );
        env.reset_with_seed(0).unwrap();
        check(env.step(&vec![0.0; adim], &mut long).unwrap_err(), dim + 3);
        assert_eq!(env.elapsed_steps(), 0, "{name}");
        let (qpos, qvel) = (env.data().qpos().to_vec(), env.data().qvel().to_vec());
        check(
            env.set_state(&qpos, &qvel, &mut short).unwrap_err(),
            dim - 1,
        );

        // A state of the wrong size is the sim layer's Shape error.
        let mut obs = vec![0.0; dim];
        match env.set_state(&qpos[1..], &qvel, &mut obs) {
            Err(EnvError::Sim(SimError::Shape { what: "qpos", .. })) => {}
            other => panic!("{name}: expected a qpos Shape error, got {:?}", other.err()),
        }
    }
}

#[test]
fn unknown_env_names_are_errors_listing_the_known_ones() {
    for name in ["hoper", "Hopper", "centipede_", "centipede_four_legs", ""] {
        match make_env(name, &Value::Null) {
            Err(error @ EnvError::UnknownEnv { .. }) => {
                let text = error.to_string();
                assert!(
                    text.contains(&format!("{name:?}")),
                    "names {name:?}: {text}"
                );
                for known in PAPER_ENVS {
                    assert!(text.contains(known), "lists {known}: {text}");
                }
            }
            Err(other) => panic!("{name:?}: expected UnknownEnv, got {other:?}"),
            Ok(_) => panic!("{name:?} built"),
        }
    }
}

#[test]
fn unknown_config_keys_are_errors_naming_the_key() {
    for name in PAPER_ENVS {
        let message = config_error(name, json!({"max_episode_step": 5}));
        assert!(
            message.contains("unknown field `max_episode_step`"),
            "{name}: {message}"
        );
        assert!(
            message.contains("max_episode_steps"),
            "{name}: the known keys are listed: {message}"
        );
        let message = config_error(name, json!([5]));
        assert!(message.contains("JSON object"), "{name}: {message}");
    }
}

#[test]
fn config_values_of_the_wrong_type_are_errors() {
    for name in PAPER_ENVS {
        let message = config_error(name, json!({"max_episode_steps": "five"}));
        assert!(
            message.contains("invalid type") && message.contains("five"),
            "{name}: {message}"
        );
        let message = config_error(name, json!({"max_episode_steps": -1}));
        assert!(message.contains("-1"), "{name}: {message}");
        // A misspelt key in an otherwise good config is still caught.
        let message = config_error(name, json!({"max_episode_steps": 5, "modle": "x.xml"}));
        assert!(message.contains("modle"), "{name}: {message}");
    }
}

#[test]
fn config_values_of_the_wrong_type_name_the_key() {
    for name in PAPER_ENVS {
        let message = config_error(name, json!({"max_episode_steps": "five"}));
        assert!(message.contains("max_episode_steps"), "{name}: {message}");
        let message = config_error(name, json!({"model": 3}));
        assert!(message.contains("model"), "{name}: {message}");
    }
}

#[test]
fn a_bad_model_file_in_the_config_gives_the_path_or_mujocos_message() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.xml");
    for name in GYM_ENVS.iter().chain(&["centipede_four"]) {
        match make_env(name, &json!({ "model": missing })) {
            Err(EnvError::Sim(SimError::Io { path, .. })) => assert_eq!(path, missing, "{name}"),
            other => panic!("{name}: expected an Io error, got {:?}", other.err()),
        }
    }
    let broken = dir.path().join("broken.xml");
    std::fs::write(
        &broken,
        r#"<mujoco><worldbody><geom size="abc"/></worldbody></mujoco>"#,
    )
    .unwrap();
    let error = make_env("walker2d", &json!({ "model": broken }))
        .err()
        .expect("an error");
    let text = error.to_string();
    assert!(
        matches!(error, EnvError::Sim(SimError::Load { .. }))
            && text.contains("broken.xml")
            && text.contains("problem reading attribute 'size'"),
        "{text}"
    );
}

/// Builds a core over `model` at (`qpos`, `qvel`) with derived quantities, and asks `task` for the outcome.
fn outcome<T: Task>(
    task: &T,
    model: &Arc<Model>,
    qpos: &[f64],
    qvel: &[f64],
    x_velocity: f64,
) -> (RewardTerms, bool) {
    let nu = model.nu();
    let mut core = MujocoCore::new("test", model.clone(), "test".into(), 1, 1, 1000).unwrap();
    core.data.set_state(qpos, qvel).unwrap();
    assert_eq!(core.action.len(), nu);
    task.outcome(&core, x_velocity)
}

/// Whether the state of `qpos0` with `edit` applied to (qpos, qvel) terminates.
fn terminates<T: Task>(
    task: &T,
    model: &Arc<Model>,
    edit: impl Fn(&mut [f64], &mut [f64]),
) -> bool {
    let mut qpos = model.qpos0().to_vec();
    let mut qvel = vec![0.0; model.nv()];
    edit(&mut qpos, &mut qvel);
    outcome(task, model, &qpos, &qvel, 0.0).1
}

#[test]
fn hopper_terminates_by_height_angle_and_state_bounds() {
    let env = hopper(PlanarConfig::hopper()).unwrap();
    let (task, model) = (env.task(), env.data().model().clone());
    assert_eq!(model.qpos0(), &[0.0, 1.25, 0.0, 0.0, 0.0, 0.0]);
    let t = |edit: &dyn Fn(&mut [f64], &mut [f64])| terminates(task, &model, edit);
    assert!(!t(&|_, _| {}), "qpos0 is healthy");
    // height qpos[1] > 0.7
    assert!(t(&|q, _| q[1] = 0.7));
    assert!(t(&|q, _| q[1] = 0.3));
    assert!(!t(&|q, _| q[1] = 0.7 + 1e-9));
    assert!(!t(&|q, _| q[1] = 500.0), "no upper height bound");
    // angle qpos[2] in (-0.2, 0.2)
    for angle in [0.2, -0.2, 0.5, -3.0] {
        assert!(t(&|q, _| q[2] = angle), "angle {angle}");
    }
    for angle in [0.19999, -0.19999] {
        assert!(!t(&|q, _| q[2] = angle), "angle {angle}");
    }
    // every entry of (qpos, qvel)[2..] in (-100, 100): joint positions and all velocities, x and z excluded
    for value in [100.0, -100.0, 1e3] {
        assert!(t(&|q, _| q[3] = value), "thigh at {value}");
        assert!(t(&|q, _| q[5] = value), "foot at {value}");
        for i in 0..6 {
            assert!(t(&|_, v| v[i] = value), "qvel[{i}] = {value}");
        }
    }
    for i in 0..6 {
        assert!(!t(&|_, v| v[i] = 99.99), "qvel[{i}] = 99.99 is healthy");
        assert!(!t(&|_, v| v[i] = -99.99), "qvel[{i}] = -99.99 is healthy");
    }
    assert!(!t(&|q, _| q[0] = 1e6), "x is not bounded");

    // The healthy reward is paid healthy or not (the episode ends instead); forward is weight × velocity.
    let qvel = [0.0; 6];
    let (terms, done) = outcome(task, &model, model.qpos0(), &qvel, 2.5);
    assert!(!done);
    assert_eq!(
        (terms.alive, terms.forward, terms.ctrl_cost),
        (1.0, 2.5, 0.0)
    );
    let mut low = model.qpos0().to_vec();
    low[1] = 0.5;
    let (terms, done) = outcome(task, &model, &low, &qvel, 0.0);
    assert!(done);
    assert_eq!(terms.alive, 1.0);
}

#[test]
fn walker2d_terminates_by_height_and_angle_only() {
    let env = walker2d(PlanarConfig::walker2d()).unwrap();
    let (task, model) = (env.task(), env.data().model().clone());
    let t = |edit: &dyn Fn(&mut [f64], &mut [f64])| terminates(task, &model, edit);
    assert!(!t(&|_, _| {}), "qpos0 is healthy");
    // height in (0.8, 2.0)
    for z in [0.8, 2.0, 0.5, 2.5] {
        assert!(t(&|q, _| q[1] = z), "height {z}");
    }
    for z in [0.8 + 1e-9, 2.0 - 1e-9, 1.5] {
        assert!(!t(&|q, _| q[1] = z), "height {z}");
    }
    // angle in (-1, 1)
    for angle in [1.0, -1.0, 1.5] {
        assert!(t(&|q, _| q[2] = angle), "angle {angle}");
    }
    for angle in [0.999, -0.999] {
        assert!(!t(&|q, _| q[2] = angle), "angle {angle}");
    }
    // No state bound: huge velocities and joint angles are healthy.
    for i in 0..model.nv() {
        assert!(!t(&|_, v| v[i] = 1e3), "qvel[{i}]");
    }
    assert!(!t(&|q, _| q[4] = 500.0));
}

#[test]
fn humanoid_terminates_by_root_height_only() {
    let env = humanoid(HumanoidConfig::default()).unwrap();
    let (task, model) = (env.task(), env.data().model().clone());
    assert_eq!(model.qpos0()[2], 1.4);
    let t = |edit: &dyn Fn(&mut [f64], &mut [f64])| terminates(task, &model, edit);
    assert!(!t(&|_, _| {}), "qpos0 is healthy");
    for z in [1.0, 2.0, 0.5, 3.0] {
        assert!(t(&|q, _| q[2] = z), "root z {z}");
    }
    for z in [1.0 + 1e-9, 2.0 - 1e-9] {
        assert!(!t(&|q, _| q[2] = z), "root z {z}");
    }
    assert!(!t(&|q, _| q[0] = 100.0));
    for i in 0..model.nv() {
        assert!(!t(&|_, v| v[i] = 1e3), "qvel[{i}]");
    }
    let qvel = vec![0.0; model.nv()];
    let (terms, _) = outcome(task, &model, model.qpos0(), &qvel, 2.0);
    assert_eq!(
        (terms.alive, terms.forward, terms.contact_cost),
        (5.0, 2.5, 0.0),
        "healthy 5, forward 1.25 × velocity, contact cost off (v4)"
    );
}

#[test]
fn half_cheetah_never_terminates() {
    let env = half_cheetah(HalfCheetahConfig::default()).unwrap();
    let (task, model) = (env.task(), env.data().model().clone());
    for (i, value) in [(1, -5.0), (1, 10.0), (2, 3.0), (2, -3.0), (5, 100.0)] {
        assert!(
            !terminates(task, &model, |q, _| q[i] = value),
            "qpos[{i}] = {value}"
        );
    }
    assert!(!terminates(task, &model, |_, v| v
        .iter_mut()
        .for_each(|x| *x = 1e3)));
    let qvel = vec![0.0; model.nv()];
    let (terms, _) = outcome(task, &model, model.qpos0(), &qvel, -3.0);
    assert_eq!((terms.alive, terms.forward), (0.0, -3.0));
}

#[test]
fn unhealthy_states_terminate_through_step() {
    // (env, qpos index, value): each state is far enough outside the healthy set that one step does not return.
    let cases = [
        ("hopper", 2, 0.5),
        ("walker2d", 2, 1.5),
        ("humanoid", 2, 3.0),
    ];
    for (name, index, value) in cases {
        let mut env = env(name);
        let model = env.data().model().clone();
        let zero_v = vec![0.0; model.nv()];
        let zero_a = vec![0.0; model.nu()];
        let mut obs = vec![0.0; env.spec().obs_dim];
        env.set_state(model.qpos0(), &zero_v, &mut obs).unwrap();
        let t = env.step(&zero_a, &mut obs).unwrap();
        assert!(!t.terminated, "{name}: healthy at qpos0");
        let mut qpos = model.qpos0().to_vec();
        qpos[index] = value;
        env.set_state(&qpos, &zero_v, &mut obs).unwrap();
        let t = env.step(&zero_a, &mut obs).unwrap();
        assert!(t.terminated && !t.truncated, "{name}: {t:?}");
    }
    let mut env = env("half_cheetah");
    let model = env.data().model().clone();
    let mut qpos = model.qpos0().to_vec();
    qpos[1] = 2.0;
    qpos[2] = 3.0; // upside down, in the air
    let mut obs = vec![0.0; 17];
    env.set_state(&qpos, &[0.0; 9], &mut obs).unwrap();
    for _ in 0..50 {
        assert!(!env.step(&[0.0; 6], &mut obs).unwrap().terminated);
    }
}

/// The x coordinate each gym task measures progress by: root x, or Humanoid's centre of mass.
fn progress_x(name: &str, env: &dyn Env) -> f64 {
    let data = env.data();
    if name == "humanoid" {
        let mass = data.model().body_mass();
        let moment: f64 = mass
            .iter()
            .enumerate()
            .map(|(b, m)| m * data.xipos()[3 * b])
            .sum();
        moment / mass.iter().sum::<f64>()
    } else {
        data.qpos()[0]
    }
}

#[test]
fn rewards_are_the_healthy_reward_plus_forward_minus_control_cost() {
    // name, healthy reward, forward weight, control cost weight
    let cases = [
        ("hopper", 1.0, 1.0, 1e-3),
        ("walker2d", 1.0, 1.0, 1e-3),
        ("half_cheetah", 0.0, 1.0, 0.1),
        ("humanoid", 5.0, 1.25, 0.1),
    ];
    assert_eq!(cases.map(|c| c.0), GYM_ENVS);
    for (name, healthy, forward_weight, ctrl_weight) in cases {
        let mut env = env(name);
        let model = env.data().model().clone();
        let (nu, nv) = (model.nu(), model.nv());
        let mut obs = vec![0.0; env.spec().obs_dim];
        env.set_state(model.qpos0(), &vec![0.0; nv], &mut obs)
            .unwrap();
        let dt = env.spec().dt;
        for step in 0..10 {
            // At rest with zero action first; then a known action, so that the control cost is exercised.
            let action: Vec<f64> = if step == 0 {
                vec![0.0; nu]
            } else {
                (0..nu)
                    .map(|i| 0.3 * env.spec().action_high[i] * (i as f64 - 1.0).signum())
                    .collect()
            };
            let x_before = progress_x(name, env.as_ref());
            let t = env.step(&action, &mut obs).unwrap();
            let velocity = (progress_x(name, env.as_ref()) - x_before) / dt;
            let at = format!("{name} step {step}");
            assert!(
                (t.info.x_velocity - velocity).abs() <= 1e-9 * velocity.abs().max(1.0),
                "{at}: x velocity {} vs {velocity} by hand",
                t.info.x_velocity
            );
            let terms = t.info.terms;
            assert_eq!(terms.alive, healthy, "{at}: healthy reward");
            assert_eq!(terms.forward, forward_weight * t.info.x_velocity, "{at}");
            let sq: f64 = action.iter().map(|a| a * a).sum();
            assert!(
                (terms.ctrl_cost - ctrl_weight * sq).abs() < 1e-15,
                "{at}: control cost {} vs {}",
                terms.ctrl_cost,
                ctrl_weight * sq
            );
            assert_eq!(terms.contact_cost, 0.0, "{at}");
            assert_eq!(
                t.reward,
                terms.total(),
                "{at}: the reward is the terms' total"
            );
            if step == 0 {
                assert_eq!(terms.ctrl_cost, 0.0);
                assert_eq!(
                    t.reward,
                    healthy + forward_weight * velocity,
                    "{at}: at rest"
                );
                assert!(!t.terminated, "{at}");
            }
        }
    }
}

/// Hopper's model with motors strong enough to blow the simulation up on any non-zero control.
fn exploding_hopper(dir: &std::path::Path) -> Box<dyn Env> {
    let xml = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/models/hopper.xml"))
        .unwrap()
        .replace(r#"gear="200""#, r#"gear="1e13""#);
    assert!(xml.contains("1e13"), "the gear was replaced");
    let path = dir.join("exploding_hopper.xml");
    std::fs::write(&path, xml).unwrap();
    let env = make_env("hopper", &json!({ "model": path })).unwrap();
    assert_eq!(env.spec().model_source, path.display().to_string());
    env
}

#[test]
fn an_unstable_step_reports_mujocos_warning() {
    let dir = tempfile::tempdir().unwrap();
    let mut env = exploding_hopper(dir.path());
    let mut obs = env.reset_with_seed(0).unwrap();
    let calm = env.step(&[0.0; 3], &mut obs).unwrap();
    assert_eq!(calm.info.sim_warnings, 0, "zero control is fine");
    let t = env.step(&[1.0; 3], &mut obs).unwrap();
    assert_eq!(t.info.sim_warnings, 1, "{t:?}");
    assert_eq!(
        env.data().warnings().total(),
        0,
        "the step took (read and zeroed) MuJoCo's counters"
    );
    assert!(obs.iter().all(|o| o.is_finite()), "MuJoCo reset the state");
    // A reset clears MuJoCo's counters: the next explosion is reported again.
    env.reset_with_seed(1).unwrap();
    assert_eq!(env.data().warnings().total(), 0);
    let t = env.step(&[1.0; 3], &mut obs).unwrap();
    assert_eq!(t.info.sim_warnings, 1, "{t:?}");
}

#[test]
fn every_unstable_step_in_an_episode_reports_its_warning() {
    let dir = tempfile::tempdir().unwrap();
    let mut env = exploding_hopper(dir.path());
    let mut obs = env.reset_with_seed(0).unwrap();
    for step in 0..5 {
        let t = env.step(&[1.0; 3], &mut obs).unwrap();
        assert!(
            t.info.sim_warnings >= 1,
            "step {step}: the simulation blew up and was reset by MuJoCo, but sim_warnings is {}",
            t.info.sim_warnings
        );
    }
}
