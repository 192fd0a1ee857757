//! A state-independent log σ per joint node type, shared by that type's actions, so the parameter does not
//! depend on the number of actions and one parameter set of a graph policy fits every Centipede.

use faer::{MatMut, MatRef};

use crate::graph::Morphology;
use crate::nn::{Param, ParamBuf, ParamLayout, Scalar};

/// `log_std` (`1 × (node types − 1)`): column `t − 1` is the log σ of every action driven by a node of type `t`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct TypeLogStd {
    param: Param,
    /// Column of `param` for every action.
    column_of_action: Vec<usize>,
}

impl TypeLogStd {
    /// Registers `name` for the joint types of `m` (a validated morphology: only the root has type 0).
    pub(crate) fn new(layout: &mut ParamLayout, name: &str, m: &Morphology) -> Self {
        let mut column_of_action = vec![0; m.action_dim];
        for node in &m.nodes {
            if let Some(a) = node.action {
                column_of_action[a] = node.node_type - 1;
            }
        }
        Self {
            param: layout.add(name, 1, m.node_types.len() - 1),
            column_of_action,
        }
    }

    pub(crate) fn param(&self) -> Param {
        self.param
    }

    pub(crate) fn init<T: Scalar>(&self, params: &mut ParamBuf<T>, value: f64) {
        params.slice_mut(self.param).fill(T::from_f64(value));
    }

    /// The per-action row (`1 × action_dim`) into `out`.
    pub(crate) fn expand<T: Scalar>(&self, params: &ParamBuf<T>, mut out: MatMut<'_, T>) {
        let per_type = params.slice(self.param);
        for (a, &c) in self.column_of_action.iter().enumerate() {
            out[(0, a)] = per_type[c];
        }
    }

    /// `grads[log_std][type] += Σ over the type's actions of dlog_std` (`1 × action_dim`).
    #[track_caller]
    pub(crate) fn backward<T: Scalar>(&self, grads: &mut ParamBuf<T>, dlog_std: MatRef<'_, T>) {
        assert_eq!(
            dlog_std.shape(),
            (1, self.column_of_action.len()),
            "TypeLogStd: dlog_std shape"
        );
        let g = grads.slice_mut(self.param);
        for (a, &c) in self.column_of_action.iter().enumerate() {
            g[c] += dlog_std[(0, a)];
        }
    }
}
