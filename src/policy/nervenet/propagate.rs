//! NerveNet's T propagation steps and their backward pass: the literal evaluation (every message network in
//! full, then the GRUs) and the folded one (`folded`), which computes the same states.

use faer::{Accum, Par};

use super::folded::FoldedMessage;
use super::workspace::NervenetWorkspace;
use super::NervenetPolicy;
use crate::nn::{InputGrad, ParamBuf, Scalar};

impl NervenetPolicy {
    /// `states[s + 1] = GRU(mean of messages from states[s], states[s])` for s < T, evaluated literally.
    pub(super) fn propagate<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &mut NervenetWorkspace<T>,
        b: usize,
        par: Par,
    ) {
        let (rows, h) = (self.index.num_nodes() * b, self.config.hidden);
        for step in 0..self.config.propagation_steps {
            let (done, next) = ws.states.split_at_mut(step + 1);
            let state = done[step].view();
            let m = &mut ws.aggregated[step];
            m.resize(rows, h);
            m.view_mut().fill(T::ZERO);
            for (kind, mws) in self.messages.iter().zip(&mut ws.messages[step]) {
                if kind.edges.entries().is_empty() {
                    continue;
                }
                let msg = kind.mlp.forward(params, mws, state, par);
                kind.edges.apply(msg, b, m.view_mut(), Accum::Add);
            }
            self.gru.forward_into(
                params,
                &mut ws.gru[step],
                m.view(),
                state,
                b,
                next[0].view_mut(),
                par,
            );
        }
    }

    /// [`NervenetPolicy::propagate`] with the message output layer folded into the GRU input maps.
    pub(super) fn propagate_folded<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        message: &FoldedMessage,
        ws: &mut NervenetWorkspace<T>,
        b: usize,
        par: Par,
    ) {
        let rows = self.index.num_nodes() * b;
        let NervenetWorkspace {
            states,
            messages,
            aggregated,
            gru,
            folded,
            ..
        } = ws;
        for (cell, gates) in self.gru.cells().iter().zip(folded.iter_mut()) {
            gates.fold(params, message, cell.input_map(), par);
        }
        let edges = &self.messages[0].edges;
        for step in 0..self.config.propagation_steps {
            let (done, next) = states.split_at_mut(step + 1);
            let state = done[step].view();
            let a = message
                .trunk
                .forward(params, &mut messages[step][0], state, par);
            let mean = &mut aggregated[step];
            mean.resize(rows, a.ncols());
            edges.apply(a, b, mean.view_mut(), Accum::Replace);
            let mean = mean.view();
            let folded = &*folded;
            self.gru.forward_into_with(
                params,
                &mut gru[step],
                |t, r, gates| folded[t].forward(mean.subrows(r.start, r.len()), gates, par),
                state,
                b,
                next[0].view_mut(),
                par,
            );
        }
    }

    /// Backward pass of [`NervenetPolicy::propagate`]: `ws.d_state` holds dL/dh^T on entry and dL/dh⁰ on exit.
    pub(super) fn backpropagate<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut NervenetWorkspace<T>,
        b: usize,
        par: Par,
    ) {
        let (rows, h) = (self.index.num_nodes() * b, self.config.hidden);
        let NervenetWorkspace {
            states,
            messages,
            aggregated,
            gru,
            d_state,
            d_prev,
            d_aggregated,
            d_message,
            ..
        } = ws;
        d_aggregated.resize(rows, h);
        d_message.resize(rows, h);
        for step in (0..self.config.propagation_steps).rev() {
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
    }

    /// Backward pass of [`NervenetPolicy::propagate_folded`] (entry and exit as
    /// [`NervenetPolicy::backpropagate`]).
    pub(super) fn backpropagate_folded<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        message: &FoldedMessage,
        ws: &mut NervenetWorkspace<T>,
        b: usize,
        par: Par,
    ) {
        let rows = self.index.num_nodes() * b;
        let NervenetWorkspace {
            states,
            messages,
            aggregated,
            gru,
            folded,
            d_state,
            d_prev,
            d_aggregated,
            d_message,
            ..
        } = ws;
        let width = message.trunk.output();
        d_aggregated.resize(rows, width);
        d_message.resize(rows, width);
        let edges = &self.messages[0].edges;
        for step in (0..self.config.propagation_steps).rev() {
            let state = states[step].view();
            let mean = aggregated[step].view();
            let mut d_mean = d_aggregated.view_mut();
            // The GRU cells cover every slot, so dL/dā and dL/dh are written in full.
            self.gru.backward_with(
                params,
                grads,
                &mut gru[step],
                |_, t, r, d_gates| {
                    folded[t].backward(
                        mean.subrows(r.start, r.len()),
                        d_gates,
                        d_mean.as_mut().subrows_mut(r.start, r.len()),
                        par,
                    )
                },
                state,
                d_state.view(),
                b,
                InputGrad::Write(d_prev.view_mut()),
                par,
            );
            edges.apply_transpose(d_aggregated.view(), b, d_message.view_mut(), Accum::Replace);
            message.trunk.backward(
                params,
                grads,
                &mut messages[step][0],
                state,
                d_message.view(),
                InputGrad::Add(d_prev.view_mut()),
                par,
            );
            core::mem::swap(d_state, d_prev);
        }
        for (cell, gates) in self.gru.cells().iter().zip(folded.iter()) {
            gates.unfold(params, grads, message, cell.input_map(), par);
        }
    }
}
