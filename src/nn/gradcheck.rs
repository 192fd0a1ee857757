//! Finite-difference gradient checks for hand-written backward passes (run them in `f64`).
//!
//! Each check perturbs one scalar at a time by ±h, evaluates the caller's scalar loss, and compares the central
//! difference `(L(θ+h) - L(θ-h)) / 2h` with the analytic gradient. Higher layers (graph networks, policies)
//! reuse these for their composite models.

use faer::{Mat, MatRef};

use super::params::ParamBuf;

/// Step size and tolerance of a check.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GradCheck {
    /// Perturbation (default 1e-5: central differences have O(h²) truncation and O(ε·|L|/h) rounding error,
    /// balanced near 1e-5 in f64).
    pub h: f64,
    /// Largest acceptable relative error (default 1e-6).
    pub tol: f64,
    /// Denominator floor: the error is `|a - n| / max(|a|, |n|, floor)`, so entries whose true gradient is ~0
    /// are judged by absolute error (default 1e-6).
    pub floor: f64,
}

impl Default for GradCheck {
    fn default() -> Self {
        Self {
            h: 1e-5,
            tol: 1e-6,
            floor: 1e-6,
        }
    }
}

/// The worst entry of a check.
#[derive(Clone, Debug, PartialEq)]
pub struct GradCheckEntry {
    /// `name[(row, col)]`.
    pub label: String,
    /// Backward pass's value.
    pub analytic: f64,
    /// Central difference.
    pub numeric: f64,
    /// Relative error as defined by [`GradCheck::floor`].
    pub rel_err: f64,
}

/// Outcome of a check.
#[derive(Clone, Debug, PartialEq)]
pub struct GradCheckReport {
    /// Scalars checked.
    pub checked: usize,
    /// Tolerance it was judged against.
    pub tol: f64,
    /// The entry with the largest relative error (`None` if nothing was checked).
    pub worst: Option<GradCheckEntry>,
}

impl GradCheckReport {
    /// Largest relative error seen.
    pub fn max_rel_err(&self) -> f64 {
        self.worst.as_ref().map_or(0.0, |w| w.rel_err)
    }
    /// True when every entry is within tolerance (a NaN error fails).
    pub fn passed(&self) -> bool {
        let e = self.max_rel_err();
        !e.is_nan() && e <= self.tol
    }
    /// Panics with the worst entry unless the check passed.
    #[track_caller]
    pub fn assert_ok(&self, what: &str) {
        assert!(self.passed(), "gradient check of {what} failed: {self}");
    }

    fn record(
        &mut self,
        label: impl FnOnce() -> String,
        analytic: f64,
        numeric: f64,
        opts: &GradCheck,
    ) {
        self.checked += 1;
        let denom = analytic.abs().max(numeric.abs()).max(opts.floor);
        let rel_err = (analytic - numeric).abs() / denom;
        // A NaN error always becomes (and stays) the worst entry.
        let worse = match &self.worst {
            None => true,
            Some(w) => !w.rel_err.is_nan() && (rel_err.is_nan() || rel_err > w.rel_err),
        };
        if worse {
            self.worst = Some(GradCheckEntry {
                label: label(),
                analytic,
                numeric,
                rel_err,
            });
        }
    }
}

impl core::fmt::Display for GradCheckReport {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match &self.worst {
            None => write!(f, "nothing checked"),
            Some(w) => write!(
                f,
                "{} entries, worst {}: analytic {:.9e} vs numeric {:.9e} (rel. err {:.3e}, tol {:.1e})",
                self.checked, w.label, w.analytic, w.numeric, w.rel_err, self.tol
            ),
        }
    }
}

/// Checks `analytic` (dL/dθ from the backward pass) against central differences of `loss` over every entry of
/// `params`. `params` is restored exactly afterwards.
pub fn check_params(
    params: &mut ParamBuf<f64>,
    analytic: &ParamBuf<f64>,
    opts: GradCheck,
    mut loss: impl FnMut(&ParamBuf<f64>) -> f64,
) -> GradCheckReport {
    params.assert_same_layout(analytic);
    let mut report = GradCheckReport {
        checked: 0,
        tol: opts.tol,
        worst: None,
    };
    for k in 0..params.len() {
        let saved = params.as_slice()[k];
        params.as_mut_slice()[k] = saved + opts.h;
        let plus = loss(params);
        params.as_mut_slice()[k] = saved - opts.h;
        let minus = loss(params);
        params.as_mut_slice()[k] = saved;
        let numeric = (plus - minus) / (2.0 * opts.h);
        let layout = params.layout();
        report.record(|| layout.label(k), analytic.as_slice()[k], numeric, &opts);
    }
    report
}

/// Checks `analytic` (dL/dx) against central differences of `loss` over every entry of the input `x`, labelled
/// `name[(row, col)]`. `x` is restored exactly afterwards.
pub fn check_input(
    x: &mut Mat<f64>,
    analytic: MatRef<'_, f64>,
    name: &str,
    opts: GradCheck,
    mut loss: impl FnMut(MatRef<'_, f64>) -> f64,
) -> GradCheckReport {
    assert_eq!(x.shape(), analytic.shape(), "check_input: gradient shape");
    let mut report = GradCheckReport {
        checked: 0,
        tol: opts.tol,
        worst: None,
    };
    for j in 0..x.ncols() {
        for i in 0..x.nrows() {
            let saved = x[(i, j)];
            x[(i, j)] = saved + opts.h;
            let plus = loss(x.as_ref());
            x[(i, j)] = saved - opts.h;
            let minus = loss(x.as_ref());
            x[(i, j)] = saved;
            let numeric = (plus - minus) / (2.0 * opts.h);
            report.record(
                || format!("{name}[({i}, {j})]"),
                analytic[(i, j)],
                numeric,
                &opts,
            );
        }
    }
    report
}

/// `Σ c ⊙ y`: the random linear loss used by gradient checks (its gradient with respect to `y` is `c`).
pub fn weighted_sum(c: MatRef<'_, f64>, y: MatRef<'_, f64>) -> f64 {
    assert_eq!(c.shape(), y.shape(), "weighted_sum: shapes");
    let mut s = 0.0;
    for j in 0..y.ncols() {
        for i in 0..y.nrows() {
            s += c[(i, j)] * y[(i, j)];
        }
    }
    s
}
