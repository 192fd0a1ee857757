//! Morphology graphs: an agent's nodes, node types and edges, and the per-node features graph policies read.

pub mod build;
pub mod error;
pub mod layout;
pub mod observer;

pub use build::{joint_type_name, JOINT_SCALARS, ROOT_SCALARS, ROOT_TYPE, SHAPE_FEATURES};
pub use error::{GraphError, GraphResult};
pub use layout::{
    Edge, EdgeKind, FeatureLayout, Morphology, Node, NodeType, JOINT_AXIS_CHANNEL,
    NUM_GLOBAL_VECTORS, NUM_VECTOR_CHANNELS, SHAPE_DIM, VECTOR_CHANNELS,
};
pub use observer::{GraphObserver, TASK_DIRECTION};
