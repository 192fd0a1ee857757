//! The diagonal Gaussian head: closed forms against hand values and Monte Carlo, sampling statistics, and
//! finite-difference checks of every backward pass.

use coordigraph::nn::gradcheck::{check_input, GradCheck};
use coordigraph::nn::init::{gaussian, rng};
use coordigraph::policy::gaussian::HALF_LN_2PI;
use coordigraph::policy::DiagGaussian;
use faer::{Mat, MatRef};

fn row(values: &[f64]) -> Mat<f64> {
    Mat::from_fn(1, values.len(), |_, j| values[j])
}

/// `batch` copies of one mean row.
fn repeated(mean: &[f64], batch: usize) -> Mat<f64> {
    Mat::from_fn(batch, mean.len(), |_, j| mean[j])
}

#[test]
fn log_prob_matches_hand_computed_values() {
    // 1-D: μ = 0.5, σ = 2, a = 1.5 → −1²/(2·4) − ln 2 − ½ ln 2π.
    let mean = row(&[0.5]);
    let log_std = row(&[2f64.ln()]);
    let actions = row(&[1.5]);
    let mut lp = [0.0f64];
    DiagGaussian::new(mean.as_ref(), log_std.as_ref()).log_prob(actions.as_ref(), &mut lp);
    assert!(
        (lp[0] - (-1.737_085_713_764_618)).abs() < 1e-12,
        "{}",
        lp[0]
    );

    // 2-D is the sum of the two 1-D terms; σ = 1 at the mean gives −½ ln 2π.
    let mean = row(&[0.5, -1.0]);
    let log_std = row(&[2f64.ln(), 0.0]);
    let actions = row(&[1.5, -1.0]);
    let mut lp = [0.0f32];
    DiagGaussian::new(mean.as_ref(), log_std.as_ref()).log_prob(actions.as_ref(), &mut lp);
    let expected = -1.737_085_713_764_618 - HALF_LN_2PI;
    assert!((f64::from(lp[0]) - expected).abs() < 1e-6, "{}", lp[0]);
}

#[test]
fn entropy_matches_closed_form_and_monte_carlo() {
    let log_std = row(&[0.0, -0.7, 0.4]);
    let mean = repeated(&[0.3, -1.0, 2.0], 40_000);
    let pi = DiagGaussian::new(mean.as_ref(), log_std.as_ref());
    let expected = 3.0 * (0.5 + HALF_LN_2PI) + (0.0 - 0.7 + 0.4);
    assert!((pi.entropy() - expected).abs() < 1e-12);

    // H = −E[log p(a)].
    let mut a = Mat::<f64>::zeros(mean.nrows(), 3);
    pi.sample(&mut rng(3), a.as_mut());
    let mut lp = vec![0.0f64; mean.nrows()];
    pi.log_prob(a.as_ref(), &mut lp);
    let mc = -lp.iter().sum::<f64>() / lp.len() as f64;
    assert!((mc - expected).abs() < 0.03, "MC {mc} vs {expected}");
}

#[test]
fn kl_is_zero_for_equal_distributions_and_positive_otherwise() {
    let mut g = rng(11);
    let mean = gaussian::<f64>(16, 4, 1.0, &mut g);
    let log_std = gaussian::<f64>(1, 4, 0.5, &mut g);
    let p = DiagGaussian::new(mean.as_ref(), log_std.as_ref());
    let mut kl = vec![1.0f64; 16];
    p.kl(&p, &mut kl);
    assert!(kl.iter().all(|k| k.abs() < 1e-12), "{kl:?}");

    for _ in 0..20 {
        let mean_q = gaussian::<f64>(16, 4, 1.0, &mut g);
        let log_std_q = gaussian::<f64>(1, 4, 0.5, &mut g);
        let q = DiagGaussian::new(mean_q.as_ref(), log_std_q.as_ref());
        p.kl(&q, &mut kl);
        assert!(kl.iter().all(|&k| k > 0.0), "{kl:?}");
    }
}

#[test]
fn kl_matches_monte_carlo_in_the_right_direction() {
    // KL(p ‖ q) = E_p[log p − log q]; the reverse direction differs for these σ, so this pins the order.
    let n = 40_000;
    let mean_p = repeated(&[0.0, 1.0], n);
    let mean_q = repeated(&[0.5, 0.0], n);
    let (ls_p, ls_q) = (row(&[-0.5, 0.2]), row(&[0.3, -0.1]));
    let p = DiagGaussian::new(mean_p.as_ref(), ls_p.as_ref());
    let q = DiagGaussian::new(mean_q.as_ref(), ls_q.as_ref());
    let mut kl = vec![0.0f64; n];
    p.kl(&q, &mut kl);
    let mut reverse = vec![0.0f64; n];
    q.kl(&p, &mut reverse);

    let mut a = Mat::<f64>::zeros(n, 2);
    p.sample(&mut rng(5), a.as_mut());
    let (mut lp, mut lq) = (vec![0.0f64; n], vec![0.0f64; n]);
    p.log_prob(a.as_ref(), &mut lp);
    q.log_prob(a.as_ref(), &mut lq);
    let mc = lp.iter().zip(&lq).map(|(p, q)| p - q).sum::<f64>() / n as f64;
    assert!(
        (mc - kl[0]).abs() < 0.02,
        "MC {mc} vs closed form {}",
        kl[0]
    );
    assert!((reverse[0] - kl[0]).abs() > 0.1, "test needs asymmetric KL");
}

#[test]
fn samples_have_the_distribution_mean_and_std() {
    let n = 50_000;
    let mu = [0.5, -1.0, 2.0];
    let ls = [0.0, -1.0, 0.5];
    let mean = repeated(&mu, n);
    let log_std = row(&ls);
    let pi = DiagGaussian::new(mean.as_ref(), log_std.as_ref());
    let mut a = Mat::<f32>::zeros(n, 3);
    let mean32 = mean.as_ref().map(|&v| v as f32);
    let log_std32 = log_std.as_ref().map(|&v| v as f32);
    DiagGaussian::new(mean32.as_ref(), log_std32.as_ref()).sample(&mut rng(1), a.as_mut());
    for j in 0..3 {
        let col: Vec<f64> = (0..n).map(|i| f64::from(a[(i, j)])).collect();
        let m = col.iter().sum::<f64>() / n as f64;
        let var = col.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1) as f64;
        let sigma = ls[j].exp();
        // Standard errors: σ/√n for the mean, ≈ σ/√(2n) for the std; allow five of them.
        assert!(
            (m - mu[j]).abs() < 5.0 * sigma / (n as f64).sqrt(),
            "mean {j}: {m}"
        );
        assert!(
            (var.sqrt() - sigma).abs() < 5.0 * sigma / (2.0 * n as f64).sqrt(),
            "std {j}: {}",
            var.sqrt()
        );
    }
    assert_eq!(pi.mode(), mean.as_ref());

    // Seeded sampling is reproducible.
    let mut b = Mat::<f32>::zeros(n, 3);
    DiagGaussian::new(mean32.as_ref(), log_std32.as_ref()).sample(&mut rng(1), b.as_mut());
    assert_eq!(a, b);
}

/// Fixed random data for the gradient checks: means, log σ and actions of one batch, and row weights.
struct Data {
    mean: Mat<f64>,
    log_std: Mat<f64>,
    actions: Mat<f64>,
    other_mean: Mat<f64>,
    other_log_std: Mat<f64>,
    w: Vec<f64>,
}

fn data() -> Data {
    let mut g = rng(21);
    let mean = gaussian::<f64>(6, 4, 1.0, &mut g);
    let log_std = gaussian::<f64>(1, 4, 0.4, &mut g);
    let actions = gaussian::<f64>(6, 4, 1.5, &mut g);
    let other_mean = gaussian::<f64>(6, 4, 1.0, &mut g);
    let other_log_std = gaussian::<f64>(1, 4, 0.4, &mut g);
    let w = (0..6).map(|i| (i as f64 * 0.7).sin() + 0.2).collect();
    Data {
        mean,
        log_std,
        actions,
        other_mean,
        other_log_std,
        w,
    }
}

fn weighted_log_prob(m: MatRef<'_, f64>, ls: MatRef<'_, f64>, d: &Data) -> f64 {
    let mut lp = vec![0.0f64; m.nrows()];
    DiagGaussian::new(m, ls).log_prob(d.actions.as_ref(), &mut lp);
    lp.iter().zip(&d.w).map(|(l, w)| l * w).sum()
}

fn weighted_kl(m: MatRef<'_, f64>, ls: MatRef<'_, f64>, d: &Data) -> f64 {
    let q = DiagGaussian::new(d.other_mean.as_ref(), d.other_log_std.as_ref());
    let mut kl = vec![0.0f64; m.nrows()];
    DiagGaussian::new(m, ls).kl(&q, &mut kl);
    kl.iter().zip(&d.w).map(|(k, w)| k * w).sum()
}

/// Checks analytic (dmean, dlog σ) of `loss` with respect to both the means and log σ.
fn check_both(
    d: &Data,
    dmean: &Mat<f64>,
    dls: &Mat<f64>,
    what: &str,
    loss: impl Fn(MatRef<'_, f64>, MatRef<'_, f64>, &Data) -> f64,
) {
    let mut mean = d.mean.clone();
    check_input(
        &mut mean,
        dmean.as_ref(),
        "mean",
        GradCheck::default(),
        |m| loss(m, d.log_std.as_ref(), d),
    )
    .assert_ok(&format!("{what} w.r.t. the mean"));
    let mut ls = d.log_std.clone();
    check_input(
        &mut ls,
        dls.as_ref(),
        "log_std",
        GradCheck::default(),
        |l| loss(d.mean.as_ref(), l, d),
    )
    .assert_ok(&format!("{what} w.r.t. log σ"));
}

#[test]
fn log_prob_backward_matches_finite_differences() {
    let d = data();
    let mut dmean = Mat::<f64>::zeros(6, 4);
    let mut dls = Mat::<f64>::zeros(1, 4);
    DiagGaussian::new(d.mean.as_ref(), d.log_std.as_ref()).log_prob_backward(
        d.actions.as_ref(),
        &d.w,
        dmean.as_mut(),
        dls.as_mut(),
    );
    check_both(&d, &dmean, &dls, "Σ w·log p", weighted_log_prob);
}

#[test]
fn kl_backward_matches_finite_differences() {
    let d = data();
    let mut dmean = Mat::<f64>::zeros(6, 4);
    let mut dls = Mat::<f64>::zeros(1, 4);
    let q = DiagGaussian::new(d.other_mean.as_ref(), d.other_log_std.as_ref());
    DiagGaussian::new(d.mean.as_ref(), d.log_std.as_ref()).kl_backward(
        &q,
        &d.w,
        dmean.as_mut(),
        dls.as_mut(),
    );
    check_both(&d, &dmean, &dls, "Σ w·KL(p ‖ q)", weighted_kl);
}

#[test]
fn entropy_backward_matches_finite_differences() {
    let d = data();
    let mut dls = Mat::<f64>::zeros(1, 4);
    let c = -0.37;
    DiagGaussian::new(d.mean.as_ref(), d.log_std.as_ref()).entropy_backward(c, dls.as_mut());
    let mut ls = d.log_std.clone();
    check_input(
        &mut ls,
        dls.as_ref(),
        "log_std",
        GradCheck::default(),
        |l| c * DiagGaussian::new(d.mean.as_ref(), l).entropy(),
    )
    .assert_ok("c·H w.r.t. log σ");
}

#[test]
fn backward_passes_accumulate() {
    let d = data();
    let pi = DiagGaussian::new(d.mean.as_ref(), d.log_std.as_ref());
    let q = DiagGaussian::new(d.other_mean.as_ref(), d.other_log_std.as_ref());
    let mut once = (Mat::<f64>::zeros(6, 4), Mat::<f64>::zeros(1, 4));
    pi.log_prob_backward(d.actions.as_ref(), &d.w, once.0.as_mut(), once.1.as_mut());
    let mut kl_only = (Mat::<f64>::zeros(6, 4), Mat::<f64>::zeros(1, 4));
    pi.kl_backward(&q, &d.w, kl_only.0.as_mut(), kl_only.1.as_mut());
    // Summing into one buffer gives the sum of the separate gradients.
    let mut both = once.clone();
    pi.kl_backward(&q, &d.w, both.0.as_mut(), both.1.as_mut());
    let expected_mean = &once.0 + &kl_only.0;
    let expected_ls = &once.1 + &kl_only.1;
    assert!((&both.0 - &expected_mean).norm_max() < 1e-12);
    assert!((&both.1 - &expected_ls).norm_max() < 1e-12);
}
