//! NerveNet, the "traditional graph" policy (`kind: "nervenet"`), exactly as `docs/graph-policies.md` defines it.
//!
//! With H = `hidden`, E = `type_embedding`, T = `propagation_steps`, per node n of type t:
//!
//! 1. `x_n = [scalars_n, vectors_n (3·7, raw world-frame coordinates)]` (root nodes also read d's x and y when
//!    the task direction varies, `Morphology::direction_input`),
//!    `h0_n = [act(W_in,t x_n + b_in,t) (H − E), e_t (E)]`;
//! 2. T times: `m_v = mean_{u→v} M_{k(u→v)}(h_u)` with one message MLP `M_k(h) = W2 act(W1 h + b1) + b2` per
//!    edge kind (`tree`, and `root_skip` when enabled), then `h_v ← GRU_t(m_v, h_v)` per node type;
//! 3. action mean of actuated node v = `MLP_out(h_v^T)` (`shared`, or one per node type with `separate`);
//! 4. value = `MLP_value(mean_n h_n^T)`; log σ is one state-independent parameter per joint node type, shared
//!    by that type's actions (as CoordiGraph's), so no parameter depends on the number of nodes.
//!
//! # Parameters
//!
//! Named by node-type and edge-kind name, never by node index, so one config on two Centipedes gives one
//! [`ParamLayout`]: `input.{type}.l0`, `embedding.{type}` (1 × E), `message.{tree|root_skip}.l{0,1}`,
//! `gru.{type}.{ih,hh}`, `output.l*` or `output.{type}.l*`, `value.l*`, `log_std` (`1 × joint types`). The
//! `root_skip` network is
//! registered whenever the config enables it, even for a graph whose nodes are all tree-linked to the root.
//!
//! Initialisation (CleanRL's conventions where they apply): orthogonal weights with gain √2 in the input and
//! hidden layers, 1 for message outputs and GRU blocks, 0.01 for the action heads and 1 for the value head;
//! zero biases; type embeddings N(0, 1) (PyTorch's `nn.Embedding` default).
//!
//! # Computation
//!
//! Node states are node-major matrices (`nn::graph`): the slots sort nodes by type, so every per-type network
//! is one GEMM over `(batch · nodes of the type)` rows and each message MLP one GEMM over all
//! `batch · nodes` rows; messages are computed per node and averaged along edges by a [`BlockMap`]. With one
//! edge kind and every node receiving messages, the message output layer is folded into the GRU input maps
//! (the `folded` module: the same function at fewer operations).

mod folded;
mod pass;
mod propagate;
mod workspace;

use std::ops::Range;
use std::sync::Arc;

use rand::Rng;
use rand_distr::StandardNormal;

use self::folded::FoldedMessage;
use super::config::{CriticNetwork, NervenetConfig};
use super::error::{PolicyError, PolicyResult};
use super::graph_common::{check_spec_fits, output_heads, value_head, GraphIndex};
use super::spec::PolicySpec;
use super::type_log_std::TypeLogStd;
use crate::graph::{Edge, EdgeKind, Morphology, NUM_VECTOR_CHANNELS};
use crate::nn::graph::{in_degrees, BlockMap, GroupedColumns, GroupedGru, NodeHeads, PooledHead};
use crate::nn::{Activation, Gru, Mlp, MlpConfig, Param, ParamBuf, ParamLayout, Scalar};

pub use workspace::NervenetWorkspace;

/// The `kind` of a NerveNet policy in [`PolicySpec`] and [`PolicyConfig`](super::PolicyConfig).
pub const NERVENET_KIND: &str = "nervenet";

/// Gain of orthogonal init in input and hidden layers.
const HIDDEN_GAIN: f64 = std::f64::consts::SQRT_2;
/// Gain of the message networks' output layers and of the GRU blocks.
const UNIT_GAIN: f64 = 1.0;
/// Gain of the action heads' output layers (initial means near zero).
const ACTOR_HEAD_GAIN: f64 = 0.01;
/// Gain of the value head's output layer.
const CRITIC_HEAD_GAIN: f64 = 1.0;

/// One message network and the edges it sends along.
#[derive(Clone, Debug, PartialEq)]
struct MessageKind {
    mlp: Mlp,
    /// sender slot → receiver slot with weight `1 / in-degree(receiver)` (over all kinds).
    edges: BlockMap,
}

/// The NerveNet policy on one morphology.
#[derive(Clone, Debug)]
pub struct NervenetPolicy {
    config: NervenetConfig,
    morphology: Arc<Morphology>,
    index: GraphIndex,
    init_log_std: f64,
    /// Per node type: the flat-row columns its nodes read (scalars, then vectors).
    inputs: GroupedColumns,
    /// Per node type: `act(W_in x + b_in)` to H − E.
    input_nets: Vec<Mlp>,
    /// Per node type: its embedding (1 × E), `None` when E = 0.
    embeddings: Vec<Option<Param>>,
    /// Per edge kind present in the config (tree, then root_skip).
    messages: Vec<MessageKind>,
    /// The single message network split for folding into the GRUs ([`folded`]), when the graph allows it and
    /// folding is on.
    folded: Option<FoldedMessage>,
    gru: GroupedGru,
    /// The action heads (none on the separate critic's trunk).
    heads: Option<NodeHeads>,
    /// The value head on this trunk (none on the actor of a separate critic).
    value: Option<PooledHead>,
    /// None on the critic trunk.
    log_std: Option<TypeLogStd>,
    /// `critic: separate`: the value network, a trunk of its own with parameters `critic.*`, and their range.
    critic: Option<(Box<NervenetPolicy>, Range<usize>)>,
    layout: Arc<ParamLayout>,
}

/// What one trunk of the policy carries on top of its propagation steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Role {
    /// Action heads, log σ and the value head (`critic: shared`).
    Full,
    /// Action heads and log σ; the value comes from a separate critic trunk.
    Actor,
    /// The value head only (the separate critic, parameters `critic.*`).
    Critic,
}

impl NervenetPolicy {
    /// A NerveNet for `morphology`, log σ initialised to `init_log_std`. Its input is the morphology's
    /// [`FeatureLayout`](crate::graph::FeatureLayout) row.
    pub fn new(
        config: &NervenetConfig,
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

    /// One trunk (input networks, messages and GRUs) with the heads of `role`, its parameters added to
    /// `layout`; the caller sets the final layout.
    fn build(
        config: &NervenetConfig,
        morphology: &Arc<Morphology>,
        init_log_std: f64,
        role: Role,
        layout: &mut ParamLayout,
    ) -> PolicyResult<Self> {
        let morphology = morphology.clone();
        let m = &*morphology;
        let index = GraphIndex::new(m)?;
        let (h, e) = (config.hidden, config.type_embedding);
        let act = config.activation.activation();
        let num_nodes = index.num_nodes();

        // With a varying task direction (`Morphology::direction_input`) root nodes also read d's x and y.
        let direction_columns = |n: usize| {
            let d = index.features.direction();
            let read = m.direction_input && m.nodes[n].node_type == 0;
            (d..d + if read { 2 } else { 0 }).collect::<Vec<_>>()
        };
        let node_columns: Vec<Vec<usize>> = (0..num_nodes)
            .map(|n| {
                index
                    .scalar_columns(n)
                    .chain(index.vector_columns(n))
                    .chain(direction_columns(n))
                    .collect()
            })
            .collect();
        let inputs = GroupedColumns::new(&index.groups, &node_columns);
        let mut input_nets = Vec::with_capacity(m.node_types.len());
        let mut embeddings = Vec::with_capacity(m.node_types.len());
        for (t, ty) in m.node_types.iter().enumerate() {
            // A type's nodes read their scalars and the 3·7 vector coordinates.
            let width = ty.scalar_dim
                + 3 * NUM_VECTOR_CHANNELS
                + if m.direction_input && t == 0 { 2 } else { 0 };
            debug_assert!(index.groups.slots(t).is_empty() || inputs.width(t) == width);
            let config = MlpConfig::new(width, &[], h - e).with_output_activation(act);
            input_nets.push(Mlp::new(layout, &format!("input.{}", ty.name), &config));
            embeddings.push((e > 0).then(|| layout.add(format!("embedding.{}", ty.name), 1, e)));
        }

        let edges = m.edges(config.root_skip);
        let in_degree = receiver_degrees(&edges, num_nodes);
        let mut kinds = vec![EdgeKind::Tree];
        if config.root_skip {
            kinds.push(EdgeKind::RootSkip);
        }
        let messages: Vec<MessageKind> = kinds
            .into_iter()
            .map(|kind| {
                let name = match kind {
                    EdgeKind::Tree => "tree",
                    EdgeKind::RootSkip => "root_skip",
                };
                let mlp = Mlp::new(
                    layout,
                    &format!("message.{name}"),
                    &MlpConfig::new(h, &[config.node_hidden], h).with_activation(act),
                );
                let terms = edges.iter().filter(|e| e.kind == kind).map(|e| {
                    let (u, v) = (index.groups.slot(e.from), index.groups.slot(e.to));
                    (u, v, 1.0 / in_degree[e.to] as f64)
                });
                MessageKind {
                    mlp,
                    edges: BlockMap::new(num_nodes, num_nodes, terms),
                }
            })
            .collect();

        let folded = foldable(&messages, &in_degree);
        let cells = m
            .node_types
            .iter()
            .enumerate()
            .map(|(t, ty)| {
                let gru = Gru::new(layout, &format!("gru.{}", ty.name), h, h);
                (gru, index.groups.slots(t))
            })
            .collect();
        let gru = GroupedGru::new(num_nodes, cells);
        let heads = (role != Role::Critic).then(|| {
            output_heads(
                layout,
                "output",
                m,
                &index,
                config.output,
                h,
                &config.network,
                config.activation,
            )
        });
        let value = (role != Role::Actor)
            .then(|| value_head(layout, "value", h, &config.network, config.activation));
        let log_std = (role != Role::Critic).then(|| TypeLogStd::new(layout, "log_std", m));
        Ok(Self {
            config: config.clone(),
            morphology,
            index,
            init_log_std,
            inputs,
            input_nets,
            embeddings,
            messages,
            folded,
            gru,
            heads,
            value,
            log_std,
            critic: None,
            layout: Arc::new(ParamLayout::new()),
        })
    }

    /// Turns folding of the message output layer into the GRU input maps on or off (on by default wherever
    /// the graph allows it: one edge kind, every node receiving messages). Both compute the same function; off
    /// is the literal evaluation, kept to test the folded one against.
    pub fn with_folded_messages(mut self, on: bool) -> Self {
        let edges = self.morphology.edges(self.config.root_skip);
        self.folded = if on {
            foldable(
                &self.messages,
                &receiver_degrees(&edges, self.index.num_nodes()),
            )
        } else {
            None
        };
        self
    }

    /// Whether the message output layer is folded into the GRU input maps.
    pub fn folds_messages(&self) -> bool {
        self.folded.is_some()
    }

    /// Rebuilds the policy a [`PolicySpec`] describes (e.g. one read from a checkpoint) on `morphology`.
    pub fn from_spec(spec: &PolicySpec, morphology: Arc<Morphology>) -> PolicyResult<Self> {
        let config: NervenetConfig = spec.config_of(NERVENET_KIND)?;
        let policy = Self::new(&config, morphology, spec.init_log_std)?;
        check_spec_fits(spec, &policy.morphology, policy.index.features.dim)?;
        Ok(policy)
    }

    /// The architecture settings.
    pub fn config(&self) -> &NervenetConfig {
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

    fn init<T: Scalar>(&self, params: &mut ParamBuf<T>, rng: &mut impl Rng) {
        for net in &self.input_nets {
            net.init_orthogonal(params, HIDDEN_GAIN, HIDDEN_GAIN, rng);
        }
        for p in self.embeddings.iter().flatten() {
            for v in params.slice_mut(*p) {
                *v = T::from_f64(rng.sample::<f64, _>(StandardNormal));
            }
        }
        for kind in &self.messages {
            kind.mlp
                .init_orthogonal(params, HIDDEN_GAIN, UNIT_GAIN, rng);
        }
        self.gru.init_orthogonal(params, UNIT_GAIN, rng);
        if let Some(heads) = &self.heads {
            heads.init_orthogonal(params, HIDDEN_GAIN, ACTOR_HEAD_GAIN, rng);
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

/// Messages each node receives over `edges` (every kind).
fn receiver_degrees(edges: &[Edge], num_nodes: usize) -> Vec<usize> {
    in_degrees(edges.iter().map(|e| e.to), num_nodes)
}

/// The message network split for folding, when the mean over a node's incoming messages is one affine map
/// of their hidden layers: a single edge kind, every node receiving at least one message, and a message
/// network with a hidden layer and an identity output.
fn foldable(messages: &[MessageKind], in_degree: &[usize]) -> Option<FoldedMessage> {
    let [kind] = messages else {
        return None;
    };
    if in_degree.contains(&0) || kind.mlp.output_activation() != Activation::Identity {
        return None;
    }
    let (trunk, output) = kind.mlp.split_last()?;
    Some(FoldedMessage { trunk, output })
}
