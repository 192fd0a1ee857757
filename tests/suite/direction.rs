//! Target directions of the 3D agents (`direction`, `heading_deg`, `initial_yaw`, `observe_direction`): the
//! forward reward projected on d against a hand computation, reproducible random headings, the observation's d,
//! the turned initial body, snapshots, the defaults' equality with today's tasks, and the planar agents' refusal.

use coordigraph::envs::direction::DirectionState;
use coordigraph::envs::{env_rng, make_env, Env, EnvMaker, SlotSnapshot, VecEnv, VecEnvSnapshot};
use serde::Serialize;
use serde_json::{json, Value};

const THREE_D: [&str; 2] = ["humanoid", "centipede_four"];

/// The horizontal position the task tracks: Humanoid's centre of mass, the Centipede's last torso.
fn tracked_point(name: &str, env: &dyn Env) -> [f64; 2] {
    let data = env.data();
    if name == "humanoid" {
        let mass = data.model().body_mass();
        let total: f64 = mass.iter().sum();
        let moment = |k: usize| -> f64 {
            mass.iter()
                .enumerate()
                .map(|(b, m)| m * data.xipos()[3 * b + k])
                .sum()
        };
        [moment(0) / total, moment(1) / total]
    } else {
        let body = data
            .model()
            .id(coordigraph::sim::ObjectKind::Body, "torso_1")
            .unwrap();
        [data.xpos()[3 * body], data.xpos()[3 * body + 1]]
    }
}

fn action(env: &dyn Env, t: usize) -> Vec<f64> {
    (0..env.spec().action_dim)
        .map(|a| 0.4 * (0.5 * t as f64 + a as f64).sin())
        .collect()
}

#[test]
fn the_forward_reward_is_the_velocity_projected_on_d() {
    for name in THREE_D {
        for heading_deg in [0.0f64, 30.0, 135.0, -100.0] {
            let weight = if name == "humanoid" { 1.25 } else { 1.0 };
            let mut env = make_env(name, &json!({ "heading_deg": heading_deg })).unwrap();
            let mut obs = env.reset_with_seed(3).unwrap();
            let (s, c) = heading_deg.to_radians().sin_cos();
            let d = env.task_direction();
            assert!((d[0] - c).abs() < 1e-15 && (d[1] - s).abs() < 1e-15 && d[2] == 0.0);
            let dt = env.spec().dt;
            for t in 0..20 {
                let before = tracked_point(name, env.as_ref());
                let a = action(env.as_ref(), t);
                let step = env.step(&a, &mut obs).unwrap();
                let after = tracked_point(name, env.as_ref());
                let (vx, vy) = ((after[0] - before[0]) / dt, (after[1] - before[1]) / dt);
                let by_hand = weight * (c * vx + s * vy);
                let at = format!("{name} heading {heading_deg} step {t}");
                assert!(
                    (step.info.terms.forward - by_hand).abs() <= 1e-9 * by_hand.abs().max(1.0),
                    "{at}: forward {} vs {by_hand} by hand",
                    step.info.terms.forward
                );
                assert!(
                    (step.info.x_velocity - vx).abs() <= 1e-9 * vx.abs().max(1.0),
                    "{at}"
                );
                if heading_deg == 0.0 {
                    assert_eq!(step.info.forward_velocity, step.info.x_velocity, "{at}");
                    assert_eq!(
                        step.info.terms.forward,
                        weight * step.info.x_velocity,
                        "{at}"
                    );
                }
                if step.done() {
                    break;
                }
            }
        }
    }
}

/// Everything an episode shows: observations, rewards and flags, bit for bit.
fn trajectory(env: &mut dyn Env, seed: u64, steps: usize) -> Vec<Vec<f64>> {
    let mut obs = env.reset_with_seed(seed).unwrap();
    let mut out = vec![obs.clone()];
    for t in 0..steps {
        let a = action(&*env, t);
        let step = env.step(&a, &mut obs).unwrap();
        let mut row = obs.clone();
        row.extend([
            step.reward,
            f64::from(u8::from(step.terminated)),
            step.info.forward_velocity,
        ]);
        out.push(row);
        if step.done() {
            break;
        }
    }
    out
}

#[test]
fn explicit_defaults_are_todays_task_bit_for_bit() {
    let defaults = json!({
        "direction": "fixed", "heading_deg": 0.0, "initial_yaw": "zero", "observe_direction": null
    });
    for name in THREE_D {
        let mut plain = make_env(name, &Value::Null).unwrap();
        let mut explicit = make_env(name, &defaults).unwrap();
        assert_eq!(plain.spec(), explicit.spec());
        assert!(!plain.spec().observes_direction);
        let (a, b) = (
            trajectory(plain.as_mut(), 11, 40),
            trajectory(explicit.as_mut(), 11, 40),
        );
        assert_eq!(a, b, "{name}");
    }
}

#[test]
fn random_headings_are_drawn_per_episode_from_the_seed_for_any_thread_count() {
    let settings = json!({ "direction": "random", "initial_yaw": "match", "max_episode_steps": 5 });
    for name in THREE_D {
        let plain_dim = make_env(name, &Value::Null).unwrap().spec().obs_dim;
        let maker = EnvMaker::new(name).with_overrides(settings.clone());
        let headings = |seed: u64, threads: usize| {
            let mut envs = VecEnv::new(&maker, 3, seed, threads).unwrap();
            assert!(envs.spec().observes_direction);
            assert_eq!(
                envs.spec().obs_dim,
                plain_dim + 2,
                "{name}: d adds (cos, sin)"
            );
            let mut seen = Vec::new();
            let mut rng = env_rng(seed, 99);
            let mut actions = vec![0.0; 3 * envs.spec().action_dim];
            for _ in 0..12 {
                envs.spec().random_actions(&mut rng, &mut actions);
                envs.step(&actions).unwrap();
                let dim = envs.spec().obs_dim;
                for i in 0..3 {
                    let d = envs.env(i).task_direction();
                    let obs = &envs.observations()[i * dim..(i + 1) * dim];
                    assert_eq!(
                        &obs[dim - 2..],
                        &d[..2],
                        "{name}: the observation ends with d"
                    );
                    seen.push(d[0].atan2(d[1]));
                }
            }
            seen
        };
        let first = headings(4, 1);
        assert_eq!(
            first,
            headings(4, 2),
            "{name}: thread count changed the headings"
        );
        assert_ne!(
            first,
            headings(5, 1),
            "{name}: the seed does not decide the headings"
        );
        let mut distinct = first.clone();
        distinct.sort_by(f64::total_cmp);
        distinct.dedup();
        assert!(
            distinct.len() >= 6,
            "{name}: headings do not change between episodes: {first:?}"
        );
    }
}

#[test]
fn a_matched_initial_yaw_turns_the_body_to_the_heading() {
    let still = json!({ "heading_deg": 90.0, "initial_yaw": "match", "reset_qpos_noise": 0.0,
                        "reset_qvel_noise": 0.0 });
    let mut env = make_env("centipede_four", &still).unwrap();
    let mut obs = env.reset_with_seed(0).unwrap();
    let q = &env.data().qpos()[3..7];
    let h = std::f64::consts::FRAC_1_SQRT_2;
    for (got, want) in q.iter().zip([h, 0.0, 0.0, h]) {
        assert!((got - want).abs() < 1e-12, "root quaternion {q:?}");
    }
    // Facing +y, the body moves as the unturned one does, turned: the turned-sideways check follows its
    // initial facing, so it lives exactly as long, and its root ends where the unturned root ends, turned by 90°.
    let unturned = json!({ "reset_qpos_noise": 0.0, "reset_qvel_noise": 0.0 });
    let mut reference = make_env("centipede_four", &unturned).unwrap();
    let mut reference_obs = reference.reset_with_seed(0).unwrap();
    let run = |env: &mut Box<dyn Env>, obs: &mut Vec<f64>| {
        let mut steps = 0;
        for t in 0..50 {
            let a = action(env.as_ref(), t);
            steps += 1;
            if env.step(&a, obs).unwrap().terminated {
                break;
            }
        }
        steps
    };
    let steps = run(&mut env, &mut obs);
    let reference_steps = run(&mut reference, &mut reference_obs);
    assert_eq!(
        steps, reference_steps,
        "a body turned to its heading lived {steps} steps, the unturned one {reference_steps}"
    );
    let (p, r) = (&env.data().qpos()[..3], &reference.data().qpos()[..3]);
    for (got, want) in p.iter().zip([-r[1], r[0], r[2]]) {
        assert!(
            (got - want).abs() < 1e-9,
            "turned root {p:?}, unturned {r:?}"
        );
    }

    // With the default `zero`, the body starts facing +x whatever the heading.
    let mut env = make_env(
        "humanoid",
        &json!({ "heading_deg": 90.0, "reset_noise_scale": 0.0 }),
    )
    .unwrap();
    env.reset_with_seed(0).unwrap();
    assert_eq!(&env.data().qpos()[3..7], &[1.0, 0.0, 0.0, 0.0]);
    let mut env = make_env(
        "humanoid",
        &json!({ "heading_deg": 90.0, "initial_yaw": "match", "reset_noise_scale": 0.0 }),
    )
    .unwrap();
    env.reset_with_seed(0).unwrap();
    let q = &env.data().qpos()[3..7];
    assert!(
        (q[0] - h).abs() < 1e-12 && (q[3] - h).abs() < 1e-12,
        "{q:?}"
    );
}

#[derive(Serialize)]
struct SnapshotBeforeDirections<'a> {
    env_name: &'a str,
    slots: &'a [SlotSnapshot],
}

#[test]
fn snapshots_keep_the_heading_and_read_the_old_format() {
    let maker = EnvMaker::new("centipede_four")
        .with_overrides(json!({ "direction": "random", "initial_yaw": "random" }));
    let mut envs = VecEnv::new(&maker, 2, 8, 1).unwrap();
    let mut actions = vec![0.1; 2 * envs.spec().action_dim];
    for _ in 0..3 {
        envs.step(&actions).unwrap();
    }
    let bytes = bincode::serialize(&envs.snapshot()).unwrap();
    let snapshot: VecEnvSnapshot = bincode::deserialize(&bytes).unwrap();
    assert_eq!(snapshot, envs.snapshot());
    let mut copy = VecEnv::new(&maker, 2, 99, 1).unwrap();
    copy.restore(&snapshot).unwrap();
    for i in 0..2 {
        assert_eq!(copy.env(i).task_direction(), envs.env(i).task_direction());
        assert_eq!(copy.env(i).snapshot(), envs.env(i).snapshot());
    }
    actions.iter_mut().for_each(|a| *a = -0.2);
    for _ in 0..30 {
        envs.step(&actions).unwrap();
        copy.step(&actions).unwrap();
        assert_eq!(copy.observations(), envs.observations());
    }

    // A snapshot written before directions existed (slots only) still reads, with no direction state.
    let old = envs.snapshot();
    let bytes = bincode::serialize(&SnapshotBeforeDirections {
        env_name: &old.env_name,
        slots: &old.slots,
    })
    .unwrap();
    let read: VecEnvSnapshot = bincode::deserialize(&bytes).unwrap();
    assert!(read.slots.iter().all(|s| s.env.direction.is_none()));
    assert!(old.slots.iter().all(|s| matches!(
        s.env.direction,
        Some(DirectionState { heading, yaw }) if heading.is_finite() && yaw.is_finite()
    )));
}

#[test]
fn planar_agents_refuse_direction_settings_and_say_why() {
    for name in ["hopper", "walker2d", "half_cheetah"] {
        for key in [
            "direction",
            "heading_deg",
            "initial_yaw",
            "observe_direction",
        ] {
            let error = make_env(name, &json!({ key: Value::Null }))
                .err()
                .expect("an error");
            let text = error.to_string();
            assert!(
                text.contains(name) && text.contains(key) && text.contains("planar"),
                "{text}"
            );
        }
    }
}

#[test]
fn bad_direction_settings_are_named() {
    for (settings, needle) in [
        (json!({ "direction": "sideways" }), "direction"),
        (json!({ "initial_yaw": 3 }), "initial_yaw"),
        (json!({ "heading_deg": "north" }), "heading_deg"),
    ] {
        for name in THREE_D {
            let text = make_env(name, &settings)
                .err()
                .expect("an error")
                .to_string();
            assert!(text.contains(needle), "{name} {settings}: {text}");
        }
    }
}
