//! Forward caches and backward scratch of a [`CoordigraphPolicy`](super::CoordigraphPolicy).

use faer::MatRef;

use crate::graph::{NUM_VECTOR_CHANNELS, SHAPE_DIM};
use crate::nn::graph::{GroupedMlpWorkspace, NodeHeadsWorkspace, PooledHeadWorkspace};
use crate::nn::subequivariant::{
    EquivariantUpdateWorkspace, GramFold, GramFoldWorkspace, GramWorkspace,
};
use crate::nn::{GruWorkspace, LayerNormWorkspace, MlpWorkspace, Scalar, Scratch};

use super::messages::MessageScratch;
use super::profile::StepProfile;
use super::{CoordigraphPolicy, Torque};
use crate::policy::config::TorqueScale;

/// What one propagation layer keeps for the backward pass.
#[derive(Clone, Debug)]
pub(super) struct LayerCache<T> {
    /// `Z'` (`3·rows × k`; empty without `subequivariant`).
    pub(super) z_prime: Scratch<T>,
    /// The fold matrix `L(W_z)ᵀ` (`k(k+1)/2 × d(d+1)/2`) and the folded invariant weight `[L W_P; W_h; W_s]`
    /// (`(d(d+1)/2 + H + 9) × node_hidden`) of the last forward pass (subequivariant only).
    pub(super) fold_matrix: Scratch<T>,
    pub(super) folded_weight: Scratch<T>,
    /// The invariants `a` (`rows × node_hidden`).
    pub(super) invariants: Scratch<T>,
    /// Per-edge messages after the activation (`(edges · batch) × H`).
    pub(super) messages: Scratch<T>,
    /// Aggregated messages `m` (`rows × H`), the GRU's input.
    pub(super) aggregated: Scratch<T>,
    pub(super) gru: GruWorkspace<T>,
    /// `gram_norm: output`: the LayerNorm of the scalar update.
    pub(super) norm: Option<LayerNormWorkspace<T>>,
    pub(super) update: Option<EquivariantUpdateWorkspace<T>>,
}

/// The torque head's caches.
#[derive(Clone, Debug)]
pub(super) enum TorqueCache<T> {
    Invariant(NodeHeadsWorkspace<T>),
    Axis {
        nets: GroupedMlpWorkspace<T>,
        /// `w` of every slot (`rows × k`; the root's rows unused) and its gradient.
        weights: Scratch<T>,
        dweights: Scratch<T>,
        /// Torques of the actuated slots (`(rows − batch) × 1`) and their gradient.
        torques: Scratch<T>,
        dtorques: Scratch<T>,
        /// Action means, `batch × action_dim`.
        mean: Scratch<T>,
    },
    /// The critic trunk has no torque head.
    Absent,
}

impl<T: Scalar> TorqueCache<T> {
    /// The torque head's output of the last forward pass (`batch × action_dim`): the action means, before
    /// `torque_scale: gram` divides them.
    pub(super) fn head_output(&self) -> MatRef<'_, T> {
        match self {
            TorqueCache::Invariant(heads) => heads.output(),
            TorqueCache::Axis { mean, .. } => mean.view(),
            TorqueCache::Absent => unreachable!("the critic trunk has no torque head"),
        }
    }
}

/// `torque_scale: gram`: the action means divided per node and sample by `‖P‖_F + 1` of the last layer.
#[derive(Clone, Debug)]
pub(super) struct TorqueScaleCache<T> {
    /// The last layer's scales `s = 1/(‖P‖_F + 1)` (`rows × 1`, slot-major), as the forward pass used them.
    pub(super) scales: Scratch<T>,
    /// The scaled action means (`batch × action_dim`), the policy's output.
    pub(super) mean: Scratch<T>,
    /// Backward: dL/d(the torque head's output); dL/ds goes into the workspace's `dgram_scale`.
    pub(super) dmean: Scratch<T>,
}

/// Everything one forward pass keeps for its backward pass, sized for a maximum batch (a larger batch grows
/// it once; afterwards nothing allocates with `Par::Seq`).
#[derive(Clone, Debug)]
pub struct CoordigraphWorkspace<T> {
    /// Samples in the last forward pass.
    pub(super) batch: usize,
    /// Per node type: its nodes' invariant inputs `[x, s]`, `(batch · nodes) × width`.
    pub(super) inputs: Vec<Scratch<T>>,
    pub(super) input_nets: Vec<MlpWorkspace<T>>,
    /// The globals stack G (`3·batch × |G|`).
    pub(super) globals: Scratch<T>,
    /// Node-major shape rows (`rows × 9`).
    pub(super) shape: Scratch<T>,
    /// Node states h⁰ … h^τ (`rows × H`).
    pub(super) states: Vec<Scratch<T>>,
    /// Vector stacks Z⁰ … Z^{τ−1} (`3·rows × 7`; none without `subequivariant`).
    pub(super) vectors: Vec<Scratch<T>>,
    pub(super) layers: Vec<LayerCache<T>>,
    /// `[vech(R), h, s]` of the layer being computed (`rows × (d(d+1)/2 + H + 9)`, vech(R) scaled by s with
    /// `gram_norm: input`), and its gradient.
    pub(super) invariant_input: Scratch<T>,
    pub(super) dinvariant_input: Scratch<T>,
    /// The layer's norms and scales (from `Z'Z'ᵀ`, [`NormalizedGram::norms`](crate::nn::subequivariant::NormalizedGram::norms)).
    pub(super) gram: GramWorkspace<T>,
    pub(super) fold: GramFoldWorkspace<T>,
    /// Backward: dL/d of the folded weight and of the fold matrix.
    pub(super) dfolded_weight: Scratch<T>,
    pub(super) dfold_matrix: Scratch<T>,
    /// `torque: invariant` (subequivariant): per head network, its first weight folded like the invariant
    /// layers' (`(d(d+1)/2 + H) × width`) and that weight's gradient; the gradient of the head's inputs
    /// `[vech(R^τ), h^τ]` (`rows × (d(d+1)/2 + H)`) and of the last layer's fold matrix through the heads.
    pub(super) head_weights: Vec<Scratch<T>>,
    pub(super) dhead_weights: Vec<Scratch<T>>,
    pub(super) dhead_input: Scratch<T>,
    pub(super) dhead_fold_matrix: Scratch<T>,
    /// Mean ‖P‖_F over the rows of each layer in the last forward pass (τ; empty without `subequivariant`).
    pub(super) gram_norm_means: Vec<f64>,
    /// Backward, `gram_norm: output`: dL/ds of the layer's scale s = 1/(‖P‖_F + 1) per row.
    pub(super) dgram_scale: Scratch<T>,
    pub(super) message: MessageScratch<T>,
    pub(super) torque: TorqueCache<T>,
    pub(super) torque_scale: Option<TorqueScaleCache<T>>,
    /// None on the actor of a separate critic.
    pub(super) value: Option<PooledHeadWorkspace<T>>,
    /// The separate critic's own workspace.
    pub(super) critic: Option<Box<CoordigraphWorkspace<T>>>,
    /// log σ per action (`1 × action_dim`).
    pub(super) log_std: Scratch<T>,
    /// Backward: dL/dh of the layer's output and input, dL/dZ likewise, dL/dZ', dL/dm and dL/da.
    pub(super) dstate: [Scratch<T>; 2],
    pub(super) dvectors: [Scratch<T>; 2],
    pub(super) dz_prime: Scratch<T>,
    pub(super) daggregated: Scratch<T>,
    pub(super) dinvariants: Scratch<T>,
    /// Time per part of the passes, when profiling (`enable_profile`).
    pub(super) profile: Option<StepProfile>,
}

impl<T: Scalar> CoordigraphWorkspace<T> {
    /// Buffers for batches of up to `max_batch` samples.
    pub fn new(p: &CoordigraphPolicy, max_batch: usize) -> Self {
        let c = &p.config;
        let (h, k, nh) = (c.hidden, c.matrix_embedding, c.node_hidden);
        let rows = p.index.num_nodes() * max_batch;
        let subeq = c.subequivariant;
        let k_rows = if subeq { 3 * rows } else { 0 };
        let groups = &p.index.groups;
        let edge_rows = p.layers.first().map_or(0, |l| l.messages.num_edges()) * max_batch;
        let m = NUM_VECTOR_CHANNELS;
        let (q, fold_width) = (p.q_width(), p.fold_width());
        let layers = p
            .layers
            .iter()
            .map(|l| LayerCache {
                z_prime: Scratch::new(k_rows, k),
                fold_matrix: Scratch::new(q, fold_width),
                folded_weight: Scratch::new(fold_width + h + SHAPE_DIM, nh),
                invariants: Scratch::new(rows, nh),
                messages: Scratch::new(edge_rows, h),
                aggregated: Scratch::new(rows, h),
                gru: GruWorkspace::new(&l.gru, rows),
                norm: l.norm.as_ref().map(|n| LayerNormWorkspace::new(n, rows)),
                update: l
                    .update
                    .as_ref()
                    .map(|u| EquivariantUpdateWorkspace::new(u, rows)),
            })
            .collect();
        let vector_stacks = if subeq { c.propagation_steps } else { 0 };
        let actions = p.morphology.action_dim;
        let torque = match &p.torque {
            Torque::Invariant(heads) => {
                TorqueCache::Invariant(NodeHeadsWorkspace::new(heads, max_batch))
            }
            Torque::Axis { nets, .. } => TorqueCache::Axis {
                nets: GroupedMlpWorkspace::new(nets, max_batch),
                weights: Scratch::new(rows, k),
                dweights: Scratch::new(rows, k),
                torques: Scratch::new(rows - max_batch, 1),
                dtorques: Scratch::new(rows - max_batch, 1),
                mean: Scratch::new(max_batch, actions),
            },
            Torque::Absent => TorqueCache::Absent,
        };
        let torque_scale = (c.torque_scale == TorqueScale::Gram
            && !matches!(p.torque, Torque::Absent))
        .then(|| TorqueScaleCache {
            scales: Scratch::new(rows, 1),
            mean: Scratch::new(max_batch, actions),
            dmean: Scratch::new(max_batch, actions),
        });
        let x_width = fold_width + h + SHAPE_DIM;
        let (head_rows, head_widths) = match (&p.torque, p.fold.is_some()) {
            (Torque::Invariant(heads), true) => (
                rows,
                heads
                    .nets()
                    .nets()
                    .iter()
                    .map(|n| n.layers()[0].output())
                    .collect(),
            ),
            _ => (0, Vec::new()),
        };
        let head_scratch = |widths: &[usize]| -> Vec<Scratch<T>> {
            widths
                .iter()
                .map(|&w| Scratch::new(fold_width + h, w))
                .collect()
        };
        Self {
            batch: 0,
            inputs: (0..groups.num_groups())
                .map(|t| {
                    Scratch::new(
                        groups.slots(t).len() * max_batch,
                        p.inputs.width(t) + SHAPE_DIM,
                    )
                })
                .collect(),
            input_nets: p
                .input_nets
                .iter()
                .enumerate()
                .map(|(t, net)| MlpWorkspace::new(net, groups.slots(t).len() * max_batch))
                .collect(),
            globals: Scratch::new(3 * max_batch, p.globals),
            shape: Scratch::new(rows, SHAPE_DIM),
            states: (0..=c.propagation_steps)
                .map(|_| Scratch::new(rows, h))
                .collect(),
            vectors: (0..vector_stacks)
                .map(|_| Scratch::new(3 * rows, m))
                .collect(),
            layers,
            invariant_input: Scratch::new(rows, x_width),
            dinvariant_input: Scratch::new(rows, x_width),
            gram: GramWorkspace::new(rows),
            fold: match &p.fold {
                Some(f) => GramFoldWorkspace::new(f, rows),
                None => GramFoldWorkspace::new(&GramFold::new(m, 1, 0), 0),
            },
            dfolded_weight: Scratch::new(fold_width + h + SHAPE_DIM, nh),
            dfold_matrix: Scratch::new(q, fold_width),
            head_weights: head_scratch(&head_widths),
            dhead_weights: head_scratch(&head_widths),
            dhead_input: Scratch::new(head_rows, fold_width + h),
            dhead_fold_matrix: Scratch::new(if head_rows > 0 { q } else { 0 }, fold_width),
            gram_norm_means: vec![0.0; vector_stacks],
            dgram_scale: Scratch::new(if subeq { rows } else { 0 }, 1),
            message: MessageScratch::new(rows, edge_rows, h),
            torque,
            torque_scale,
            value: p
                .value
                .as_ref()
                .map(|v| PooledHeadWorkspace::new(v, max_batch)),
            critic: p
                .critic
                .as_ref()
                .map(|(net, _)| Box::new(Self::new(net, max_batch))),
            log_std: Scratch::new(1, actions),
            dstate: [Scratch::new(rows, h), Scratch::new(rows, h)],
            dvectors: [Scratch::new(k_rows, m), Scratch::new(k_rows, m)],
            dz_prime: Scratch::new(k_rows, k),
            daggregated: Scratch::new(rows, h),
            dinvariants: Scratch::new(rows, nh),
            profile: None,
        }
    }

    /// Starts (or restarts from zero) timing every later pass part by part ([`Part`](super::profile::Part)).
    pub fn enable_profile(&mut self) {
        self.profile = Some(StepProfile::default());
        if let Some(critic) = self.critic.as_mut() {
            critic.enable_profile();
        }
    }

    /// Time per part of the passes since [`CoordigraphWorkspace::enable_profile`] (a separate critic's trunk
    /// included); `None` when not profiling.
    pub fn profile(&self) -> Option<StepProfile> {
        let mut total = self.profile.clone()?;
        if let Some(critic) = self.critic.as_ref().and_then(|c| c.profile()) {
            total.add(&critic);
        }
        Some(total)
    }

    /// Samples in the last forward pass.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// Per layer, the mean of ‖P_n‖_F (P = Z'ᵀZ', the raw Gram matrix, whichever `gram_norm`) over the rows
    /// (samples × nodes) of the last forward pass: `propagation_steps` values, empty without `subequivariant`,
    /// zeros before the first forward pass.
    pub fn gram_norm_means(&self) -> &[f64] {
        &self.gram_norm_means
    }
}
