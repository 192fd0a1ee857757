//! `--set a.b.c=value` overrides applied to a JSON config before it is typed.

use serde_json::{Map, Value};

/// An override that could not be applied; names the argument as the user wrote it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("--set {arg}: {reason}")]
pub struct OverrideError {
    pub arg: String,
    pub reason: String,
}

/// Applies each `key.path=value` in order, so a later one wins over an earlier one.
pub fn apply_overrides(root: &mut Value, overrides: &[String]) -> Result<(), OverrideError> {
    overrides
        .iter()
        .try_for_each(|arg| apply_override(root, arg))
}

/// Sets the key at a dotted path to `value`, creating missing intermediate objects.
///
/// The value is parsed as JSON (`0.995`, `true`, `[256,256]`, `null`, `"quoted"`); anything that is not valid
/// JSON is taken as a plain string, so `env.name=walker2d` needs no quotes.
pub fn apply_override(root: &mut Value, arg: &str) -> Result<(), OverrideError> {
    let fail = |reason: String| OverrideError {
        arg: arg.to_string(),
        reason,
    };
    let (path, text) = arg
        .split_once('=')
        .ok_or_else(|| fail("expected KEY.PATH=VALUE".into()))?;
    let keys: Vec<&str> = path.split('.').collect();
    if keys.iter().any(|key| key.is_empty()) {
        return Err(fail(format!("key path {path:?} has an empty segment")));
    }
    let value = serde_json::from_str(text).unwrap_or_else(|_| Value::String(text.to_string()));

    let (last, parents) = keys.split_last().expect("split always yields a segment");
    let mut node = root;
    for (depth, key) in parents.iter().enumerate() {
        let object = as_object(node).map_err(|kind| fail(not_an_object(&keys[..depth], kind)))?;
        node = object
            .entry(key.to_string())
            .or_insert_with(|| Value::Object(Map::new()));
    }
    let object = as_object(node).map_err(|kind| fail(not_an_object(parents, kind)))?;
    object.insert(last.to_string(), value);
    Ok(())
}

/// The object inside `value`, or the JSON type it has instead.
fn as_object(value: &mut Value) -> Result<&mut Map<String, Value>, &'static str> {
    match value {
        Value::Object(map) => Ok(map),
        Value::Null => Err("null"),
        Value::Bool(_) => Err("a boolean"),
        Value::Number(_) => Err("a number"),
        Value::String(_) => Err("a string"),
        Value::Array(_) => Err("an array"),
    }
}

fn not_an_object(path: &[&str], kind: &str) -> String {
    if path.is_empty() {
        format!("the config is {kind}, not an object")
    } else {
        format!("`{}` is {kind}, not an object", path.join("."))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn set(root: &mut Value, arg: &str) -> Result<(), OverrideError> {
        apply_override(root, arg)
    }

    #[test]
    fn values_are_json_when_they_parse_and_strings_otherwise() {
        let mut root = json!({});
        for arg in [
            "ppo.gamma=0.995",
            "ppo.norm_obs=false",
            "policy.actor_hidden=[256,256]",
            "ppo.target_kl=null",
            "env.name=walker2d",
            "name=\"123\"",
            "run.tag=a=b",
        ] {
            set(&mut root, arg).unwrap();
        }
        assert_eq!(
            root,
            json!({
                "ppo": {"gamma": 0.995, "norm_obs": false, "target_kl": null},
                "policy": {"actor_hidden": [256, 256]},
                "env": {"name": "walker2d"},
                "name": "123",
                "run": {"tag": "a=b"},
            })
        );
    }

    #[test]
    fn intermediate_objects_are_created_and_siblings_kept() {
        let mut root = json!({"env": {"name": "hopper"}});
        set(&mut root, "env.settings.forward_reward_weight=2").unwrap();
        assert_eq!(
            root,
            json!({"env": {"name": "hopper", "settings": {"forward_reward_weight": 2}}})
        );
    }

    #[test]
    fn later_overrides_win() {
        let mut root = json!({});
        apply_overrides(&mut root, &["run.seed=1".into(), "run.seed=2".into()]).unwrap();
        assert_eq!(root, json!({"run": {"seed": 2}}));
    }

    #[test]
    fn a_path_through_a_non_object_is_an_error() {
        let mut root = json!({"ppo": {"gamma": 0.99}, "policy": {"actor_hidden": [64]}});
        let error = set(&mut root, "ppo.gamma.x=1").unwrap_err();
        assert_eq!(
            error.to_string(),
            "--set ppo.gamma.x=1: `ppo.gamma` is a number, not an object"
        );
        let error = set(&mut root, "policy.actor_hidden.0=3").unwrap_err();
        assert!(error
            .to_string()
            .contains("`policy.actor_hidden` is an array"));
        let error = set(&mut json!([]), "a=1").unwrap_err();
        assert!(error.to_string().contains("the config is an array"));
    }

    #[test]
    fn malformed_arguments_are_errors() {
        let mut root = json!({});
        assert!(set(&mut root, "ppo.gamma")
            .unwrap_err()
            .reason
            .contains("KEY.PATH=VALUE"));
        assert!(set(&mut root, "ppo..gamma=1")
            .unwrap_err()
            .reason
            .contains("empty segment"));
        assert!(set(&mut root, "=1")
            .unwrap_err()
            .reason
            .contains("empty segment"));
        assert_eq!(root, json!({}));
    }
}
