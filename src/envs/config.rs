//! Typed environment configs from JSON: defaults first, then the user's keys; unknown keys are errors.

use serde::de::DeserializeOwned;
use serde::Serialize;
use serde_json::Value;

use super::error::{EnvError, EnvResult};

/// Applies the keys of `overrides` (a JSON object, or null for none) onto `defaults` and checks the result.
///
/// `T` must reject unknown fields (`#[serde(deny_unknown_fields)]`) so that a misspelt key is reported.
pub fn with_overrides<T: Serialize + DeserializeOwned>(
    env: &str,
    defaults: T,
    overrides: &Value,
) -> EnvResult<T> {
    let error = |message: String| EnvError::Config {
        env: env.to_string(),
        message,
    };
    let mut merged = serde_json::to_value(defaults).map_err(|e| error(e.to_string()))?;
    match overrides {
        Value::Null => {}
        Value::Object(keys) => {
            let target = merged
                .as_object_mut()
                .ok_or_else(|| error("config is not an object".into()))?;
            for (key, value) in keys {
                target.insert(key.clone(), value.clone());
            }
        }
        other => {
            return Err(error(format!(
                "expected a JSON object of settings, got {other}"
            )))
        }
    }
    // Through serde_path_to_error so that a wrong-typed value names its key (serde_json's own message does not).
    serde_path_to_error::deserialize(merged).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        if path.is_empty() || path == "." {
            error(inner.to_string())
        } else {
            error(format!("{path}: {inner}"))
        }
    })
}
