//! What both graph policies (NerveNet, CoordiGraph) derive from a [`Morphology`]: its validation, the slot order
//! of node-major matrices (nodes grouped by type), the actuated slots, per-node feature columns, and the
//! type-named output and value heads of `docs/graph-policies.md` ("Shared structure").
//!
//! Parameters are named by node-type name (never by node index), so one config on two agents of a family
//! (the Centipedes) gives one [`ParamLayout`].

use core::ops::Range;

use super::config::{ActivationName, OutputNetworks};
use super::error::{PolicyError, PolicyResult};
use super::spec::PolicySpec;
use crate::graph::{Edge, FeatureLayout, Morphology, NUM_VECTOR_CHANNELS};
use crate::nn::graph::{GroupedMlp, NodeGroups, NodeHeads, PooledHead};
use crate::nn::{Mlp, MlpConfig, ParamLayout};

/// Checks that a spec read from a checkpoint describes a policy of `morphology`'s dimensions (a graph policy's
/// parameters fit any graph of its family, but its input row and actions are the graph's own).
pub fn check_spec_fits(
    spec: &PolicySpec,
    morphology: &Morphology,
    input_dim: usize,
) -> PolicyResult<()> {
    let action_dim = morphology.action_dim;
    if (spec.input_dim, spec.action_dim) != (input_dim, action_dim) {
        return Err(PolicyError::BadSpec(format!(
            "the spec is for input {} and {} actions, the morphology of `{}` has input {input_dim} and \
             {action_dim} actions",
            spec.input_dim, spec.action_dim, morphology.env_name
        )));
    }
    Ok(())
}

/// Checks the invariants graph policies rely on, naming the first violation: node 0 is the root (type 0, no
/// action) and the only node of type 0; every other node drives exactly one action and every action has one
/// node; type indices, edge endpoints and shape rows fit; type names are unique (parameters are named by them).
pub fn validate_morphology(m: &Morphology) -> PolicyResult<()> {
    let bad = |what: String| {
        Err(PolicyError::InvalidConfig(format!(
            "morphology of `{}`: {what}",
            m.env_name
        )))
    };
    if m.nodes.is_empty() || m.node_types.is_empty() {
        return bad("no nodes or no node types".into());
    }
    for (i, t) in m.node_types.iter().enumerate() {
        if m.node_types[..i].iter().any(|u| u.name == t.name) {
            return bad(format!("node type name `{}` appears twice", t.name));
        }
    }
    if m.action_dim == 0 {
        return bad("no actions".into());
    }
    if m.action_dim + 1 != m.nodes.len() {
        return bad(format!(
            "{} nodes for {} actions (expected the root plus one node per action)",
            m.nodes.len(),
            m.action_dim
        ));
    }
    let mut action_seen = vec![false; m.action_dim];
    for (i, n) in m.nodes.iter().enumerate() {
        if n.node_type >= m.node_types.len() {
            return bad(format!(
                "node {i} (`{}`) has type {} of {}",
                n.name,
                n.node_type,
                m.node_types.len()
            ));
        }
        match (i, n.node_type, n.action) {
            (0, 0, None) => {}
            (0, _, _) => return bad("node 0 must be the root (type 0, no action)".into()),
            (_, 0, _) => return bad(format!("node {i} (`{}`) has the root's type 0", n.name)),
            (_, _, None) => return bad(format!("node {i} (`{}`) drives no action", n.name)),
            (_, _, Some(a)) if a >= m.action_dim => {
                return bad(format!(
                    "node {i} (`{}`) drives action {a} of {}",
                    n.name, m.action_dim
                ))
            }
            (_, _, Some(a)) if action_seen[a] => {
                return bad(format!("action {a} is driven by two nodes"))
            }
            (_, _, Some(a)) => action_seen[a] = true,
        }
    }
    for e in &m.tree_edges {
        if e.from >= m.nodes.len() || e.to >= m.nodes.len() || e.from == e.to {
            return bad(format!(
                "tree edge {} → {} is not between two distinct nodes",
                e.from, e.to
            ));
        }
    }
    if m.shape.len() != m.nodes.len() {
        return bad(format!(
            "{} shape rows for {} nodes",
            m.shape.len(),
            m.nodes.len()
        ));
    }
    Ok(())
}

/// A validated morphology's node-major indexing: slots grouped by node type (the root alone in slot 0, then
/// the actuated nodes), and the action of every slot.
#[derive(Clone, Debug, PartialEq)]
pub struct GraphIndex {
    /// Slot order: nodes sorted by type, then by node index.
    pub groups: NodeGroups,
    /// Action driven by the node in each slot (`None` for the root's slot 0).
    pub action_of_slot: Vec<Option<usize>>,
    /// The feature encoding the policy reads.
    pub features: FeatureLayout,
}

impl GraphIndex {
    /// Validates `m` ([`validate_morphology`]) and derives its indexing.
    pub fn new(m: &Morphology) -> PolicyResult<Self> {
        validate_morphology(m)?;
        let types: Vec<usize> = m.nodes.iter().map(|n| n.node_type).collect();
        let groups = NodeGroups::new(&types, m.node_types.len());
        let action_of_slot = (0..m.nodes.len())
            .map(|s| m.nodes[groups.node(s)].action)
            .collect();
        Ok(Self {
            groups,
            action_of_slot,
            features: m.feature_layout(),
        })
    }

    /// Number of nodes (= slots).
    pub fn num_nodes(&self) -> usize {
        self.groups.num_nodes()
    }

    /// Slots of the actuated nodes: every slot after the root's.
    pub fn actuated_slots(&self) -> Range<usize> {
        1..self.num_nodes()
    }

    /// `(sender slot, receiver slot)` of every edge.
    pub fn edge_slots(&self, edges: &[Edge]) -> Vec<(usize, usize)> {
        edges
            .iter()
            .map(|e| (self.groups.slot(e.from), self.groups.slot(e.to)))
            .collect()
    }

    /// Flat-row columns of `node`'s scalars.
    pub fn scalar_columns(&self, node: usize) -> Range<usize> {
        let start = self.features.scalar_offsets[node];
        start..start + self.features.scalar_dims[node]
    }

    /// Flat-row columns of `node`'s vector channels, channel after channel, xyz (3 · 7).
    pub fn vector_columns(&self, node: usize) -> Range<usize> {
        let start = self.features.vector(node, 0);
        start..start + 3 * NUM_VECTOR_CHANNELS
    }
}

/// Output networks: per actuated node an MLP (`network` hidden widths, output 1) on its `input`-wide state row;
/// `shared`: one network `{prefix}.l*` for every actuated node, `separate`: one `{prefix}.{type}.l*` per
/// non-root node type (registered for every type of the morphology, with or without nodes).
#[allow(clippy::too_many_arguments)]
pub fn output_heads(
    layout: &mut ParamLayout,
    prefix: &str,
    m: &Morphology,
    index: &GraphIndex,
    output: OutputNetworks,
    input: usize,
    network: &[usize],
    act: ActivationName,
) -> NodeHeads {
    let config = MlpConfig::new(input, network, 1).with_activation(act.activation());
    let nets = match output {
        OutputNetworks::Shared => vec![(Mlp::new(layout, prefix, &config), index.actuated_slots())],
        OutputNetworks::Separate => (1..m.node_types.len())
            .map(|t| {
                let name = format!("{prefix}.{}", m.node_types[t].name);
                (Mlp::new(layout, &name, &config), index.groups.slots(t))
            })
            .collect(),
    };
    NodeHeads::new(
        GroupedMlp::new(index.num_nodes(), nets),
        index.action_of_slot.clone(),
        m.action_dim,
    )
}

/// The value network `{prefix}.l*`: an MLP (`network` hidden widths, output 1) on the mean over nodes of the
/// `input`-wide node states.
pub fn value_head(
    layout: &mut ParamLayout,
    prefix: &str,
    input: usize,
    network: &[usize],
    act: ActivationName,
) -> PooledHead {
    let config = MlpConfig::new(input, network, 1).with_activation(act.activation());
    PooledHead::new(Mlp::new(layout, prefix, &config))
}
