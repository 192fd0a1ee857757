//! Forward caches and backward scratch of a [`NervenetPolicy`](super::NervenetPolicy).

use crate::nn::graph::{GroupedGruWorkspace, NodeHeadsWorkspace, PooledHeadWorkspace};
use crate::nn::{MlpWorkspace, Scalar, Scratch};

use super::folded::FoldedGates;
use super::NervenetPolicy;

/// Everything one forward pass keeps for its backward pass, sized for a maximum batch (a larger batch grows
/// it once; afterwards nothing allocates with `Par::Seq`).
#[derive(Clone, Debug)]
pub struct NervenetWorkspace<T> {
    /// Samples in the last forward pass.
    pub(super) batch: usize,
    /// Per node type: its nodes' gathered inputs, `(batch · nodes) × width`.
    pub(super) inputs: Vec<Scratch<T>>,
    /// Per node type: the input network's caches.
    pub(super) input_nets: Vec<MlpWorkspace<T>>,
    /// Node states h⁰ … h^T, node-major `(batch · nodes) × H`.
    pub(super) states: Vec<Scratch<T>>,
    /// Per step, per edge kind: the message network's caches (its output is `M_k(h)` for every node), or,
    /// folded, those of its hidden layers.
    pub(super) messages: Vec<Vec<MlpWorkspace<T>>>,
    /// Per step: the aggregated messages `m`, node-major (folded: the aggregated hidden layers ā).
    pub(super) aggregated: Vec<Scratch<T>>,
    /// Per node type, when folded: the folded GRU input maps and their gradients.
    pub(super) folded: Vec<FoldedGates<T>>,
    /// Per step: the GRU cells' caches.
    pub(super) gru: Vec<GroupedGruWorkspace<T>>,
    /// None on the separate critic's trunk.
    pub(super) heads: Option<NodeHeadsWorkspace<T>>,
    /// None on the actor of a separate critic.
    pub(super) value: Option<PooledHeadWorkspace<T>>,
    /// The separate critic's own workspace.
    pub(super) critic: Option<Box<NervenetWorkspace<T>>>,
    /// log σ per action, expanded from the per-type parameter.
    pub(super) log_std: Scratch<T>,
    /// dL/dh of the step being back-propagated.
    pub(super) d_state: Scratch<T>,
    /// dL/dh of the step before it.
    pub(super) d_prev: Scratch<T>,
    /// dL/dm (folded: dL/dā).
    pub(super) d_aggregated: Scratch<T>,
    /// dL/dM_k(h) (folded: dL/da).
    pub(super) d_message: Scratch<T>,
}

impl<T: Scalar> NervenetWorkspace<T> {
    /// Buffers for batches of up to `max_batch` samples.
    pub fn new(p: &NervenetPolicy, max_batch: usize) -> Self {
        let h = p.config.hidden;
        let steps = p.config.propagation_steps;
        let rows = p.index.num_nodes() * max_batch;
        let node_major = || Scratch::new(rows, h);
        let groups = &p.index.groups;
        // Messages are aggregated at the hidden width of the message network when folded.
        let message_width = match &p.folded {
            Some(_) => p.config.node_hidden,
            None => h,
        };
        Self {
            batch: 0,
            inputs: (0..groups.num_groups())
                .map(|t| Scratch::new(groups.slots(t).len() * max_batch, p.inputs.width(t)))
                .collect(),
            input_nets: p
                .input_nets
                .iter()
                .enumerate()
                .map(|(t, net)| MlpWorkspace::new(net, groups.slots(t).len() * max_batch))
                .collect(),
            states: (0..=steps).map(|_| node_major()).collect(),
            messages: (0..steps)
                .map(|_| match &p.folded {
                    Some(f) => vec![MlpWorkspace::new(&f.trunk, rows)],
                    None => p
                        .messages
                        .iter()
                        .map(|k| MlpWorkspace::new(&k.mlp, rows))
                        .collect(),
                })
                .collect(),
            aggregated: (0..steps)
                .map(|_| Scratch::new(rows, message_width))
                .collect(),
            folded: match &p.folded {
                Some(_) => (0..groups.num_groups())
                    .map(|_| FoldedGates::new(p.config.node_hidden, 3 * h))
                    .collect(),
                None => Vec::new(),
            },
            gru: (0..steps)
                .map(|_| GroupedGruWorkspace::new(&p.gru, max_batch))
                .collect(),
            heads: p
                .heads
                .as_ref()
                .map(|h| NodeHeadsWorkspace::new(h, max_batch)),
            value: p
                .value
                .as_ref()
                .map(|v| PooledHeadWorkspace::new(v, max_batch)),
            critic: p
                .critic
                .as_ref()
                .map(|(net, _)| Box::new(Self::new(net, max_batch))),
            log_std: Scratch::new(1, p.morphology.action_dim),
            d_state: node_major(),
            d_prev: node_major(),
            d_aggregated: Scratch::new(rows, message_width),
            d_message: Scratch::new(rows, message_width),
        }
    }

    /// Samples in the last forward pass.
    pub fn batch(&self) -> usize {
        self.batch
    }
}
