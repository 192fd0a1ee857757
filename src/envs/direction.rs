//! Target directions for the 3D agents (Humanoid and the Centipedes): the heading an episode is rewarded for
//! moving along, how the body starts turned, and whether the flat observation shows the heading.
//!
//! Settings (keys of `env.settings`):
//! - `direction`: `fixed` (default: `heading_deg` every episode) or `random` (a heading drawn uniformly on the
//!   circle at every reset, from the environment's own RNG stream);
//! - `heading_deg`: the heading when fixed, in degrees from +x towards +y (0 = +x, today's task); also the
//!   heading of a `random` environment before its first reset;
//! - `initial_yaw`: `zero` (default: the body starts facing +x, as today), `match` (turned to the heading) or
//!   `random` (uniform on the circle, independent of the heading);
//! - `observe_direction`: whether the flat observation ends with d = (cos, sin) of the heading; default: when
//!   `direction` is `random`. Graph observers always see d as the global vector d.
//!
//! With the defaults every task is today's bit for bit: no RNG draw is added and the forward velocity is the x
//! velocity itself.

use std::f64::consts::TAU;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::error::{EnvError, EnvResult};
use super::spec::EnvRng;

/// The task direction of tasks without one: +x.
pub const DEFAULT_DIRECTION: [f64; 3] = [1.0, 0.0, 0.0];

/// The setting keys of this module, which planar agents reject.
pub const DIRECTION_KEYS: [&str; 4] = [
    "direction",
    "heading_deg",
    "initial_yaw",
    "observe_direction",
];

/// Where an episode's heading comes from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DirectionMode {
    /// `heading_deg` in every episode.
    #[default]
    Fixed,
    /// A new heading per episode, uniform on the circle.
    Random,
}

/// How the body is turned about the vertical through its root at a reset.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitialYaw {
    /// Not turned: facing +x, as in the original tasks.
    #[default]
    Zero,
    /// Turned to the episode's heading.
    Match,
    /// Turned by an angle uniform on the circle.
    Random,
}

/// The direction settings as the 3D agents' configs hold them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DirectionSettings {
    pub direction: DirectionMode,
    pub heading_deg: f64,
    pub initial_yaw: InitialYaw,
    pub observe_direction: Option<bool>,
}

/// What a snapshot keeps of a task direction: the episode's heading and initial yaw (radians).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DirectionState {
    pub heading: f64,
    pub yaw: f64,
}

/// The direction of a running task: its settings and the current episode's heading and initial yaw.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskDirection {
    mode: DirectionMode,
    initial_yaw: InitialYaw,
    observe: bool,
    fixed_heading: f64,
    heading: f64,
    cos_sin: [f64; 2],
    yaw: f64,
    yaw_cos_sin: [f64; 2],
}

impl TaskDirection {
    /// Checks the settings of environment `env` and starts at `heading_deg` (the yaw its `initial_yaw` gives).
    pub fn new(env: &str, settings: &DirectionSettings) -> EnvResult<TaskDirection> {
        if !settings.heading_deg.is_finite() {
            return Err(EnvError::Config {
                env: env.to_string(),
                message: format!(
                    "heading_deg must be a finite number of degrees, got {}",
                    settings.heading_deg
                ),
            });
        }
        let heading = settings.heading_deg.to_radians();
        let mut direction = TaskDirection {
            mode: settings.direction,
            initial_yaw: settings.initial_yaw,
            observe: settings
                .observe_direction
                .unwrap_or(settings.direction == DirectionMode::Random),
            fixed_heading: heading,
            heading: 0.0,
            cos_sin: [1.0, 0.0],
            yaw: 0.0,
            yaw_cos_sin: [1.0, 0.0],
        };
        direction.set_heading(heading);
        let yaw = match settings.initial_yaw {
            InitialYaw::Match => heading,
            InitialYaw::Zero | InitialYaw::Random => 0.0,
        };
        direction.set_yaw(yaw);
        Ok(direction)
    }

    /// Whether the flat observation ends with (cos, sin) of the heading.
    pub fn observed(&self) -> bool {
        self.observe
    }

    /// Entries the flat observation gains: 2 when observed, else 0.
    pub fn obs_extra(&self) -> usize {
        if self.observe {
            2
        } else {
            0
        }
    }

    /// The current heading in radians.
    pub fn heading(&self) -> f64 {
        self.heading
    }

    /// The current episode's initial yaw in radians.
    pub fn yaw(&self) -> f64 {
        self.yaw
    }

    /// The unit task direction d = (cos, sin, 0) of the heading.
    pub fn vector(&self) -> [f64; 3] {
        [self.cos_sin[0], self.cos_sin[1], 0.0]
    }

    fn set_heading(&mut self, heading: f64) {
        self.heading = heading;
        // Exactly (1, 0) at heading 0, so the default task's projections are its x velocity.
        let (s, c) = heading.sin_cos();
        self.cos_sin = [c, s];
    }

    fn set_yaw(&mut self, yaw: f64) {
        self.yaw = yaw;
        let (s, c) = yaw.sin_cos();
        self.yaw_cos_sin = [c, s];
    }

    /// Starts an episode: draws the heading (when random), then the initial yaw (when random), from `rng`; with
    /// `fixed` and `zero` nothing is drawn. Returns the yaw to turn the initial state by, `None` for no turn.
    pub fn start_episode(&mut self, rng: &mut EnvRng) -> Option<f64> {
        let heading = match self.mode {
            DirectionMode::Fixed => self.fixed_heading,
            DirectionMode::Random => rng.random_range(0.0..TAU),
        };
        self.set_heading(heading);
        let yaw = match self.initial_yaw {
            InitialYaw::Zero => 0.0,
            InitialYaw::Match => heading,
            InitialYaw::Random => rng.random_range(0.0..TAU),
        };
        self.set_yaw(yaw);
        (self.initial_yaw != InitialYaw::Zero).then_some(yaw)
    }

    /// The velocity `v` (x, y) projected on d. At heading 0 this is `v[0]` itself, bit for bit.
    pub fn project(&self, v: [f64; 2]) -> f64 {
        if self.heading == 0.0 {
            v[0]
        } else {
            self.cos_sin[0] * v[0] + self.cos_sin[1] * v[1]
        }
    }

    /// The horizontal offset `(dx, dy)` across the body's initial facing (its y coordinate in the frame turned
    /// by the initial yaw): `dy` itself when the body started unturned.
    pub fn across_initial_facing(&self, offset: [f64; 2]) -> f64 {
        if self.yaw == 0.0 {
            offset[1]
        } else {
            -self.yaw_cos_sin[1] * offset[0] + self.yaw_cos_sin[0] * offset[1]
        }
    }

    /// Writes (cos, sin) of the heading into `out` (2 entries) when observed.
    pub fn write_observation(&self, out: &mut [f64]) {
        if self.observe {
            out.copy_from_slice(&self.cos_sin);
        }
    }

    pub fn state(&self) -> DirectionState {
        DirectionState {
            heading: self.heading,
            yaw: self.yaw,
        }
    }

    pub fn restore(&mut self, state: DirectionState) {
        self.set_heading(state.heading);
        self.set_yaw(state.yaw);
    }
}

/// Turns a state about the vertical through the root of its free joint (qpos address `qpos_adr`, dof address
/// `dof_adr`) by `yaw` radians: the root position stays, its orientation is turned (`q_z(yaw) ⊗ q`, using the
/// quaternion as it is, normalised or not), the linear velocity (world frame) is turned, and the angular velocity
/// (body frame) and every other joint are unchanged.
pub fn turn_free_root(
    qpos: &mut [f64],
    qvel: &mut [f64],
    qpos_adr: usize,
    dof_adr: usize,
    yaw: f64,
) {
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
    let q = &mut qpos[qpos_adr + 3..qpos_adr + 7];
    let turned = turn.quaternion() * Quaternion::new(q[0], q[1], q[2], q[3]);
    q.copy_from_slice(&[turned.w, turned.i, turned.j, turned.k]);
    let v = &mut qvel[dof_adr..dof_adr + 3];
    let turned = turn * Vector3::new(v[0], v[1], v[2]);
    v.copy_from_slice(turned.as_slice());
}

/// Rejects the direction keys for a planar agent, saying why.
pub fn reject_for_planar(env: &str, overrides: &Value) -> EnvResult<()> {
    let Value::Object(keys) = overrides else {
        return Ok(());
    };
    if let Some(key) = DIRECTION_KEYS.iter().find(|k| keys.contains_key(**k)) {
        return Err(EnvError::Config {
            env: env.to_string(),
            message: format!(
                "`{key}`: {env} is a planar agent (it moves only in the x–z plane), so it has no heading to turn; \
                 the direction settings ({}) apply to the 3D agents, humanoid and centipede_*",
                DIRECTION_KEYS.join(", ")
            ),
        });
    }
    Ok(())
}

/// `settings` (a JSON object of an environment's settings, or null) changed to run at a fixed `heading_deg` with
/// the body turned alike (`initial_yaw: match`), keeping the observation's layout: when the original settings show
/// d in the flat observation (`observe_direction`, or `direction: random` without it), the new ones do too.
pub fn turned_settings(env: &str, settings: &Value, heading_deg: f64) -> EnvResult<Value> {
    let fail = |message: String| EnvError::Config {
        env: env.to_string(),
        message,
    };
    let mut keys = match settings {
        Value::Null => serde_json::Map::new(),
        Value::Object(keys) => keys.clone(),
        other => {
            return Err(fail(format!(
                "expected a JSON object of settings, got {other}"
            )))
        }
    };
    if !heading_deg.is_finite() {
        return Err(fail(format!(
            "heading {heading_deg} is not a finite number of degrees"
        )));
    }
    let observed = match keys.get("observe_direction") {
        Some(Value::Bool(observed)) => *observed,
        Some(Value::Null) | None => keys.get("direction") == Some(&Value::from("random")),
        Some(other) => {
            return Err(fail(format!(
                "observe_direction must be true, false or null, got {other}"
            )))
        }
    };
    keys.insert("direction".into(), Value::from("fixed"));
    keys.insert("heading_deg".into(), Value::from(heading_deg));
    keys.insert("initial_yaw".into(), Value::from("match"));
    keys.insert("observe_direction".into(), Value::from(observed));
    Ok(Value::Object(keys))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envs::env_rng;

    fn settings(
        direction: DirectionMode,
        heading_deg: f64,
        initial_yaw: InitialYaw,
    ) -> DirectionSettings {
        DirectionSettings {
            direction,
            heading_deg,
            initial_yaw,
            observe_direction: None,
        }
    }

    #[test]
    fn the_default_draws_nothing_and_projects_the_x_velocity_exactly() {
        let mut d = TaskDirection::new("t", &settings(DirectionMode::Fixed, 0.0, InitialYaw::Zero))
            .unwrap();
        let mut rng = env_rng(3, 0);
        let before = rng.clone();
        assert_eq!(d.start_episode(&mut rng), None);
        assert_eq!(rng, before, "no draw");
        assert_eq!(d.project([0.3, f64::NAN]), 0.3);
        assert_eq!(d.across_initial_facing([f64::NAN, -0.2]), -0.2);
        assert_eq!(d.vector(), DEFAULT_DIRECTION);
        assert!(!d.observed());
    }

    #[test]
    fn random_headings_come_from_the_stream_and_are_observed() {
        let s = settings(DirectionMode::Random, 0.0, InitialYaw::Match);
        let draw = |seed| {
            let mut d = TaskDirection::new("t", &s).unwrap();
            let mut rng = env_rng(seed, 2);
            (0..5)
                .map(|_| {
                    let yaw = d.start_episode(&mut rng).unwrap();
                    assert_eq!(yaw, d.heading());
                    d.heading()
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(draw(1), draw(1));
        assert_ne!(draw(1), draw(2));
        assert!(draw(1).iter().all(|h| (0.0..TAU).contains(h)));
        assert!(TaskDirection::new("t", &s).unwrap().observed());
    }

    #[test]
    fn turning_a_root_turns_orientation_and_linear_velocity_only() {
        let (mut qpos, mut qvel) = (
            vec![0.5, -1.0, 0.7, 1.0, 0.0, 0.0, 0.0, 0.3],
            vec![1.0, 2.0, 3.0, 0.1, 0.2, 0.3, 0.4],
        );
        turn_free_root(&mut qpos, &mut qvel, 0, 0, std::f64::consts::FRAC_PI_2);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let expect_q = [0.5, -1.0, 0.7, h, 0.0, 0.0, h, 0.3];
        let expect_v = [-2.0, 1.0, 3.0, 0.1, 0.2, 0.3, 0.4];
        for (a, b) in qpos.iter().zip(expect_q).chain(qvel.iter().zip(expect_v)) {
            assert!((a - b).abs() < 1e-12, "{qpos:?} {qvel:?}");
        }
    }

    #[test]
    fn turned_settings_keep_the_observation_layout() {
        let s = turned_settings(
            "t",
            &serde_json::json!({"direction": "random", "alive_reward": 2}),
            90.0,
        )
        .unwrap();
        assert_eq!(
            s,
            serde_json::json!({"direction": "fixed", "heading_deg": 90.0, "initial_yaw": "match",
                               "observe_direction": true, "alive_reward": 2})
        );
        let s = turned_settings("t", &Value::Null, 180.0).unwrap();
        assert_eq!(s["observe_direction"], Value::from(false));
    }
}
