//! The [`Policy`] implementation of [`CoordigraphPolicy`] and its forward pass.

use std::sync::Arc;

use faer::{Accum, MatMut, MatRef, Par};
use rand::Rng;

use super::profile::{self, Part, Pass, StepProfile};
use super::workspace::{CoordigraphWorkspace, TorqueCache};
use super::{CoordigraphPolicy, Torque, COORDIGRAPH_KIND};
use crate::graph::{JOINT_AXIS_CHANNEL, NUM_VECTOR_CHANNELS, SHAPE_DIM};
use crate::nn::graph::block_rows;
use crate::nn::linear::affine_forward;
use crate::nn::scratch::copy_columns;
use crate::nn::subequivariant::{GramFold, GramFoldWorkspace, GramWorkspace};
use crate::nn::{fastmath, Param, ParamBuf, ParamLayout, Scalar};
use crate::policy::checkpoint::PolicySpec;
use crate::policy::config::GramNorm;
use crate::policy::traits::{OutputGrads, Policy, PolicyOutput};

impl Policy for CoordigraphPolicy {
    type Workspace<T: Scalar> = CoordigraphWorkspace<T>;

    fn input_dim(&self) -> usize {
        self.index.features.dim
    }
    fn action_dim(&self) -> usize {
        self.morphology.action_dim
    }
    fn layout(&self) -> &Arc<ParamLayout> {
        &self.layout
    }
    /// `1 × joint node types` (one log σ per type, shared by its actions), not `1 × action_dim`.
    fn log_std(&self) -> Param {
        self.log_std
            .as_ref()
            .expect("the actor trunk has log σ")
            .param()
    }

    fn spec(&self) -> PolicySpec {
        PolicySpec::new(
            COORDIGRAPH_KIND,
            &self.config,
            self.input_dim(),
            self.action_dim(),
            self.init_log_std,
        )
    }

    fn init_params<T: Scalar>(&self, params: &mut ParamBuf<T>, rng: &mut impl Rng) {
        self.init(params, rng);
    }

    fn workspace<T: Scalar>(&self, max_batch: usize) -> CoordigraphWorkspace<T> {
        CoordigraphWorkspace::new(self, max_batch)
    }

    #[track_caller]
    fn forward<'a, T: Scalar>(
        &self,
        params: &'a ParamBuf<T>,
        ws: &'a mut CoordigraphWorkspace<T>,
        input: MatRef<'_, T>,
        par: Par,
    ) -> PolicyOutput<'a, T> {
        assert_eq!(
            input.ncols(),
            self.input_dim(),
            "CoordigraphPolicy: input width"
        );
        self.forward_pass(params, ws, input, par);
        let CoordigraphWorkspace {
            batch,
            states,
            torque,
            torque_scale,
            value,
            log_std,
            critic,
            profile,
            ..
        } = ws;
        let value = match (&self.critic, critic) {
            (Some((net, _)), Some(cws)) => {
                net.forward_pass(params, cws, input, par);
                net.value_forward(params, cws, par)
            }
            _ => {
                let head = self
                    .value
                    .as_ref()
                    .expect("a trunk without a critic has a value head");
                let last = states[self.config.propagation_steps].view();
                let out = head.forward(
                    params,
                    value.as_mut().expect("value workspace"),
                    last,
                    *batch,
                    par,
                );
                profile::lap(profile, Part::ValueHead, Pass::Forward);
                out
            }
        };
        let torque: &'a TorqueCache<T> = torque;
        let mean = match torque_scale.as_ref() {
            Some(ts) => ts.mean.view(),
            None => torque.head_output(),
        };
        PolicyOutput {
            mean,
            log_std: log_std.view(),
            value,
        }
    }

    #[track_caller]
    fn backward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut CoordigraphWorkspace<T>,
        input: MatRef<'_, T>,
        dout: OutputGrads<'_, T>,
        par: Par,
    ) {
        assert_eq!(
            input.nrows(),
            ws.batch,
            "CoordigraphPolicy: input rows differ from the forward batch"
        );
        // The critic's workspace is moved out for the actor's pass and back (a pointer move, no allocation).
        let critic_ws = ws.critic.take();
        self.backward_pass(params, grads, ws, dout, par);
        ws.critic = critic_ws;
        if let (Some((net, _)), Some(cws)) = (&self.critic, ws.critic.as_mut()) {
            net.backward_pass(params, grads, cws, dout, par);
        }
    }

    fn critic_params(&self) -> Option<core::ops::Range<usize>> {
        self.critic.as_ref().map(|(_, range)| range.clone())
    }

    /// `gram_norm_l{l}`: the mean ‖P‖_F of layer l over the last forward pass's nodes and samples (the actor's
    /// trunk), the scale the `gram_norm` modes divide by.
    fn diagnostics<T: Scalar>(&self, ws: &CoordigraphWorkspace<T>, out: &mut Vec<(String, f64)>) {
        for (l, norm) in ws.gram_norm_means().iter().enumerate() {
            out.push((format!("gram_norm_l{l}"), *norm));
        }
    }
}

impl CoordigraphPolicy {
    /// Everything up to the action means and log σ; the value head runs in [`Policy::forward`], which returns
    /// its output.
    fn forward_pass<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &mut CoordigraphWorkspace<T>,
        input: MatRef<'_, T>,
        par: Par,
    ) {
        let b = input.nrows();
        let (h, tau) = (self.config.hidden, self.config.propagation_steps);
        let rows = self.index.num_nodes() * b;
        let q = self.q_width();
        let CoordigraphWorkspace {
            batch,
            inputs,
            input_nets,
            globals,
            shape,
            states,
            vectors,
            layers,
            invariant_input,
            gram,
            fold,
            head_weights,
            gram_norm_means,
            message,
            torque,
            torque_scale,
            log_std,
            profile,
            ..
        } = ws;
        profile::start(profile);
        let lap = |p: &mut Option<StepProfile>, part: Part| profile::lap(p, part, Pass::Forward);
        let raw_gram = self.config.gram_norm == GramNorm::Output;
        *batch = b;
        for s in states.iter_mut() {
            s.resize(rows, h);
        }
        shape.resize(rows, SHAPE_DIM);
        self.inputs.shape_rows(b, shape.view_mut());
        if self.config.subequivariant {
            // The ablation reads its vectors through the per-type input gather instead.
            globals.resize(3 * b, self.globals);
            self.inputs.globals(input, globals.view_mut());
            for z in vectors.iter_mut() {
                z.resize(3 * rows, NUM_VECTOR_CHANNELS);
            }
            self.inputs.vectors(input, vectors[0].view_mut());
        }
        lap(profile, Part::Other);

        // h⁰ = act(W_in,t [x, s] + b_in,t) per node type.
        let groups = &self.index.groups;
        for t in 0..groups.num_groups() {
            let slots = groups.slots(t);
            if slots.is_empty() {
                continue;
            }
            let r = block_rows(&slots, b);
            inputs[t].resize(r.len(), self.inputs.width(t) + SHAPE_DIM);
            self.inputs.gather_type(t, input, inputs[t].view_mut());
            let y = self.input_nets[t].forward(params, &mut input_nets[t], inputs[t].view(), par);
            states[0]
                .view_mut()
                .subrows_mut(r.start, r.len())
                .copy_from(y);
        }
        lap(profile, Part::InputNets);

        let fw = self.fold_width();
        invariant_input.resize(rows, fw + h + SHAPE_DIM);
        for (l, (layer, cache)) in self.layers.iter().zip(layers.iter_mut()).enumerate() {
            let (done, next) = states.split_at_mut(l + 1);
            let state = done[l].view();
            let mut x = invariant_input.view_mut();
            if let (Some(mix), Some(fold_op)) = (&layer.mix, &self.fold) {
                cache.z_prime.resize(3 * rows, self.config.matrix_embedding);
                mix.forward(
                    params,
                    vectors[l].view(),
                    globals.view(),
                    cache.z_prime.view_mut(),
                    par,
                );
                lap(profile, Part::ChannelMix);
                self.gram_inputs(
                    fold_op,
                    cache.z_prime.view(),
                    vectors[l].view(),
                    globals.view(),
                    x.as_mut().subcols_mut(0, fw),
                    gram,
                    fold,
                );
                gram_norm_means[l] = gram.mean_norm();
                lap(profile, Part::Gram);
            }
            copy_columns(x.as_mut().subcols_mut(fw, h), state);
            copy_columns(x.as_mut().subcols_mut(fw + h, SHAPE_DIM), shape.view());

            cache.invariants.resize(rows, self.config.node_hidden);
            match (&layer.mix, &self.fold) {
                (Some(mix), Some(fold_op)) => {
                    // a = act([s·vech(R), h, s] [L W_P; W_h; W_s] + b_a): the same as [vech(Q), h, s] W_a.
                    let w = params.view(layer.invariant.weight());
                    cache.fold_matrix.resize(q, fw);
                    fold_op.fold_matrix(
                        params.view(mix.weight()),
                        cache.fold_matrix.view_mut(),
                        fold,
                    );
                    cache
                        .folded_weight
                        .resize(fw + h + SHAPE_DIM, self.config.node_hidden);
                    let mut fwt = cache.folded_weight.view_mut();
                    fold_op.fold_weight(
                        cache.fold_matrix.view(),
                        w.subrows(0, q),
                        fwt.as_mut().subrows_mut(0, fw),
                        par,
                    );
                    fwt.subrows_mut(fw, h + SHAPE_DIM)
                        .copy_from(w.subrows(q, h + SHAPE_DIM));
                    let bias = layer.invariant.bias().map(|b| params.slice(b));
                    affine_forward(
                        invariant_input.view(),
                        cache.folded_weight.view(),
                        bias,
                        cache.invariants.view_mut(),
                        Accum::Replace,
                        par,
                    );
                }
                _ => layer.invariant.forward(
                    params,
                    invariant_input.view(),
                    cache.invariants.view_mut(),
                    par,
                ),
            }
            self.act.forward_in_place(cache.invariants.view_mut());
            lap(profile, Part::Invariant);

            cache.aggregated.resize(rows, h);
            layer.messages.forward(
                params,
                message,
                cache.invariants.view(),
                b,
                &mut cache.messages,
                cache.aggregated.view_mut(),
                par,
            );
            lap(profile, Part::Messages);
            let new_state =
                layer
                    .gru
                    .forward(params, &mut cache.gru, cache.aggregated.view(), state, par);
            copy_columns(next[0].view_mut(), new_state);
            if let (Some(norm), Some(nws)) = (&layer.norm, cache.norm.as_mut()) {
                // h ← LayerNorm(h + s (GRU(m, h) − h)), s = 1/(‖P‖_F + 1) per row.
                let scales = gram.scales();
                let old = done[l].as_slice();
                fastmath::vectorize(
                    #[inline(always)]
                    || {
                        for (new, old) in next[0]
                            .as_mut_slice()
                            .chunks_exact_mut(rows)
                            .zip(old.chunks_exact(rows))
                        {
                            for ((n, &o), &s) in new.iter_mut().zip(old).zip(scales) {
                                *n = o + s * (*n - o);
                            }
                        }
                    },
                );
                norm.forward_in_place(params, nws, next[0].view_mut());
            }
            lap(profile, Part::ScalarUpdate);

            if let (Some(update), Some(uws)) = (&layer.update, cache.update.as_mut()) {
                let (zl, zn) = vectors.split_at_mut(l + 1);
                update.coefficients_forward(
                    params,
                    uws,
                    next[0].view(),
                    raw_gram.then(|| gram.scales()),
                    par,
                );
                lap(profile, Part::MixingHead);
                update.apply(uws, cache.z_prime.view(), zl[l].view(), zn[0].view_mut());
                lap(profile, Part::VectorUpdate);
            }
        }

        let last = states[tau].view();
        match (&self.torque, &mut *torque) {
            (Torque::Invariant(heads), TorqueCache::Invariant(hws)) => {
                // The head reads [vech(Q), h^τ] of the last layer (vech(P) with `gram_norm: output`): the last
                // layer's [vech(R), h] is still in the invariant input, and each network's first weight is
                // folded as the invariant layers' are.
                let x_width = fw + h;
                copy_columns(invariant_input.view_mut().subcols_mut(fw, h), last);
                let x = invariant_input.view().subcols(0, x_width);
                match &self.fold {
                    Some(fold_op) => {
                        let lt = layers[tau - 1].fold_matrix.view();
                        for (net, folded) in heads.nets().nets().iter().zip(head_weights.iter_mut())
                        {
                            let w = params.view(net.layers()[0].weight());
                            folded.resize(x_width, w.ncols());
                            let mut f = folded.view_mut();
                            fold_op.fold_weight(
                                lt,
                                w.subrows(0, q),
                                f.as_mut().subrows_mut(0, fw),
                                par,
                            );
                            f.subrows_mut(fw, h).copy_from(w.subrows(q, h));
                        }
                        heads.forward_with_first(params, hws, x, b, head_weights, par);
                    }
                    None => {
                        heads.forward(params, hws, x, b, par);
                    }
                }
            }
            (
                Torque::Axis { nets, head },
                TorqueCache::Axis {
                    nets: nws,
                    weights,
                    torques,
                    mean,
                    ..
                },
            ) => {
                let k = self.config.matrix_embedding;
                weights.resize(rows, k);
                nets.forward_into(params, nws, last, b, weights.view_mut(), par);
                torques.resize(rows - b, 1);
                let z_prime = layers[tau - 1].z_prime.view();
                head.forward(
                    z_prime,
                    vectors[0].view().subcols(JOINT_AXIS_CHANNEL, 1),
                    b..rows,
                    weights.view().subrows(b, rows - b),
                    torques.view_mut(),
                );
                mean.resize(b, self.morphology.action_dim);
                let mut mean = mean.view_mut();
                for (s, a) in self.index.action_of_slot.iter().enumerate().skip(1) {
                    let a = a.expect("every slot after the root drives an action");
                    mean.as_mut()
                        .col_mut(a)
                        .copy_from(torques.view().col(0).subrows((s - 1) * b, b));
                }
            }
            (Torque::Absent, TorqueCache::Absent) => {}
            _ => unreachable!("the workspace was built for this policy's torque head"),
        }
        if let Some(ts) = torque_scale.as_mut() {
            // μ = s · (the head's output), s = 1/(‖P‖_F + 1) of the last layer at the action's node (SGRL's
            // decoder output divided by its F-norm); `gram` still holds the last layer's scales.
            let raw = torque.head_output();
            ts.scales.resize(rows, 1);
            ts.scales.as_mut_slice().copy_from_slice(gram.scales());
            ts.mean.resize(b, self.morphology.action_dim);
            ts.mean.view_mut().fill(T::ZERO);
            let scales = ts.scales.as_slice();
            let mut mean = ts.mean.view_mut();
            for (slot, a) in self.index.action_of_slot.iter().enumerate() {
                if let Some(a) = *a {
                    for i in 0..b {
                        mean[(i, a)] = raw[(i, a)] * scales[slot * b + i];
                    }
                }
            }
        }
        lap(profile, Part::TorqueHead);
        if let Some(net) = &self.log_std {
            log_std.resize(1, self.morphology.action_dim);
            net.expand(params, log_std.view_mut());
        }
        lap(profile, Part::Other);
    }

    /// A layer's norms and scales into `gram` (from `Z'`) and its Gram inputs `vech(R)` of `Y = [Z, G]` into
    /// `out` (scaled by s with `gram_norm: input`), keeping Y in `fold` for the backward pass.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn gram_inputs<T: Scalar>(
        &self,
        fold_op: &GramFold,
        z_prime: MatRef<'_, T>,
        z: MatRef<'_, T>,
        globals: MatRef<'_, T>,
        out: MatMut<'_, T>,
        gram: &mut GramWorkspace<T>,
        fold: &mut GramFoldWorkspace<T>,
    ) {
        self.gram.norms(z_prime, gram);
        let raw_gram = self.config.gram_norm == GramNorm::Output;
        fold_op.features(z, globals, (!raw_gram).then(|| gram.scales()), out, fold);
    }

    /// The value head on the last node states of this trunk's last forward pass.
    fn value_forward<'a, T: Scalar>(
        &self,
        params: &'a ParamBuf<T>,
        ws: &'a mut CoordigraphWorkspace<T>,
        par: Par,
    ) -> MatRef<'a, T> {
        let head = self
            .value
            .as_ref()
            .expect("the critic trunk has a value head");
        let last = ws.states[self.config.propagation_steps].view();
        let value = ws.value.as_mut().expect("value workspace");
        let out = head.forward(params, value, last, ws.batch, par);
        profile::lap(&mut ws.profile, Part::ValueHead, Pass::Forward);
        out
    }
}
