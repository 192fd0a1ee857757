//! CoordiGraph, the subequivariant GNN policy (`kind: "coordigraph"`), exactly as `docs/graph-policies.md`
//! defines it (docs/sources.md §5, the paper's eqs. 1-6).
//!
//! With H = `hidden`, k = `matrix_embedding`, τ = `propagation_steps`, m = 7 vector channels and the globals
//! G = [g, d] (only [g] without `directionality`), per node n of type t with scalars x_n, shape s_n and vectors
//! Z_n (3 × m):
//!
//! 1. `h⁰_n = act(W_in,t [x_n, s_n] + b_in,t)`, `Z⁰_n = Z_n`;
//! 2. layer l = 0..τ−1: `Z'_n = [Z_n W_z, G]`, `Q_n = Z'ᵀZ'/(‖Z'ᵀZ'‖_F + 1)`,
//!    `a_n = act(W_a [vech(Q_n), h_n, s_n] + b_a)` with `vech` the k(k+1)/2 entries on and above the diagonal
//!    (Q is symmetric: they are all of it, at half the width of `vec`); messages `m_uv = act(W_s a_u + W_r a_v + b_m)` summed at v
//!    with weight `1/√(|N(u)||N(v)|)`; `h_v ← GRU(m_v, h_v)`; `Z_v ← Z_v + Z'_v C_v`, `C_v = reshape(W_c h_v + b_c)`
//!    (not in the last layer, whose vectors nothing reads);
//! 3. `torque: invariant`: action mean = `MLP_out([vech(Q_v), h_v])` with the last layer's Q; `torque: axis`:
//!    `⟨Z'_v MLP_out(h_v), axis_v⟩` with the last layer's Z';
//! 4. value = `MLP_value(mean_n h_n)`; log σ one parameter per joint node type.
//!
//! `gram_norm: output` (SGRL's normalisation; `input` is the above): the raw `P_n = Z'ᵀZ'` replaces Q in the
//! invariant input and the torque head, with `s_n = 1/(‖P_n‖_F + 1)` of the layer's P: `C_v = s_v reshape(W_c h_v +
//! b_c)` and `h_v ← LayerNorm^l(h_v + s_v (GRU(m_v, h_v) − h_v))` (`layer{l}.norm`, gain 1 and bias 0 at init).
//!
//! `subequivariant: false` drops Z', Q and the vector updates; each node's input is then
//! `[x_n, vec(Z_n), vec(G), s_n]` (raw world-frame coordinates) and `a_n = act(W_a [h_n, s_n] + b_a)`.
//!
//! # Parameters
//!
//! Named by node-type name and layer, never by node index, so one config gives one [`ParamLayout`] on every
//! agent with the same node types (all Centipedes): `input.{type}.l0`, `layer{l}.mix` (W_z),
//! `layer{l}.invariant` (W_a, input rows `[vech(Q), h, s]`), `layer{l}.message` (`[W_s | W_r]`, and b_m),
//! `layer{l}.gru.{ih,hh}`, `layer{l}.norm.{gain,bias}` (`gram_norm: output` only), `layer{l}.update` (W_c, b_c), `output.l*` or `output.{type}.l*`, `value.l*`,
//! `log_std` (`1 × joint types`).
//!
//! Initialisation: orthogonal weights with gain √2 in input, invariant, message and hidden output layers, 1 for
//! the channel mixing and the GRU blocks, [`UPDATE_GAIN`] for the vector update, 0.01 for the action heads and
//! 1 for the value head; zero biases.
//!
//! # Computation
//!
//! Node-major rows (`slot · batch + sample`, slots grouped by node type, `nn::graph`); vectors as stacks
//! `3·rows × channels` (`nn::subequivariant`), so channel mixing is one GEMM per layer and the Gram matrices,
//! vector updates and torques are tight loops over contiguous columns. The invariant layers and the invariant
//! torque heads read the Gram matrix at the rank of its vectors: `vech(P) W = vech(R) (L(W_z) W)` with `R = YᵀY`,
//! `Y = [Z, G]` (`nn::subequivariant::fold`; docs/graph-policies.md, "Evaluation order"). The backward pass
//! recomputes each layer's `[vech(R), h, s]` rather than keeping τ copies of that `rows × (d(d+1)/2 + H + 9)`
//! matrix.

mod backward;
mod forward;
mod inputs;
mod messages;
pub mod profile;
mod workspace;

use std::ops::Range;
use std::sync::Arc;

use rand::Rng;

use self::inputs::NodeInputs;
use self::messages::Messages;
use super::checkpoint::PolicySpec;
use super::config::{CoordigraphConfig, CriticNetwork, GramNorm, OutputNetworks, TorqueHead};
use super::error::{PolicyError, PolicyResult};
use super::graph_common::{check_spec_fits, output_heads, value_head, GraphIndex};
use super::type_log_std::TypeLogStd;
use crate::graph::{Morphology, NUM_VECTOR_CHANNELS, SHAPE_DIM};
use crate::nn::graph::{GroupedMlp, NodeHeads, PooledHead};
use crate::nn::subequivariant::{
    AxisTorque, ChannelMix, EquivariantUpdate, GramFold, NormalizedGram,
};
use crate::nn::{
    Activation, Gru, LayerNorm, Linear, Mlp, MlpConfig, ParamBuf, ParamLayout, Scalar,
};

pub use workspace::CoordigraphWorkspace;

/// The `kind` of a CoordiGraph policy in [`PolicySpec`] and [`PolicyConfig`](super::PolicyConfig).
pub const COORDIGRAPH_KIND: &str = "coordigraph";

/// Gain of orthogonal init in input, invariant, message and hidden layers.
const HIDDEN_GAIN: f64 = std::f64::consts::SQRT_2;
/// Gain of the channel mixing and the GRU blocks.
const UNIT_GAIN: f64 = 1.0;
/// Gain of the vector-update coefficients: small, so at initialisation each update is a perturbation of the
/// identity and the vectors' scale does not grow with depth.
pub const UPDATE_GAIN: f64 = 0.1;
/// Gain of the action heads' output layers (initial means near zero).
const ACTOR_HEAD_GAIN: f64 = 0.01;
/// Gain of the value head's output layer.
const CRITIC_HEAD_GAIN: f64 = 1.0;

/// One propagation layer.
#[derive(Clone, Debug, PartialEq)]
struct Layer {
    /// `Z' = [Z W_z, G]` (subequivariant only).
    mix: Option<ChannelMix>,
    /// `a = act(W_a [vech(Q), h, s] + b_a)`.
    invariant: Linear,
    messages: Messages,
    gru: Gru,
    /// `gram_norm: output`: `h ← LayerNorm(h + (GRU(m, h) − h)/(‖P‖_F + 1))`.
    norm: Option<LayerNorm>,
    /// `Z ← Z + Z' C(h)` (subequivariant, every layer but the last).
    update: Option<EquivariantUpdate>,
}

/// What one trunk of the policy carries on top of its propagation layers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Role {
    /// Torque heads, log σ and the value head (`critic: shared`).
    Full,
    /// Torque heads and log σ; the value comes from a separate critic trunk.
    Actor,
    /// The value head only (the separate critic, parameters `critic.*`).
    Critic,
}

/// How node states become action means.
#[derive(Clone, Debug, PartialEq)]
enum Torque {
    /// One scalar head per actuated node on `[vech(Q), h]`.
    Invariant(NodeHeads),
    /// Per actuated node `w = MLP_out(h)` (k wide), torque `⟨Z' w, axis⟩`.
    Axis { nets: GroupedMlp, head: AxisTorque },
    /// No torque head (the separate critic's trunk).
    Absent,
}

/// The CoordiGraph policy on one morphology.
#[derive(Clone, Debug)]
pub struct CoordigraphPolicy {
    config: CoordigraphConfig,
    morphology: Arc<Morphology>,
    index: GraphIndex,
    init_log_std: f64,
    act: Activation,
    /// Number of global vectors (2 with `directionality`, else 1).
    globals: usize,
    inputs: NodeInputs,
    /// Per node type: `act(W_in [x, s] + b_in)` to H.
    input_nets: Vec<Mlp>,
    layers: Vec<Layer>,
    gram: NormalizedGram,
    /// `vech(P) W_a = vech(R) (L W_a)` for the invariant layers (subequivariant only).
    fold: Option<GramFold>,
    torque: Torque,
    /// The value head on this trunk (none on the actor of a separate critic).
    value: Option<PooledHead>,
    /// None on the critic trunk.
    log_std: Option<TypeLogStd>,
    /// `critic: separate`: the value network, a trunk of its own with parameters `critic.*`, and their range.
    critic: Option<(Box<CoordigraphPolicy>, Range<usize>)>,
    layout: Arc<ParamLayout>,
}

impl CoordigraphPolicy {
    /// A CoordiGraph policy for `morphology`, log σ initialised to `init_log_std`. Its input is the morphology's
    /// [`FeatureLayout`](crate::graph::FeatureLayout) row.
    pub fn new(
        config: &CoordigraphConfig,
        morphology: Arc<Morphology>,
        init_log_std: f64,
    ) -> PolicyResult<Self> {
        config.validate().map_err(PolicyError::InvalidConfig)?;
        if !init_log_std.is_finite() {
            return Err(PolicyError::InvalidConfig(format!(
                "init_log_std must be finite, got {init_log_std}"
            )));
        }
        let mut layout = ParamLayout::new();
        let mut policy = match config.critic {
            CriticNetwork::Shared => {
                Self::build(config, &morphology, init_log_std, Role::Full, &mut layout)?
            }
            CriticNetwork::Separate => {
                let mut actor =
                    Self::build(config, &morphology, init_log_std, Role::Actor, &mut layout)?;
                let start = layout.len();
                let critic = layout.scoped("critic", |l| {
                    Self::build(config, &morphology, init_log_std, Role::Critic, l)
                })?;
                actor.critic = Some((Box::new(critic), start..layout.len()));
                actor
            }
        };
        let layout = Arc::new(layout);
        if let Some((critic, _)) = policy.critic.as_mut() {
            critic.layout = layout.clone();
        }
        policy.layout = layout;
        Ok(policy)
    }

    /// One trunk (input networks and propagation layers) with the heads of `role`, its parameters added to
    /// `layout`; the caller sets the final layout.
    fn build(
        config: &CoordigraphConfig,
        morphology: &Arc<Morphology>,
        init_log_std: f64,
        role: Role,
        layout: &mut ParamLayout,
    ) -> PolicyResult<Self> {
        let morphology = morphology.clone();
        let m = &*morphology;
        let index = GraphIndex::new(m)?;
        check_links_both_ways(m)?;
        let (h, k, tau) = (
            config.hidden,
            config.matrix_embedding,
            config.propagation_steps,
        );
        let subequivariant = config.subequivariant;
        let globals = if config.directionality { 2 } else { 1 };
        let act = config.activation.activation();
        let num_nodes = index.num_nodes();

        let inputs = NodeInputs::new(m, &index, globals, !subequivariant);
        let input_nets = m
            .node_types
            .iter()
            .enumerate()
            .map(|(t, ty)| {
                let raw = if subequivariant {
                    0
                } else {
                    3 * (NUM_VECTOR_CHANNELS + globals)
                };
                let width = ty.scalar_dim + raw;
                debug_assert!(index.groups.slots(t).is_empty() || inputs.width(t) == width);
                let config = MlpConfig::new(width + SHAPE_DIM, &[], h).with_output_activation(act);
                Mlp::new(layout, &format!("input.{}", ty.name), &config)
            })
            .collect();

        let gram = NormalizedGram::new(k);
        let q_width = if subequivariant { gram.output() } else { 0 };
        let edges = index.edge_slots(&m.edges(config.root_skip));
        let layers = (0..tau)
            .map(|l| {
                let p = format!("layer{l}");
                let mix = subequivariant.then(|| {
                    ChannelMix::new(layout, &format!("{p}.mix"), NUM_VECTOR_CHANNELS, k, globals)
                });
                let invariant = Linear::new(
                    layout,
                    &format!("{p}.invariant"),
                    q_width + h + SHAPE_DIM,
                    config.node_hidden,
                );
                let messages = Messages::new(
                    layout,
                    &format!("{p}.message"),
                    config.node_hidden,
                    h,
                    act,
                    &edges,
                    num_nodes,
                );
                let gru = Gru::new(layout, &format!("{p}.gru"), h, h);
                let norm = (config.gram_norm == GramNorm::Output)
                    .then(|| LayerNorm::new(layout, &format!("{p}.norm"), h));
                let update = (subequivariant && l + 1 < tau).then(|| {
                    EquivariantUpdate::new(
                        layout,
                        &format!("{p}.update"),
                        h,
                        k,
                        NUM_VECTOR_CHANNELS,
                    )
                });
                Layer {
                    mix,
                    invariant,
                    messages,
                    gru,
                    norm,
                    update,
                }
            })
            .collect();

        let torque = match (role, config.torque) {
            (Role::Critic, _) => Torque::Absent,
            (_, TorqueHead::Invariant) => Torque::Invariant(output_heads(
                layout,
                "output",
                m,
                &index,
                config.output,
                q_width + h,
                &config.network,
                config.activation,
            )),
            (_, TorqueHead::Axis) => Torque::Axis {
                nets: axis_weight_nets(layout, m, &index, config, act),
                head: AxisTorque::new(k),
            },
        };
        let value = (role != Role::Actor)
            .then(|| value_head(layout, "value", h, &config.network, config.activation));
        let log_std = (role != Role::Critic).then(|| TypeLogStd::new(layout, "log_std", m));
        Ok(Self {
            config: config.clone(),
            morphology,
            index,
            init_log_std,
            act,
            globals,
            inputs,
            input_nets,
            layers,
            gram,
            fold: subequivariant.then(|| GramFold::new(NUM_VECTOR_CHANNELS, k, globals)),
            torque,
            value,
            log_std,
            critic: None,
            layout: Arc::new(ParamLayout::new()),
        })
    }

    /// Rebuilds the policy a [`PolicySpec`] describes (e.g. one read from a checkpoint) on `morphology`.
    pub fn from_spec(spec: &PolicySpec, morphology: Arc<Morphology>) -> PolicyResult<Self> {
        let config: CoordigraphConfig = spec.config_of(COORDIGRAPH_KIND)?;
        let policy = Self::new(&config, morphology, spec.init_log_std)?;
        check_spec_fits(spec, &policy.morphology, policy.index.features.dim)?;
        Ok(policy)
    }

    /// The architecture settings.
    pub fn config(&self) -> &CoordigraphConfig {
        &self.config
    }
    /// The morphology the policy runs on.
    pub fn morphology(&self) -> &Arc<Morphology> {
        &self.morphology
    }
    /// The node-major indexing (slot order by node type).
    pub fn index(&self) -> &GraphIndex {
        &self.index
    }

    /// Width of the Gram block of the invariant inputs: k(k+1)/2 (0 without `subequivariant`).
    fn q_width(&self) -> usize {
        if self.config.subequivariant {
            self.gram.output()
        } else {
            0
        }
    }

    /// Width of the Gram block the invariant layers' GEMM reads: `vech(R)`, d(d+1)/2 with d = 7 + |G| (0 without
    /// `subequivariant`).
    fn fold_width(&self) -> usize {
        self.fold.map_or(0, |f| f.width())
    }

    fn init<T: Scalar>(&self, params: &mut ParamBuf<T>, rng: &mut impl Rng) {
        for net in &self.input_nets {
            net.init_orthogonal(params, HIDDEN_GAIN, HIDDEN_GAIN, rng);
        }
        for layer in &self.layers {
            if let Some(mix) = &layer.mix {
                mix.init_orthogonal(params, UNIT_GAIN, rng);
            }
            layer.invariant.init_orthogonal(params, HIDDEN_GAIN, rng);
            layer.messages.init_orthogonal(params, HIDDEN_GAIN, rng);
            layer.gru.init_orthogonal(params, UNIT_GAIN, rng);
            if let Some(norm) = &layer.norm {
                norm.init(params);
            }
            if let Some(update) = &layer.update {
                update.init_orthogonal(params, UPDATE_GAIN, rng);
            }
        }
        match &self.torque {
            Torque::Invariant(heads) => {
                heads.init_orthogonal(params, HIDDEN_GAIN, ACTOR_HEAD_GAIN, rng)
            }
            Torque::Axis { nets, .. } => {
                nets.init_orthogonal(params, HIDDEN_GAIN, ACTOR_HEAD_GAIN, rng)
            }
            Torque::Absent => {}
        }
        if let Some(value) = &self.value {
            value
                .mlp()
                .init_orthogonal(params, HIDDEN_GAIN, CRITIC_HEAD_GAIN, rng);
        }
        if let Some(log_std) = &self.log_std {
            log_std.init(params, self.init_log_std);
        }
        if let Some((critic, _)) = &self.critic {
            critic.init(params, rng);
        }
    }
}

/// The axis head's weight networks `w = MLP_out(h)` (k wide): `output.l*` for every actuated node, or
/// `output.{type}.l*` per joint type, with the slots each runs on.
fn axis_weight_nets(
    layout: &mut ParamLayout,
    m: &Morphology,
    index: &GraphIndex,
    config: &CoordigraphConfig,
    act: Activation,
) -> GroupedMlp {
    let net = MlpConfig::new(config.hidden, &config.network, config.matrix_embedding)
        .with_activation(act);
    let nets = match config.output {
        OutputNetworks::Shared => vec![(Mlp::new(layout, "output", &net), index.actuated_slots())],
        OutputNetworks::Separate => (1..m.node_types.len())
            .map(|t| {
                let name = format!("output.{}", m.node_types[t].name);
                (Mlp::new(layout, &name, &net), index.groups.slots(t))
            })
            .collect(),
    };
    GroupedMlp::new(index.num_nodes(), nets)
}

/// Messages are normalised by the degrees of both ends, so every link must be listed in both directions.
fn check_links_both_ways(m: &Morphology) -> PolicyResult<()> {
    for e in &m.tree_edges {
        if !m
            .tree_edges
            .iter()
            .any(|r| r.from == e.to && r.to == e.from)
        {
            return Err(PolicyError::InvalidConfig(format!(
                "morphology of `{}`: tree edge {} → {} has no reverse edge (links must be listed both ways)",
                m.env_name, e.from, e.to
            )));
        }
    }
    Ok(())
}
