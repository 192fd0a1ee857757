//! The training config: one JSON file naming the environment, the policy, the PPO settings and the run settings.
//!
//! Loading goes text → JSON → `--set` overrides → typed config → validation, so that every error names the key
//! path it is about (`ppo.gamma: ...`) whether the bad value came from the file or from the command line.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use super::overrides::{apply_overrides, OverrideError};
use crate::envs::{make_env, EnvError};
use crate::error_chain::ErrorChain;
use crate::policy::config::{CoordigraphConfig, MlpPolicyConfig, NervenetConfig, PolicyConfig};
use crate::ppo::config::PpoConfig;

/// A whole training run's configuration; every key has a default except `env.name`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Free-form label; prefixes the run directory's name.
    #[serde(default)]
    pub name: Option<String>,
    pub env: EnvSection,
    #[serde(default)]
    pub policy: PolicyConfig,
    #[serde(default)]
    pub ppo: PpoConfig,
    #[serde(default)]
    pub run: RunSettings,
}

/// Which environment to train on and its settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvSection {
    /// Registry name (`hopper`, `centipede_six`, ...).
    pub name: String,
    /// That environment's config keys, passed to `make_env`; keys left out keep the environment's defaults.
    #[serde(default = "empty_object")]
    pub settings: Value,
}

fn empty_object() -> Value {
    Value::Object(Map::new())
}

/// How the run is driven, as opposed to what is learnt.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunSettings {
    /// Master seed of the environments, the policy initialisation and minibatch shuffling.
    pub seed: u64,
    /// Worker threads; 0 uses every core.
    pub threads: usize,
    /// Evaluate every this many iterations; 0 evaluates only at the end.
    pub eval_every: u64,
    /// Episodes per periodic evaluation.
    pub eval_episodes: usize,
    /// Episodes of the evaluation after the last iteration; 0 skips it.
    pub final_eval_episodes: usize,
    /// Write a checkpoint every this many iterations; 0 writes one only at the end.
    pub checkpoint_every: u64,
    /// Numbered checkpoints (`iter-<N>.ckpt`) kept besides `latest.ckpt`.
    pub keep_checkpoints: usize,
    /// Print a progress line every this many iterations (when stderr is not a terminal).
    pub log_every: u64,
    /// Evaluate with the action mean instead of sampling.
    pub deterministic_eval: bool,
    /// Start from the policy and the observation and reward statistics of this run directory's latest
    /// checkpoint instead of a fresh initialisation (fine-tuning, e.g. a CentipedeFour policy on CentipedeSix);
    /// the optimiser, learning-rate schedule and environments start fresh. Unset: a fresh policy.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub init_from: Option<std::path::PathBuf>,
}

impl Default for RunSettings {
    fn default() -> Self {
        RunSettings {
            seed: 0,
            threads: 0,
            eval_every: 10,
            eval_episodes: 10,
            final_eval_episodes: 10,
            checkpoint_every: 10,
            keep_checkpoints: 3,
            log_every: 1,
            deterministic_eval: true,
            init_from: None,
        }
    }
}

impl RunSettings {
    /// Checks the settings; messages name the key under `run`.
    pub fn validate(&self) -> Result<(), String> {
        if self.log_every == 0 {
            return Err("run.log_every: must be at least 1, got 0".into());
        }
        if self.eval_every > 0 && self.eval_episodes == 0 {
            return Err(format!(
                "run.eval_episodes: must be at least 1 when run.eval_every is {} (set eval_every to 0 to \
                 disable periodic evaluation), got 0",
                self.eval_every
            ));
        }
        Ok(())
    }

    /// The thread count to use: `threads`, or the machine's parallelism when it is 0.
    pub fn resolved_threads(&self) -> usize {
        match self.threads {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            n => n,
        }
    }
}

/// Why a config could not be loaded; the message names the file (or "config") and the key path.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config {}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{origin}: not valid JSON")]
    Syntax {
        origin: Origin,
        source: serde_json::Error,
    },
    #[error("{origin}")]
    Override {
        origin: Origin,
        source: OverrideError,
    },
    /// A key with a wrong name, type or value; `message` starts with its path, e.g. `ppo.gamma: ...`.
    #[error("{origin}: {message}")]
    Invalid { origin: Origin, message: String },
}

/// Where a config came from, for error messages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Origin {
    File(PathBuf),
    /// Built in memory (tests, the CLI's own defaults).
    Value,
}

impl fmt::Display for Origin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Origin::File(path) => write!(f, "{}", path.display()),
            Origin::Value => f.write_str("config"),
        }
    }
}

impl TrainConfig {
    /// Reads a JSON config file, applies `--set` overrides and validates the result.
    pub fn from_file(
        path: impl AsRef<Path>,
        overrides: &[String],
    ) -> Result<TrainConfig, ConfigError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let origin = Origin::File(path.to_path_buf());
        let value = serde_json::from_str(&text).map_err(|source| ConfigError::Syntax {
            origin: origin.clone(),
            source,
        })?;
        Self::load(value, overrides, origin)
    }

    /// As [`TrainConfig::from_file`], from JSON already in memory.
    pub fn from_value(value: Value, overrides: &[String]) -> Result<TrainConfig, ConfigError> {
        Self::load(value, overrides, Origin::Value)
    }

    fn load(
        mut value: Value,
        overrides: &[String],
        origin: Origin,
    ) -> Result<TrainConfig, ConfigError> {
        apply_overrides(&mut value, overrides).map_err(|source| ConfigError::Override {
            origin: origin.clone(),
            source,
        })?;
        default_policy_kind(&mut value);
        let invalid = |message: String| ConfigError::Invalid {
            origin: origin.clone(),
            message,
        };
        let config = typed_config(value).map_err(invalid)?;
        config.validate().map_err(invalid)?;
        Ok(config)
    }

    /// Checks every section; the environment is built once, which is the only complete check of its settings.
    pub fn validate(&self) -> Result<(), String> {
        self.ppo.validate()?;
        self.policy.validate()?;
        self.run.validate()?;
        make_env(&self.env.name, &self.env.settings).map_err(|error| match error {
            EnvError::UnknownEnv { .. } => format!("env.name: {error}"),
            EnvError::Config { .. } => format!("env.settings: {error}"),
            other => format!("env: {}", ErrorChain(&other)),
        })?;
        Ok(())
    }

    /// The resolved config (every default filled in) as pretty JSON, as written to a run's `config.json`.
    pub fn to_json_pretty(&self) -> String {
        let mut text = serde_json::to_string_pretty(self).expect("a config always serialises");
        text.push('\n');
        text
    }

    /// Identifies the resolved config, so a checkpoint can be matched to the config it was trained with.
    ///
    /// CRC32 of the compact JSON, whose key order is the structs' (fixed by the code, not by the file).
    pub fn config_hash(&self) -> String {
        let bytes = serde_json::to_vec(self).expect("a config always serialises");
        format!("{:08x}", crc32fast::hash(&bytes))
    }
}

/// Gives a `policy` section without `kind` the default policy's kind, as a config without a `policy` section
/// gets the default policy: so `--set policy.actor_hidden=[128,128]` works on a file that names no policy.
fn default_policy_kind(value: &mut Value) {
    if let Some(policy) = value.get_mut("policy").and_then(Value::as_object_mut) {
        policy
            .entry("kind")
            .or_insert_with(|| Value::from(PolicyConfig::default().kind()));
    }
}

/// Deserialises with the path of the failing key in front of serde's message.
fn typed<T: DeserializeOwned>(value: Value) -> Result<T, String> {
    typed_at("", value)
}

/// As [`typed`], for a value found at `prefix` (a dotted path, empty for the root).
fn typed_at<T: DeserializeOwned>(prefix: &str, value: Value) -> Result<T, String> {
    serde_path_to_error::deserialize(value).map_err(|error| {
        let path = match (prefix, error.path().to_string()) {
            (prefix, path) if path == "." => prefix.to_string(),
            ("", path) => path,
            (prefix, path) => format!("{prefix}.{path}"),
        };
        let inner = error.into_inner();
        if path.is_empty() {
            inner.to_string()
        } else {
            format!("{path}: {inner}")
        }
    })
}

/// Types the whole config. Serde reads the `policy` enum (tagged by `kind`) through a buffer that hides where
/// inside it an error is, so such errors are re-diagnosed on the selected variant's own config type.
fn typed_config(value: Value) -> Result<TrainConfig, String> {
    let policy = value.get("policy").cloned();
    typed(value).map_err(|message| {
        policy
            .filter(|_| message.starts_with("policy: "))
            .and_then(|policy| policy_variant_error(&policy))
            .unwrap_or(message)
    })
}

/// The error of the `policy` section with its full key path, when the variant named by `kind` is known here;
/// `None` leaves serde's own message (which names the section and the field, but not the path within it).
fn policy_variant_error(policy: &Value) -> Option<String> {
    let mut fields = policy.as_object()?.clone();
    let kind = fields.remove("kind")?;
    let fields = Value::Object(fields);
    match kind.as_str()? {
        "mlp" => typed_at::<MlpPolicyConfig>("policy", fields).err(),
        "nervenet" => typed_at::<NervenetConfig>("policy", fields).err(),
        "coordigraph" => typed_at::<CoordigraphConfig>("policy", fields).err(),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::config::ActivationName;
    use serde_json::json;

    fn load(value: Value) -> Result<TrainConfig, String> {
        TrainConfig::from_value(value, &[]).map_err(|e| e.to_string())
    }

    fn minimal() -> Value {
        json!({"env": {"name": "hopper"}})
    }

    #[test]
    fn a_minimal_config_takes_every_default() {
        let config = load(minimal()).unwrap();
        assert_eq!(config.name, None);
        assert_eq!(config.env.settings, json!({}));
        assert_eq!(config.policy, PolicyConfig::Mlp(MlpPolicyConfig::default()));
        assert_eq!(config.ppo, PpoConfig::default());
        assert_eq!(config.run, RunSettings::default());
    }

    #[test]
    fn the_resolved_config_round_trips_through_json() {
        let config = load(json!({
            "name": "trial",
            "env": {"name": "walker2d", "settings": {"forward_reward_weight": 2.0}},
            "policy": {"kind": "mlp", "actor_hidden": [32], "activation": "relu"},
            "ppo": {"gamma": 0.995, "target_kl": 0.02},
            "run": {"seed": 7, "eval_every": 0},
        }))
        .unwrap();
        let text = config.to_json_pretty();
        let resolved: Value = serde_json::from_str(&text).unwrap();
        // Every default is written out, so the file alone says exactly what ran.
        assert_eq!(resolved["ppo"]["num_minibatches"], json!(32));
        assert_eq!(resolved["run"]["keep_checkpoints"], json!(3));
        assert_eq!(resolved["policy"]["critic_hidden"], json!([64, 64]));
        assert_eq!(resolved["policy"]["kind"], json!("mlp"));
        assert_eq!(load(resolved).unwrap(), config);
    }

    #[test]
    fn config_hash_follows_the_resolved_config() {
        let base = load(minimal()).unwrap();
        let explicit = load(json!({"env": {"name": "hopper"}, "ppo": {"gamma": 0.99}})).unwrap();
        assert_eq!(base.config_hash(), explicit.config_hash());
        let other = TrainConfig::from_value(minimal(), &["run.seed=1".into()]).unwrap();
        assert_ne!(base.config_hash(), other.config_hash());
        assert_eq!(base.config_hash().len(), 8);
    }

    #[test]
    fn unknown_keys_are_named_with_their_path() {
        let error = load(json!({"env": {"name": "hopper"}, "ppo": {"gamm": 0.9}})).unwrap_err();
        assert!(
            error.starts_with("config: ppo.gamm: unknown field `gamm`, expected one of"),
            "{error}"
        );
        let error = load(json!({"env": {"name": "hopper"}, "run": {"sead": 1}})).unwrap_err();
        assert!(error.contains("run.sead: unknown field `sead`"), "{error}");
        let error = load(json!({"env": {"name": "hopper", "setting": {}}})).unwrap_err();
        assert!(
            error.contains("env.setting: unknown field `setting`"),
            "{error}"
        );
        let error = load(json!({"env": {"name": "hopper"}, "nme": "x"})).unwrap_err();
        assert!(
            error.contains("config: nme: unknown field `nme`"),
            "{error}"
        );
    }

    #[test]
    fn wrong_types_are_named_with_their_path() {
        let error = load(json!({"env": {"name": "hopper"}, "ppo": {"gamma": "x"}})).unwrap_err();
        assert_eq!(
            error,
            "config: ppo.gamma: invalid type: string \"x\", expected f64"
        );
        let error = load(json!({"env": {"name": "hopper"}, "run": {"seed": -1}})).unwrap_err();
        assert!(
            error.contains("run.seed: invalid value: integer `-1`"),
            "{error}"
        );
        let error = load(json!({"ppo": {}})).unwrap_err();
        assert!(error.contains("missing field `env`"), "{error}");
    }

    #[test]
    fn unknown_keys_inside_the_policy_variant_are_rejected() {
        let error = load(json!({
            "env": {"name": "hopper"},
            "policy": {"kind": "mlp", "actor_hiden": [64]},
        }))
        .unwrap_err();
        assert!(
            error.starts_with(
                "config: policy.actor_hiden: unknown field `actor_hiden`, expected one of"
            ),
            "{error}"
        );
        let error = load(json!({
            "env": {"name": "hopper"},
            "policy": {"kind": "mlp", "actor_hidden": [64, "x"]},
        }))
        .unwrap_err();
        assert_eq!(
            error,
            "config: policy.actor_hidden[1]: invalid type: string \"x\", expected usize"
        );
        let error =
            load(json!({"env": {"name": "hopper"}, "policy": {"kind": "gnn"}})).unwrap_err();
        assert!(
            error.starts_with(
                "config: policy.kind: unknown variant `gnn`, expected one of `mlp`, `nervenet`, `coordigraph`"
            ),
            "{error}"
        );
        // `kind` defaults to the default policy's, like the whole section does.
        let config =
            load(json!({"env": {"name": "hopper"}, "policy": {"actor_hidden": [8]}})).unwrap();
        assert_eq!(config.policy.kind(), "mlp");
        let config = load(json!({
            "env": {"name": "hopper"},
            "policy": {"kind": "mlp", "activation": "elu"},
        }))
        .unwrap();
        let PolicyConfig::Mlp(mlp) = &config.policy else {
            panic!("expected an mlp policy")
        };
        assert_eq!(mlp.activation, ActivationName::Elu);
    }

    #[test]
    fn environments_are_checked_by_building_them() {
        let error = load(json!({"env": {"name": "ant"}})).unwrap_err();
        assert!(
            error.starts_with("config: env.name: unknown environment \"ant\""),
            "{error}"
        );
        let error = load(json!({"env": {"name": "hopper", "settings": {"bogus": 1}}})).unwrap_err();
        assert!(error.starts_with("config: env.settings: "), "{error}");
        assert!(error.contains("bogus"), "{error}");
        let error = load(json!({"env": {"name": "hopper", "settings": [1]}})).unwrap_err();
        assert!(error.starts_with("config: env.settings: "), "{error}");
        load(json!({"env": {"name": "centipede_four", "settings": null}})).unwrap();
    }

    #[test]
    fn section_validation_runs_after_typing() {
        let error = load(json!({"env": {"name": "hopper"}, "ppo": {"gamma": 1.5}})).unwrap_err();
        assert_eq!(error, "config: ppo.gamma: must be in (0, 1], got 1.5");
        let error = load(
            json!({"env": {"name": "hopper"}, "policy": {"kind": "mlp", "actor_hidden": [0]}}),
        )
        .unwrap_err();
        assert!(error.contains("policy.actor_hidden"), "{error}");
        let error = load(json!({"env": {"name": "hopper"}, "run": {"log_every": 0}})).unwrap_err();
        assert!(
            error.contains("run.log_every: must be at least 1"),
            "{error}"
        );
        let error =
            load(json!({"env": {"name": "hopper"}, "run": {"eval_episodes": 0}})).unwrap_err();
        assert!(error.contains("run.eval_episodes"), "{error}");
        load(json!({"env": {"name": "hopper"}, "run": {"eval_episodes": 0, "eval_every": 0}}))
            .unwrap();
    }

    #[test]
    fn overrides_apply_before_typing_and_their_errors_name_the_argument() {
        let overrides = [
            "ppo.gamma=0.995".to_string(),
            "env.name=walker2d".into(),
            "policy.actor_hidden=[128,128]".into(),
            "env.settings.healthy_reward=0.5".into(),
        ];
        let config = TrainConfig::from_value(minimal(), &overrides).unwrap();
        assert_eq!(config.ppo.gamma, 0.995);
        assert_eq!(config.env.name, "walker2d");
        assert_eq!(config.env.settings, json!({"healthy_reward": 0.5}));
        let PolicyConfig::Mlp(mlp) = &config.policy else {
            panic!("expected an mlp policy")
        };
        assert_eq!(mlp.actor_hidden, vec![128, 128]);

        let error = TrainConfig::from_value(minimal(), &["ppo.gamma=x".into()]).unwrap_err();
        assert_eq!(
            error.to_string(),
            "config: ppo.gamma: invalid type: string \"x\", expected f64"
        );
        let error = TrainConfig::from_value(minimal(), &["env.name.x=1".into()]).unwrap_err();
        assert!(matches!(error, ConfigError::Override { .. }), "{error}");
        let message = ErrorChain(&error).to_string();
        assert!(message.contains("`env.name` is a string"), "{message}");
    }

    #[test]
    fn files_are_read_and_missing_or_broken_files_named() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("nope.json");
        let error = TrainConfig::from_file(&missing, &[]).unwrap_err();
        assert!(matches!(error, ConfigError::Read { .. }));
        assert!(error.to_string().contains("nope.json"), "{error}");

        let broken = dir.path().join("broken.json");
        std::fs::write(&broken, "{\"env\": ").unwrap();
        let error = TrainConfig::from_file(&broken, &[])
            .unwrap_err()
            .to_string();
        assert!(error.contains("broken.json: not valid JSON"), "{error}");

        let good = dir.path().join("good.json");
        std::fs::write(&good, r#"{"env": {"name": "hopper"}, "ppo": {"gamm": 1}}"#).unwrap();
        let error = TrainConfig::from_file(&good, &[]).unwrap_err().to_string();
        assert!(
            error.contains("good.json: ppo.gamm: unknown field"),
            "{error}"
        );
        std::fs::write(
            &good,
            r#"{"env": {"name": "hopper"}, "ppo": {"gamma": 0.9}}"#,
        )
        .unwrap();
        let config = TrainConfig::from_file(&good, &["run.seed=4".into()]).unwrap();
        assert_eq!((config.ppo.gamma, config.run.seed), (0.9, 4));
    }

    #[test]
    fn resolved_threads_uses_every_core_for_zero() {
        let mut run = RunSettings::default();
        assert!(run.resolved_threads() >= 1);
        run.threads = 3;
        assert_eq!(run.resolved_threads(), 3);
    }
}
