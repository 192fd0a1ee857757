//! The diagonal Gaussian action head (the paper's eqs. 10-11): batched means with one state-independent log σ.
//!
//! A batch of distributions is a `batch × action_dim` matrix of means plus a `1 × action_dim` row of log standard
//! deviations shared by every row. Per-row quantities (log-probabilities, KL divergences) go into caller slices;
//! backward passes are vector-Jacobian products that *add* into caller gradient buffers, so a loss that uses the
//! log-probability, the KL and the entropy sums their gradients in place. Everything is computed in `f64`
//! whatever the storage precision, which keeps `f32` log-ratios of nearly equal log-probabilities accurate.

use faer::{MatMut, MatRef};
use rand::Rng;
use rand_distr::StandardNormal;

use crate::nn::{Param, ParamBuf, ParamLayout, Scalar};

/// ½·ln(2π): the normalising constant of one standard normal dimension in log space.
pub const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

/// A batch of diagonal Gaussians `N(mean_i, diag(σ²))` with `σ = exp(log_std)` shared by every row.
///
/// A view: borrows the mean matrix and the log σ row, owns nothing.
#[derive(Clone, Copy, Debug)]
pub struct DiagGaussian<'a, T> {
    mean: MatRef<'a, T>,
    log_std: MatRef<'a, T>,
}

impl<'a, T: Scalar> DiagGaussian<'a, T> {
    /// The distributions with means `mean` (`batch × action_dim`) and log σ `log_std` (`1 × action_dim`).
    #[track_caller]
    pub fn new(mean: MatRef<'a, T>, log_std: MatRef<'a, T>) -> Self {
        assert_eq!(log_std.nrows(), 1, "DiagGaussian: log_std must be one row");
        assert_eq!(
            log_std.ncols(),
            mean.ncols(),
            "DiagGaussian: log_std width must equal the action dimension"
        );
        Self { mean, log_std }
    }

    /// Number of distributions (rows).
    pub fn batch(&self) -> usize {
        self.mean.nrows()
    }
    /// Action dimension.
    pub fn dim(&self) -> usize {
        self.mean.ncols()
    }
    /// The means, `batch × action_dim`.
    pub fn mean(&self) -> MatRef<'a, T> {
        self.mean
    }
    /// The log standard deviations, `1 × action_dim`.
    pub fn log_std(&self) -> MatRef<'a, T> {
        self.log_std
    }
    /// The deterministic action (evaluation without exploration noise): the mean.
    pub fn mode(&self) -> MatRef<'a, T> {
        self.mean
    }

    fn log_std_at(&self, j: usize) -> f64 {
        self.log_std[(0, j)].to_f64()
    }

    #[track_caller]
    fn check_rows<U>(&self, rows: &[U], what: &str) {
        assert_eq!(
            rows.len(),
            self.batch(),
            "DiagGaussian: {what} needs one entry per row"
        );
    }

    #[track_caller]
    fn check_same_shape(&self, m: (usize, usize), what: &str) {
        assert_eq!(
            m,
            (self.batch(), self.dim()),
            "DiagGaussian: {what} must be batch × action_dim"
        );
    }

    /// `out[i] = log p_i(actions_i) = Σ_j −(a_ij − μ_ij)²/(2σ_j²) − log σ_j − ½ ln 2π`.
    #[track_caller]
    pub fn log_prob<U: Scalar>(&self, actions: MatRef<'_, T>, out: &mut [U]) {
        self.check_same_shape(actions.shape(), "actions");
        self.check_rows(out, "log_prob output");
        let mut constant = 0.0;
        for j in 0..self.dim() {
            constant -= self.log_std_at(j) + HALF_LN_2PI;
        }
        // Rows outer with an `f64` sum, so an `f32` output is rounded once rather than once per dimension.
        for (i, o) in out.iter_mut().enumerate() {
            let mut s = constant;
            for j in 0..self.dim() {
                let z = actions[(i, j)].to_f64() - self.mean[(i, j)].to_f64();
                s -= 0.5 * z * z * (-2.0 * self.log_std_at(j)).exp();
            }
            *o = U::from_f64(s);
        }
    }

    /// Adds `Σ_i dlogp_i · ∂ log p_i(actions_i)/∂(μ, log σ)` into `dmean` (`batch × action_dim`) and `dlog_std`
    /// (`1 × action_dim`): `∂/∂μ_ij = (a_ij − μ_ij)/σ_j²`, `∂/∂log σ_j = (a_ij − μ_ij)²/σ_j² − 1`.
    #[track_caller]
    pub fn log_prob_backward<U: Scalar>(
        &self,
        actions: MatRef<'_, T>,
        dlogp: &[U],
        mut dmean: MatMut<'_, T>,
        mut dlog_std: MatMut<'_, T>,
    ) {
        self.check_same_shape(actions.shape(), "actions");
        self.check_same_shape(dmean.shape(), "dmean");
        self.check_rows(dlogp, "dlogp");
        assert_eq!(dlog_std.shape(), (1, self.dim()), "DiagGaussian: dlog_std");
        for j in 0..self.dim() {
            let inv_var = (-2.0 * self.log_std_at(j)).exp();
            let mut dls = 0.0;
            for (i, w) in dlogp.iter().enumerate() {
                let w = w.to_f64();
                let z = actions[(i, j)].to_f64() - self.mean[(i, j)].to_f64();
                let dm = &mut dmean[(i, j)];
                *dm = T::from_f64(dm.to_f64() + w * z * inv_var);
                dls += w * (z * z * inv_var - 1.0);
            }
            let d = &mut dlog_std[(0, j)];
            *d = T::from_f64(d.to_f64() + dls);
        }
    }

    /// Entropy of each row (the same for all rows, as σ is state-independent): `Σ_j ½ + ½ ln 2π + log σ_j`.
    pub fn entropy(&self) -> f64 {
        (0..self.dim())
            .map(|j| 0.5 + HALF_LN_2PI + self.log_std_at(j))
            .sum()
    }

    /// Adds `dentropy · ∂H/∂log σ` into `dlog_std`; the derivative is 1 in every dimension.
    ///
    /// `dentropy` is the loss's derivative with respect to the per-row entropy (e.g. `−ent_coef` for a bonus on
    /// the batch-mean entropy).
    #[track_caller]
    pub fn entropy_backward(&self, dentropy: f64, mut dlog_std: MatMut<'_, T>) {
        assert_eq!(dlog_std.shape(), (1, self.dim()), "DiagGaussian: dlog_std");
        for j in 0..self.dim() {
            let d = &mut dlog_std[(0, j)];
            *d = T::from_f64(d.to_f64() + dentropy);
        }
    }

    /// `out[i] = KL(self_i ‖ other_i) = Σ_j log(σq_j/σp_j) + (σp_j² + (μp_ij − μq_ij)²)/(2σq_j²) − ½`.
    #[track_caller]
    pub fn kl<U: Scalar>(&self, other: &DiagGaussian<'_, T>, out: &mut [U]) {
        self.check_same_shape(other.mean.shape(), "the other distribution's mean");
        self.check_rows(out, "kl output");
        let mut constant = 0.0;
        for j in 0..self.dim() {
            let (lp, lq) = (self.log_std_at(j), other.log_std_at(j));
            let var_ratio = (2.0 * (lp - lq)).exp();
            constant += lq - lp + 0.5 * var_ratio - 0.5;
        }
        for (i, o) in out.iter_mut().enumerate() {
            let mut s = constant;
            for j in 0..self.dim() {
                let d = self.mean[(i, j)].to_f64() - other.mean[(i, j)].to_f64();
                s += 0.5 * d * d * (-2.0 * other.log_std_at(j)).exp();
            }
            *o = U::from_f64(s);
        }
    }

    /// Adds `Σ_i dkl_i · ∂ KL(self_i ‖ other_i)/∂(μp, log σp)` into `dmean` and `dlog_std` (gradients with respect to
    /// `self`; `other` is held fixed): `∂/∂μp = (μp − μq)/σq²`, `∂/∂log σp = σp²/σq² − 1`.
    #[track_caller]
    pub fn kl_backward<U: Scalar>(
        &self,
        other: &DiagGaussian<'_, T>,
        dkl: &[U],
        mut dmean: MatMut<'_, T>,
        mut dlog_std: MatMut<'_, T>,
    ) {
        self.check_same_shape(other.mean.shape(), "the other distribution's mean");
        self.check_same_shape(dmean.shape(), "dmean");
        self.check_rows(dkl, "dkl");
        assert_eq!(dlog_std.shape(), (1, self.dim()), "DiagGaussian: dlog_std");
        for j in 0..self.dim() {
            let (lp, lq) = (self.log_std_at(j), other.log_std_at(j));
            let inv_var_q = (-2.0 * lq).exp();
            let dls_per_row = (2.0 * (lp - lq)).exp() - 1.0;
            let mut dls = 0.0;
            for (i, w) in dkl.iter().enumerate() {
                let w = w.to_f64();
                let d = self.mean[(i, j)].to_f64() - other.mean[(i, j)].to_f64();
                let dm = &mut dmean[(i, j)];
                *dm = T::from_f64(dm.to_f64() + w * d * inv_var_q);
                dls += w * dls_per_row;
            }
            let g = &mut dlog_std[(0, j)];
            *g = T::from_f64(g.to_f64() + dls);
        }
    }

    /// Draws `out = μ + σ ⊙ ε` with `ε ~ N(0, I)`, row by row (all of row 0's dimensions first), so a seeded
    /// generator gives the same actions for the same batch on every platform.
    #[track_caller]
    pub fn sample(&self, rng: &mut impl Rng, mut out: MatMut<'_, T>) {
        self.check_same_shape(out.shape(), "sample output");
        for i in 0..self.batch() {
            for j in 0..self.dim() {
                let eps: f64 = rng.sample(StandardNormal);
                let a = self.mean[(i, j)].to_f64() + self.log_std_at(j).exp() * eps;
                out[(i, j)] = T::from_f64(a);
            }
        }
    }
}

/// The state-independent log σ of a Gaussian head: one `1 × action_dim` parameter in the policy's layout.
///
/// Every policy owns one, so registering, initialising, viewing and accumulating its gradient live here once.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LogStd {
    param: Param,
}

impl LogStd {
    /// Registers `name` (`1 × action_dim`) in the layout.
    pub fn new(layout: &mut ParamLayout, name: &str, action_dim: usize) -> Self {
        Self {
            param: layout.add(name, 1, action_dim),
        }
    }
    /// The parameter handle.
    pub fn param(&self) -> Param {
        self.param
    }
    /// Action dimension.
    pub fn dim(&self) -> usize {
        self.param.cols()
    }
    /// Sets every log σ to `value`.
    pub fn init<T: Scalar>(&self, params: &mut ParamBuf<T>, value: f64) {
        params.slice_mut(self.param).fill(T::from_f64(value));
    }
    /// The current log σ, `1 × action_dim`.
    pub fn view<'a, T: Scalar>(&self, params: &'a ParamBuf<T>) -> MatRef<'a, T> {
        params.view(self.param)
    }
    /// `grads[log σ] += dlog_std` (`1 × action_dim`).
    #[track_caller]
    pub fn backward<T: Scalar>(&self, grads: &mut ParamBuf<T>, dlog_std: MatRef<'_, T>) {
        assert_eq!(dlog_std.shape(), (1, self.dim()), "LogStd: gradient shape");
        let g = grads.slice_mut(self.param);
        for (j, g) in g.iter_mut().enumerate() {
            *g += dlog_std[(0, j)];
        }
    }
}
