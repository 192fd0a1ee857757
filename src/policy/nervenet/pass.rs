//! The [`Policy`] implementation of [`NervenetPolicy`]: input networks, heads and their gradients around the
//! propagation steps of `propagate`.

use std::sync::Arc;

use faer::{MatRef, Par};
use rand::Rng;

use super::workspace::NervenetWorkspace;
use super::{NervenetPolicy, NERVENET_KIND};
use crate::nn::graph::block_rows;
use crate::nn::reduce::add_column_sums;
use crate::nn::{InputGrad, Param, ParamBuf, ParamLayout, Scalar};
use crate::policy::spec::PolicySpec;
use crate::policy::traits::{OutputGrads, Policy, PolicyOutput};

impl Policy for NervenetPolicy {
    type Workspace<T: Scalar> = NervenetWorkspace<T>;

    fn input_dim(&self) -> usize {
        self.index.features.dim
    }
    fn action_dim(&self) -> usize {
        self.morphology.action_dim
    }
    fn layout(&self) -> &Arc<ParamLayout> {
        &self.layout
    }
    fn log_std(&self) -> Param {
        self.log_std
            .as_ref()
            .expect("the actor trunk has log σ")
            .param()
    }

    fn critic_params(&self) -> Option<core::ops::Range<usize>> {
        self.critic.as_ref().map(|(_, range)| range.clone())
    }

    fn spec(&self) -> PolicySpec {
        PolicySpec::new(
            NERVENET_KIND,
            &self.config,
            self.input_dim(),
            self.action_dim(),
            self.init_log_std,
        )
    }

    fn init_params<T: Scalar>(&self, params: &mut ParamBuf<T>, rng: &mut impl Rng) {
        self.init(params, rng);
    }

    fn workspace<T: Scalar>(&self, max_batch: usize) -> NervenetWorkspace<T> {
        NervenetWorkspace::new(self, max_batch)
    }

    #[track_caller]
    fn forward<'a, T: Scalar>(
        &self,
        params: &'a ParamBuf<T>,
        ws: &'a mut NervenetWorkspace<T>,
        input: MatRef<'_, T>,
        par: Par,
    ) -> PolicyOutput<'a, T> {
        assert_eq!(
            input.ncols(),
            self.input_dim(),
            "NervenetPolicy: input width"
        );
        self.forward_pass(params, ws, input, par);
        let NervenetWorkspace {
            batch,
            states,
            heads,
            value,
            log_std,
            critic,
            ..
        } = ws;
        let value = match (&self.critic, critic) {
            (Some((net, _)), Some(cws)) => {
                net.forward_pass(params, cws, input, par);
                let head = net
                    .value
                    .as_ref()
                    .expect("the critic trunk has a value head");
                let last = cws.states[net.config.propagation_steps].view();
                let vws = cws.value.as_mut().expect("value workspace");
                head.forward(params, vws, last, cws.batch, par)
            }
            _ => {
                let head = self
                    .value
                    .as_ref()
                    .expect("a trunk without a critic has a value head");
                let last = states[self.config.propagation_steps].view();
                head.forward(
                    params,
                    value.as_mut().expect("value workspace"),
                    last,
                    *batch,
                    par,
                )
            }
        };
        let heads: &'a Option<_> = heads;
        PolicyOutput {
            mean: heads
                .as_ref()
                .expect("the actor trunk has action heads")
                .output(),
            log_std: log_std.view(),
            value,
        }
    }

    #[track_caller]
    fn backward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut NervenetWorkspace<T>,
        input: MatRef<'_, T>,
        dout: OutputGrads<'_, T>,
        par: Par,
    ) {
        assert_eq!(
            input.nrows(),
            ws.batch,
            "NervenetPolicy: input rows differ from the forward batch"
        );
        // The critic's workspace is moved out for the actor's pass and back (a pointer move, no allocation).
        let critic_ws = ws.critic.take();
        self.backward_pass(params, grads, ws, dout, par);
        ws.critic = critic_ws;
        if let (Some((net, _)), Some(cws)) = (&self.critic, ws.critic.as_mut()) {
            net.backward_pass(params, grads, cws, dout, par);
        }
    }
}

impl NervenetPolicy {
    /// Everything up to the action means and log σ (the trunk alone on the critic); the value head runs in
    /// [`Policy::forward`].
    fn forward_pass<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &mut NervenetWorkspace<T>,
        input: MatRef<'_, T>,
        par: Par,
    ) {
        let b = input.nrows();
        let (h, e) = (self.config.hidden, self.config.type_embedding);
        let rows = self.index.num_nodes() * b;
        ws.batch = b;
        for s in ws.states.iter_mut() {
            s.resize(rows, h);
        }

        // h⁰ = [act(W_in,t x + b_in,t), e_t] per node type.
        let groups = &self.index.groups;
        for t in 0..groups.num_groups() {
            let slots = groups.slots(t);
            if slots.is_empty() {
                continue;
            }
            let r = block_rows(&slots, b);
            let x = &mut ws.inputs[t];
            x.resize(r.len(), self.inputs.width(t));
            self.inputs.gather_group(t, input, x.view_mut());
            let y = self.input_nets[t].forward(params, &mut ws.input_nets[t], x.view(), par);
            let mut h0 = ws.states[0].view_mut().subrows_mut(r.start, r.len());
            h0.as_mut().subcols_mut(0, h - e).copy_from(y);
            if let Some(emb) = self.embeddings[t] {
                let emb = params.view(emb);
                h0.subcols_mut(h - e, e)
                    .copy_from(MatRef::from_repeated_row(emb.row(0), r.len()));
            }
        }

        // T steps of messages, mean aggregation and per-type GRU updates.
        match &self.folded {
            Some(message) => self.propagate_folded(params, message, ws, b, par),
            None => self.propagate(params, ws, b, par),
        }

        let NervenetWorkspace {
            states,
            heads,
            log_std,
            ..
        } = ws;
        if let Some(net) = &self.log_std {
            log_std.resize(1, self.morphology.action_dim);
            net.expand(params, log_std.view_mut());
        }
        let last = states[self.config.propagation_steps].view();
        if let (Some(net), Some(hws)) = (&self.heads, heads.as_mut()) {
            net.forward(params, hws, last, b, par);
        }
    }

    /// The backward pass of [`Self::forward_pass`] and of this trunk's value head, if it has one.
    fn backward_pass<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut NervenetWorkspace<T>,
        dout: OutputGrads<'_, T>,
        par: Par,
    ) {
        let b = ws.batch;
        let (h, e) = (self.config.hidden, self.config.type_embedding);
        let steps = self.config.propagation_steps;
        let rows = self.index.num_nodes() * b;
        for s in [&mut ws.d_state, &mut ws.d_prev] {
            s.resize(rows, h);
        }

        // dL/dh^T from the action heads (actuated rows) and the pooled value (every row).
        let last = ws.states[steps].view();
        ws.d_state.view_mut().fill(T::ZERO);
        if let (Some(net), Some(hws)) = (&self.heads, ws.heads.as_mut()) {
            net.backward(
                params,
                grads,
                hws,
                last,
                dout.mean,
                b,
                InputGrad::Add(ws.d_state.view_mut()),
                par,
            );
        }
        if let (Some(net), Some(vws)) = (&self.value, ws.value.as_mut()) {
            net.backward(
                params,
                grads,
                vws,
                dout.value,
                InputGrad::Add(ws.d_state.view_mut()),
                par,
            );
        }

        match &self.folded {
            Some(message) => self.backpropagate_folded(params, grads, message, ws, b, par),
            None => self.backpropagate(params, grads, ws, b, par),
        }
        let NervenetWorkspace {
            inputs,
            input_nets,
            d_state,
            ..
        } = ws;

        // d_state is now dL/dh⁰: its last E columns reach the embeddings, the rest the input networks.
        let groups = &self.index.groups;
        for t in 0..groups.num_groups() {
            let slots = groups.slots(t);
            if slots.is_empty() {
                continue;
            }
            let r = block_rows(&slots, b);
            let dh0 = d_state.view().subrows(r.start, r.len());
            if let Some(emb) = self.embeddings[t] {
                add_column_sums(grads.slice_mut(emb), dh0.subcols(h - e, e));
            }
            self.input_nets[t].backward(
                params,
                grads,
                &mut input_nets[t],
                inputs[t].view(),
                dh0.subcols(0, h - e),
                InputGrad::Skip,
                par,
            );
        }
        if let Some(net) = &self.log_std {
            net.backward(grads, dout.log_std);
        }
    }
}
