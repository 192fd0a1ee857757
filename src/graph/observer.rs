//! Per-node features of a morphology graph, read from the simulator state into one flat row ([`FeatureLayout`]).
//!
//! Scalars: the root's height; a joint's position and velocity. World-frame 3-vectors ([`VECTOR_CHANNELS`]): the
//! node's point minus the centroid of all node points (the root's point is its body origin, a joint node's its
//! joint anchor), that point's linear velocity as a point of the node's body, the body's angular velocity, the
//! joint's axis (zero for the root), the body frame's x and z axes, the force part of the body's external (contact)
//! force. Globals: the gravity direction g (the model's gravity, normalised) and the task direction d (the
//! environment's, +x unless its settings give another heading; see `envs::direction`).
//!
//! The state is read as the environment left it: after a step that is MuJoCo's post-step state, whose derived
//! quantities (positions, velocities) belong to the last substep's start, as in the environments' own observations.

use std::sync::Arc;

use nalgebra::Vector3;
use serde_json::Value;

use super::error::{GraphError, GraphResult};
use super::layout::{FeatureLayout, Morphology, NUM_VECTOR_CHANNELS};
use crate::envs::{make_env, EnvMaker, GroupKind, ObsGroups, Observer};
use crate::sim::{Data, Model, ModelSizes};

/// The default task direction d: the original tasks reward progress along +x.
pub const TASK_DIRECTION: [f64; 3] = crate::envs::direction::DEFAULT_DIRECTION;

/// Where one node's features come from, resolved once.
#[derive(Debug, Clone, Copy, PartialEq)]
struct NodeSource {
    body: usize,
    /// Joint id, its qpos address and dof address (None for the root).
    joint: Option<(usize, usize, usize)>,
    /// The body whose `subtree_com` is the reference point of this body's `cvel`.
    tree_root: usize,
}

/// Writes a morphology's features from simulator states. Shared by every environment slot (`Arc`), immutable.
#[derive(Debug, Clone)]
pub struct GraphObserver {
    morphology: Arc<Morphology>,
    layout: FeatureLayout,
    sources: Vec<NodeSource>,
    sizes: ModelSizes,
    groups: ObsGroups,
    description: String,
}

impl GraphObserver {
    /// An observer of `morphology` on states of `model`; fails when the graph's bodies and joints are not those of
    /// the model or the model has no gravity.
    pub fn new(morphology: Arc<Morphology>, model: &Model) -> GraphResult<GraphObserver> {
        let mismatch = |message: String| GraphError::ModelMismatch {
            env: morphology.env_name.clone(),
            message,
        };
        check_structure(&morphology).map_err(mismatch)?;
        check_gravity(model).map_err(|_| GraphError::ZeroGravity {
            env: morphology.env_name.clone(),
        })?;
        let rootid = model.body_rootid();
        let (jnt_body, qposadr, dofadr) =
            (model.jnt_bodyid(), model.jnt_qposadr(), model.jnt_dofadr());
        let mut sources = Vec::with_capacity(morphology.num_nodes());
        for (index, node) in morphology.nodes.iter().enumerate() {
            if node.body >= model.nbody() {
                return Err(mismatch(format!(
                    "node {index} ({}) observes body {}, the model has {} bodies",
                    node.name,
                    node.body,
                    model.nbody()
                )));
            }
            let joint = match node.joint {
                None => None,
                Some(j) if j < model.njnt() && jnt_body[j] as usize == node.body => {
                    Some((j, qposadr[j] as usize, dofadr[j] as usize))
                }
                Some(j) => {
                    return Err(mismatch(format!(
                        "node {index} ({}) has joint {j}, which is not a joint of body {} in this model",
                        node.name, node.body
                    )))
                }
            };
            sources.push(NodeSource {
                body: node.body,
                joint,
                tree_root: rootid[node.body] as usize,
            });
        }
        if morphology.action_dim != model.nu() {
            return Err(mismatch(format!(
                "the graph has {} actions, the model {} actuators",
                morphology.action_dim,
                model.nu()
            )));
        }
        let layout = morphology.feature_layout();
        let groups = feature_groups(&morphology, &layout);
        let description = describe(&morphology, &layout);
        Ok(GraphObserver {
            morphology,
            layout,
            sources,
            sizes: model.sizes(),
            groups,
            description,
        })
    }

    /// The morphology of `model` and an observer of it.
    pub fn from_model(env_name: &str, model: &Model) -> GraphResult<GraphObserver> {
        GraphObserver::new(Arc::new(Morphology::from_model(env_name, model)?), model)
    }

    /// An observer for the environments `maker` builds (one is built to read its model).
    pub fn for_maker(maker: &EnvMaker) -> GraphResult<GraphObserver> {
        GraphObserver::for_env(&maker.name, &maker.overrides)
    }

    /// An observer for environment `name` with `settings` (a JSON object of its config keys, or null).
    /// When the environment shows its task direction in its own observation (`observe_direction`), the
    /// morphology says so too ([`Morphology::direction_input`]): NerveNet then reads d.
    pub fn for_env(name: &str, settings: &Value) -> GraphResult<GraphObserver> {
        let env = make_env(name, settings)?;
        let mut morphology = Morphology::from_model(&env.spec().name, env.data().model())?;
        morphology.direction_input = env.spec().observes_direction;
        GraphObserver::new(Arc::new(morphology), env.data().model())
    }

    pub fn morphology(&self) -> &Arc<Morphology> {
        &self.morphology
    }

    pub fn layout(&self) -> &FeatureLayout {
        &self.layout
    }

    /// Writes the features of `data`'s state into `out`, with the default task direction d = +x; checks that
    /// `data` is a state of a model like the one this observer was made for and that `out` has
    /// [`FeatureLayout::dim`] entries.
    pub fn write_features(&self, data: &Data, out: &mut [f64]) -> GraphResult<()> {
        self.write_task_features(data, TASK_DIRECTION, out)
    }

    /// [`GraphObserver::write_features`] with the task direction `direction` (an environment's
    /// [`crate::envs::Env::task_direction`]).
    pub fn write_task_features(
        &self,
        data: &Data,
        direction: [f64; 3],
        out: &mut [f64],
    ) -> GraphResult<()> {
        let mismatch = |message: String| GraphError::ModelMismatch {
            env: self.morphology.env_name.clone(),
            message,
        };
        if out.len() != self.layout.dim {
            return Err(mismatch(format!(
                "feature buffer has {} entries, the layout {}",
                out.len(),
                self.layout.dim
            )));
        }
        self.check_model(data.model()).map_err(mismatch)?;
        self.write(data, direction, out);
        Ok(())
    }

    /// The unchecked body of [`GraphObserver::write_task_features`]; allocates nothing.
    fn write(&self, data: &Data, direction: [f64; 3], out: &mut [f64]) {
        let layout = &self.layout;
        let (qpos, qvel) = (data.qpos(), data.qvel());
        let (xpos, xanchor, xaxis, xmat) = (data.xpos(), data.xanchor(), data.xaxis(), data.xmat());
        let (cvel, subtree_com, cfrc_ext) = (data.cvel(), data.subtree_com(), data.cfrc_ext());
        let mut centroid = Vector3::zeros();
        for (n, source) in self.sources.iter().enumerate() {
            let b = source.body;
            let scalars = &mut out[layout.scalar_offsets[n]..][..layout.scalar_dims[n]];
            let point = match source.joint {
                None => {
                    scalars[0] = xpos[3 * b + 2];
                    vec3(xpos, b)
                }
                Some((j, qadr, dadr)) => {
                    scalars[0] = qpos[qadr];
                    scalars[1] = qvel[dadr];
                    vec3(xanchor, j)
                }
            };
            // cvel is the body's spatial velocity [angular; linear] about its tree's subtree_com.
            let omega = vec3(&cvel[6 * b..], 0);
            let linear = vec3(&cvel[6 * b + 3..], 0);
            // The linear part shifted to the node's point: v_p = v_c + ω × (p − c).
            let velocity = linear + omega.cross(&(point - vec3(subtree_com, source.tree_root)));
            let axis = source
                .joint
                .map_or(Vector3::zeros(), |(j, _, _)| vec3(xaxis, j));
            // xmat is row-major: the body frame's x and z axes are its first and last columns.
            let m = &xmat[9 * b..9 * b + 9];
            // In the order of VECTOR_CHANNELS (checked by the test below).
            let channels: [Vector3<f64>; NUM_VECTOR_CHANNELS] = [
                point,
                velocity,
                omega,
                axis,
                Vector3::new(m[0], m[3], m[6]),
                Vector3::new(m[2], m[5], m[8]),
                vec3(&cfrc_ext[6 * b + 3..], 0),
            ];
            for (channel, value) in channels.iter().enumerate() {
                out[layout.vector(n, channel)..][..3].copy_from_slice(value.as_slice());
            }
            centroid += point;
        }
        let nodes = self.sources.len() as f64;
        for n in 0..self.sources.len() {
            let position = &mut out[layout.vector(n, 0)..][..3];
            for k in 0..3 {
                position[k] -= centroid[k] / nodes;
            }
        }
        let gravity = Vector3::from(data.model().gravity()).normalize();
        out[layout.gravity()..][..3].copy_from_slice(gravity.as_slice());
        out[layout.direction()..][..3].copy_from_slice(&direction);
    }
}

/// Entry `index` of an array of 3-vectors.
fn vec3(values: &[f64], index: usize) -> Vector3<f64> {
    Vector3::from_column_slice(&values[3 * index..3 * index + 3])
}

fn check_gravity(model: &Model) -> Result<(), String> {
    if model.gravity().iter().any(|g| *g != 0.0) {
        Ok(())
    } else {
        Err("the model's gravity is zero, so the gravity direction g is undefined".into())
    }
}

/// Internal consistency of a morphology that may have come from a file.
fn check_structure(morphology: &Morphology) -> Result<(), String> {
    let nodes = morphology.num_nodes();
    if nodes == 0 || morphology.nodes[0].joint.is_some() || morphology.nodes[0].node_type != 0 {
        return Err("node 0 must be the root (type 0, no joint)".into());
    }
    if morphology.shape.len() != nodes {
        return Err(format!(
            "{} shape rows for {nodes} nodes",
            morphology.shape.len()
        ));
    }
    for (index, node) in morphology.nodes.iter().enumerate() {
        let Some(node_type) = morphology.node_types.get(node.node_type) else {
            return Err(format!(
                "node {index} has type {}, there are {} types",
                node.node_type,
                morphology.node_types.len()
            ));
        };
        let expected = if node.joint.is_some() { 2 } else { 1 };
        if node_type.scalar_dim != expected {
            return Err(format!(
                "node {index} ({}) has type {} with {} scalars, the observer writes {expected}",
                node.name, node_type.name, node_type.scalar_dim
            ));
        }
    }
    Ok(())
}

/// Scalars: one Centered group per (node type, scalar); vectors: one Vector3 group per channel; g and d: Raw.
fn feature_groups(morphology: &Morphology, layout: &FeatureLayout) -> ObsGroups {
    let mut first_group_of_type = Vec::with_capacity(morphology.node_types.len());
    let mut kinds = Vec::new();
    for node_type in &morphology.node_types {
        first_group_of_type.push(kinds.len());
        kinds.extend(std::iter::repeat_n(
            GroupKind::Centered,
            node_type.scalar_dim,
        ));
    }
    let first_vector_group = kinds.len();
    kinds.extend([GroupKind::Vector3; NUM_VECTOR_CHANNELS]);
    let (gravity_group, direction_group) = (kinds.len(), kinds.len() + 1);
    kinds.extend([GroupKind::Raw, GroupKind::Raw]);

    let mut group_of = vec![usize::MAX; layout.dim];
    for (n, node) in morphology.nodes.iter().enumerate() {
        for f in 0..layout.scalar_dims[n] {
            group_of[layout.scalar_offsets[n] + f] = first_group_of_type[node.node_type] + f;
        }
        for channel in 0..NUM_VECTOR_CHANNELS {
            group_of[layout.vector(n, channel)..][..3].fill(first_vector_group + channel);
        }
    }
    group_of[layout.gravity()..][..3].fill(gravity_group);
    group_of[layout.direction()..][..3].fill(direction_group);
    // A node type without nodes would leave its groups empty; Morphology::from_model makes types from nodes.
    let mut groups = ObsGroups { kinds, group_of };
    drop_empty_groups(&mut groups);
    groups
}

/// Renumbers the groups so that every group has a coordinate (a hand-written morphology may list unused types).
fn drop_empty_groups(groups: &mut ObsGroups) {
    let mut used = vec![false; groups.kinds.len()];
    for &g in &groups.group_of {
        used[g] = true;
    }
    let mut renumber = vec![usize::MAX; used.len()];
    let mut kinds = Vec::with_capacity(used.len());
    for (g, &is_used) in used.iter().enumerate() {
        if is_used {
            renumber[g] = kinds.len();
            kinds.push(groups.kinds[g]);
        }
    }
    for g in &mut groups.group_of {
        *g = renumber[*g];
    }
    groups.kinds = kinds;
}

fn describe(morphology: &Morphology, layout: &FeatureLayout) -> String {
    let json = serde_json::to_vec(morphology).expect("a morphology serialises");
    format!(
        "graph observer of {} ({} nodes, {} types, {} features, morphology crc32 {:08x})",
        morphology.env_name,
        morphology.num_nodes(),
        morphology.node_types.len(),
        layout.dim,
        crc32fast::hash(&json)
    )
}

impl Observer for GraphObserver {
    fn obs_dim(&self) -> usize {
        self.layout.dim
    }

    fn obs_groups(&self) -> ObsGroups {
        self.groups.clone()
    }

    fn check_model(&self, model: &Model) -> Result<(), String> {
        if model.sizes() != self.sizes {
            return Err(format!(
                "the model's sizes {:?} are not those the graph was built for, {:?}",
                model.sizes(),
                self.sizes
            ));
        }
        check_gravity(model)
    }

    /// Ignores `base_obs`: every feature comes from `data` and the task direction.
    fn observe(&self, data: &Data, _base_obs: &[f64], direction: [f64; 3], out: &mut [f64]) {
        self.write(data, direction, out);
    }

    fn describe(&self) -> String {
        self.description.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::super::layout::{JOINT_AXIS_CHANNEL, VECTOR_CHANNELS};

    /// `write` fills the channels in this order.
    #[test]
    fn channels_are_written_in_layout_order() {
        assert_eq!(
            VECTOR_CHANNELS,
            [
                "position",
                "linear_velocity",
                "angular_velocity",
                "joint_axis",
                "body_x_axis",
                "body_z_axis",
                "contact_force"
            ]
        );
        assert_eq!(VECTOR_CHANNELS[JOINT_AXIS_CHANNEL], "joint_axis");
    }
}
