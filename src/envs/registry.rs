//! Environment names → constructors with typed configs.

use std::sync::Arc;

use serde_json::Value;

use super::centipede::{CentipedeConfig, CentipedeEnv};
use super::config::with_overrides;
use super::direction::reject_for_planar;
use super::error::{EnvError, EnvResult};
use super::gym::{
    half_cheetah, hopper, humanoid, walker2d, HalfCheetahConfig, HumanoidConfig, PlanarConfig,
};
use super::observer::{ObservedEnv, Observer};
use super::spec::Env;

/// The paper's seven agents, in the order of its tables' columns where it has one.
pub const PAPER_ENVS: [&str; 7] = [
    "hopper",
    "walker2d",
    "half_cheetah",
    "humanoid",
    "centipede_four",
    "centipede_six",
    "centipede_ten",
];

const NUMBER_WORDS: [(&str, usize); 6] = [
    ("four", 4),
    ("six", 6),
    ("eight", 8),
    ("ten", 10),
    ("twelve", 12),
    ("fourteen", 14),
];

/// The leg count named by `centipede_<N>`, where N is a number word (`four`) or digits (`8`).
pub fn centipede_legs(name: &str) -> Option<usize> {
    let suffix = name.strip_prefix("centipede_")?;
    NUMBER_WORDS
        .iter()
        .find(|(word, _)| *word == suffix)
        .map(|(_, legs)| *legs)
        .or_else(|| suffix.parse().ok())
}

fn unknown(name: &str) -> EnvError {
    EnvError::UnknownEnv {
        name: name.to_string(),
        known: format!("{}, centipede_<N> for even N", PAPER_ENVS.join(", ")),
    }
}

/// Builds environment `name` with the settings in `overrides` (a JSON object of that env's config keys, or null).
pub fn make_env(name: &str, overrides: &Value) -> EnvResult<Box<dyn Env>> {
    if matches!(name, "hopper" | "walker2d" | "half_cheetah") {
        reject_for_planar(name, overrides)?;
    }
    Ok(match name {
        "hopper" => Box::new(hopper(with_overrides(
            name,
            PlanarConfig::hopper(),
            overrides,
        )?)?),
        "walker2d" => Box::new(walker2d(with_overrides(
            name,
            PlanarConfig::walker2d(),
            overrides,
        )?)?),
        "half_cheetah" => Box::new(half_cheetah(with_overrides(
            name,
            HalfCheetahConfig::default(),
            overrides,
        )?)?),
        "humanoid" => Box::new(humanoid(with_overrides(
            name,
            HumanoidConfig::default(),
            overrides,
        )?)?),
        _ => {
            let legs = centipede_legs(name).ok_or_else(|| unknown(name))?;
            Box::new(CentipedeEnv::new(
                legs,
                with_overrides(name, CentipedeConfig::default(), overrides)?,
            )?)
        }
    })
}

/// A recipe for identical environments: what a vectorised environment builds one of per slot.
#[derive(Clone)]
pub struct EnvMaker {
    pub name: String,
    pub overrides: Value,
    /// When set, every environment is wrapped in an [`ObservedEnv`] emitting this observer's features.
    pub observer: Option<Arc<dyn Observer>>,
}

impl EnvMaker {
    pub fn new(name: impl Into<String>) -> EnvMaker {
        EnvMaker {
            name: name.into(),
            overrides: Value::Null,
            observer: None,
        }
    }

    pub fn with_overrides(mut self, overrides: Value) -> EnvMaker {
        self.overrides = overrides;
        self
    }

    /// Environments built by this maker observe through `observer` (one shared instance for all of them).
    pub fn with_observer(mut self, observer: Arc<dyn Observer>) -> EnvMaker {
        self.observer = Some(observer);
        self
    }

    pub fn build(&self) -> EnvResult<Box<dyn Env>> {
        let env = make_env(&self.name, &self.overrides)?;
        Ok(match &self.observer {
            None => env,
            Some(observer) => Box::new(ObservedEnv::new(env, observer.clone())?),
        })
    }
}

/// Observers are compared by their descriptions, which name everything that determines their output.
impl PartialEq for EnvMaker {
    fn eq(&self, other: &EnvMaker) -> bool {
        self.name == other.name
            && self.overrides == other.overrides
            && self.observer.as_ref().map(|o| o.describe())
                == other.observer.as_ref().map(|o| o.describe())
    }
}

impl std::fmt::Debug for EnvMaker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EnvMaker")
            .field("name", &self.name)
            .field("overrides", &self.overrides)
            .field("observer", &self.observer.as_ref().map(|o| o.describe()))
            .finish()
    }
}
