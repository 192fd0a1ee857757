//! MlpPolicy: shapes, CleanRL initialisation, backward against finite differences, workspaces, checkpoints.

use coordigraph::nn::gradcheck::{check_params, weighted_sum, GradCheck};
use coordigraph::nn::init::{gaussian, rng};
use coordigraph::nn::{NnError, ParamBuf};
use coordigraph::policy::{
    load_policy, save_policy, ActivationName, MlpPolicy, MlpPolicyConfig, OutputGrads, Policy,
    PolicyError, PolicySpec,
};
use faer::{Mat, MatRef, Par};

fn config(actor: &[usize], critic: &[usize], activation: ActivationName) -> MlpPolicyConfig {
    MlpPolicyConfig {
        actor_hidden: actor.to_vec(),
        critic_hidden: critic.to_vec(),
        activation,
    }
}

fn default_policy() -> MlpPolicy {
    MlpPolicy::new(&MlpPolicyConfig::default(), 11, 3, -0.5).unwrap()
}

/// Euclidean norm of column `j`.
fn col_norm(m: MatRef<'_, f32>, j: usize) -> f64 {
    (0..m.nrows())
        .map(|i| f64::from(m[(i, j)]).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn forward_shapes_and_layout() {
    let p = default_policy();
    let names: Vec<&str> = p
        .layout()
        .entries()
        .iter()
        .map(|e| e.name.as_str())
        .collect();
    assert_eq!(
        names,
        [
            "actor.l0.weight",
            "actor.l0.bias",
            "actor.l1.weight",
            "actor.l1.bias",
            "actor.l2.weight",
            "actor.l2.bias",
            "critic.l0.weight",
            "critic.l0.bias",
            "critic.l1.weight",
            "critic.l1.bias",
            "critic.l2.weight",
            "critic.l2.bias",
            "actor.log_std",
        ]
    );
    let per_net = |out: usize| 11 * 64 + 64 + 64 * 64 + 64 + 64 * out + out;
    assert_eq!(p.num_params(), per_net(3) + per_net(1) + 3);
    assert_eq!((p.input_dim(), p.action_dim()), (11, 3));

    let params = p.new_params::<f32>(&mut rng(0));
    let mut ws = p.workspace::<f32>(7);
    let obs = gaussian::<f32>(7, 11, 1.0, &mut rng(1));
    let out = p.forward(&params, &mut ws, obs.as_ref(), Par::Seq);
    assert_eq!(out.mean.shape(), (7, 3));
    assert_eq!(out.value.shape(), (7, 1));
    assert_eq!(out.log_std.shape(), (1, 3));
    assert_eq!(out.batch(), 7);
    assert_eq!(out.distribution().dim(), 3);
}

#[test]
fn initialisation_follows_cleanrl() {
    let p = default_policy();
    let params = p.new_params::<f32>(&mut rng(4));
    assert!(params.slice(p.log_std()).iter().all(|&v| v == -0.5));
    let layout = p.layout();
    let view = |name: &str| params.view(layout.find(name).unwrap());
    for (name, gain) in [
        ("actor.l0.weight", 2f64.sqrt()),
        ("actor.l1.weight", 2f64.sqrt()),
        ("actor.l2.weight", 0.01),
        ("critic.l1.weight", 2f64.sqrt()),
        ("critic.l2.weight", 1.0),
    ] {
        // Tall weights have orthonormal columns, wide ones (the first layer: 11 → 64) orthonormal rows.
        let w = view(name);
        let w = if w.nrows() >= w.ncols() {
            w
        } else {
            w.transpose()
        };
        for j in 0..w.ncols() {
            let n = col_norm(w, j);
            assert!(
                (n - gain).abs() < 1e-5 * gain.max(1.0),
                "{name} line {j}: {n}"
            );
        }
    }
    for e in layout.entries().iter().filter(|e| e.name.ends_with("bias")) {
        let b = params.slice(layout.find(&e.name).unwrap());
        assert!(b.iter().all(|&v| v == 0.0), "{} not zero", e.name);
    }
    // The small head keeps initial means near zero for unit-scale observations.
    let obs = gaussian::<f32>(32, 11, 1.0, &mut rng(5));
    let mut ws = p.workspace::<f32>(32);
    let out = p.forward(&params, &mut ws, obs.as_ref(), Par::Seq);
    let max_mean = (0..32)
        .flat_map(|i| (0..3).map(move |j| (i, j)))
        .map(|(i, j)| out.mean[(i, j)].abs())
        .fold(0.0f32, f32::max);
    assert!(max_mean < 0.1, "initial |mean| up to {max_mean}");
    // Same seed, same parameters.
    assert_eq!(
        p.new_params::<f32>(&mut rng(4)).as_slice(),
        params.as_slice()
    );
}

/// Random non-trivial parameters: the CleanRL init's tiny head would make actor gradients hard to judge.
fn random_params(p: &MlpPolicy, seed: u64) -> ParamBuf<f64> {
    let mut params = p.new_params::<f64>(&mut rng(seed));
    let noise = gaussian::<f64>(params.len(), 1, 0.3, &mut rng(seed + 1));
    for (v, n) in params.as_mut_slice().iter_mut().zip(noise.col(0).iter()) {
        *v += n;
    }
    params
}

/// Central differences of a composed network carry ~1e-10 absolute rounding error, which is 1e-6 relative for
/// the smallest (~1e-4) gradients here; 1e-5 still exposes any wrong term (those are off by O(1)).
fn tolerance() -> GradCheck {
    GradCheck {
        tol: 1e-5,
        ..GradCheck::default()
    }
}

#[test]
fn backward_matches_finite_differences() {
    for activation in [ActivationName::Tanh, ActivationName::Elu] {
        let p = MlpPolicy::new(&config(&[6, 5], &[7], activation), 4, 3, 0.2).unwrap();
        let mut params = random_params(&p, 9);
        let mut g = rng(10);
        let obs = gaussian::<f64>(5, 4, 1.0, &mut g);
        let c_mean = gaussian::<f64>(5, 3, 1.0, &mut g);
        let c_ls = gaussian::<f64>(1, 3, 1.0, &mut g);
        let c_value = gaussian::<f64>(5, 1, 1.0, &mut g);
        // L = Σ c_mean ⊙ mean + Σ c_ls ⊙ log σ + Σ c_value ⊙ value, so dL/d(outputs) are the c's.
        let mut ws = p.workspace::<f64>(5);
        p.forward(&params, &mut ws, obs.as_ref(), Par::Seq);
        let mut grads = params.zeros_like();
        let dout = OutputGrads {
            mean: c_mean.as_ref(),
            log_std: c_ls.as_ref(),
            value: c_value.as_ref(),
        };
        p.backward(&params, &mut grads, &mut ws, obs.as_ref(), dout, Par::Seq);
        let report = check_params(&mut params, &grads, tolerance(), |theta| {
            let out = p.forward(theta, &mut ws, obs.as_ref(), Par::Seq);
            weighted_sum(c_mean.as_ref(), out.mean)
                + weighted_sum(c_ls.as_ref(), out.log_std)
                + weighted_sum(c_value.as_ref(), out.value)
        });
        report.assert_ok(&format!("MlpPolicy ({activation:?})"));
        assert_eq!(report.checked, p.num_params());

        // Backward accumulates: a second call doubles the gradient.
        let mut twice = grads.clone();
        p.forward(&params, &mut ws, obs.as_ref(), Par::Seq);
        p.backward(&params, &mut twice, &mut ws, obs.as_ref(), dout, Par::Seq);
        for (t, g) in twice.as_slice().iter().zip(grads.as_slice()) {
            assert!((t - 2.0 * g).abs() <= 1e-12 * g.abs().max(1.0));
        }
    }
}

#[test]
fn workspace_reuse_and_precisions_agree() {
    let p = default_policy();
    let params = p.new_params::<f64>(&mut rng(2));
    let obs = gaussian::<f64>(16, 11, 1.0, &mut rng(3));
    let mut fresh = p.workspace::<f64>(16);
    let reference = p.forward(&params, &mut fresh, obs.as_ref(), Par::Seq);
    let (ref_mean, ref_value) = (reference.mean.to_owned(), reference.value.to_owned());

    // A workspace built small, grown, then used at a smaller batch gives the same rows.
    let mut ws = p.workspace::<f64>(2);
    let small = obs.as_ref().subrows(0, 4);
    p.forward(&params, &mut ws, obs.as_ref(), Par::Seq);
    let out = p.forward(&params, &mut ws, small, Par::Seq);
    assert_eq!(out.mean, ref_mean.as_ref().subrows(0, 4));
    assert_eq!(out.value, ref_value.as_ref().subrows(0, 4));

    // f32 agrees with f64 to single precision; the parallel path with the sequential one.
    let params32 = params.cast::<f32>();
    let obs32 = obs.as_ref().map(|&v| v as f32);
    let mut ws32 = p.workspace::<f32>(16);
    let out32 = p.forward(&params32, &mut ws32, obs32.as_ref(), Par::rayon(2));
    for i in 0..16 {
        for j in 0..3 {
            assert!((f64::from(out32.mean[(i, j)]) - ref_mean[(i, j)]).abs() < 1e-5);
        }
        assert!((f64::from(out32.value[(i, 0)]) - ref_value[(i, 0)]).abs() < 1e-4);
    }
}

#[test]
fn checkpoint_round_trip() {
    let p = default_policy();
    let params = p.new_params::<f32>(&mut rng(8));
    let bytes = save_policy(&p, &params);

    let mut loaded = ParamBuf::<f32>::zeros(p.layout());
    load_policy(&p, &mut loaded, &bytes).unwrap();
    assert_eq!(loaded.as_slice(), params.as_slice());

    // The checkpoint describes its policy well enough to rebuild it.
    let spec = PolicySpec::from_checkpoint(&bytes).unwrap();
    assert_eq!(spec, p.spec());
    let rebuilt = MlpPolicy::from_spec(&spec).unwrap();
    assert_eq!(**rebuilt.layout(), **p.layout());
    let mut again = ParamBuf::<f32>::zeros(rebuilt.layout());
    load_policy(&rebuilt, &mut again, &bytes).unwrap();
    assert_eq!(again.as_slice(), params.as_slice());

    // The bare parameter record round-trips too.
    let mut raw = params.zeros_like();
    raw.load_bytes(&params.to_bytes()).unwrap();
    assert_eq!(raw.as_slice(), params.as_slice());

    // The initial log σ is not architecture: a checkpoint loads into a differently initialised policy.
    let other_init = MlpPolicy::new(&MlpPolicyConfig::default(), 11, 3, 0.0).unwrap();
    let mut fine_tune = ParamBuf::<f32>::zeros(other_init.layout());
    load_policy(&other_init, &mut fine_tune, &bytes).unwrap();
}

#[test]
fn loading_another_architecture_is_a_clear_error() {
    let p = default_policy();
    let params = p.new_params::<f32>(&mut rng(8));
    let bytes = save_policy(&p, &params);
    let mismatch = |other: &MlpPolicy| {
        let mut buf = ParamBuf::<f32>::zeros(other.layout());
        let before = buf.as_slice().to_vec();
        let err = load_policy(other, &mut buf, &bytes).unwrap_err();
        assert_eq!(
            buf.as_slice(),
            before.as_slice(),
            "failed load changed params"
        );
        err
    };

    // Other widths, other input or action dimension: named in the error.
    let wider = MlpPolicy::new(
        &config(&[64, 64], &[128, 64], ActivationName::Tanh),
        11,
        3,
        -0.5,
    )
    .unwrap();
    let err = mismatch(&wider);
    assert!(
        matches!(err, PolicyError::ArchitectureMismatch { .. }),
        "{err}"
    );
    let msg = err.to_string();
    assert!(msg.contains("[128,64]") && msg.contains("[64,64]"), "{msg}");
    let other_obs = MlpPolicy::new(&MlpPolicyConfig::default(), 17, 3, -0.5).unwrap();
    assert!(matches!(
        mismatch(&other_obs),
        PolicyError::ArchitectureMismatch { .. }
    ));

    // Same parameter shapes, different activation: the bare record cannot tell, the policy record can.
    let relu = MlpPolicy::new(
        &config(&[64, 64], &[64, 64], ActivationName::Relu),
        11,
        3,
        -0.5,
    )
    .unwrap();
    let mut bare = ParamBuf::<f32>::zeros(relu.layout());
    bare.load_bytes(&params.to_bytes()).unwrap();
    assert!(matches!(
        mismatch(&relu),
        PolicyError::ArchitectureMismatch { .. }
    ));

    // The bare record refuses other shapes, naming the parameter.
    let mut wider_buf = ParamBuf::<f32>::zeros(wider.layout());
    let err = wider_buf.load_bytes(&params.to_bytes()).unwrap_err();
    assert!(matches!(err, NnError::EntryMismatch { .. }), "{err}");

    // Wrong precision, truncation, trailing bytes, not a policy record.
    let mut f64_buf = ParamBuf::<f64>::zeros(p.layout());
    assert!(matches!(
        load_policy(&p, &mut f64_buf, &bytes),
        Err(PolicyError::Checkpoint(NnError::DtypeMismatch { .. }))
    ));
    let mut buf = ParamBuf::<f32>::zeros(p.layout());
    assert!(matches!(
        load_policy(&p, &mut buf, &bytes[..bytes.len() - 3]),
        Err(PolicyError::Checkpoint(NnError::Truncated { .. }))
    ));
    let mut long = bytes.clone();
    long.push(0);
    assert!(matches!(
        load_policy(&p, &mut buf, &long),
        Err(PolicyError::Checkpoint(NnError::TrailingBytes { count: 1 }))
    ));
    assert!(matches!(
        load_policy(&p, &mut buf, &params.to_bytes()),
        Err(PolicyError::Checkpoint(NnError::BadMagic { .. }))
    ));
    assert!(buf.as_slice().iter().all(|&v| v == 0.0));
}

#[test]
fn invalid_configs_and_specs_are_rejected() {
    let zero = config(&[64, 0], &[64], ActivationName::Tanh);
    let err = MlpPolicy::new(&zero, 11, 3, 0.0).unwrap_err();
    assert!(matches!(err, PolicyError::InvalidConfig(_)), "{err}");
    assert!(err.to_string().contains("actor_hidden"), "{err}");
    assert!(MlpPolicy::new(&MlpPolicyConfig::default(), 0, 3, 0.0).is_err());
    assert!(MlpPolicy::new(&MlpPolicyConfig::default(), 11, 3, f64::NAN).is_err());

    let mut spec = default_policy().spec();
    spec.kind = "nervenet".into();
    assert!(matches!(
        MlpPolicy::from_spec(&spec),
        Err(PolicyError::BadSpec(_))
    ));
    let mut spec = default_policy().spec();
    spec.config = serde_json::json!({ "actor_hidden": "wide" });
    assert!(matches!(
        MlpPolicy::from_spec(&spec),
        Err(PolicyError::BadSpec(_))
    ));
}

#[test]
fn policies_are_usable_generically() {
    // What PPO does with any `P: Policy`: build buffers from the policy alone and run a batch.
    fn run<P: Policy>(p: &P, obs: MatRef<'_, f32>) -> (Mat<f32>, Mat<f32>) {
        let params = p.new_params::<f32>(&mut rng(0));
        let mut ws = p.workspace::<f32>(obs.nrows());
        let out = p.forward(&params, &mut ws, obs, Par::Seq);
        (out.mean.to_owned(), out.value.to_owned())
    }
    let p = default_policy();
    let obs = gaussian::<f32>(3, 11, 1.0, &mut rng(1));
    let (mean, value) = run(&p, obs.as_ref());
    assert_eq!((mean.shape(), value.shape()), ((3, 3), (3, 1)));
    assert!(mean.as_ref().is_all_finite() && value.as_ref().is_all_finite());
}
