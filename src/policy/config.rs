//! Policy architectures as config: the `policy` section of a training config.

use serde::{Deserialize, Serialize};

use crate::graph::NUM_VECTOR_CHANNELS;

/// Hidden-layer nonlinearity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActivationName {
    Tanh,
    Relu,
    Elu,
}

impl ActivationName {
    /// The nn layer's activation of this name.
    pub fn activation(self) -> crate::nn::Activation {
        match self {
            ActivationName::Tanh => crate::nn::Activation::Tanh,
            ActivationName::Relu => crate::nn::Activation::Relu,
            ActivationName::Elu => crate::nn::Activation::ELU,
        }
    }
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

/// Output networks of a graph policy: one shared by every actuated node, or one per node type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OutputNetworks {
    Shared,
    Separate,
}

/// Where a graph policy's value estimate comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CriticNetwork {
    /// The value head reads the actor's last node states: one network, one gradient clip for both losses.
    Shared,
    /// A value network of the same kind with its own parameters (`critic.*`) and its own gradient-norm clip.
    Separate,
}

impl CriticNetwork {
    /// Keys added after runs were recorded are left out of the serialised config at the default that keeps
    /// the old behaviour, so the config hash (and with it `train --resume`) of older runs is unchanged.
    pub fn is_shared(&self) -> bool {
        *self == CriticNetwork::Shared
    }
}

/// How CoordiGraph turns a node's state into its joint's torque (action mean).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TorqueHead {
    /// An MLP on the node's invariant state.
    Invariant,
    /// An equivariant vector per node dotted with the joint's world-frame axis (SGRL's actor).
    Axis,
}

/// Where CoordiGraph normalises its Gram invariant P = Z'ᵀZ' by `‖P‖_F + 1` (docs/graph-policies.md).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GramNorm {
    /// At the input: `Q = P/(‖P‖_F + 1)` enters the invariant networks.
    #[default]
    Input,
    /// At the output (SGRL's way): raw `P` enters the invariant networks; the vector-update coefficients and
    /// the scalar update are divided by `‖P‖_F + 1`, and the scalar stream gets a residual and a LayerNorm.
    Output,
}

impl GramNorm {
    /// Left out of the serialised config at this default (see [`CriticNetwork::is_shared`]).
    pub fn is_input(&self) -> bool {
        *self == GramNorm::Input
    }
}

/// Whether CoordiGraph's action means are divided by the last layer's `‖P‖_F + 1` (docs/graph-policies.md).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TorqueScale {
    /// The torque head's output is the action mean.
    #[default]
    Raw,
    /// The torque head's output divided by `‖P‖_F + 1` of the last layer's raw Gram matrix, per node and
    /// sample, as SGRL's decoder divides its output (needs `gram_norm: output`, whose heads read raw `P`).
    Gram,
}

impl TorqueScale {
    /// Left out of the serialised config at this default (see [`CriticNetwork::is_shared`]).
    pub fn is_raw(&self) -> bool {
        *self == TorqueScale::Raw
    }
}

/// The traditional graph (NerveNet, docs/sources.md §4). Table 1 keys: `hidden` (hidden state), `node_hidden`,
/// `network` (network shape), `output` (output network), `root_skip` (skip connection from/to root),
/// `propagation_steps`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NervenetConfig {
    /// Node state width (the GRU state).
    pub hidden: usize,
    /// Width of the learned node-type embedding that fills the last part of the initial state.
    pub type_embedding: usize,
    /// Hidden width of the per-node input and per-edge-type message networks.
    pub node_hidden: usize,
    /// Hidden widths of the output networks and of the value network.
    pub network: Vec<usize>,
    pub output: OutputNetworks,
    /// Adds root↔node edges (a message network of their own) for every node.
    pub root_skip: bool,
    pub propagation_steps: usize,
    pub activation: ActivationName,
    #[serde(skip_serializing_if = "CriticNetwork::is_shared")]
    pub critic: CriticNetwork,
}

impl Default for NervenetConfig {
    fn default() -> Self {
        NervenetConfig {
            hidden: 64,
            type_embedding: 32,
            node_hidden: 64,
            network: vec![64, 64],
            output: OutputNetworks::Shared,
            root_skip: false,
            propagation_steps: 4,
            activation: ActivationName::Tanh,
            critic: CriticNetwork::Shared,
        }
    }
}

impl NervenetConfig {
    pub fn validate(&self) -> Result<(), String> {
        check_graph_widths(
            self.hidden,
            self.node_hidden,
            &self.network,
            self.propagation_steps,
        )?;
        if self.type_embedding >= self.hidden {
            return Err(format!(
                "policy.type_embedding: must be smaller than policy.hidden ({}), got {}",
                self.hidden, self.type_embedding
            ));
        }
        Ok(())
    }
}

/// CoordiGraph, the subequivariant GNN (docs/sources.md §5, the paper's eqs. 1-6). Table 1 keys as for
/// [`NervenetConfig`], plus `matrix_embedding` (k of the k × k invariant Gram matrix).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CoordigraphConfig {
    /// Node state width.
    pub hidden: usize,
    /// Hidden width of the per-node invariant and message networks.
    pub node_hidden: usize,
    /// Hidden widths of the output networks and of the value network.
    pub network: Vec<usize>,
    pub output: OutputNetworks,
    /// Adds root↔node edges for every node (the paper's skip connection from/to root).
    pub root_skip: bool,
    pub propagation_steps: usize,
    /// k: channels of the mixed vector stack Z' (including g and d), so the Gram matrix is k × k.
    pub matrix_embedding: usize,
    /// Off: the same vectors are fed as raw world-frame scalars and no Gram matrix is formed (ablation).
    pub subequivariant: bool,
    /// Off: the task direction d is left out of the global vectors (ablation).
    pub directionality: bool,
    pub torque: TorqueHead,
    /// Where the Gram invariant is normalised (`input`, today's; `output`, SGRL's). Needs `subequivariant`
    /// for `output`.
    #[serde(skip_serializing_if = "GramNorm::is_input")]
    pub gram_norm: GramNorm,
    /// `gram`: the action means divided by the last layer's `‖P‖_F + 1` (SGRL's decoder); needs
    /// `gram_norm: output`.
    #[serde(skip_serializing_if = "TorqueScale::is_raw")]
    pub torque_scale: TorqueScale,
    pub activation: ActivationName,
    #[serde(skip_serializing_if = "CriticNetwork::is_shared")]
    pub critic: CriticNetwork,
}

impl Default for CoordigraphConfig {
    fn default() -> Self {
        CoordigraphConfig {
            hidden: 64,
            node_hidden: 64,
            network: vec![64, 64],
            output: OutputNetworks::Shared,
            root_skip: true,
            propagation_steps: 4,
            matrix_embedding: 32,
            subequivariant: true,
            directionality: true,
            torque: TorqueHead::Invariant,
            gram_norm: GramNorm::Input,
            torque_scale: TorqueScale::Raw,
            activation: ActivationName::Tanh,
            critic: CriticNetwork::Shared,
        }
    }
}

impl CoordigraphConfig {
    pub fn validate(&self) -> Result<(), String> {
        check_graph_widths(
            self.hidden,
            self.node_hidden,
            &self.network,
            self.propagation_steps,
        )?;
        if self.matrix_embedding < 3 {
            return Err(format!(
                "policy.matrix_embedding: must be at least 3 (g, d and one mixed channel), got {}",
                self.matrix_embedding
            ));
        }
        // Z' = [Z W_z, G]: W_z mixes the node's input vector channels into k − |G| channels, which must leave
        // room for all of them, or the first layer already discards a direction the observation carries.
        let globals = if self.directionality { 2 } else { 1 };
        if self.subequivariant && self.matrix_embedding < NUM_VECTOR_CHANNELS + globals {
            return Err(format!(
                "policy.matrix_embedding: k = {k} leaves {mixed} mixed channels (k minus {globals} global \
                 vector{s}: g{d}) for the node's {NUM_VECTOR_CHANNELS} input vector channels, so one would be \
                 lost in every layer; use at least {need}",
                k = self.matrix_embedding,
                mixed = self.matrix_embedding.saturating_sub(globals),
                s = if globals == 2 { "s" } else { "" },
                d = if globals == 2 { ", d" } else { "" },
                need = NUM_VECTOR_CHANNELS + globals,
            ));
        }
        if !self.subequivariant && self.torque == TorqueHead::Axis {
            return Err(
                "policy.torque: `axis` needs policy.subequivariant = true (allowed with subequivariant = false: \
                 `invariant`)"
                    .to_string(),
            );
        }
        if !self.subequivariant && self.gram_norm == GramNorm::Output {
            return Err(
                "policy.gram_norm: `output` needs policy.subequivariant = true (without it there is no Gram matrix; \
                 allowed with subequivariant = false: `input`)"
                    .to_string(),
            );
        }
        if self.torque_scale == TorqueScale::Gram && self.gram_norm != GramNorm::Output {
            return Err(
                "policy.torque_scale: `gram` needs policy.gram_norm = \"output\" (it divides the torque by the \
                 raw Gram matrix's ‖P‖_F + 1, which only `output` leaves to the heads; allowed with `input`: `raw`)"
                    .to_string(),
            );
        }
        Ok(())
    }
}

fn check_graph_widths(
    hidden: usize,
    node_hidden: usize,
    network: &[usize],
    propagation_steps: usize,
) -> Result<(), String> {
    for (key, value) in [
        ("hidden", hidden),
        ("node_hidden", node_hidden),
        ("propagation_steps", propagation_steps),
    ] {
        if value == 0 {
            return Err(format!("policy.{key}: must be at least 1, got 0"));
        }
    }
    if network.contains(&0) {
        return Err(format!(
            "policy.network: widths must be at least 1, got {network:?}"
        ));
    }
    Ok(())
}

/// Which policy to train; `kind` selects the variant and the other keys are its settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PolicyConfig {
    Mlp(MlpPolicyConfig),
    Nervenet(NervenetConfig),
    Coordigraph(CoordigraphConfig),
}

impl Default for PolicyConfig {
    fn default() -> Self {
        PolicyConfig::Mlp(MlpPolicyConfig::default())
    }
}

impl PolicyConfig {
    /// Every [`PolicyConfig::kind`], the values of a config's `policy.kind`.
    pub const KINDS: [&'static str; 3] = ["mlp", "nervenet", "coordigraph"];

    pub fn validate(&self) -> Result<(), String> {
        match self {
            PolicyConfig::Mlp(config) => config.validate(),
            PolicyConfig::Nervenet(config) => config.validate(),
            PolicyConfig::Coordigraph(config) => config.validate(),
        }
    }

    /// Short name for tables and run directories.
    pub fn kind(&self) -> &'static str {
        match self {
            PolicyConfig::Mlp(_) => "mlp",
            PolicyConfig::Nervenet(_) => "nervenet",
            PolicyConfig::Coordigraph(_) => "coordigraph",
        }
    }
}
