//! The [`Policy`] implementation of [`NervenetPolicy`]: forward and backward passes over node-major states.

use std::sync::Arc;

use faer::{Accum, MatRef, Par};
use rand::Rng;

use super::workspace::NervenetWorkspace;
use super::{NervenetPolicy, NERVENET_KIND};
use crate::nn::graph::block_rows;
use crate::nn::{InputGrad, Param, ParamBuf, ParamLayout, Scalar};
use crate::policy::checkpoint::PolicySpec;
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
        self.log_std.param()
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
        let b = input.nrows();
        let (h, e) = (self.config.hidden, self.config.type_embedding);
        let rows = self.index.num_nodes() * b;
        let NervenetWorkspace {
            batch,
            inputs,
            input_nets,
            states,
            messages,
            aggregated,
            gru,
            heads,
            value,
            ..
        } = ws;
        *batch = b;
        for s in states.iter_mut().chain(aggregated.iter_mut()) {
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
            inputs[t].resize(r.len(), self.inputs.width(t));
            self.inputs.gather_group(t, input, inputs[t].view_mut());
            let y = self.input_nets[t].forward(params, &mut input_nets[t], inputs[t].view(), par);
            let mut h0 = states[0].view_mut().subrows_mut(r.start, r.len());
            h0.as_mut().subcols_mut(0, h - e).copy_from(y);
            if let Some(emb) = self.embeddings[t] {
                let emb = params.view(emb);
                h0.subcols_mut(h - e, e)
                    .copy_from(MatRef::from_repeated_row(emb.row(0), r.len()));
            }
        }

        // T steps of messages, mean aggregation and per-type GRU updates.
        for step in 0..self.config.propagation_steps {
            let (done, next) = states.split_at_mut(step + 1);
            let state = done[step].view();
            let mut m = aggregated[step].view_mut();
            m.fill(T::ZERO);
            for (kind, mws) in self.messages.iter().zip(&mut messages[step]) {
                if kind.edges.entries().is_empty() {
                    continue;
                }
                let msg = kind.mlp.forward(params, mws, state, par);
                kind.edges.apply(msg, b, m.as_mut(), Accum::Add);
            }
            self.gru.forward_into(
                params,
                &mut gru[step],
                aggregated[step].view(),
                state,
                b,
                next[0].view_mut(),
                par,
            );
        }

        let last = states[self.config.propagation_steps].view();
        let mean = self.heads.forward(params, heads, last, b, par);
        let value = self.value.forward(params, value, last, b, par);
        PolicyOutput {
            mean,
            log_std: self.log_std.view(params),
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
        let b = ws.batch;
        assert_eq!(
            input.nrows(),
            b,
            "NervenetPolicy: input rows differ from the forward batch"
        );
        let (h, e) = (self.config.hidden, self.config.type_embedding);
        let steps = self.config.propagation_steps;
        let rows = self.index.num_nodes() * b;
        let NervenetWorkspace {
            inputs,
            input_nets,
            states,
            messages,
            aggregated,
            gru,
            heads,
            value,
            d_state,
            d_prev,
            d_aggregated,
            d_message,
            ..
        } = ws;
        for s in [
            &mut *d_state,
            &mut *d_prev,
            &mut *d_aggregated,
            &mut *d_message,
        ] {
            s.resize(rows, h);
        }

        // dL/dh^T from the action heads (actuated rows) and the pooled value (every row).
        let last = states[steps].view();
        d_state.view_mut().fill(T::ZERO);
        self.heads.backward(
            params,
            grads,
            heads,
            last,
            dout.mean,
            b,
            InputGrad::Add(d_state.view_mut()),
            par,
        );
        self.value.backward(
            params,
            grads,
            value,
            dout.value,
            InputGrad::Add(d_state.view_mut()),
            par,
        );

        for step in (0..steps).rev() {
            let state = states[step].view();
            // The GRU cells cover every slot, so dL/dm and dL/dh are written in full.
            self.gru.backward(
                params,
                grads,
                &mut gru[step],
                aggregated[step].view(),
                state,
                d_state.view(),
                b,
                InputGrad::Write(d_aggregated.view_mut()),
                InputGrad::Write(d_prev.view_mut()),
                par,
            );
            for (kind, mws) in self.messages.iter().zip(&mut messages[step]) {
                if kind.edges.entries().is_empty() {
                    continue;
                }
                kind.edges.apply_transpose(
                    d_aggregated.view(),
                    b,
                    d_message.view_mut(),
                    Accum::Replace,
                );
                kind.mlp.backward(
                    params,
                    grads,
                    mws,
                    state,
                    d_message.view(),
                    InputGrad::Add(d_prev.view_mut()),
                    par,
                );
            }
            core::mem::swap(d_state, d_prev);
        }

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
                let g = grads.slice_mut(emb);
                for (j, g) in g.iter_mut().enumerate() {
                    let col = dh0.col(h - e + j);
                    let mut s = T::ZERO;
                    for i in 0..col.nrows() {
                        s += col[i];
                    }
                    *g += s;
                }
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
        self.log_std.backward(grads, dout.log_std);
    }
}
