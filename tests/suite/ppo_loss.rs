//! The PPO minibatch loss: hand-computed values and diagnostics, finite-difference checks of its gradients with
//! respect to the policy outputs (both clipping regimes, every term on), and of the whole loss (clip + β·KL +
//! value) through `MlpPolicy`, NerveNet and CoordiGraph (shared and separate critics) with respect to every
//! parameter, with their f32 and f64 forward passes compared.

use crate::synthetic_graphs;

use std::sync::Arc;

use coordigraph::graph::Morphology;
use coordigraph::nn::gradcheck::{check_input, check_params, GradCheck};
use coordigraph::nn::init::{gaussian, rng};
use coordigraph::nn::ParamBuf;
use coordigraph::policy::config::{
    CoordigraphConfig, CriticNetwork, GramNorm, NervenetConfig, OutputNetworks, TorqueHead,
    TorqueScale,
};
use coordigraph::policy::{
    ActivationName, CoordigraphPolicy, DiagGaussian, MlpPolicy, MlpPolicyConfig, NervenetPolicy,
    Policy, PolicyOutput,
};
use coordigraph::ppo::config::PpoConfig;
use coordigraph::ppo::{
    normalize_advantages, ppo_loss, PpoLossConfig, PpoLossStats, PpoLossWorkspace, PpoMinibatch,
};
use faer::{Mat, MatRef, Par};

const B: usize = 8;
const A: usize = 3;
const EPS: f64 = 0.2;

/// Log-ratios log r_i: four inside [log 0.8, log 1.2] and four outside, all away from the kinks.
const LOG_RATIOS: [f64; B] = [0.05, -0.05, 0.4, -0.4, 0.1, -0.3, 0.25, -0.12];
/// Advantages chosen so that, among the clipped rows, rows 2 and 5 take the (flat) clipped branch and rows 3 and 6
/// the unclipped one.
const ADVANTAGES: [f64; B] = [0.8, -0.5, 1.0, 0.7, -1.1, -0.8, -1.2, 0.3];
/// V − V_old: rows 2-5 move by more than ε.
const VALUE_STEPS: [f64; B] = [0.05, -0.1, 0.5, -0.6, 0.45, -0.35, 0.15, 0.0];
/// R − V_old: with the steps above, rows 2 and 3 take the clipped branch (flat), rows 4 and 5 the unclipped one.
const RETURN_OFFSETS: [f64; B] = [0.3, -0.2, 1.0, -1.3, 0.0, 0.1, -0.4, 0.25];

fn config(clip_vloss: bool) -> PpoLossConfig {
    PpoLossConfig {
        clip_coef: EPS,
        clip_vloss,
        vf_coef: 0.7,
        ent_coef: 0.05,
        kl_coef: 0.3,
    }
}

/// A minibatch's recorded data, owned.
#[derive(Clone)]
struct Recorded {
    actions: Mat<f64>,
    old_log_prob: Vec<f64>,
    old_mean: Mat<f64>,
    old_log_std: Mat<f64>,
    advantages: Vec<f64>,
    returns: Vec<f64>,
    old_values: Vec<f64>,
}

impl Recorded {
    fn view(&self) -> PpoMinibatch<'_, f64> {
        PpoMinibatch {
            actions: self.actions.as_ref(),
            old_log_prob: &self.old_log_prob,
            old_mean: self.old_mean.as_ref(),
            old_log_std: self.old_log_std.as_ref(),
            advantages: &self.advantages,
            returns: &self.returns,
            old_values: &self.old_values,
        }
    }
}

/// Recorded data placing the current outputs `(mean, log_std, value)` at [`LOG_RATIOS`] and [`VALUE_STEPS`],
/// with an old policy that differs in mean and σ (so the KL penalty has a gradient).
fn record(mean: MatRef<'_, f64>, log_std: MatRef<'_, f64>, value: MatRef<'_, f64>) -> Recorded {
    let mut g = rng(77);
    let (b, a) = mean.shape();
    let actions = &mean.to_owned() + &gaussian::<f64>(b, a, 0.8, &mut g);
    let mut log_prob = vec![0.0; b];
    DiagGaussian::new(mean, log_std).log_prob(actions.as_ref(), &mut log_prob);
    let old_log_prob = (0..b).map(|i| log_prob[i] - LOG_RATIOS[i]).collect();
    let old_mean = &mean.to_owned() + &gaussian::<f64>(b, a, 0.3, &mut g);
    let old_log_std = Mat::from_fn(1, a, |_, j| log_std[(0, j)] + [0.1, -0.2, 0.05][j]);
    let old_values: Vec<f64> = (0..b).map(|i| value[(i, 0)] - VALUE_STEPS[i]).collect();
    let returns = (0..b).map(|i| old_values[i] + RETURN_OFFSETS[i]).collect();
    Recorded {
        actions,
        old_log_prob,
        old_mean,
        old_log_std,
        advantages: ADVANTAGES.to_vec(),
        returns,
        old_values,
    }
}

fn outputs() -> (Mat<f64>, Mat<f64>, Mat<f64>) {
    let mut g = rng(5);
    (
        gaussian::<f64>(B, A, 1.0, &mut g),
        Mat::from_fn(1, A, |_, j| [-0.3, 0.2, -0.6][j]),
        gaussian::<f64>(B, 1, 1.0, &mut g),
    )
}

fn loss_of(
    cfg: &PpoLossConfig,
    mean: MatRef<'_, f64>,
    log_std: MatRef<'_, f64>,
    value: MatRef<'_, f64>,
    rec: &Recorded,
    ws: &mut PpoLossWorkspace<f64>,
) -> PpoLossStats {
    let out = PolicyOutput {
        mean,
        log_std,
        value,
    };
    ppo_loss(cfg, &out, &rec.view(), ws)
}

#[test]
fn gradients_wrt_outputs_match_finite_differences() {
    let (mean, log_std, value) = outputs();
    let rec = record(mean.as_ref(), log_std.as_ref(), value.as_ref());
    for clip_vloss in [true, false] {
        for kl_coef in [0.0, 0.3] {
            let cfg = PpoLossConfig {
                kl_coef,
                ..config(clip_vloss)
            };
            let what = format!("PPO loss (clip_vloss {clip_vloss}, kl_coef {kl_coef})");
            let mut ws = PpoLossWorkspace::new(B, A);
            let stats = loss_of(
                &cfg,
                mean.as_ref(),
                log_std.as_ref(),
                value.as_ref(),
                &rec,
                &mut ws,
            );
            assert_eq!(
                stats.clip_fraction, 0.5,
                "the data must straddle the clip range"
            );
            let (dmean, dls, dv) = (
                ws.dmean().to_owned(),
                ws.dlog_std().to_owned(),
                ws.dvalue().to_owned(),
            );
            let mut probe = PpoLossWorkspace::new(B, A);
            let opts = GradCheck::default();

            let mut m = mean.clone();
            check_input(&mut m, dmean.as_ref(), "mean", opts, |m| {
                loss_of(&cfg, m, log_std.as_ref(), value.as_ref(), &rec, &mut probe).loss
            })
            .assert_ok(&format!("{what} w.r.t. the mean"));
            let mut l = log_std.clone();
            check_input(&mut l, dls.as_ref(), "log_std", opts, |l| {
                loss_of(&cfg, mean.as_ref(), l, value.as_ref(), &rec, &mut probe).loss
            })
            .assert_ok(&format!("{what} w.r.t. log σ"));
            let mut v = value.clone();
            check_input(&mut v, dv.as_ref(), "value", opts, |v| {
                loss_of(&cfg, mean.as_ref(), log_std.as_ref(), v, &rec, &mut probe).loss
            })
            .assert_ok(&format!("{what} w.r.t. the value"));

            // The flat branches really are flat: clipped surrogate rows 2 and 5 have no mean gradient
            // unless the KL penalty supplies one.
            if kl_coef == 0.0 {
                for i in [2, 5] {
                    assert!((0..A).all(|j| dmean[(i, j)] == 0.0), "row {i}");
                }
            }
            if clip_vloss {
                assert_eq!((dv[(2, 0)], dv[(3, 0)]), (0.0, 0.0));
            }
            assert!(dv[(4, 0)] != 0.0 && dv[(5, 0)] != 0.0);
        }
    }
}

#[test]
fn a_wrong_gradient_fails_the_check() {
    let (mean, log_std, value) = outputs();
    let rec = record(mean.as_ref(), log_std.as_ref(), value.as_ref());
    let cfg = config(true);
    let mut ws = PpoLossWorkspace::new(B, A);
    loss_of(
        &cfg,
        mean.as_ref(),
        log_std.as_ref(),
        value.as_ref(),
        &rec,
        &mut ws,
    );
    // A 1% error in one entry, and a dropped term (the entropy bonus's −c_ent on each log σ).
    let mut wrong = ws.dmean().to_owned();
    wrong[(0, 1)] *= 1.01;
    let mut probe = PpoLossWorkspace::new(B, A);
    let mut m = mean.clone();
    let report = check_input(&mut m, wrong.as_ref(), "mean", GradCheck::default(), |m| {
        loss_of(&cfg, m, log_std.as_ref(), value.as_ref(), &rec, &mut probe).loss
    });
    assert!(!report.passed(), "{report}");
    assert_eq!(report.worst.unwrap().label, "mean[(0, 1)]");

    let mut no_entropy = ws.dlog_std().to_owned();
    for j in 0..A {
        no_entropy[(0, j)] += cfg.ent_coef;
    }
    let mut l = log_std.clone();
    let report = check_input(
        &mut l,
        no_entropy.as_ref(),
        "log_std",
        GradCheck::default(),
        |l| loss_of(&cfg, mean.as_ref(), l, value.as_ref(), &rec, &mut probe).loss,
    );
    assert!(!report.passed(), "{report}");
}

#[test]
fn values_and_diagnostics_match_hand_computation() {
    // Two rows, one action: row 0 has log r = 0.4 (clipped, A > 0), row 1 log r = −0.1 (inside, A < 0).
    let mean = Mat::from_fn(2, 1, |i, _| [0.2, -0.5][i]);
    let log_std = Mat::from_fn(1, 1, |_, _| -0.4);
    let value = Mat::from_fn(2, 1, |i, _| [1.0, -0.2][i]);
    let actions = Mat::from_fn(2, 1, |i, _| [0.7, -0.1][i]);
    let mut lp = [0.0; 2];
    DiagGaussian::new(mean.as_ref(), log_std.as_ref()).log_prob(actions.as_ref(), &mut lp);
    let rec = Recorded {
        actions,
        old_log_prob: vec![lp[0] - 0.4, lp[1] + 0.1],
        old_mean: Mat::from_fn(2, 1, |i, _| [0.0, -0.5][i]),
        old_log_std: Mat::from_fn(1, 1, |_, _| -0.4),
        advantages: vec![1.0, -2.0],
        returns: vec![1.5, 0.0],
        old_values: vec![0.5, -0.25],
    };
    let cfg = config(true);
    let mut ws = PpoLossWorkspace::new(1, 1);
    let s = loss_of(
        &cfg,
        mean.as_ref(),
        log_std.as_ref(),
        value.as_ref(),
        &rec,
        &mut ws,
    );
    let (r0, r1) = (0.4f64.exp(), (-0.1f64).exp());
    let pg = 0.5 * ((-r0).max(-1.2) + (2.0 * r1).max(2.0 * r1));
    assert!((s.policy_loss - pg).abs() < 1e-12);
    // Row 0: V moves 0.5 > ε from 0.5: clipped V = 0.7, errors 0.5² vs 0.8² → 0.64.
    // Row 1: V moves 0.05 (inside): both 0.04.
    let vl = 0.5 * 0.5 * (0.64 + 0.04);
    assert!((s.value_loss - vl).abs() < 1e-12);
    let entropy = 0.5 + 0.5 * (2.0 * std::f64::consts::PI).ln() - 0.4;
    assert!((s.entropy - entropy).abs() < 1e-12);
    // Same σ: KL is the mean gap²/(2σ²), only row 0's 0.2.
    let kl = 0.5 * 0.2f64.powi(2) / (2.0 * (-0.8f64).exp());
    assert!((s.kl_penalty - kl).abs() < 1e-12);
    assert!((s.approx_kl - 0.5 * ((r0 - 1.0 - 0.4) + (r1 - 1.0 + 0.1))).abs() < 1e-12);
    assert!((s.old_approx_kl - 0.5 * (-0.4 + 0.1)).abs() < 1e-12);
    assert_eq!(s.clip_fraction, 0.5);
    let total = pg + cfg.kl_coef * kl - cfg.ent_coef * entropy + cfg.vf_coef * vl;
    assert!((s.loss - total).abs() < 1e-12);

    // Without value clipping: ½·mean of the plain squared errors.
    let s = loss_of(
        &config(false),
        mean.as_ref(),
        log_std.as_ref(),
        value.as_ref(),
        &rec,
        &mut ws,
    );
    assert!((s.value_loss - 0.5 * 0.5 * (0.25 + 0.04)).abs() < 1e-12);
}

#[test]
fn on_policy_minibatch_has_zero_kl_and_plain_surrogate() {
    let (mean, log_std, value) = outputs();
    let mut rec = record(mean.as_ref(), log_std.as_ref(), value.as_ref());
    DiagGaussian::new(mean.as_ref(), log_std.as_ref())
        .log_prob(rec.actions.as_ref(), &mut rec.old_log_prob);
    rec.old_mean = mean.clone();
    rec.old_log_std = log_std.clone();
    let mut ws = PpoLossWorkspace::new(B, A);
    let s = loss_of(
        &config(true),
        mean.as_ref(),
        log_std.as_ref(),
        value.as_ref(),
        &rec,
        &mut ws,
    );
    assert_eq!(
        (s.approx_kl, s.old_approx_kl, s.clip_fraction),
        (0.0, 0.0, 0.0)
    );
    assert!(s.kl_penalty.abs() < 1e-15);
    let mean_adv = ADVANTAGES.iter().sum::<f64>() / B as f64;
    assert!((s.policy_loss + mean_adv).abs() < 1e-12);
}

#[test]
fn workspace_handles_changing_batch_sizes() {
    let (mean, log_std, value) = outputs();
    let rec = record(mean.as_ref(), log_std.as_ref(), value.as_ref());
    let cfg = config(true);
    let mut big = PpoLossWorkspace::new(B, A);
    let full = loss_of(
        &cfg,
        mean.as_ref(),
        log_std.as_ref(),
        value.as_ref(),
        &rec,
        &mut big,
    );
    // A workspace first used on a smaller minibatch grows and then gives identical results.
    let mut ws = PpoLossWorkspace::new(2, A);
    let half = |m: &Mat<f64>| m.as_ref().subrows(0, 4).to_owned();
    let small_rec = Recorded {
        actions: half(&rec.actions),
        old_log_prob: rec.old_log_prob[..4].to_vec(),
        old_mean: half(&rec.old_mean),
        old_log_std: rec.old_log_std.clone(),
        advantages: rec.advantages[..4].to_vec(),
        returns: rec.returns[..4].to_vec(),
        old_values: rec.old_values[..4].to_vec(),
    };
    loss_of(
        &cfg,
        mean.as_ref().subrows(0, 4),
        log_std.as_ref(),
        value.as_ref().subrows(0, 4),
        &small_rec,
        &mut ws,
    );
    assert_eq!(ws.dmean().shape(), (4, A));
    let again = loss_of(
        &cfg,
        mean.as_ref(),
        log_std.as_ref(),
        value.as_ref(),
        &rec,
        &mut ws,
    );
    assert_eq!(again, full);
    assert_eq!(ws.dmean(), big.dmean());
    assert_eq!(ws.dlog_std(), big.dlog_std());
    assert_eq!(ws.dvalue(), big.dvalue());
}

#[test]
fn config_and_advantage_normalisation() {
    let c = PpoLossConfig::from(&PpoConfig::default());
    assert_eq!((c.clip_coef, c.clip_vloss, c.vf_coef), (0.2, true, 0.5));
    let mut adv = [1.0f32, 2.0, 3.0, 6.0];
    normalize_advantages(&mut adv);
    let mean: f32 = adv.iter().sum::<f32>() / 4.0;
    let var: f32 = adv.iter().map(|a| (a - mean).powi(2)).sum::<f32>() / 3.0;
    assert!(mean.abs() < 1e-6 && (var.sqrt() - 1.0).abs() < 1e-6);
    let mut one = [5.0f64];
    normalize_advantages(&mut one);
    assert_eq!(one, [0.0]);
}

/// The whole loss through a policy: forward → PPO loss → backward, checked against finite differences of the
/// composed scalar over every parameter. Written for any `Policy`, so graph policies can reuse the recipe.
fn check_whole_loss<P: Policy>(
    policy: &P,
    params: &mut ParamBuf<f64>,
    obs: MatRef<'_, f64>,
    cfg: &PpoLossConfig,
) -> coordigraph::nn::gradcheck::GradCheckReport {
    let b = obs.nrows();
    let mut pws = policy.workspace::<f64>(b);
    let mut lws = PpoLossWorkspace::new(b, policy.action_dim());
    let rec = {
        let out = policy.forward(params, &mut pws, obs, Par::Seq);
        record(out.mean, out.log_std, out.value)
    };
    let mut grads = params.zeros_like();
    let out = policy.forward(params, &mut pws, obs, Par::Seq);
    ppo_loss(cfg, &out, &rec.view(), &mut lws);
    policy.backward(params, &mut grads, &mut pws, obs, lws.grads(), Par::Seq);
    // Central differences of the composed loss carry ~1e-10 absolute rounding error, 1e-6 relative for its
    // smallest gradients; 1e-5 still exposes any wrong term. Through a deep graph policy some gradients are
    // ~1e-9, where that rounding is 1e-5 relative: entries below 1e-4 are judged by absolute error (1e-9).
    let opts = GradCheck {
        tol: 1e-5,
        floor: 1e-4,
        ..GradCheck::default()
    };
    check_params(params, &grads, opts, |theta| {
        let out = policy.forward(theta, &mut pws, obs, Par::Seq);
        ppo_loss(cfg, &out, &rec.view(), &mut lws).loss
    })
}

fn small_policy() -> (MlpPolicy, ParamBuf<f64>, Mat<f64>) {
    let cfg = MlpPolicyConfig {
        actor_hidden: vec![8, 6],
        critic_hidden: vec![7],
        activation: ActivationName::Tanh,
    };
    let policy = MlpPolicy::new(&cfg, 5, A, -0.3).unwrap();
    let mut params = policy.new_params::<f64>(&mut rng(3));
    // Perturb the CleanRL init (whose 0.01 head makes actor gradients tiny) so every entry is exercised.
    let noise = gaussian::<f64>(params.len(), 1, 0.3, &mut rng(4));
    for (v, n) in params.as_mut_slice().iter_mut().zip(noise.col(0).iter()) {
        *v += n;
    }
    let obs = gaussian::<f64>(B, 5, 1.0, &mut rng(6));
    (policy, params, obs)
}

#[test]
fn whole_loss_through_mlp_policy_matches_finite_differences() {
    let (policy, mut params, obs) = small_policy();
    for clip_vloss in [true, false] {
        let report = check_whole_loss(&policy, &mut params, obs.as_ref(), &config(clip_vloss));
        report.assert_ok(&format!(
            "PPO loss through MlpPolicy (clip_vloss {clip_vloss})"
        ));
        assert_eq!(report.checked, policy.num_params());
    }
}

#[test]
fn whole_loss_check_catches_a_wrong_parameter_gradient() {
    let (policy, mut params, obs) = small_policy();
    let cfg = config(true);
    let b = obs.nrows();
    let mut pws = policy.workspace::<f64>(b);
    let mut lws = PpoLossWorkspace::new(b, A);
    let rec = {
        let out = policy.forward(&params, &mut pws, obs.as_ref(), Par::Seq);
        record(out.mean, out.log_std, out.value)
    };
    let mut grads = params.zeros_like();
    let out = policy.forward(&params, &mut pws, obs.as_ref(), Par::Seq);
    ppo_loss(&cfg, &out, &rec.view(), &mut lws);
    policy.backward(
        &params,
        &mut grads,
        &mut pws,
        obs.as_ref(),
        lws.grads(),
        Par::Seq,
    );
    // Forget the log σ gradient, as a backward pass that ignored it would.
    grads.slice_mut(policy.log_std()).fill(0.0);
    let report = check_params(&mut params, &grads, GradCheck::default(), |theta| {
        let out = policy.forward(theta, &mut pws, obs.as_ref(), Par::Seq);
        ppo_loss(&cfg, &out, &rec.view(), &mut lws).loss
    });
    assert!(!report.passed(), "{report}");
    assert!(
        report.worst.unwrap().label.starts_with("actor.log_std"),
        "the report names the wrong entry"
    );
}

/// Initial parameters plus noise, so the 0.01 action heads do not hide a wrong actor gradient.
fn perturbed<P: Policy>(policy: &P, seed: u64) -> ParamBuf<f64> {
    let mut params = policy.new_params::<f64>(&mut rng(seed));
    let noise = gaussian::<f64>(params.len(), 1, 0.3, &mut rng(seed + 1));
    for (v, n) in params.as_mut_slice().iter_mut().zip(noise.col(0).iter()) {
        *v += n;
    }
    params
}

/// The whole loss through `policy` on Hopper's graph (3 actions, as [`record`] expects), every parameter
/// checked and reached; then the same forward pass in f32 against f64.
fn check_graph_policy<P: Policy>(policy: &P, what: &str) {
    let m = Morphology::for_env("hopper", &serde_json::Value::Null).unwrap();
    assert_eq!(policy.action_dim(), A);
    let obs = synthetic_graphs::features(&m.feature_layout(), B, 9);
    let mut params = perturbed(policy, 21);
    for clip_vloss in [true, false] {
        let report = check_whole_loss(policy, &mut params, obs.as_ref(), &config(clip_vloss));
        report.assert_ok(&format!(
            "PPO loss through {what} (clip_vloss {clip_vloss})"
        ));
        assert_eq!(report.checked, policy.num_params());
    }

    // f32 and f64 forward passes of the same parameters agree to f32 precision.
    let mut p32 = ParamBuf::<f32>::zeros(policy.layout());
    for (d, s) in p32.as_mut_slice().iter_mut().zip(params.as_slice()) {
        *d = *s as f32;
    }
    let obs32 = Mat::<f32>::from_fn(obs.nrows(), obs.ncols(), |i, j| obs[(i, j)] as f32);
    let mut ws64 = policy.workspace::<f64>(B);
    let mut ws32 = policy.workspace::<f32>(B);
    let o64 = policy.forward(&params, &mut ws64, obs.as_ref(), Par::Seq);
    let o32 = policy.forward(&p32, &mut ws32, obs32.as_ref(), Par::Seq);
    for (name, a, b) in [
        ("mean", o64.mean, o32.mean),
        ("value", o64.value, o32.value),
        ("log_std", o64.log_std, o32.log_std),
    ] {
        for i in 0..a.nrows() {
            for j in 0..a.ncols() {
                let (x, y) = (a[(i, j)], b[(i, j)] as f64);
                assert!(
                    (x - y).abs() <= 1e-4 * x.abs().max(1.0),
                    "{what}: f32 {name}[({i}, {j})] = {y} against f64 {x}"
                );
            }
        }
    }
}

#[test]
fn whole_loss_through_graph_policies_matches_finite_differences() {
    let hopper = Arc::new(Morphology::for_env("hopper", &serde_json::Value::Null).unwrap());
    for critic in [CriticNetwork::Shared, CriticNetwork::Separate] {
        let nervenet = NervenetConfig {
            hidden: 6,
            type_embedding: 2,
            node_hidden: 5,
            network: vec![4],
            output: OutputNetworks::Separate,
            root_skip: true,
            propagation_steps: 2,
            activation: ActivationName::Tanh,
            critic,
        };
        let policy = NervenetPolicy::new(&nervenet, hopper.clone(), -0.3).unwrap();
        check_graph_policy(&policy, &format!("NerveNet (critic {critic:?})"));
        for (subequivariant, torque, gram_norm, torque_scale) in [
            (
                true,
                TorqueHead::Invariant,
                GramNorm::Input,
                TorqueScale::Raw,
            ),
            (true, TorqueHead::Axis, GramNorm::Input, TorqueScale::Raw),
            (
                true,
                TorqueHead::Invariant,
                GramNorm::Output,
                TorqueScale::Raw,
            ),
            (true, TorqueHead::Axis, GramNorm::Output, TorqueScale::Gram),
            (
                false,
                TorqueHead::Invariant,
                GramNorm::Input,
                TorqueScale::Raw,
            ),
        ] {
            let coordigraph = CoordigraphConfig {
                hidden: 5,
                node_hidden: 4,
                network: vec![3],
                output: OutputNetworks::Separate,
                root_skip: true,
                propagation_steps: 2,
                matrix_embedding: 9,
                subequivariant,
                directionality: true,
                torque,
                gram_norm,
                torque_scale,
                activation: ActivationName::Tanh,
                critic,
            };
            let policy = CoordigraphPolicy::new(&coordigraph, hopper.clone(), -0.3).unwrap();
            check_graph_policy(
                &policy,
                &format!(
                    "CoordiGraph (subequivariant {subequivariant}, {torque:?}, {gram_norm:?}, {torque_scale:?}, critic {critic:?})"
                ),
            );
        }
    }
}

#[test]
fn a_separate_critic_has_its_own_parameters_and_reports_their_range() {
    let hopper = Arc::new(Morphology::for_env("hopper", &serde_json::Value::Null).unwrap());
    let base = CoordigraphConfig {
        matrix_embedding: 9,
        ..CoordigraphConfig::default()
    };
    let shared = CoordigraphPolicy::new(&base, hopper.clone(), 0.0).unwrap();
    let separate = CoordigraphPolicy::new(
        &CoordigraphConfig {
            critic: CriticNetwork::Separate,
            ..base
        },
        hopper,
        0.0,
    )
    .unwrap();
    assert!(shared.critic_params().is_none());
    let range = separate
        .critic_params()
        .expect("a separate critic reports its range");
    assert_eq!(range.end, separate.num_params());
    let layout = separate.layout();
    for e in layout.entries() {
        let inside = range.contains(&e.offset) || (e.rows * e.cols == 0 && e.offset == range.end);
        assert_eq!(
            e.name.starts_with("critic."),
            inside,
            "`{}` at {} against the critic's range {range:?}",
            e.name,
            e.offset
        );
    }
    let names: Vec<&str> = layout.entries().iter().map(|e| e.name.as_str()).collect();
    assert!(names.contains(&"critic.value.l0.weight"), "{names:?}");
    assert!(names.contains(&"critic.layer0.gru.ih.weight"), "{names:?}");
    assert!(
        !names.iter().any(|n| n.starts_with("value.")),
        "the actor keeps no value head: {names:?}"
    );
    assert!(!names
        .iter()
        .any(|n| n.starts_with("critic.output") || n.starts_with("critic.log_std")));
    // The actor alone is the shared policy without its value head.
    let actor: Vec<&str> = names
        .iter()
        .copied()
        .filter(|n| !n.starts_with("critic."))
        .collect();
    let shared_names: Vec<&str> = shared
        .layout()
        .entries()
        .iter()
        .map(|e| e.name.as_str())
        .filter(|n| !n.starts_with("value."))
        .collect();
    assert_eq!(actor, shared_names);
}
