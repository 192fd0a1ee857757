//! The backward pass of [`CoordigraphPolicy`]: heads, then the layers in reverse, then the input networks.

use faer::{Accum, MatMut, MatRef, Par};

use super::profile::{self, Part, Pass, StepProfile};
use super::workspace::{CoordigraphWorkspace, TorqueCache};
use super::{CoordigraphPolicy, Torque};
use crate::graph::{JOINT_AXIS_CHANNEL, NUM_VECTOR_CHANNELS, SHAPE_DIM};
use crate::nn::graph::block_rows;
use crate::nn::linear::affine_backward;
use crate::nn::scratch::{copy_columns, for_each_column_pair};
use crate::nn::{fastmath, InputGrad, ParamBuf, Scalar};
use crate::policy::config::GramNorm;
use crate::policy::traits::OutputGrads;

/// `dst += src` (column slices in one vectorised loop when both have contiguous columns).
fn add_into<T: Scalar>(mut dst: MatMut<'_, T>, src: MatRef<'_, T>) {
    let add = |d: &mut [T], s: &[T]| {
        fastmath::vectorize(
            #[inline(always)]
            || {
                for (d, &s) in d.iter_mut().zip(s) {
                    *d += s;
                }
            },
        )
    };
    if for_each_column_pair(dst.as_mut(), src, add).is_none() {
        faer::zip!(dst, src).for_each(|faer::unzip!(d, s)| *d += *s);
    }
}

impl CoordigraphPolicy {
    pub(super) fn backward_pass<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut CoordigraphWorkspace<T>,
        dout: OutputGrads<'_, T>,
        par: Par,
    ) {
        let b = ws.batch;
        let (h, tau) = (self.config.hidden, self.config.propagation_steps);
        let rows = self.index.num_nodes() * b;
        let q = self.q_width();
        let subeq = self.config.subequivariant;
        assert_eq!(
            dout.mean.shape(),
            (b, self.morphology.action_dim),
            "CoordigraphPolicy: dmean shape"
        );
        assert_eq!(
            dout.value.shape(),
            (b, 1),
            "CoordigraphPolicy: dvalue shape"
        );
        let CoordigraphWorkspace {
            inputs,
            input_nets,
            globals,
            shape,
            states,
            vectors,
            layers,
            invariant_input,
            dinvariant_input,
            gram,
            fold,
            dfolded_weight,
            dfold_matrix,
            head_weights,
            dhead_weights,
            dhead_input,
            dhead_fold_matrix,
            dgram_scale,
            message,
            torque,
            torque_scale,
            value,
            dstate,
            dvectors,
            dz_prime,
            daggregated,
            dinvariants,
            profile,
            ..
        } = ws;
        profile::start(profile);
        let lap = |p: &mut Option<StepProfile>, part: Part| profile::lap(p, part, Pass::Backward);
        if let Some(log_std) = &self.log_std {
            log_std.backward(grads, dout.log_std);
        }

        let [dstate_a, dstate_b] = dstate;
        let (mut dh_next, mut dh_cur) = (dstate_a, dstate_b);
        let [dvec_a, dvec_b] = dvectors;
        let (mut dz_next, mut dz_cur) = (dvec_a, dvec_b);
        for d in [&mut *dh_next, &mut *dh_cur] {
            d.resize(rows, h);
        }
        if subeq {
            for d in [&mut *dz_next, &mut *dz_cur] {
                d.resize(3 * rows, NUM_VECTOR_CHANNELS);
            }
            dz_prime.resize(3 * rows, self.config.matrix_embedding);
            dz_prime.view_mut().fill(T::ZERO);
        }
        let fw = self.fold_width();
        dinvariant_input.resize(rows, fw + h + SHAPE_DIM);
        lap(profile, Part::Other);

        // Value and torque heads: dL/dh^τ into dh_next (and dL/dQ, dL/dZ' of the last layer).
        match (&self.value, value.as_mut()) {
            (Some(head), Some(vws)) => head.backward(
                params,
                grads,
                vws,
                dout.value,
                InputGrad::Write(dh_next.view_mut()),
                par,
            ),
            // The actor of a separate critic: only the torque heads reach its trunk.
            _ => dh_next.view_mut().fill(T::ZERO),
        }
        lap(profile, Part::ValueHead);
        let last = states[tau].view();
        let raw_gram = self.config.gram_norm == GramNorm::Output;
        // `torque_scale: gram`, μ = s·y: dL/dy = s dL/dμ into the head, dL/ds = dL/dμ · y into `dgram_scale`,
        // which the last layer (the first below) starts from instead of zero before its Gram backward.
        let dmean = match torque_scale.as_mut() {
            Some(ts) => {
                let raw = torque.head_output();
                ts.dmean.resize(b, self.morphology.action_dim);
                ts.dmean.view_mut().fill(T::ZERO);
                dgram_scale.resize(rows, 1);
                dgram_scale.as_mut_slice().fill(T::ZERO);
                let (scales, dscale) = (ts.scales.as_slice(), dgram_scale.as_mut_slice());
                let mut dy = ts.dmean.view_mut();
                for (slot, a) in self.index.action_of_slot.iter().enumerate() {
                    if let Some(a) = *a {
                        for i in 0..b {
                            let r = slot * b + i;
                            dy[(i, a)] = dout.mean[(i, a)] * scales[r];
                            dscale[r] += dout.mean[(i, a)] * raw[(i, a)];
                        }
                    }
                }
                ts.dmean.view()
            }
            None => dout.mean,
        };
        match (&self.torque, torque) {
            (Torque::Invariant(heads), TorqueCache::Invariant(hws)) => {
                // The forward left the head's input [vech(R^τ), h^τ] in the invariant input.
                let x = invariant_input.view().subcols(0, fw + h);
                match (&self.fold, self.layers[tau - 1].mix.as_ref()) {
                    (Some(fold_op), Some(mix)) => {
                        // The root's rows get no head gradient; dL/dvech(R^τ) waits for the last layer.
                        dhead_input.resize(rows, fw + h);
                        let mut dx = dhead_input.view_mut();
                        dx.as_mut().subrows_mut(0, b).fill(T::ZERO);
                        for d in dhead_weights.iter_mut() {
                            d.view_mut().fill(T::ZERO);
                        }
                        heads.backward_with_first(
                            params,
                            grads,
                            hws,
                            x,
                            dmean,
                            b,
                            InputGrad::Write(dx),
                            (head_weights, dhead_weights),
                            par,
                        );
                        add_into(dh_next.view_mut(), dhead_input.view().subcols(fw, h));
                        // The folded weights' gradients into the heads' first weights and, through L, W_z^{τ−1}.
                        let lt = layers[tau - 1].fold_matrix.view();
                        dhead_fold_matrix.resize(q, fw);
                        for (g, (net, dfw)) in heads
                            .nets()
                            .nets()
                            .iter()
                            .zip(dhead_weights.iter())
                            .enumerate()
                        {
                            let weight = net.layers()[0].weight();
                            let dfw = dfw.view();
                            let w = params.view(weight);
                            let mut dw = grads.view_mut(weight);
                            add_into(dw.as_mut().subrows_mut(q, h), dfw.subrows(fw, h));
                            fold_op.fold_weight_backward(
                                lt,
                                w.subrows(0, q),
                                dfw.subrows(0, fw),
                                dw.subrows_mut(0, q),
                                dhead_fold_matrix.view_mut(),
                                if g == 0 { Accum::Replace } else { Accum::Add },
                                par,
                            );
                        }
                        fold_op.fold_matrix_backward(
                            params.view(mix.weight()),
                            dhead_fold_matrix.view(),
                            grads.view_mut(mix.weight()),
                            fold,
                        );
                    }
                    _ => {
                        let mut dx = dinvariant_input.view_mut();
                        dx.as_mut().subrows_mut(0, b).fill(T::ZERO);
                        heads.backward(
                            params,
                            grads,
                            hws,
                            x,
                            dmean,
                            b,
                            InputGrad::Write(dx.as_mut().subcols_mut(0, h)),
                            par,
                        );
                        add_into(dh_next.view_mut(), dx.as_ref().subcols(0, h));
                    }
                }
            }
            (
                Torque::Axis { nets, head },
                TorqueCache::Axis {
                    nets: nws,
                    weights,
                    dweights,
                    dtorques,
                    ..
                },
            ) => {
                dtorques.resize(rows - b, 1);
                let mut dt = dtorques.view_mut();
                for (s, a) in self.index.action_of_slot.iter().enumerate().skip(1) {
                    let a = a.expect("every slot after the root drives an action");
                    dt.as_mut()
                        .col_mut(0)
                        .subrows_mut((s - 1) * b, b)
                        .copy_from(dmean.col(a));
                }
                let k = self.config.matrix_embedding;
                dweights.resize(rows, k);
                let mut dw = dweights.view_mut();
                dw.as_mut().subrows_mut(0, b).fill(T::ZERO);
                head.backward(
                    layers[tau - 1].z_prime.view(),
                    vectors[0].view().subcols(JOINT_AXIS_CHANNEL, 1),
                    b..rows,
                    weights.view().subrows(b, rows - b),
                    dtorques.view(),
                    InputGrad::Write(dw.subrows_mut(b, rows - b)),
                    InputGrad::Add(dz_prime.view_mut()),
                );
                nets.backward(
                    params,
                    grads,
                    nws,
                    last,
                    dweights.view(),
                    b,
                    InputGrad::Add(dh_next.view_mut()),
                    par,
                );
            }
            (Torque::Absent, TorqueCache::Absent) => {}
            _ => unreachable!("the workspace was built for this policy's torque head"),
        }
        lap(profile, Part::TorqueHead);

        // Layers in reverse: dh_next = dL/dh^{l+1}, dz_next = dL/dZ^{l+1} on entry.
        for l in (0..tau).rev() {
            let (layer, cache) = (&self.layers[l], &mut layers[l]);
            // Recompute this layer's [vech(R), h, s] (the forward pass keeps only the last one), which also
            // restores the layer's norms and scales in `gram` and its Y in `fold`.
            let mut x = invariant_input.view_mut();
            if let Some(fold_op) = &self.fold {
                self.gram_inputs(
                    fold_op,
                    cache.z_prime.view(),
                    vectors[l].view(),
                    globals.view(),
                    x.as_mut().subcols_mut(0, fw),
                    gram,
                    fold,
                );
                lap(profile, Part::Gram);
            }
            copy_columns(x.as_mut().subcols_mut(fw, h), states[l].view());
            copy_columns(x.subcols_mut(fw + h, SHAPE_DIM), shape.view());
            if subeq {
                // The last layer keeps the torque scale's dL/ds (written above, same shape).
                dgram_scale.resize(rows, 1);
                if torque_scale.is_none() || l + 1 < tau {
                    dgram_scale.as_mut_slice().fill(T::ZERO);
                }
            }
            lap(profile, Part::Invariant);

            let mut dz_cur_written = false;
            if let (Some(update), Some(uws)) = (&layer.update, cache.update.as_mut()) {
                update.backward_vectors(
                    uws,
                    cache.z_prime.view(),
                    dz_next.view(),
                    if raw_gram {
                        Some((gram.scales(), dgram_scale.as_mut_slice()))
                    } else {
                        None
                    },
                    InputGrad::Add(dz_prime.view_mut()),
                    if l > 0 {
                        InputGrad::Write(dz_cur.view_mut())
                    } else {
                        InputGrad::Skip
                    },
                );
                lap(profile, Part::VectorUpdate);
                update.backward_coefficients(
                    params,
                    grads,
                    uws,
                    states[l + 1].view(),
                    InputGrad::Add(dh_next.view_mut()),
                    par,
                );
                lap(profile, Part::MixingHead);
                dz_cur_written = true;
            }

            if let (Some(norm), Some(nws)) = (&layer.norm, cache.norm.as_mut()) {
                // h^{l+1} = LayerNorm(u), u = h + s (g − h) with g = GRU(m, h): dL/du, then dL/ds += Σ dL/du ⊙
                // (g − h), and dh_next ← dL/dg = s dL/du (the direct path (1 − s) dL/du = ‖P‖ dL/dg is added
                // to dh_cur after the GRU).
                norm.backward_in_place(params, grads, nws, dh_next.view_mut());
                let (g, old) = (cache.gru.output(), states[l].as_slice());
                let (scales, ds) = (gram.scales(), dgram_scale.as_mut_slice());
                for (c, (du, old)) in dh_next
                    .as_mut_slice()
                    .chunks_exact_mut(rows)
                    .zip(old.chunks_exact(rows))
                    .enumerate()
                {
                    let g = g
                        .col(c)
                        .try_as_col_major()
                        .expect("a GRU workspace's output has contiguous columns")
                        .as_slice();
                    fastmath::vectorize(
                        #[inline(always)]
                        || {
                            for ((((du, &g), &o), d), &s) in
                                du.iter_mut().zip(g).zip(old).zip(ds.iter_mut()).zip(scales)
                            {
                                *d += *du * (g - o);
                                *du *= s;
                            }
                        },
                    );
                }
            }

            daggregated.resize(rows, h);
            layer.gru.backward(
                params,
                grads,
                &mut cache.gru,
                cache.aggregated.view(),
                states[l].view(),
                dh_next.view(),
                InputGrad::Write(daggregated.view_mut()),
                InputGrad::Write(dh_cur.view_mut()),
                par,
            );
            if layer.norm.is_some() {
                let norms = gram.norms();
                fastmath::vectorize(
                    #[inline(always)]
                    || {
                        for (d, dg) in dh_cur
                            .as_mut_slice()
                            .chunks_exact_mut(rows)
                            .zip(dh_next.as_slice().chunks_exact(rows))
                        {
                            for ((d, &dg), &n) in d.iter_mut().zip(dg).zip(norms) {
                                *d += n * dg;
                            }
                        }
                    },
                );
            }
            lap(profile, Part::ScalarUpdate);

            dinvariants.resize(rows, self.config.node_hidden);
            layer.messages.backward(
                params,
                grads,
                message,
                cache.invariants.view(),
                cache.messages.view(),
                daggregated.view(),
                b,
                InputGrad::Write(dinvariants.view_mut()),
                par,
            );
            lap(profile, Part::Messages);
            self.act
                .backward_in_place(cache.invariants.view(), dinvariants.view_mut());

            let (Some(mix), Some(fold_op)) = (&layer.mix, &self.fold) else {
                layer.invariant.backward(
                    params,
                    grads,
                    invariant_input.view(),
                    dinvariants.view(),
                    InputGrad::Write(dinvariant_input.view_mut()),
                    par,
                );
                add_into(dh_cur.view_mut(), dinvariant_input.view().subcols(fw, h));
                lap(profile, Part::Invariant);
                core::mem::swap(&mut dh_next, &mut dh_cur);
                core::mem::swap(&mut dz_next, &mut dz_cur);
                continue;
            };
            // The folded weight [L W_P; W_h; W_s]: its gradient, then W_a's rows and, through L, W_z's.
            let (weight, bias) = (
                layer.invariant.weight(),
                layer
                    .invariant
                    .bias()
                    .expect("the invariant layer has a bias"),
            );
            dfolded_weight.resize(fw + h + SHAPE_DIM, self.config.node_hidden);
            dfolded_weight.view_mut().fill(T::ZERO);
            affine_backward(
                invariant_input.view(),
                cache.folded_weight.view(),
                dinvariants.view(),
                dfolded_weight.view_mut(),
                Some(grads.slice_mut(bias)),
                InputGrad::Write(dinvariant_input.view_mut()),
                par,
            );
            let dfw = dfolded_weight.view();
            let w = params.view(weight);
            let mut dw = grads.view_mut(weight);
            add_into(
                dw.as_mut().subrows_mut(q, h + SHAPE_DIM),
                dfw.subrows(fw, h + SHAPE_DIM),
            );
            dfold_matrix.resize(q, fw);
            fold_op.fold_weight_backward(
                cache.fold_matrix.view(),
                w.subrows(0, q),
                dfw.subrows(0, fw),
                dw.subrows_mut(0, q),
                dfold_matrix.view_mut(),
                Accum::Replace,
                par,
            );
            fold_op.fold_matrix_backward(
                params.view(mix.weight()),
                dfold_matrix.view(),
                grads.view_mut(mix.weight()),
                fold,
            );
            if l + 1 == tau && matches!(self.torque, Torque::Invariant(_)) {
                // The torque heads read this layer's vech(R) too.
                add_into(
                    dinvariant_input.view_mut().subcols_mut(0, fw),
                    dhead_input.view().subcols(0, fw),
                );
            }
            let dx = dinvariant_input.view();
            add_into(dh_cur.view_mut(), dx.subcols(fw, h));
            lap(profile, Part::Invariant);

            // vech(R) → dL/dZ directly, and (`gram_norm: input`) dL/ds; then s → Z' (both modes).
            let dz = match (l > 0, dz_cur_written) {
                (false, _) => InputGrad::Skip,
                (true, true) => InputGrad::Add(dz_cur.view_mut()),
                (true, false) => InputGrad::Write(dz_cur.view_mut()),
            };
            fold_op.features_backward(
                (!raw_gram).then(|| gram.scales()),
                dx.subcols(0, fw),
                dz,
                (!raw_gram).then(|| dgram_scale.as_mut_slice()),
                fold,
            );
            self.gram.norms_backward(
                cache.z_prime.view(),
                dgram_scale.as_slice(),
                gram,
                dz_prime.view_mut(),
            );
            lap(profile, Part::Gram);
            let dz = if l > 0 {
                InputGrad::Add(dz_cur.view_mut())
            } else {
                InputGrad::Skip
            };
            mix.backward(params, grads, vectors[l].view(), dz_prime.view(), dz, par);
            dz_prime.view_mut().fill(T::ZERO);
            lap(profile, Part::ChannelMix);
            core::mem::swap(&mut dh_next, &mut dh_cur);
            core::mem::swap(&mut dz_next, &mut dz_cur);
        }

        // dh_next = dL/dh⁰: the input networks (their inputs are observations).
        let groups = &self.index.groups;
        for t in 0..groups.num_groups() {
            let slots = groups.slots(t);
            if slots.is_empty() {
                continue;
            }
            let r = block_rows(&slots, b);
            self.input_nets[t].backward(
                params,
                grads,
                &mut input_nets[t],
                inputs[t].view(),
                dh_next.view().subrows(r.start, r.len()),
                InputGrad::Skip,
                par,
            );
        }
        lap(profile, Part::InputNets);
    }
}
