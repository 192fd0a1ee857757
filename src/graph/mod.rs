//! Morphology graphs: an agent's nodes, node types and edges, and the per-node features graph policies read.

pub mod layout;

pub use layout::{
    Edge, EdgeKind, FeatureLayout, Morphology, Node, NodeType, JOINT_AXIS_CHANNEL,
    NUM_GLOBAL_VECTORS, NUM_VECTOR_CHANNELS, SHAPE_DIM, VECTOR_CHANNELS,
};
