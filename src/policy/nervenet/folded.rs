//! NerveNet's message output layer folded into the GRU input maps, a faster evaluation of the same network.
//!
//! With one edge kind and every node receiving messages, the mean weights of a node's incoming edges sum to
//! one, so `m_v = mean_u (a_u W2 + b2) = ā_v W2 + b2` with `a = act(h W1 + b1)` the message network's hidden
//! layer and `ā_v = mean_u a_u`. The input gates of node type t are then
//! `m_v W_i,t + b_i,t = ā_v (W2 W_i,t) + (b2 W_i,t + b_i,t)`: one GEMM of width `node_hidden` per step instead
//! of the message output GEMM and the GRU input GEMM. The products are formed once per forward pass (they are
//! `node_hidden × 3H`, far smaller than the `(batch · nodes)`-row GEMMs) and their gradients mapped back to
//! `W2, b2, W_i,t, b_i,t` once per backward pass.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatRef, Par};

use crate::nn::linear::{affine_backward, affine_forward};
use crate::nn::{InputGrad, Linear, Mlp, ParamBuf, Scalar, Scratch};

/// The message network split for folding: its hidden layers, and the output layer folded into each GRU.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct FoldedMessage {
    /// `a = act(h W1 + b1)`, run per node.
    pub trunk: Mlp,
    /// `W2, b2`, never applied on its own.
    pub output: Linear,
}

/// Per node type: the folded weight `W2 W_i,t` (`node_hidden × 3H`) and bias `b2 W_i,t + b_i,t` (`1 × 3H`),
/// and their gradients over one backward pass.
#[derive(Clone, Debug)]
pub(super) struct FoldedGates<T> {
    weight: Scratch<T>,
    bias: Scratch<T>,
    d_weight: Scratch<T>,
    d_bias: Scratch<T>,
}

impl<T: Scalar> FoldedGates<T> {
    pub fn new(node_hidden: usize, gates: usize) -> Self {
        Self {
            weight: Scratch::new(node_hidden, gates),
            bias: Scratch::new(1, gates),
            d_weight: Scratch::new(node_hidden, gates),
            d_bias: Scratch::new(1, gates),
        }
    }

    /// Forms the folded weight and bias of the GRU input map `input` (`W_i,t`, `b_i,t`) and clears their
    /// gradients.
    pub fn fold(
        &mut self,
        params: &ParamBuf<T>,
        message: &FoldedMessage,
        input: &Linear,
        par: Par,
    ) {
        let (w2, wi) = (
            params.view(message.output.weight()),
            params.view(input.weight()),
        );
        self.weight.resize(w2.nrows(), wi.ncols());
        self.bias.resize(1, wi.ncols());
        self.d_weight.resize(w2.nrows(), wi.ncols());
        self.d_bias.resize(1, wi.ncols());
        matmul(self.weight.view_mut(), Accum::Replace, w2, wi, T::ONE, par);
        let mut bias = self.bias.view_mut();
        match input.bias() {
            Some(bi) => bias.copy_from(params.view(bi)),
            None => bias.fill(T::ZERO),
        }
        if let Some(b2) = message.output.bias() {
            matmul(bias, Accum::Add, params.view(b2), wi, T::ONE, par);
        }
        self.d_weight.view_mut().fill(T::ZERO);
        self.d_bias.view_mut().fill(T::ZERO);
    }

    /// `gates = ā W_f + c` for the rows of one node type.
    pub fn forward(&self, aggregated: MatRef<'_, T>, gates: faer::MatMut<'_, T>, par: Par) {
        affine_forward(
            aggregated,
            self.weight.view(),
            Some(self.bias.as_slice()),
            gates,
            Accum::Replace,
            par,
        );
    }

    /// Accumulates the folded gradients from dL/d(gates) and writes dL/dā.
    pub fn backward(
        &mut self,
        aggregated: MatRef<'_, T>,
        d_gates: MatRef<'_, T>,
        d_aggregated: faer::MatMut<'_, T>,
        par: Par,
    ) {
        affine_backward(
            aggregated,
            self.weight.view(),
            d_gates,
            self.d_weight.view_mut(),
            Some(self.d_bias.as_mut_slice()),
            InputGrad::Write(d_aggregated),
            par,
        );
    }

    /// Maps the folded gradients back to the parameters: with G = dL/dW_f and g = dL/dc,
    /// `dW2 += G W_iᵀ`, `db2 += g W_iᵀ`, `dW_i += W2ᵀ G + b2ᵀ g`, `db_i += g`.
    pub fn unfold(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        message: &FoldedMessage,
        input: &Linear,
        par: Par,
    ) {
        let (w2, wi) = (
            params.view(message.output.weight()),
            params.view(input.weight()),
        );
        let (dw, db) = (self.d_weight.view(), self.d_bias.view());
        matmul(
            grads.view_mut(message.output.weight()),
            Accum::Add,
            dw,
            wi.transpose(),
            T::ONE,
            par,
        );
        matmul(
            grads.view_mut(input.weight()),
            Accum::Add,
            w2.transpose(),
            dw,
            T::ONE,
            par,
        );
        if let Some(b2) = message.output.bias() {
            matmul(
                grads.view_mut(b2),
                Accum::Add,
                db,
                wi.transpose(),
                T::ONE,
                par,
            );
            matmul(
                grads.view_mut(input.weight()),
                Accum::Add,
                params.view(b2).transpose(),
                db,
                T::ONE,
                par,
            );
        }
        if let Some(bi) = input.bias() {
            for (g, &d) in grads.slice_mut(bi).iter_mut().zip(self.d_bias.as_slice()) {
                *g += d;
            }
        }
    }
}
