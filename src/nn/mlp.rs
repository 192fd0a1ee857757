//! Multi-layer perceptron: a stack of [`Linear`] layers with an activation between them.

use faer::{MatMut, MatRef, Par};
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::activation::Activation;
use super::input_grad::InputGrad;
use super::linear::{affine_backward, affine_forward, Linear};
use super::params::{ParamBuf, ParamLayout};
use super::scalar::Scalar;
use super::scratch::Scratch;

/// Shape and nonlinearities of an [`Mlp`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MlpConfig {
    /// Input width.
    pub input: usize,
    /// Widths of the hidden layers (empty: a single affine layer).
    pub hidden: Vec<usize>,
    /// Output width.
    pub output: usize,
    /// Applied after every hidden layer.
    pub activation: Activation,
    /// Applied after the last layer ([`Activation::Identity`] for a linear head).
    pub output_activation: Activation,
}

impl MlpConfig {
    /// `input → hidden… → output` with tanh hidden activations and a linear output.
    pub fn new(input: usize, hidden: &[usize], output: usize) -> Self {
        Self {
            input,
            hidden: hidden.to_vec(),
            output,
            activation: Activation::Tanh,
            output_activation: Activation::Identity,
        }
    }
    /// Sets the hidden activation.
    pub fn with_activation(mut self, a: Activation) -> Self {
        self.activation = a;
        self
    }
    /// Sets the output activation.
    pub fn with_output_activation(mut self, a: Activation) -> Self {
        self.output_activation = a;
        self
    }
}

/// A stack of affine layers `{prefix}.l0`, `{prefix}.l1`, … with activations.
///
/// Like [`Linear`], holds only parameter handles; the activations of a forward pass are cached in an
/// [`MlpWorkspace`] owned by the caller, so several workspaces can run the same weights (e.g. one per graph
/// propagation step, whose gradients then accumulate into the shared weights).
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    layers: Vec<Linear>,
    activation: Activation,
    output_activation: Activation,
}

impl Mlp {
    /// Registers the layers' parameters under `prefix`.
    pub fn new(layout: &mut ParamLayout, prefix: &str, config: &MlpConfig) -> Self {
        let mut widths = Vec::with_capacity(config.hidden.len() + 2);
        widths.push(config.input);
        widths.extend_from_slice(&config.hidden);
        widths.push(config.output);
        let layers = widths
            .windows(2)
            .enumerate()
            .map(|(l, w)| Linear::new(layout, &format!("{prefix}.l{l}"), w[0], w[1]))
            .collect();
        Self {
            layers,
            activation: config.activation,
            output_activation: config.output_activation,
        }
    }

    /// The affine layers, input first.
    pub fn layers(&self) -> &[Linear] {
        &self.layers
    }
    /// The network without its last layer (its layers keep their activation, the last of them included), and
    /// that last layer; `None` for a single-layer network.
    ///
    /// Both share this network's parameters: a caller that applies the last layer itself, e.g. folded into the
    /// next linear map, computes the same function when the output activation is the identity.
    pub fn split_last(&self) -> Option<(Mlp, Linear)> {
        let (last, trunk) = self.layers.split_last()?;
        if trunk.is_empty() {
            return None;
        }
        let trunk = Mlp {
            layers: trunk.to_vec(),
            activation: self.activation,
            output_activation: self.activation,
        };
        Some((trunk, last.clone()))
    }
    /// The activation after the last layer.
    pub fn output_activation(&self) -> Activation {
        self.output_activation
    }
    /// Input width.
    pub fn input(&self) -> usize {
        self.layers[0].input()
    }
    /// Output width.
    pub fn output(&self) -> usize {
        self.layers[self.layers.len() - 1].output()
    }
    /// Widest layer output (sizes the backward scratch).
    fn max_width(&self) -> usize {
        self.layers
            .iter()
            .map(|l| l.output().max(l.input()))
            .max()
            .unwrap_or(0)
    }

    fn activation_of(&self, l: usize) -> Activation {
        if l + 1 == self.layers.len() {
            self.output_activation
        } else {
            self.activation
        }
    }

    /// Orthogonal init: hidden layers with `hidden_gain`, the last with `output_gain`, biases zero.
    ///
    /// CleanRL uses √2 hidden, 0.01 for a policy head and 1 for a value head.
    pub fn init_orthogonal<T: Scalar>(
        &self,
        params: &mut ParamBuf<T>,
        hidden_gain: f64,
        output_gain: f64,
        rng: &mut impl Rng,
    ) {
        let last = self.layers.len() - 1;
        for (l, layer) in self.layers.iter().enumerate() {
            let gain = if l == last { output_gain } else { hidden_gain };
            layer.init_orthogonal(params, gain, rng);
        }
    }

    /// Forward pass on a `batch × input` `x`; returns the `batch × output` result, which lives in `ws`.
    ///
    /// Keeps every layer's output in `ws` for [`Mlp::backward`].
    #[track_caller]
    pub fn forward<'w, T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &'w mut MlpWorkspace<T>,
        x: MatRef<'_, T>,
        par: Par,
    ) -> MatRef<'w, T> {
        assert_eq!(x.ncols(), self.input(), "Mlp: input width");
        self.forward_impl(params, ws, x, None, par)
    }

    /// [`Mlp::forward`] with `first` (`x`'s width × the first layer's output) in place of the first layer's
    /// weight, e.g. a weight folded with a linear map of the input (the bias stays the parameter's).
    #[track_caller]
    pub fn forward_with_first<'w, T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &'w mut MlpWorkspace<T>,
        x: MatRef<'_, T>,
        first: MatRef<'_, T>,
        par: Par,
    ) -> MatRef<'w, T> {
        assert_eq!(
            x.ncols(),
            first.nrows(),
            "Mlp: input width of the first weight"
        );
        assert_eq!(
            first.ncols(),
            self.layers[0].output(),
            "Mlp: output width of the first weight"
        );
        self.forward_impl(params, ws, x, Some(first), par)
    }

    fn forward_impl<'w, T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &'w mut MlpWorkspace<T>,
        x: MatRef<'_, T>,
        first: Option<MatRef<'_, T>>,
        par: Par,
    ) -> MatRef<'w, T> {
        ws.prepare(self, x.nrows());
        for (l, layer) in self.layers.iter().enumerate() {
            let (done, rest) = ws.outputs.split_at_mut(l);
            let input = if l == 0 { x } else { done[l - 1].view() };
            let mut y = rest[0].view_mut();
            match first.filter(|_| l == 0) {
                Some(w) => {
                    let b = layer.bias().map(|b| params.slice(b));
                    affine_forward(input, w, b, y.as_mut(), faer::Accum::Replace, par);
                }
                None => layer.forward(params, input, y.as_mut(), par),
            }
            self.activation_of(l).forward_in_place(y);
        }
        ws.outputs[self.layers.len() - 1].view()
    }

    /// Backward pass for the last forward on `ws`: accumulates parameter gradients into `grads` and writes or
    /// adds dL/dx into `dx` unless skipped.
    ///
    /// `x` must be the input of that forward call and `dy` is dL/d(output), `batch × output`.
    #[allow(clippy::too_many_arguments)]
    #[track_caller]
    pub fn backward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut MlpWorkspace<T>,
        x: MatRef<'_, T>,
        dy: MatRef<'_, T>,
        dx: InputGrad<'_, T>,
        par: Par,
    ) {
        assert_eq!(x.ncols(), self.input(), "Mlp: input width");
        self.backward_impl(params, grads, ws, x, dy, dx, None, par);
    }

    /// Backward pass of [`Mlp::forward_with_first`] with the same `first`: the first layer's weight gradient is
    /// added to `dfirst` (its bias gradient to `grads`), every other as in [`Mlp::backward`].
    #[allow(clippy::too_many_arguments)]
    #[track_caller]
    pub fn backward_with_first<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut MlpWorkspace<T>,
        x: MatRef<'_, T>,
        dy: MatRef<'_, T>,
        dx: InputGrad<'_, T>,
        first: (MatRef<'_, T>, MatMut<'_, T>),
        par: Par,
    ) {
        assert_eq!(
            x.ncols(),
            first.0.nrows(),
            "Mlp: input width of the first weight"
        );
        self.backward_impl(params, grads, ws, x, dy, dx, Some(first), par);
    }

    #[allow(clippy::too_many_arguments)]
    fn backward_impl<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut MlpWorkspace<T>,
        x: MatRef<'_, T>,
        dy: MatRef<'_, T>,
        dx: InputGrad<'_, T>,
        mut first: Option<(MatRef<'_, T>, MatMut<'_, T>)>,
        par: Par,
    ) {
        let batch = ws.batch;
        assert_eq!(
            x.nrows(),
            batch,
            "Mlp: x rows differ from the forward batch"
        );
        assert_eq!(
            dy.nrows(),
            batch,
            "Mlp: dy rows differ from the forward batch"
        );
        assert_eq!(dy.ncols(), self.output(), "Mlp: dy width");
        let n = self.layers.len();
        let MlpWorkspace {
            outputs,
            grad_a,
            grad_b,
            ..
        } = ws;
        // `cur` holds dL/d(output of layer l), turned in place into dL/d(pre-activation); the linear backward
        // writes dL/d(input of layer l) into `next`; then the two swap roles.
        let (mut cur, mut next) = (grad_a, grad_b);
        cur.resize(batch, self.output());
        super::scratch::copy_columns(cur.view_mut(), dy);
        let mut dx = Some(dx);
        for l in (0..n).rev() {
            let layer = &self.layers[l];
            self.activation_of(l)
                .backward_in_place(outputs[l].view(), cur.view_mut());
            if l == 0 {
                let dx = dx.take().expect("first layer reached once");
                match first.take() {
                    Some((w, dw)) => {
                        let db = layer.bias().map(|b| grads.slice_mut(b));
                        affine_backward(x, w, cur.view(), dw, db, dx, par);
                    }
                    None => layer.backward(params, grads, x, cur.view(), dx, par),
                }
            } else {
                next.resize(batch, layer.input());
                layer.backward(
                    params,
                    grads,
                    outputs[l - 1].view(),
                    cur.view(),
                    InputGrad::Write(next.view_mut()),
                    par,
                );
                core::mem::swap(&mut cur, &mut next);
            }
        }
    }
}

/// Per-call caches of an [`Mlp`]: every layer's output and two gradient buffers for the backward sweep.
///
/// Sized at construction for `max_batch` rows; a larger batch grows it once (allocating), after which calls
/// at or below the largest batch seen allocate nothing.
#[derive(Clone, Debug)]
pub struct MlpWorkspace<T> {
    outputs: Vec<Scratch<T>>,
    grad_a: Scratch<T>,
    grad_b: Scratch<T>,
    batch: usize,
}

impl<T: Scalar> MlpWorkspace<T> {
    /// Buffers for batches of up to `max_batch` rows.
    pub fn new(mlp: &Mlp, max_batch: usize) -> Self {
        let w = mlp.max_width();
        Self {
            outputs: mlp
                .layers
                .iter()
                .map(|l| Scratch::new(max_batch, l.output()))
                .collect(),
            grad_a: Scratch::new(max_batch, w),
            grad_b: Scratch::new(max_batch, w),
            batch: 0,
        }
    }

    /// Batch size of the last forward pass.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// Output of the last forward pass.
    pub fn output(&self) -> MatRef<'_, T> {
        self.outputs
            .last()
            .expect("an Mlp has at least one layer")
            .view()
    }

    fn prepare(&mut self, mlp: &Mlp, batch: usize) {
        assert_eq!(
            self.outputs.len(),
            mlp.layers.len(),
            "MlpWorkspace was built for a different Mlp"
        );
        for (s, l) in self.outputs.iter_mut().zip(&mlp.layers) {
            s.resize(batch, l.output());
        }
        self.batch = batch;
    }
}
