//! The morphology graph of an agent and the flat per-sample feature encoding graph policies read.
//!
//! A [`Morphology`] is built once from a loaded model (see `graph::build`); a [`FeatureLayout`] says where each
//! node's scalars and 3-vectors sit in the flat observation row that `graph::GraphObserver` writes and the graph
//! policies read. Both are plain data so that policies can be built and tested on synthetic graphs too.

use serde::{Deserialize, Serialize};

/// Names of the per-node 3-vector channels, in encoding order (all in the world frame).
pub const VECTOR_CHANNELS: [&str; 7] = [
    "position", // node position minus the centroid of all nodes (the paper's eq. 6)
    "linear_velocity",
    "angular_velocity",
    "joint_axis",    // the joint's world-frame axis; zero for the root
    "body_x_axis",   // the node body's frame x axis (orientation)
    "body_z_axis",   // the node body's frame z axis (orientation)
    "contact_force", // external (contact) force on the node's body, cfrc_ext's force part
];
/// Index of the joint-axis channel in [`VECTOR_CHANNELS`].
pub const JOINT_AXIS_CHANNEL: usize = 3;
/// Number of vector channels per node.
pub const NUM_VECTOR_CHANNELS: usize = VECTOR_CHANNELS.len();
/// Global vectors after the node blocks: gravity direction g, then task direction d.
pub const NUM_GLOBAL_VECTORS: usize = 2;
/// Width of a node's static shape features (the paper's object-aware `s_i`, eq. 2).
pub const SHAPE_DIM: usize = 9;

/// A class of nodes that share networks (NerveNet's node types). Type 0 is always the root.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct NodeType {
    /// Canonical name: `root`, or the joint name without side markers and indices (`lefthip_3` → `hip`).
    pub name: String,
    /// Number of per-node scalar observations of this type.
    pub scalar_dim: usize,
}

/// One node: the root (top body and the non-motor joints on it) or one actuated joint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Node {
    /// The joint's name, or the root body's name.
    pub name: String,
    /// Index into [`Morphology::node_types`].
    pub node_type: usize,
    /// MuJoCo body id whose state the node observes (nB: a joint observes the body it moves).
    pub body: usize,
    /// MuJoCo joint id (None for the root).
    pub joint: Option<usize>,
    /// Index of the action (actuator) that drives this node's joint (None for the root).
    pub action: Option<usize>,
}

/// Why two nodes are connected: it selects NerveNet's message network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EdgeKind {
    /// Parent/child nesting of the MJCF bodies.
    Tree,
    /// The optional root-to-all skip connection.
    RootSkip,
}

/// A directed edge `from → to` (messages flow from `from` to `to`); undirected links appear in both directions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Edge {
    pub from: usize,
    pub to: usize,
    pub kind: EdgeKind,
}

/// An agent's morphology graph. Node 0 is the root.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Morphology {
    /// Environment the graph was built for.
    pub env_name: String,
    /// Root first, the others sorted by name, so agents of one family (the Centipedes) share type indices.
    pub node_types: Vec<NodeType>,
    pub nodes: Vec<Node>,
    /// Tree edges in both directions (no root skip edges; see [`Morphology::edges`]).
    pub tree_edges: Vec<Edge>,
    /// Static shape features per node, `nodes.len()` rows of [`SHAPE_DIM`].
    pub shape: Vec<[f64; SHAPE_DIM]>,
    /// Number of actions; every action has exactly one node.
    pub action_dim: usize,
    /// The task direction varies between episodes and the flat observation shows it (`observe_direction`):
    /// NerveNet's root nodes then also read d's horizontal coordinates. Not a property of the model, so
    /// `from_model` leaves it off; `GraphObserver::for_env` and `Morphology::for_env` set it from the settings.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub direction_input: bool,
}

impl Morphology {
    pub fn num_nodes(&self) -> usize {
        self.nodes.len()
    }

    /// The edges messages flow along: the tree edges, plus root↔node skip edges (both directions, for every node
    /// not already linked to the root by a tree edge) when `root_skip` is on.
    pub fn edges(&self, root_skip: bool) -> Vec<Edge> {
        let mut edges = self.tree_edges.clone();
        if root_skip {
            for node in 1..self.nodes.len() {
                let linked = self
                    .tree_edges
                    .iter()
                    .any(|e| (e.from == 0 && e.to == node) || (e.from == node && e.to == 0));
                if !linked {
                    for (from, to) in [(0, node), (node, 0)] {
                        edges.push(Edge {
                            from,
                            to,
                            kind: EdgeKind::RootSkip,
                        });
                    }
                }
            }
        }
        edges
    }

    /// Node index of every action, in action order.
    pub fn action_nodes(&self) -> Vec<usize> {
        let mut out = vec![usize::MAX; self.action_dim];
        for (i, node) in self.nodes.iter().enumerate() {
            if let Some(a) = node.action {
                out[a] = i;
            }
        }
        out
    }

    /// The flat encoding of this graph's features.
    pub fn feature_layout(&self) -> FeatureLayout {
        FeatureLayout::new(
            self.nodes
                .iter()
                .map(|n| self.node_types[n.node_type].scalar_dim)
                .collect(),
        )
    }
}

/// Where everything sits in one flat feature row:
/// `[scalars of node 0, node 1, …][vectors: node-major, channel, xyz][g xyz][d xyz]`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FeatureLayout {
    /// Offset of each node's scalars.
    pub scalar_offsets: Vec<usize>,
    /// Number of scalars of each node.
    pub scalar_dims: Vec<usize>,
    /// Offset of node 0's first vector channel.
    pub vector_offset: usize,
    /// Offset of g; d follows at `globals_offset + 3`.
    pub globals_offset: usize,
    /// Total row width.
    pub dim: usize,
}

impl FeatureLayout {
    pub fn new(scalar_dims: Vec<usize>) -> FeatureLayout {
        let mut scalar_offsets = Vec::with_capacity(scalar_dims.len());
        let mut offset = 0;
        for &d in &scalar_dims {
            scalar_offsets.push(offset);
            offset += d;
        }
        let vector_offset = offset;
        let globals_offset = vector_offset + scalar_dims.len() * NUM_VECTOR_CHANNELS * 3;
        FeatureLayout {
            scalar_offsets,
            scalar_dims,
            vector_offset,
            globals_offset,
            dim: globals_offset + NUM_GLOBAL_VECTORS * 3,
        }
    }

    pub fn num_nodes(&self) -> usize {
        self.scalar_dims.len()
    }

    /// Offset of `channel`'s x coordinate for `node`.
    pub fn vector(&self, node: usize, channel: usize) -> usize {
        self.vector_offset + (node * NUM_VECTOR_CHANNELS + channel) * 3
    }

    /// Offset of the gravity direction g.
    pub fn gravity(&self) -> usize {
        self.globals_offset
    }

    /// Offset of the task direction d.
    pub fn direction(&self) -> usize {
        self.globals_offset + 3
    }
}
