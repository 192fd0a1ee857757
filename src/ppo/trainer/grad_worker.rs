//! One gradient chunk of a minibatch: its gathered rollout rows, the policy's and the loss's workspaces, and the
//! chunk's gradients (the unit of parallel work, so the sum over chunks does not depend on the thread count).

use faer::{Mat, Par};

use crate::nn::ParamBuf;
use crate::policy::Policy;
use crate::ppo::loss::{ppo_loss, PpoLossConfig, PpoLossStats, PpoLossWorkspace, PpoMinibatch};
use crate::ppo::rollout::Rollout;

/// One gradient chunk's buffers: the gathered rows, the policy's and the loss's workspaces, its gradients.
pub(super) struct GradWorker<P: Policy> {
    pub(super) ws: P::Workspace<f32>,
    pub(super) loss_ws: PpoLossWorkspace<f32>,
    pub(super) grads: ParamBuf<f32>,
    pub(super) inputs: Mat<f32>,
    pub(super) actions: Mat<f32>,
    pub(super) old_means: Mat<f32>,
    pub(super) old_log_probs: Vec<f32>,
    pub(super) advantages: Vec<f32>,
    pub(super) returns: Vec<f32>,
    pub(super) old_values: Vec<f32>,
    pub(super) stats: PpoLossStats,
    pub(super) rows: usize,
    /// The chunk's share of the minibatch: the trainer sums `weight · grads` over the chunks.
    pub(super) weight: f32,
}

impl<P: Policy> GradWorker<P> {
    pub(super) fn new(policy: &P, params: &ParamBuf<f32>, max_rows: usize) -> GradWorker<P> {
        let (input_dim, action_dim) = (policy.input_dim(), policy.action_dim());
        GradWorker {
            ws: policy.workspace(max_rows),
            loss_ws: PpoLossWorkspace::new(max_rows, action_dim),
            grads: params.zeros_like(),
            inputs: Mat::zeros(max_rows, input_dim),
            actions: Mat::zeros(max_rows, action_dim),
            old_means: Mat::zeros(max_rows, action_dim),
            old_log_probs: vec![0.0; max_rows],
            advantages: vec![0.0; max_rows],
            returns: vec![0.0; max_rows],
            old_values: vec![0.0; max_rows],
            stats: PpoLossStats::default(),
            rows: 0,
            weight: 0.0,
        }
    }

    /// Copies the rollout rows `indices` (with their minibatch-normalised advantages) into this worker.
    pub(super) fn gather(&mut self, rollout: &Rollout, indices: &[usize], advantages: &[f64]) {
        let (d, a) = (rollout.input_dim, rollout.action_dim);
        self.rows = indices.len();
        for (row, (&i, &adv)) in indices.iter().zip(advantages).enumerate() {
            for j in 0..d {
                self.inputs[(row, j)] = rollout.inputs[i * d + j];
            }
            for j in 0..a {
                self.actions[(row, j)] = rollout.actions[i * a + j];
                self.old_means[(row, j)] = rollout.means[i * a + j];
            }
            self.old_log_probs[row] = rollout.log_probs[i] as f32;
            self.advantages[row] = adv as f32;
            self.returns[row] = rollout.returns[i] as f32;
            self.old_values[row] = rollout.values[i] as f32;
        }
    }

    /// Loss and gradients of the gathered rows; `weight` (their share of the minibatch) is kept for the
    /// trainer, which scales while summing the chunks.
    pub(super) fn compute(
        &mut self,
        policy: &P,
        params: &ParamBuf<f32>,
        old_log_std: &Mat<f32>,
        loss: &PpoLossConfig,
        weight: f32,
    ) {
        let n = self.rows;
        let inputs = self.inputs.as_ref().subrows(0, n);
        let out = policy.forward(params, &mut self.ws, inputs, Par::Seq);
        let minibatch = PpoMinibatch {
            actions: self.actions.as_ref().subrows(0, n),
            old_log_prob: &self.old_log_probs[..n],
            old_mean: self.old_means.as_ref().subrows(0, n),
            old_log_std: old_log_std.as_ref(),
            advantages: &self.advantages[..n],
            returns: &self.returns[..n],
            old_values: &self.old_values[..n],
        };
        self.stats = ppo_loss(loss, &out, &minibatch, &mut self.loss_ws);
        self.grads.fill_zero();
        policy.backward(
            params,
            &mut self.grads,
            &mut self.ws,
            inputs,
            self.loss_ws.grads(),
            Par::Seq,
        );
        self.weight = weight;
    }
}
