//! Building an agent's [`Morphology`] from its compiled model (docs/graph-policies.md, "The morphology graph").
//!
//! - **Root** (node 0): the one body hanging from the world, with every joint on it that no actuator drives.
//! - **Joint nodes**: one per actuator, in actuator order; each drives one hinge or slide joint, and the node
//!   observes the body that joint moves.
//! - **Types**: `root`, and for a joint its name with side markers and indices removed ([`joint_type_name`]);
//!   sorted by name after `root`.
//! - **Tree edges**: a joint node is linked to the nodes of the nearest strict ancestor body that has any (the top
//!   body always has the root), and nodes on the same body are linked to each other; every link in both directions.
//! - **Shape** ([`SHAPE_FEATURES`]): of the node's body, log(1 + mass), its geoms counted by type, the mean of their
//!   size vectors.
//!
//! Anything the graph cannot represent (a second agent, an actuator on a ball joint, a passive joint below the top
//! body, unnamed joints) is an error naming it.

use std::collections::BTreeSet;

use serde_json::Value;

use super::error::{GraphError, GraphResult};
use super::layout::{Edge, EdgeKind, Morphology, Node, NodeType, SHAPE_DIM};
use crate::envs::make_env;
use crate::sim::{GeomType, JointType, Model, ObjectKind};

/// Name of the root node's type (type 0).
pub const ROOT_TYPE: &str = "root";
/// Scalars per root node: the height (z) of the top body.
pub const ROOT_SCALARS: usize = 1;
/// Scalars per joint node: the joint's position and velocity.
pub const JOINT_SCALARS: usize = 2;
/// The entries of a node's shape row, in order.
pub const SHAPE_FEATURES: [&str; SHAPE_DIM] = [
    "log1p_mass",
    "capsules",
    "spheres",
    "boxes",
    "cylinders",
    "other_geoms",
    "mean_size_0",
    "mean_size_1",
    "mean_size_2",
];

/// The type name of a joint: its name split at `_`, each piece stripped of a leading `left` or `right` (any case)
/// and of every digit, empty pieces dropped, the rest joined with `_`.
///
/// `lefthip_3` → `hip`, `thigh_left_joint` → `thigh_joint`, `right_knee` → `knee`, `right_shoulder1` → `shoulder`,
/// `bodyupdown_2` → `bodyupdown`. So Hopper's and Walker2d's legs share the types `thigh_joint`, `leg_joint` and
/// `foot_joint`, and every Centipede has the types `ankle`, `body`, `bodyupdown` and `hip`. A piece that merely
/// begins with "left" or "right" loses it too (`rightangle` → `angle`).
pub fn joint_type_name(joint: &str) -> String {
    joint
        .split('_')
        .map(|piece| {
            let lower = piece.to_ascii_lowercase();
            let marker = ["left", "right"]
                .iter()
                .find(|side| lower.starts_with(*side))
                .map_or(0, |side| side.len());
            piece[marker..]
                .chars()
                .filter(|c| !c.is_ascii_digit())
                .collect::<String>()
        })
        .filter(|piece| !piece.is_empty())
        .collect::<Vec<_>>()
        .join("_")
}

impl Morphology {
    /// The morphology graph of `model`, for the environment called `env_name`.
    pub fn from_model(env_name: &str, model: &Model) -> GraphResult<Morphology> {
        let env = || env_name.to_string();
        let top = top_body(env_name, model)?;
        let joints = actuated_joints(env_name, model)?;
        check_passive_joints(env_name, model, top, &joints)?;

        let root_name = model
            .name(ObjectKind::Body, top)
            .ok_or(GraphError::Unnamed {
                env: env(),
                what: "body",
                id: top,
            })?
            .to_string();
        let mut joint_nodes = Vec::with_capacity(joints.len());
        for (action, &joint) in joints.iter().enumerate() {
            let name = model
                .name(ObjectKind::Joint, joint)
                .ok_or(GraphError::Unnamed {
                    env: env(),
                    what: "joint",
                    id: joint,
                })?
                .to_string();
            let type_name = joint_type_name(&name);
            if type_name.is_empty() {
                return Err(GraphError::EmptyTypeName {
                    env: env(),
                    joint: name,
                });
            }
            if type_name == ROOT_TYPE {
                return Err(GraphError::ReservedTypeName {
                    env: env(),
                    joint: name,
                });
            }
            joint_nodes.push((name, type_name, joint, action));
        }

        let type_names: BTreeSet<&str> = joint_nodes.iter().map(|n| n.1.as_str()).collect();
        let mut node_types = vec![NodeType {
            name: ROOT_TYPE.into(),
            scalar_dim: ROOT_SCALARS,
        }];
        node_types.extend(type_names.iter().map(|name| NodeType {
            name: name.to_string(),
            scalar_dim: JOINT_SCALARS,
        }));
        let type_index = |name: &str| {
            node_types
                .iter()
                .position(|t| t.name == name)
                .expect("every joint type name is in the list")
        };

        let jnt_body = model.jnt_bodyid();
        let mut nodes = vec![Node {
            name: root_name,
            node_type: 0,
            body: top,
            joint: None,
            action: None,
        }];
        for (name, type_name, joint, action) in &joint_nodes {
            nodes.push(Node {
                name: name.clone(),
                node_type: type_index(type_name),
                body: jnt_body[*joint] as usize,
                joint: Some(*joint),
                action: Some(*action),
            });
        }

        let tree_edges = tree_edges(model, top, &nodes);
        let shape = nodes.iter().map(|n| body_shape(model, n.body)).collect();
        Ok(Morphology {
            env_name: env(),
            node_types,
            nodes,
            tree_edges,
            shape,
            action_dim: model.nu(),
            direction_input: false,
        })
    }

    /// The morphology of environment `name` built with `settings` (a JSON object of its config keys, or null).
    pub fn for_env(name: &str, settings: &Value) -> GraphResult<Morphology> {
        let env = make_env(name, settings)?;
        let mut morphology = Morphology::from_model(&env.spec().name, env.data().model())?;
        morphology.direction_input = env.spec().observes_direction;
        Ok(morphology)
    }
}

/// A body's name, or `#id` when it has none (for messages only).
pub(super) fn body_label(model: &Model, body: usize) -> String {
    model
        .name(ObjectKind::Body, body)
        .map_or_else(|| format!("#{body}"), str::to_string)
}

fn joint_label(model: &Model, joint: usize) -> String {
    model
        .name(ObjectKind::Joint, joint)
        .map_or_else(|| format!("#{joint}"), str::to_string)
}

fn actuator_label(model: &Model, actuator: usize) -> String {
    model
        .name(ObjectKind::Actuator, actuator)
        .map_or_else(|| format!("#{actuator}"), str::to_string)
}

/// The one body whose parent is the world.
fn top_body(env: &str, model: &Model) -> GraphResult<usize> {
    let parent = model.body_parentid();
    let tops: Vec<usize> = (1..model.nbody()).filter(|&b| parent[b] == 0).collect();
    match tops.as_slice() {
        [] => Err(GraphError::NoBodies { env: env.into() }),
        [top] => Ok(*top),
        _ => Err(GraphError::SeveralTopBodies {
            env: env.into(),
            count: tops.len(),
            bodies: tops
                .iter()
                .map(|&b| body_label(model, b))
                .collect::<Vec<_>>()
                .join(", "),
        }),
    }
}

/// The joint of every actuator, in actuator order; each a hinge or slide joint driven by no other actuator.
fn actuated_joints(env: &str, model: &Model) -> GraphResult<Vec<usize>> {
    if model.nu() == 0 {
        return Err(GraphError::NoActuators { env: env.into() });
    }
    let mut driver: Vec<Option<usize>> = vec![None; model.njnt()];
    let mut joints = Vec::with_capacity(model.nu());
    for actuator in 0..model.nu() {
        let joint =
            model
                .actuator_joint(actuator)
                .ok_or_else(|| GraphError::ActuatorNotOnJoint {
                    env: env.into(),
                    actuator: actuator_label(model, actuator),
                })?;
        let kind = model.joint_type(joint);
        if !matches!(kind, JointType::Hinge | JointType::Slide) {
            return Err(GraphError::ActuatorJointType {
                env: env.into(),
                actuator: actuator_label(model, actuator),
                joint: joint_label(model, joint),
                kind,
            });
        }
        if let Some(first) = driver[joint] {
            return Err(GraphError::SharedJoint {
                env: env.into(),
                joint: joint_label(model, joint),
                first: actuator_label(model, first),
                second: actuator_label(model, actuator),
            });
        }
        driver[joint] = Some(actuator);
        joints.push(joint);
    }
    Ok(joints)
}

/// Joints no actuator drives belong to the root, so they must be on the top body.
fn check_passive_joints(
    env: &str,
    model: &Model,
    top: usize,
    actuated: &[usize],
) -> GraphResult<()> {
    let jnt_body = model.jnt_bodyid();
    match (0..model.njnt()).find(|j| !actuated.contains(j) && jnt_body[*j] as usize != top) {
        None => Ok(()),
        Some(joint) => Err(GraphError::UnobservedJoint {
            env: env.into(),
            joint: joint_label(model, joint),
            body: body_label(model, jnt_body[joint] as usize),
        }),
    }
}

/// Undirected links along the body tree, each as two directed tree edges, ordered by (lower, higher) node index.
fn tree_edges(model: &Model, top: usize, nodes: &[Node]) -> Vec<Edge> {
    let parent = model.body_parentid();
    let mut nodes_of_body: Vec<Vec<usize>> = vec![Vec::new(); model.nbody()];
    for (index, node) in nodes.iter().enumerate() {
        nodes_of_body[node.body].push(index);
    }
    let mut links = BTreeSet::new();
    for (index, node) in nodes.iter().enumerate().skip(1) {
        let mut linked: Vec<usize> = nodes_of_body[node.body].clone();
        if node.body != top {
            // Every body below the top has the top among its ancestors, and the top holds the root.
            let mut ancestor = parent[node.body] as usize;
            while nodes_of_body[ancestor].is_empty() && ancestor != top {
                ancestor = parent[ancestor] as usize;
            }
            linked.extend(&nodes_of_body[ancestor]);
        }
        for other in linked.into_iter().filter(|&o| o != index) {
            links.insert((index.min(other), index.max(other)));
        }
    }
    links
        .into_iter()
        .flat_map(|(a, b)| {
            [(a, b), (b, a)].map(|(from, to)| Edge {
                from,
                to,
                kind: EdgeKind::Tree,
            })
        })
        .collect()
}

/// [`SHAPE_FEATURES`] of `body`.
fn body_shape(model: &Model, body: usize) -> [f64; SHAPE_DIM] {
    let mut shape = [0.0; SHAPE_DIM];
    shape[0] = model.body_mass()[body].ln_1p();
    let first = model.body_geomadr()[body].max(0) as usize;
    let count = model.body_geomnum()[body] as usize;
    let sizes = model.geom_size();
    for geom in first..first + count {
        let slot = match model.geom_type(geom) {
            GeomType::Capsule => 1,
            GeomType::Sphere => 2,
            GeomType::Box => 3,
            GeomType::Cylinder => 4,
            _ => 5,
        };
        shape[slot] += 1.0;
        for k in 0..3 {
            shape[6 + k] += sizes[3 * geom + k] / count as f64;
        }
    }
    shape
}

#[cfg(test)]
mod tests {
    use super::joint_type_name;

    #[test]
    fn type_names_drop_side_markers_indices_and_empty_pieces() {
        for (joint, expected) in [
            ("lefthip_3", "hip"),
            ("righthip_12", "hip"),
            ("thigh_left_joint", "thigh_joint"),
            ("thigh_joint", "thigh_joint"),
            ("right_knee", "knee"),
            ("left_hip_x", "hip_x"),
            ("right_shoulder1", "shoulder"),
            ("ankle_0", "ankle"),
            ("body_1", "body"),
            ("bodyupdown_1", "bodyupdown"),
            ("bthigh", "bthigh"),
            ("abdomen_z", "abdomen_z"),
            ("Left_Arm", "Arm"),
            ("left_1", ""),
        ] {
            assert_eq!(joint_type_name(joint), expected, "{joint}");
        }
    }
}
