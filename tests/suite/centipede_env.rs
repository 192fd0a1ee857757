//! CentipedeN-v1: parity with the reference trajectories, hand-built healthy and unhealthy states, the reward at
//! rest, the observation layout, action errors, resets and config checks.

use crate::common;

use common::{assert_close, parity_fixture, replay_fixture, repo_path};
use coordigraph::envs::centipede::{CentipedeConfig, CentipedeEnv};
use coordigraph::envs::{Env, EnvError};
use coordigraph::sim::ObjectKind;

const TOL: f64 = 1e-6;

fn env(legs: usize) -> CentipedeEnv {
    CentipedeEnv::new(legs, CentipedeConfig::default()).expect("build centipede")
}

fn obs_buffer(env: &CentipedeEnv) -> Vec<f64> {
    vec![0.0; env.spec().obs_dim]
}

/// Replays every case of `tests/fixtures/parity/<fixture>.json`: the initial observation, then per step the
/// observation, reward, each reward term and the termination flag, then the final state, all to `TOL`. Returns
/// the largest absolute differences seen in (observations and states, rewards and terms).
fn replay(env: &mut CentipedeEnv, fixture: &str) -> (f64, f64) {
    let doc = parity_fixture(fixture);
    let spec = env.spec().clone();
    assert_eq!(
        spec.obs_dim as u64,
        doc["obs_dim"].as_u64().unwrap(),
        "obs_dim"
    );
    assert_eq!(spec.action_dim as u64, doc["nu"].as_u64().unwrap(), "nu");
    assert_eq!(
        spec.frame_skip as u64,
        doc["frame_skip"].as_u64().unwrap(),
        "frame_skip"
    );
    assert_eq!(spec.dt, doc["dt"].as_f64().unwrap(), "dt");
    let track = doc["track_body"].as_str().unwrap();
    assert_eq!(
        env.data().model().name(ObjectKind::Body, env.track_body()),
        Some(track)
    );

    let mut terms =
        |at: &str, case: &serde_json::Value, t: usize, tr: &coordigraph::envs::Transition| {
            for (key, got) in [
                ("forward", tr.info.terms.forward),
                ("ctrl_cost", tr.info.terms.ctrl_cost),
                ("contact_cost", tr.info.terms.contact_cost),
            ] {
                assert_close(
                    &format!("{at} {key}"),
                    &[got],
                    &[case[key][t].as_f64().unwrap()],
                    TOL,
                );
            }
            assert_eq!(tr.info.terms.alive, 1.0, "{at} alive");
        };
    let diffs = replay_fixture(env, &doc, TOL, &|_, _| 0.0, &mut terms);
    (diffs.state, diffs.reward)
}

#[test]
fn four_matches_the_reference() {
    let (state, reward) = replay(&mut env(4), "centipede_four");
    eprintln!("centipede_four: largest difference in obs/state {state:e}, in rewards {reward:e}");
    // Same library, same model, same call sequence: the simulation itself matches bit for bit; only the order
    // in which the reward terms are summed differs.
    assert_eq!(
        state, 0.0,
        "centipede_four: observations and states are bit-identical"
    );
}

#[test]
fn six_matches_the_reference() {
    let (state, reward) = replay(&mut env(6), "centipede_six");
    eprintln!("centipede_six: largest difference in obs/state {state:e}, in rewards {reward:e}");
    // Same library, same model, same call sequence: the simulation itself matches bit for bit; only the order
    // in which the reward terms are summed differs.
    assert_eq!(
        state, 0.0,
        "centipede_six: observations and states are bit-identical"
    );
}

#[test]
fn ten_matches_the_reference() {
    let (state, reward) = replay(&mut env(10), "centipede_ten");
    eprintln!("centipede_ten: largest difference in obs/state {state:e}, in rewards {reward:e}");
    // Same library, same model, same call sequence: the simulation itself matches bit for bit; only the order
    // in which the reward terms are summed differs.
    assert_eq!(
        state, 0.0,
        "centipede_ten: observations and states are bit-identical"
    );
}

/// A model given by path (the `model` setting) replays the reference too. The file is ours, copied under
/// NerveNet's name; `tests/suite/models.rs` shows that it compiles to NerveNet's own file.
#[test]
fn a_model_file_given_by_path_matches_the_reference_too() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("CentipedeFour.xml");
    std::fs::copy(repo_path("models/centipede_four.xml"), &path).unwrap();
    let config = CentipedeConfig {
        model: Some(path),
        ..CentipedeConfig::default()
    };
    let mut env = CentipedeEnv::new(4, config).unwrap();
    assert!(
        env.spec().model_source.ends_with("CentipedeFour.xml"),
        "{}",
        env.spec().model_source
    );
    replay(&mut env, "centipede_four");
}

#[test]
fn specs_name_the_model_and_sizes() {
    for (legs, name, source, obs_dim) in [
        (
            4,
            "centipede_four",
            "models/centipede_four.xml",
            15 + 16 + 6 * 11,
        ),
        (
            6,
            "centipede_six",
            "models/centipede_six.xml",
            21 + 22 + 6 * 16,
        ),
        (
            10,
            "centipede_ten",
            "models/centipede_ten.xml",
            33 + 34 + 6 * 26,
        ),
        (
            8,
            "centipede_8",
            "generated: centipede --legs 8",
            27 + 28 + 6 * 21,
        ),
    ] {
        let env = env(legs);
        let spec = env.spec();
        assert_eq!(
            (spec.name.as_str(), spec.model_source.as_str(), spec.obs_dim),
            (name, source, obs_dim)
        );
        assert_eq!(spec.frame_skip, 5);
        assert_eq!(spec.dt, 0.05);
        assert_eq!(spec.max_episode_steps, 1000);
        assert_eq!(spec.action_low, vec![-1.0; spec.action_dim]);
        assert_eq!(spec.action_high, vec![1.0; spec.action_dim]);
        assert_eq!(env.segments(), legs / 2);
        assert!(
            source.starts_with("generated") || repo_path(source).is_file(),
            "{source} exists"
        );
    }
}

#[test]
fn observation_is_qpos_qvel_and_clipped_contact_forces() {
    let mut env = env(4);
    let mut obs = obs_buffer(&env);
    // Let it land so that the contact forces are non-zero and some exceed the clip.
    let zero = vec![0.0; env.spec().action_dim];
    for _ in 0..30 {
        env.step(&zero, &mut obs).unwrap();
    }
    let data = env.data();
    let (nq, nv) = (data.qpos().len(), data.qvel().len());
    assert_eq!(obs.len(), (nq - 2) + nv + data.cfrc_ext().len());
    assert_eq!(&obs[..nq - 2], &data.qpos()[2..], "qpos without x and y");
    assert_eq!(&obs[nq - 2..nq - 2 + nv], data.qvel(), "qvel");
    let forces = &obs[nq - 2 + nv..];
    let clipped: Vec<f64> = data.cfrc_ext().iter().map(|f| f.clamp(-1.0, 1.0)).collect();
    assert_eq!(forces, clipped.as_slice(), "cfrc_ext clipped to ±1");
    assert!(
        data.cfrc_ext().iter().any(|f| f.abs() > 1.0),
        "some contact force exceeds the clip"
    );
    assert!(
        forces[..6].iter().all(|&f| f == 0.0),
        "the world body's row is there and zero"
    );
}

/// The start pose: qpos0 with every ankle at 60 degrees, at rest.
fn start_pose(env: &CentipedeEnv) -> (Vec<f64>, Vec<f64>) {
    (env.init_qpos().to_vec(), vec![0.0; env.data().qvel().len()])
}

/// The root's orientation as a yaw of `degrees` about z.
fn set_yaw(qpos: &mut [f64], degrees: f64) {
    let half = degrees.to_radians() / 2.0;
    qpos[3..7].copy_from_slice(&[half.cos(), 0.0, 0.0, half.sin()]);
}

fn healthy_after_set(env: &mut CentipedeEnv, qpos: &[f64], qvel: &[f64]) -> bool {
    let mut obs = obs_buffer(env);
    env.set_state(qpos, qvel, &mut obs).unwrap();
    env.is_healthy()
}

#[test]
fn start_pose_is_where_the_generator_puts_the_torsos() {
    let mut env = env(6);
    let (qpos, qvel) = start_pose(&env);
    for &adr in env.ankle_qpos() {
        assert_eq!(qpos[adr], 60f64.to_radians());
    }
    assert!(healthy_after_set(&mut env, &qpos, &qvel));
    let xpos = env.data().geom_xpos();
    for (k, &g) in env.torso_geoms().iter().enumerate() {
        let centre = &xpos[3 * g..3 * g + 3];
        assert_close(
            &format!("torso {k} centre"),
            centre,
            &[0.5 * k as f64, 0.0, 0.75],
            1e-12,
        );
    }
}

#[test]
fn heights_outside_the_range_are_unhealthy() {
    for legs in [4, 10] {
        let mut env = env(legs);
        let (mut qpos, qvel) = start_pose(&env);
        for (z, healthy) in [
            (0.30, false),
            (0.34, false),
            (0.36, true),
            (0.75, true),
            (1.14, true),
            (1.2, false),
        ] {
            qpos[2] = z;
            assert_eq!(
                healthy_after_set(&mut env, &qpos, &qvel),
                healthy,
                "{legs} legs, root at z = {z}"
            );
        }
        // Pitching the root by 30° about y (nose down) puts torso k 0.5·k·sin 30° = 0.25·k below the first one:
        // 0.5 for Four's torso_1 (healthy), 0 for Ten's torso_4 (too low).
        qpos[2] = 0.75;
        let half = 30f64.to_radians() / 2.0;
        qpos[3..7].copy_from_slice(&[half.cos(), 0.0, half.sin(), 0.0]);
        assert_eq!(
            healthy_after_set(&mut env, &qpos, &qvel),
            legs == 4,
            "{legs} legs pitched down 30 degrees"
        );
    }
}

#[test]
fn a_turned_body_is_unhealthy() {
    // With the root yawed by ψ, consecutive torso centres are 0.5·sin ψ apart in y: 0.433 at 60°, 0.470 at 70°.
    let mut env = env(4);
    let (mut qpos, qvel) = start_pose(&env);
    for (yaw, healthy) in [
        (0.0, true),
        (60.0, true),
        (-60.0, true),
        (70.0, false),
        (-70.0, false),
        (90.0, false),
    ] {
        set_yaw(&mut qpos, yaw);
        assert_eq!(
            healthy_after_set(&mut env, &qpos, &qvel),
            healthy,
            "yaw {yaw}"
        );
    }
    // A bend between segments counts as well: body_1 at its 20° limit on top of a 55° yaw gives
    // 0.25·sin 55° + 0.25·sin 75° = 0.446 (healthy); with 58° it is 0.451.
    let body_1 = env.data().model().id(ObjectKind::Joint, "body_1").unwrap();
    let adr = env.data().model().jnt_qposadr()[body_1] as usize;
    qpos[adr] = 20f64.to_radians();
    set_yaw(&mut qpos, 55.0);
    assert!(
        healthy_after_set(&mut env, &qpos, &qvel),
        "yaw 55 + bend 20"
    );
    set_yaw(&mut qpos, 58.0);
    assert!(
        !healthy_after_set(&mut env, &qpos, &qvel),
        "yaw 58 + bend 20"
    );
}

#[test]
fn a_non_finite_state_is_unhealthy() {
    let mut env = env(4);
    let (qpos, mut qvel) = start_pose(&env);
    qvel[7] = f64::NAN;
    assert!(!healthy_after_set(&mut env, &qpos, &qvel));
}

#[test]
fn unhealthy_states_terminate_the_step_and_healthy_ones_do_not() {
    let mut env = env(4);
    let zero = vec![0.0; env.spec().action_dim];
    let mut obs = obs_buffer(&env);
    let (start, qvel) = start_pose(&env);
    // Upside down (rolled 180° about x), the sphere rests on the floor with the legs in the air; at the root's
    // normal height the feet would be below the floor and the contacts would throw the body up.
    let mut too_low = start.clone();
    too_low[2] = 0.3;
    too_low[3..7].copy_from_slice(&[0.0, 1.0, 0.0, 0.0]);
    let mut too_high = start.clone();
    // A body at rest falls 0.5·9.81·0.05² = 0.012 in one step: still above 1.15.
    too_high[2] = 1.3;
    let mut turned = start.clone();
    set_yaw(&mut turned, 80.0);
    for (what, qpos) in [
        ("too low", &too_low),
        ("too high", &too_high),
        ("turned", &turned),
    ] {
        env.set_state(qpos, &qvel, &mut obs).unwrap();
        let tr = env.step(&zero, &mut obs).unwrap();
        assert!(tr.terminated && !tr.truncated, "{what}: {tr:?}");
        assert_eq!(
            tr.info.terms.alive, 1.0,
            "{what}: the alive reward is paid on the terminating step"
        );
    }
    // Standing still from the start pose: it drops onto its feet and stays up.
    env.set_state(&start, &qvel, &mut obs).unwrap();
    for t in 0..100 {
        let tr = env.step(&zero, &mut obs).unwrap();
        assert!(
            !tr.terminated,
            "zero action from the start pose terminated at step {t}"
        );
    }
}

#[test]
fn reward_at_rest_is_one_minus_the_contact_cost() {
    let mut env = env(4);
    let zero = vec![0.0; env.spec().action_dim];
    let mut obs = obs_buffer(&env);
    let (qpos, qvel) = start_pose(&env);
    env.set_state(&qpos, &qvel, &mut obs).unwrap();
    // In the air, symmetric about the xz plane and at rest: no contact, no forward motion, no control.
    let tr = env.step(&zero, &mut obs).unwrap();
    assert_eq!(tr.info.terms.ctrl_cost, 0.0);
    assert_eq!(tr.info.terms.contact_cost, 0.0);
    assert!(
        tr.info.terms.forward.abs() < 1e-9,
        "forward {}",
        tr.info.terms.forward
    );
    assert!((tr.reward - 1.0).abs() < 1e-9, "reward {}", tr.reward);
    // Settled on the floor: forward velocity vanishes, the contact cost is what remains.
    let mut last = tr;
    for _ in 0..200 {
        last = env.step(&zero, &mut obs).unwrap();
    }
    let terms = last.info.terms;
    assert!(
        terms.contact_cost > 0.0,
        "standing on the floor has contact forces"
    );
    assert_eq!(terms.ctrl_cost, 0.0);
    assert!(
        terms.forward.abs() < 1e-4,
        "settled, forward {}",
        terms.forward
    );
    assert!(
        (last.reward - (1.0 - terms.contact_cost)).abs() < 1e-4,
        "{last:?}"
    );
    assert_close(
        "reward",
        &[last.reward],
        &[terms.forward + 1.0 - terms.contact_cost],
        1e-15,
    );
    // The contact cost is 0.5e-3 · (4 / 4) · Σ clip(cfrc_ext, ±1)².
    let sum: f64 = env
        .data()
        .cfrc_ext()
        .iter()
        .map(|f| f.clamp(-1.0, 1.0).powi(2))
        .sum();
    assert_close(
        "contact cost",
        &[terms.contact_cost],
        &[0.5e-3 * sum],
        1e-15,
    );
}

#[test]
fn cost_weights_scale_with_four_over_the_leg_count() {
    for legs in [4, 6, 10] {
        let mut env = env(legs);
        let mut obs = obs_buffer(&env);
        let action: Vec<f64> = (0..env.spec().action_dim)
            .map(|i| if i % 2 == 0 { 0.5 } else { -2.0 })
            .collect();
        let tr = env.step(&action, &mut obs).unwrap();
        // The applied action is clipped to ±1 before its cost is taken.
        let sq: f64 = action.iter().map(|a| a.clamp(-1.0, 1.0).powi(2)).sum();
        assert_close(
            &format!("{legs} legs ctrl cost"),
            &[tr.info.terms.ctrl_cost],
            &[0.5 * 4.0 / legs as f64 * sq],
            1e-15,
        );
        assert_close(
            &format!("{legs} legs total"),
            &[tr.reward],
            &[tr.info.terms.total()],
            0.0,
        );
    }
}

#[test]
fn bad_actions_are_errors_naming_the_problem() {
    let mut env = env(4);
    let mut obs = obs_buffer(&env);
    let mut action = vec![0.0; 10];
    action[3] = f64::NAN;
    let error = env.step(&action, &mut obs).unwrap_err();
    assert!(
        matches!(error, EnvError::NonFiniteAction { index: 3, .. }),
        "{error:?}"
    );
    let text = error.to_string();
    assert!(
        text.contains('3') && text.contains("NaN") && text.contains("finite"),
        "{text}"
    );

    let error = env.step(&[0.0; 9], &mut obs).unwrap_err();
    assert!(
        matches!(
            error,
            EnvError::ActionLength {
                expected: 10,
                got: 9,
                ..
            }
        ),
        "{error:?}"
    );
    let text = error.to_string();
    assert!(
        text.contains("centipede_four") && text.contains("10") && text.contains('9'),
        "{text}"
    );

    let mut short = vec![0.0; 5];
    let error = env.step(&[0.0; 10], &mut short).unwrap_err();
    assert!(
        matches!(
            error,
            EnvError::ObservationLength {
                expected: 97,
                got: 5,
                ..
            }
        ),
        "{error:?}"
    );
    assert_eq!(
        env.elapsed_steps(),
        0,
        "rejected steps do not advance the episode"
    );
}

#[test]
fn resets_are_deterministic_healthy_and_inside_the_joint_ranges() {
    let mut env = env(6);
    let a = env.reset_with_seed(7).unwrap();
    let a_state = (env.data().qpos().to_vec(), env.data().qvel().to_vec());
    let b = env.reset_with_seed(7).unwrap();
    assert_eq!(a, b, "same seed, same start");
    assert_eq!(
        (env.data().qpos().to_vec(), env.data().qvel().to_vec()),
        a_state
    );
    let c = env.reset_with_seed(8).unwrap();
    assert_ne!(a, c, "another seed, another start");

    let model = env.data().model().clone();
    let ankles: Vec<usize> = (0..6)
        .map(|i| model.id(ObjectKind::Joint, &format!("ankle_{i}")).unwrap())
        .collect();
    let init = env.init_qpos().to_vec();
    for seed in 0..50 {
        env.reset_with_seed(seed).unwrap();
        assert!(env.is_healthy(), "seed {seed}");
        assert!(
            (1..=100).contains(&env.reset_attempts()),
            "seed {seed}: {} attempts",
            env.reset_attempts()
        );
        assert_eq!(env.elapsed_steps(), 0);
        let qpos = env.data().qpos();
        let norm = qpos[3..7].iter().map(|c| c * c).sum::<f64>().sqrt();
        assert!(
            (norm - 1.0).abs() < 1e-12,
            "seed {seed}: root quaternion norm {norm}"
        );
        for &j in &ankles {
            let (adr, range) = (
                model.jnt_qposadr()[j] as usize,
                &model.jnt_range()[2 * j..2 * j + 2],
            );
            assert!(
                range[0] <= qpos[adr] && qpos[adr] <= range[1],
                "seed {seed}: ankle {j} at {}",
                qpos[adr]
            );
            assert!(
                (qpos[adr] - init[adr]).abs() <= 0.1,
                "seed {seed}: ankle noise within ±0.1"
            );
        }
        // Non-quaternion entries stay within ±0.1 of the start pose.
        for (i, (q, q0)) in qpos
            .iter()
            .zip(&init)
            .enumerate()
            .filter(|(i, _)| !(3..7).contains(i))
        {
            assert!(
                (q - q0).abs() <= 0.1,
                "seed {seed}: qpos[{i}] = {q}, start {q0}"
            );
        }
        assert!(
            env.data().qvel().iter().any(|v| *v != 0.0),
            "seed {seed}: velocities are drawn"
        );
    }
}

#[test]
fn a_reset_that_finds_no_healthy_state_fails() {
    let config = CentipedeConfig {
        healthy_z_range: [2.0, 3.0],
        max_reset_attempts: 7,
        ..CentipedeConfig::default()
    };
    let mut env = CentipedeEnv::new(4, config).unwrap();
    let error = env.reset_with_seed(0).unwrap_err();
    assert!(
        matches!(error, EnvError::ResetFailed { attempts: 7, .. }),
        "{error:?}"
    );
    assert!(error.to_string().contains("centipede_four"), "{error}");
}

#[test]
fn episodes_are_truncated_at_the_step_limit() {
    let config = CentipedeConfig {
        max_episode_steps: 3,
        ..CentipedeConfig::default()
    };
    let mut env = CentipedeEnv::new(4, config).unwrap();
    let mut obs = env.reset_with_seed(1).unwrap();
    let zero = vec![0.0; 10];
    let flags: Vec<bool> = (0..3)
        .map(|_| env.step(&zero, &mut obs).unwrap().truncated)
        .collect();
    assert_eq!(flags, [false, false, true]);
    assert_eq!(env.elapsed_steps(), 3);
}

#[test]
fn configs_are_checked() {
    let parsed: CentipedeConfig = serde_json::from_str(r#"{"ankle_init_deg": 45.0}"#).unwrap();
    assert_eq!(
        parsed,
        CentipedeConfig {
            ankle_init_deg: 45.0,
            ..CentipedeConfig::default()
        }
    );
    let unknown = serde_json::from_str::<CentipedeConfig>(r#"{"ankle_init": 45.0}"#).unwrap_err();
    assert!(unknown.to_string().contains("ankle_init"), "{unknown}");

    let config_error = |legs: usize, config: CentipedeConfig| match CentipedeEnv::new(legs, config)
    {
        Err(EnvError::Config { message, .. }) => message,
        Err(other) => panic!("expected a config error, got {other:?}"),
        Ok(_) => panic!("expected a config error"),
    };
    let message = config_error(
        4,
        CentipedeConfig {
            ankle_init_deg: 10.0,
            ..CentipedeConfig::default()
        },
    );
    assert!(
        message.contains("ankle_init_deg") && message.contains("30.0..100.0"),
        "{message}"
    );
    let message = config_error(
        4,
        CentipedeConfig {
            max_reset_attempts: 0,
            ..CentipedeConfig::default()
        },
    );
    assert!(message.contains("max_reset_attempts"), "{message}");
    let message = config_error(
        4,
        CentipedeConfig {
            healthy_z_range: [1.0, 0.5],
            ..CentipedeConfig::default()
        },
    );
    assert!(message.contains("healthy_z_range"), "{message}");
    let message = config_error(
        4,
        CentipedeConfig {
            reset_qpos_noise: -0.1,
            ..CentipedeConfig::default()
        },
    );
    assert!(message.contains("reset_qpos_noise"), "{message}");
    let message = config_error(5, CentipedeConfig::default());
    assert!(message.contains("even"), "{message}");
    let message = config_error(0, CentipedeConfig::default());
    assert!(message.contains("at least"), "{message}");
}

#[test]
fn a_user_model_without_centipede_parts_is_rejected() {
    let config = CentipedeConfig {
        model: Some(repo_path("models/hopper.xml")),
        ..CentipedeConfig::default()
    };
    match CentipedeEnv::new(4, config) {
        Err(EnvError::Model { message, .. }) => assert!(message.contains("free root"), "{message}"),
        other => panic!("expected a model error, got {:?}", other.err()),
    }
    // CentipedeFour's file has no third segment or fifth ankle.
    let config = CentipedeConfig {
        model: Some(repo_path("models/centipede_four.xml")),
        ..CentipedeConfig::default()
    };
    match CentipedeEnv::new(6, config) {
        Err(EnvError::Model { message, .. }) => {
            assert!(message.contains("torsoGeom_2"), "{message}")
        }
        other => panic!("expected a model error, got {:?}", other.err()),
    }
}
