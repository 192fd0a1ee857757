//! Policy architectures as config: the `policy` section of a training config.

use serde::{Deserialize, Serialize};

/// Hidden-layer nonlinearity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActivationName {
    Tanh,
    Relu,
    Elu,
}

/// The MLP baseline: separate actor and critic MLPs on the flat observation (CleanRL's architecture).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MlpPolicyConfig {
    /// Hidden widths of the actor (action mean).
    pub actor_hidden: Vec<usize>,
    /// Hidden widths of the critic (value).
    pub critic_hidden: Vec<usize>,
    pub activation: ActivationName,
}

impl Default for MlpPolicyConfig {
    fn default() -> Self {
        MlpPolicyConfig {
            actor_hidden: vec![64, 64],
            critic_hidden: vec![64, 64],
            activation: ActivationName::Tanh,
        }
    }
}

impl MlpPolicyConfig {
    pub fn validate(&self) -> Result<(), String> {
        for (key, widths) in [
            ("actor_hidden", &self.actor_hidden),
            ("critic_hidden", &self.critic_hidden),
        ] {
            if widths.contains(&0) {
                return Err(format!(
                    "policy.{key}: widths must be at least 1, got {widths:?}"
                ));
            }
        }
        Ok(())
    }
}

/// Which policy to train; `kind` selects the variant and the other keys are its settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PolicyConfig {
    Mlp(MlpPolicyConfig),
}

impl Default for PolicyConfig {
    fn default() -> Self {
        PolicyConfig::Mlp(MlpPolicyConfig::default())
    }
}

impl PolicyConfig {
    pub fn validate(&self) -> Result<(), String> {
        match self {
            PolicyConfig::Mlp(config) => config.validate(),
        }
    }

    /// Short name for tables and run directories.
    pub fn kind(&self) -> &'static str {
        match self {
            PolicyConfig::Mlp(_) => "mlp",
        }
    }
}
