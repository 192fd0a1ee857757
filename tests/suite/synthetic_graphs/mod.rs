//! Hand-built morphologies for graph-policy tests: Centipede-like graphs of any length, node permutations of a
//! graph with the matching permutation of a feature row, and rotations of a feature row's vectors.
#![allow(dead_code)]

use coordigraph::graph::{
    Edge, EdgeKind, FeatureLayout, Morphology, Node, NodeType, NUM_GLOBAL_VECTORS,
    NUM_VECTOR_CHANNELS, SHAPE_DIM,
};
use std::sync::Arc;

use coordigraph::nn::init::{gaussian, rng};
use coordigraph::nn::ParamBuf;
use coordigraph::policy::{load_policy, save_policy, OutputGrads, Policy, PolicyError, PolicySpec};
use faer::{Mat, Par};

/// Node types of every Centipede: root, then the joint types sorted by name.
const CENTIPEDE_TYPES: [(&str, usize); 5] = [
    ("root", 1),
    ("ankle", 2),
    ("body", 2),
    ("bodyupdown", 2),
    ("hip", 2),
];

/// A Centipede-like graph with `legs` legs (`legs / 2` torsos): torso 0 is the root; torso k > 0 carries a
/// `body` and a `bodyupdown` joint linked to each other and to the nodes of torso k − 1; every torso carries
/// a left and a right hip (linked to the torso's nodes) with an ankle below it. Actions in node order.
/// CentipedeSix (`legs = 6`) has 17 nodes: root, 6 hips, 6 ankles, 2 body, 2 bodyupdown.
pub fn centipede(legs: usize) -> Morphology {
    assert!(legs >= 2 && legs % 2 == 0);
    let ty = |name: &str| CENTIPEDE_TYPES.iter().position(|t| t.0 == name).unwrap();
    let mut nodes = vec![Node {
        name: "torso_0".into(),
        node_type: 0,
        body: 1,
        joint: None,
        action: None,
    }];
    let mut edges = Vec::new();
    let link = |edges: &mut Vec<Edge>, a: usize, b: usize| {
        edges.push(Edge {
            from: a,
            to: b,
            kind: EdgeKind::Tree,
        });
        edges.push(Edge {
            from: b,
            to: a,
            kind: EdgeKind::Tree,
        });
    };
    let add = |nodes: &mut Vec<Node>, name: String, t: &str| {
        let i = nodes.len();
        nodes.push(Node {
            name,
            node_type: ty(t),
            body: 1 + i,
            joint: Some(i),
            action: Some(i - 1),
        });
        i
    };
    let mut previous_torso = vec![0];
    for k in 0..legs / 2 {
        let torso = if k == 0 {
            vec![0]
        } else {
            let body = add(&mut nodes, format!("body_{k}"), "body");
            let updown = add(&mut nodes, format!("bodyupdown_{k}"), "bodyupdown");
            link(&mut edges, body, updown);
            for &p in &previous_torso {
                link(&mut edges, body, p);
                link(&mut edges, updown, p);
            }
            vec![body, updown]
        };
        for side in ["left", "right"] {
            let hip = add(&mut nodes, format!("{side}hip_{k}"), "hip");
            for &t in &torso {
                link(&mut edges, hip, t);
            }
            let ankle = add(&mut nodes, format!("{side}ankle_{k}"), "ankle");
            link(&mut edges, ankle, hip);
        }
        previous_torso = torso;
    }
    let n = nodes.len();
    Morphology {
        env_name: format!("SyntheticCentipede{legs}"),
        node_types: CENTIPEDE_TYPES
            .iter()
            .map(|&(name, scalar_dim)| NodeType {
                name: name.into(),
                scalar_dim,
            })
            .collect(),
        nodes,
        tree_edges: edges,
        shape: (0..n)
            .map(|i| core::array::from_fn(|j| 0.1 * (i + j) as f64))
            .collect::<Vec<[f64; SHAPE_DIM]>>(),
        action_dim: n - 1,
        direction_input: false,
    }
}

/// `m` with its nodes reordered: new node `i` is old node `order[i]` (`order[0]` must be 0, the root). With
/// `renumber_actions` the actions follow the new node order (as a model with reordered actuators would);
/// otherwise every joint keeps its action index.
pub fn permuted(m: &Morphology, order: &[usize], renumber_actions: bool) -> Morphology {
    assert_eq!(order[0], 0);
    let mut new_of_old = vec![0; order.len()];
    for (new, &old) in order.iter().enumerate() {
        new_of_old[old] = new;
    }
    let nodes = order
        .iter()
        .enumerate()
        .map(|(new, &old)| {
            let mut node = m.nodes[old].clone();
            if renumber_actions && new > 0 {
                node.action = Some(new - 1);
            }
            node
        })
        .collect();
    // Reverse the edge list too, so aggregation order differs as well.
    let tree_edges = m
        .tree_edges
        .iter()
        .rev()
        .map(|e| Edge {
            from: new_of_old[e.from],
            to: new_of_old[e.to],
            kind: e.kind,
        })
        .collect();
    Morphology {
        env_name: format!("{} (permuted)", m.env_name),
        node_types: m.node_types.clone(),
        nodes,
        tree_edges,
        shape: order.iter().map(|&o| m.shape[o]).collect(),
        action_dim: m.action_dim,
        direction_input: m.direction_input,
    }
}

/// The feature rows of `x` (laid out by `from`) rewritten for the permuted layout `to`, where new node `i` is
/// old node `order[i]`.
pub fn permute_features(
    x: &Mat<f64>,
    from: &FeatureLayout,
    to: &FeatureLayout,
    order: &[usize],
) -> Mat<f64> {
    let mut y = Mat::<f64>::zeros(x.nrows(), to.dim);
    for r in 0..x.nrows() {
        for (new, &old) in order.iter().enumerate() {
            for j in 0..from.scalar_dims[old] {
                y[(r, to.scalar_offsets[new] + j)] = x[(r, from.scalar_offsets[old] + j)];
            }
            for j in 0..3 * NUM_VECTOR_CHANNELS {
                y[(r, to.vector(new, 0) + j)] = x[(r, from.vector(old, 0) + j)];
            }
        }
        for j in 0..3 * NUM_GLOBAL_VECTORS {
            y[(r, to.globals_offset + j)] = x[(r, from.globals_offset + j)];
        }
    }
    y
}

/// `x` with every 3-vector (all node channels, g and d) rotated by `angle` about the z (gravity) axis.
pub fn rotate_about_z(x: &Mat<f64>, layout: &FeatureLayout, angle: f64) -> Mat<f64> {
    let (s, c) = angle.sin_cos();
    let mut y = x.clone();
    let mut starts: Vec<usize> = (0..layout.num_nodes())
        .flat_map(|n| (0..NUM_VECTOR_CHANNELS).map(move |ch| (n, ch)))
        .map(|(n, ch)| layout.vector(n, ch))
        .collect();
    starts.extend([layout.gravity(), layout.direction()]);
    for r in 0..x.nrows() {
        for &o in &starts {
            let (vx, vy) = (x[(r, o)], x[(r, o + 1)]);
            y[(r, o)] = c * vx - s * vy;
            y[(r, o + 1)] = s * vx + c * vy;
        }
    }
    y
}

/// Random feature rows with g = (0, 0, −1) and d = (1, 0, 0) as the observer writes them.
pub fn features(layout: &FeatureLayout, batch: usize, seed: u64) -> Mat<f64> {
    let mut x = coordigraph::nn::init::gaussian::<f64>(
        batch,
        layout.dim,
        1.0,
        &mut coordigraph::nn::init::rng(seed),
    );
    for r in 0..batch {
        let g = layout.gravity();
        let d = layout.direction();
        for (o, v) in [(g, [0.0, 0.0, -1.0]), (d, [1.0, 0.0, 0.0])] {
            for j in 0..3 {
                x[(r, o + j)] = v[j];
            }
        }
    }
    x
}

/// Forward + backward of `policy` on the first rows of `x` (9 rows) through workspaces built small, grown and
/// shrunk, and on 1 and 2 threads: every result is bit-identical to a fresh workspace's on one thread.
pub fn assert_workspaces_reusable<P: Policy>(policy: &P, params: &ParamBuf<f64>, x: &Mat<f64>) {
    let p = policy;
    let c_mean = gaussian::<f64>(9, p.action_dim(), 1.0, &mut rng(4));
    let c_value = gaussian::<f64>(9, 1, 1.0, &mut rng(5));
    let c_ls = gaussian::<f64>(1, p.action_dim(), 1.0, &mut rng(6));
    let grads_of = |ws: &mut P::Workspace<f64>, rows: usize, par: Par| {
        let x = x.as_ref().subrows(0, rows);
        let out = p.forward(params, ws, x, par);
        let (mean, value) = (out.mean.to_owned(), out.value.to_owned());
        let mut grads = params.zeros_like();
        let dout = OutputGrads {
            mean: c_mean.as_ref().subrows(0, rows),
            log_std: c_ls.as_ref(),
            value: c_value.as_ref().subrows(0, rows),
        };
        p.backward(params, &mut grads, ws, x, dout, par);
        (mean, value, grads)
    };
    let (ref_mean, ref_value, ref_grads) = grads_of(&mut p.workspace(9), 9, Par::Seq);
    let (ref3_mean, _, ref3_grads) = grads_of(&mut p.workspace(3), 3, Par::Seq);

    // Built small, grown, then shrunk: same results as fresh workspaces.
    let mut ws = p.workspace::<f64>(2);
    let (mean, value, grads) = grads_of(&mut ws, 9, Par::Seq);
    assert_eq!((mean, value), (ref_mean.clone(), ref_value.clone()));
    assert_eq!(grads.as_slice(), ref_grads.as_slice());
    let (mean3, _, grads3) = grads_of(&mut ws, 3, Par::Seq);
    assert_eq!(mean3, ref3_mean);
    assert_eq!(grads3.as_slice(), ref3_grads.as_slice());
    assert_eq!(mean3.as_ref(), ref_mean.as_ref().subrows(0, 3));

    // Two threads give bit-identical outputs and gradients.
    let (mean, value, grads) = grads_of(&mut ws, 9, Par::rayon(2));
    assert_eq!((mean, value), (ref_mean, ref_value));
    assert_eq!(grads.as_slice(), ref_grads.as_slice());
}

/// A graph policy's checkpoint round trip on CentipedeSix: its spec rebuilds it and the parameters load back
/// exactly; a spec for another morphology (CentipedeFour), of `other_kind`, or with the broken `bad_config` is
/// refused by `from_spec`.
pub fn assert_checkpoint_round_trip<P: Policy>(
    policy: &P,
    kind: &str,
    other_kind: &str,
    bad_config: serde_json::Value,
    from_spec: impl Fn(&PolicySpec, Arc<Morphology>) -> Result<P, PolicyError>,
) {
    let m = Arc::new(centipede(6));
    let params = policy.new_params::<f32>(&mut rng(1));
    let bytes = save_policy(policy, &params);
    let spec = PolicySpec::from_checkpoint(&bytes).unwrap();
    assert_eq!(spec.kind, kind);
    assert_eq!(spec, policy.spec());
    let rebuilt = from_spec(&spec, m.clone()).unwrap();
    let mut loaded = ParamBuf::<f32>::zeros(rebuilt.layout());
    load_policy(&rebuilt, &mut loaded, &bytes).unwrap();
    assert_eq!(loaded.as_slice(), params.as_slice());

    let err = from_spec(&spec, Arc::new(centipede(4))).err().unwrap();
    assert!(
        matches!(err, PolicyError::BadSpec(_)) && err.to_string().contains("SyntheticCentipede4"),
        "{err}"
    );
    let mut other = spec.clone();
    other.kind = other_kind.into();
    assert!(matches!(
        from_spec(&other, m.clone()),
        Err(PolicyError::BadSpec(_))
    ));
    let mut other = spec;
    other.config = bad_config;
    assert!(matches!(from_spec(&other, m), Err(PolicyError::BadSpec(_))));
}
