//! `coordigraph bench flops`: the FLOP account of one CoordiGraph training step, part by part.
//!
//! One gradient chunk of a training config's minibatch (what each training thread computes, `Par::Seq`) is
//! timed with the policy's part profiler (`CoordigraphWorkspace::enable_profile`) beside the operations each
//! part performs (`CoordigraphPolicy::flop_account`); each part's largest matrix product is timed alone with
//! faer at the same shape, and a square sgemm (512³) gives the core's ceiling, all in the same run. The
//! optimizer step of a minibatch (summing the chunks' gradients, their norm, clipping, Adam: `ppo::update_step`)
//! is timed on the same parameters.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context};
use clap::Args;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};
use rand::Rng;
use rand_distr::StandardNormal;

use crate::envs::env_rng;
use crate::graph::Morphology;
use crate::nn::{Adam, AdamConfig, ParamBuf};
use crate::policy::coordigraph::profile::{Part, Pass};
use crate::policy::{CoordigraphPolicy, OutputGrads, Policy, PolicyConfig};
use crate::ppo::trainer::GRAD_CHUNKS;
use crate::ppo::update_step;

#[derive(Debug, Args)]
pub struct FlopsBenchArgs {
    /// Training config whose CoordiGraph policy and minibatch are accounted.
    #[arg(long, default_value = "configs/coordigraph/hopper.json")]
    config: PathBuf,
    /// Config overrides, as for `coordigraph train`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
    /// Samples per gradient chunk (default: the config's minibatch divided among the trainer's gradient chunks,
    /// the batch each training thread computes).
    #[arg(long)]
    batch: Option<usize>,
    /// Untimed steps first.
    #[arg(long, default_value_t = 5)]
    warmup: usize,
    /// Timed steps; the least time of each part (and of the whole step) is reported.
    #[arg(long, default_value_t = 100)]
    iterations: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// The least of `xs` (0 for none): on a shared machine the step least disturbed by other processes, so the
/// figure closest to the code's own cost (medians of a busy machine's steps mostly measure its load).
fn best(xs: &[f64]) -> f64 {
    xs.iter().copied().reduce(f64::min).unwrap_or(0.0)
}

/// GFLOP/s of faer's f32 `C = A B` (`m × k` by `k × n`) on one core: the fastest of at least 30 single calls
/// (and about 50 ms of them), the one least disturbed by other processes.
fn gemm_gflops(m: usize, k: usize, n: usize, rng: &mut impl Rng) -> f64 {
    let mut normal = || rng.sample::<f32, _>(StandardNormal);
    let a = Mat::<f32>::from_fn(m, k, |_, _| normal());
    let b = Mat::<f32>::from_fn(k, n, |_, _| normal());
    let mut c = Mat::<f32>::zeros(m, n);
    let flops = 2.0 * (m * k * n) as f64;
    let calls = ((5e9 / flops).ceil() as usize).clamp(30, 100_000);
    let mut product = || {
        matmul(
            c.as_mut(),
            Accum::Replace,
            a.as_ref(),
            b.as_ref(),
            1.0,
            Par::Seq,
        )
    };
    product(); // warm-up
    let mut best = f64::INFINITY;
    for _ in 0..calls {
        let start = Instant::now();
        product();
        best = best.min(start.elapsed().as_secs_f64());
    }
    std::hint::black_box(&c);
    flops / best / 1e9
}

pub fn run(args: FlopsBenchArgs) -> anyhow::Result<()> {
    if args.iterations == 0 {
        bail!("--iterations must be at least 1, got 0");
    }
    let config = crate::run::TrainConfig::from_file(&args.config, &args.overrides)?;
    let PolicyConfig::Coordigraph(cg) = &config.policy else {
        bail!(
            "bench flops accounts a CoordiGraph policy; the config's policy.kind is `{}`",
            config.policy.kind()
        );
    };
    let minibatch = config.ppo.minibatch_size();
    let batch = args
        .batch
        .unwrap_or_else(|| minibatch.div_ceil(GRAD_CHUNKS).max(1));
    if batch == 0 {
        bail!("--batch must be at least 1, got 0");
    }
    let morphology = Arc::new(
        Morphology::for_env(&config.env.name, &config.env.settings)
            .with_context(|| format!("morphology graph of `{}`", config.env.name))?,
    );
    let policy = CoordigraphPolicy::new(cg, morphology.clone(), config.ppo.init_log_std)?;
    let mut rng = env_rng(args.seed, 0);
    let mut params: ParamBuf<f32> = policy.new_params(&mut rng);
    let (d, a) = (policy.input_dim(), policy.action_dim());
    let mut normal = |scale: f32| scale * rng.sample::<f32, _>(StandardNormal);
    let features = Mat::<f32>::from_fn(batch, d, |_, _| normal(1.0));
    let inv = 1.0 / batch as f32;
    let dmean = Mat::<f32>::from_fn(batch, a, |_, _| normal(inv));
    let dvalue = Mat::<f32>::from_fn(batch, 1, |_, _| normal(inv));
    let dlog_std = Mat::<f32>::from_fn(1, a, |_, _| normal(1.0));
    let dout = OutputGrads {
        mean: dmean.as_ref(),
        log_std: dlog_std.as_ref(),
        value: dvalue.as_ref(),
    };
    let mut ws = policy.workspace::<f32>(batch);
    let mut grads = params.zeros_like();
    let step = |grads: &mut ParamBuf<f32>, ws: &mut _| {
        policy.forward(&params, ws, features.as_ref(), Par::Seq);
        grads.fill_zero();
        policy.backward(&params, grads, ws, features.as_ref(), dout, Par::Seq);
    };
    for _ in 0..args.warmup {
        step(&mut grads, &mut ws);
    }
    // The whole chunk step without the profiler, then with it (per part, per step).
    let mut whole = Vec::with_capacity(args.iterations);
    for _ in 0..args.iterations {
        let start = Instant::now();
        step(&mut grads, &mut ws);
        whole.push(start.elapsed().as_secs_f64());
    }
    let whole = best(&whole);
    let mut per_part: Vec<[Vec<f64>; 2]> = vec![[Vec::new(), Vec::new()]; Part::ALL.len()];
    let mut profiled = Vec::with_capacity(args.iterations);
    for _ in 0..args.iterations {
        ws.enable_profile();
        let start = Instant::now();
        step(&mut grads, &mut ws);
        profiled.push(start.elapsed().as_secs_f64());
        let profile = ws.profile().expect("profiling is enabled");
        for (i, &part) in Part::ALL.iter().enumerate() {
            per_part[i][0].push(profile.seconds(part, Pass::Forward));
            per_part[i][1].push(profile.seconds(part, Pass::Backward));
        }
    }
    let profiled = best(&profiled);

    // The optimizer step of one minibatch on the same parameter count, as the trainer runs it (one thread).
    let chunk_grads: Vec<ParamBuf<f32>> = (0..GRAD_CHUNKS).map(|_| grads.clone()).collect();
    let mut summed = params.zeros_like();
    let mut adam = Adam::new(&params, AdamConfig::default());
    let blocks = update_step::num_blocks(params.len());
    let (mut norms, mut finite) = (vec![[0.0; 2]; blocks], vec![true; blocks]);
    let critic = policy.critic_params();
    let weight = 1.0 / GRAD_CHUNKS as f32;
    let mut optimizer_times = Vec::with_capacity(args.iterations);
    for i in 0..args.warmup + args.iterations {
        let start = Instant::now();
        let chunks: Vec<(&[f32], f32)> =
            chunk_grads.iter().map(|g| (g.as_slice(), weight)).collect();
        let (norm, critic_norm) =
            update_step::sum_chunks(summed.as_mut_slice(), &chunks, &critic, &mut norms, false);
        let factor = |n: f64| {
            let coef = 0.5 / (n + 1e-6);
            (coef < 1.0).then_some(coef as f32)
        };
        let step = adam.begin_step();
        let ok = update_step::adam_blocks(
            &step,
            params.as_mut_slice(),
            summed.as_slice(),
            adam.moments_mut(),
            (factor(norm), factor(critic_norm)),
            &critic,
            &mut finite,
            false,
        );
        if i >= args.warmup {
            optimizer_times.push(start.elapsed().as_secs_f64());
        }
        if !ok {
            bail!("the benchmark's parameters became non-finite");
        }
    }
    let optimizer = best(&optimizer_times);
    let num_params = params.len();
    // Per parameter: GRAD_CHUNKS multiply-adds, a square and an add for the norm, Adam's 11 operations (the
    // clip factor's multiply included).
    let optimizer_flops = num_params as f64 * (2.0 * GRAD_CHUNKS as f64 + 2.0 + 11.0);

    let account = policy.flop_account(batch);
    let mut gemm_rng = env_rng(args.seed, 1);
    let ceiling = gemm_gflops(512, 512, 512, &mut gemm_rng);
    let rows = morphology.num_nodes() * batch;
    let widths = cg
        .network
        .iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join(", ");
    println!(
        "coordigraph on {} ({} nodes, {} edges{}): hidden {}, node_hidden {}, k {}, network [{}], {} steps, {} \
         parameters; gradient chunk of {} samples ({} rows; minibatch {} / {} chunks), one thread (Par::Seq), \
         best of {} steps after {} warm-up",
        config.env.name,
        morphology.num_nodes(),
        morphology.edges(cg.root_skip).len(),
        if cg.root_skip { " with root skips" } else { "" },
        cg.hidden,
        cg.node_hidden,
        cg.matrix_embedding,
        widths,
        cg.propagation_steps,
        num_params,
        batch,
        rows,
        minibatch,
        GRAD_CHUNKS,
        args.iterations,
        args.warmup
    );
    println!(
        "{:<26} {:>8} {:>8} {:>6} {:>9} {:>9} {:>8} {:>17} {:>9}",
        "part",
        "fwd ms",
        "bwd ms",
        "time%",
        "fwd MFLOP",
        "bwd MFLOP",
        "GFLOP/s",
        "GEMM m×k×n",
        "GEMM GF/s"
    );
    let (mut sum_time, mut sum_flops) = (0.0, 0.0);
    let part_total: f64 = per_part.iter_mut().map(|[f, b]| best(f) + best(b)).sum();
    for (i, &part) in Part::ALL.iter().enumerate() {
        let (fwd, bwd) = (best(&per_part[i][0]), best(&per_part[i][1]));
        let flops = account
            .iter()
            .find(|p| p.part == part)
            .expect("every part is accounted");
        if fwd + bwd == 0.0 && flops.forward + flops.backward == 0.0 {
            continue;
        }
        let total_flops = flops.forward + flops.backward;
        sum_time += fwd + bwd;
        sum_flops += total_flops;
        let rate = if fwd + bwd > 0.0 {
            total_flops / (fwd + bwd) / 1e9
        } else {
            0.0
        };
        let (shape, gemm) = match flops.gemm {
            Some((m, k, n)) => (
                format!("{m}×{k}×{n}"),
                format!("{:.1}", gemm_gflops(m, k, n, &mut gemm_rng)),
            ),
            None => ("-".to_string(), "-".to_string()),
        };
        println!(
            "{:<26} {:>8.3} {:>8.3} {:>6.1} {:>9.2} {:>9.2} {:>8.1} {:>17} {:>9}",
            part.name(),
            fwd * 1e3,
            bwd * 1e3,
            100.0 * (fwd + bwd) / part_total,
            flops.forward / 1e6,
            flops.backward / 1e6,
            rate,
            shape,
            gemm
        );
    }
    println!(
        "sum of parts {:.3} ms (profiled step {:.3} ms), {:.1} MFLOP: {:.1} GFLOP/s",
        sum_time * 1e3,
        profiled * 1e3,
        sum_flops / 1e6,
        sum_flops / sum_time / 1e9
    );
    println!(
        "chunk step (forward + backward, unprofiled) {:.3} ms: {:.1} GFLOP/s",
        whole * 1e3,
        sum_flops / whole / 1e9
    );
    println!(
        "optimizer step (sum of {GRAD_CHUNKS} chunk gradients, norm, clip, Adam; {num_params} parameters) {:.3} ms: \
         {:.1} MFLOP, {:.1} GFLOP/s",
        optimizer * 1e3,
        optimizer_flops / 1e6,
        optimizer_flops / optimizer / 1e9
    );
    let minibatch_time = GRAD_CHUNKS as f64 * whole + optimizer;
    let minibatch_flops = GRAD_CHUNKS as f64 * sum_flops + optimizer_flops;
    let achieved = minibatch_flops / minibatch_time / 1e9;
    println!(
        "one minibatch update on one core ({GRAD_CHUNKS} chunks + optimizer) {:.3} ms, {:.1} MFLOP: {:.1} GFLOP/s = \
         {:.2} of the sgemm ceiling (faer f32 512×512×512 on one core: {:.1} GFLOP/s)",
        minibatch_time * 1e3,
        minibatch_flops / 1e6,
        achieved,
        achieved / ceiling,
        ceiling
    );
    Ok(())
}
