//! Why a model has no morphology graph, or a graph does not fit a model.

use crate::envs::EnvError;
use crate::sim::JointType;

#[derive(Debug, thiserror::Error)]
pub enum GraphError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error("{env}: the model has no bodies besides the world")]
    NoBodies { env: String },
    #[error("{env}: {count} bodies hang from the world ({bodies}); a morphology graph needs exactly one agent")]
    SeveralTopBodies {
        env: String,
        count: usize,
        bodies: String,
    },
    #[error("{env}: the model has no actuators, so its graph would have no joint nodes")]
    NoActuators { env: String },
    #[error(
        "{env}: actuator {actuator} does not drive a joint (tendon, site or body transmission)"
    )]
    ActuatorNotOnJoint { env: String, actuator: String },
    #[error("{env}: actuator {actuator} drives {joint}, a {kind:?} joint; joint nodes need a hinge or slide joint")]
    ActuatorJointType {
        env: String,
        actuator: String,
        joint: String,
        kind: JointType,
    },
    #[error("{env}: joint {joint} is driven by two actuators, {first} and {second}")]
    SharedJoint {
        env: String,
        joint: String,
        first: String,
        second: String,
    },
    #[error(
        "{env}: joint {joint} (on body {body}) is neither actuated nor on the top body, so no node observes it"
    )]
    UnobservedJoint {
        env: String,
        joint: String,
        body: String,
    },
    #[error("{env}: {what} {id} has no name; node names and types come from names")]
    Unnamed {
        env: String,
        what: &'static str,
        id: usize,
    },
    #[error(
        "{env}: joint {joint} has no type name once side markers and digits are removed (nothing but `left`, `right`, digits and `_`)"
    )]
    EmptyTypeName { env: String, joint: String },
    #[error("{env}: joint {joint}'s type name is `root`, which is reserved for the root node")]
    ReservedTypeName { env: String, joint: String },
    #[error("{env}: the model's gravity is zero, so the gravity direction g is undefined")]
    ZeroGravity { env: String },
    #[error("the graph of {env} does not fit this model: {message}")]
    ModelMismatch { env: String, message: String },
}

pub type GraphResult<T> = Result<T, GraphError>;
