//! `coordigraph bench policy`: one training step of the graph policies — forward, the loss gradient, backward and
//! an Adam step on one batch — timed for our NerveNet and CoordiGraph and, in the same run, for the same NerveNet
//! written in PyTorch (scripts/bench/python/nervenet_bench.py), with the ratio.
//!
//! Both sides time the same step: `L = −mean_i(log π(a_i|s_i)·A_i) + 0.5·mean_i((V(s_i) − R_i)²)` on fixed
//! random features, actions, advantages and returns, backward, Adam; warm-up steps, then the median. Ours splits
//! the batch into one shard per thread, each run with `Par::Seq` on a rayon worker, and sums the shard gradients
//! (as the PPO update does); PyTorch runs its intra-op threads.

use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context};
use clap::Args;
use faer::{Mat, Par};
use rand::Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;

use super::python_bench::{PythonArgs, PythonScript};
use crate::envs::{env_rng, thread_pool};
use crate::graph::Morphology;
use crate::nn::{Adam, AdamConfig, ParamBuf};
use crate::policy::config::{CoordigraphConfig, NervenetConfig, OutputNetworks};
use crate::policy::{
    ActivationName, CoordigraphPolicy, NervenetPolicy, OutputGrads, Policy, PolicyOutput,
};

#[derive(Debug, Args)]
pub struct PolicyBenchArgs {
    /// Environment whose morphology graph the policies run on.
    #[arg(long, default_value = "centipede_six")]
    env: String,
    /// Samples per training step.
    #[arg(long, default_value_t = 512)]
    batch: usize,
    /// Node state width H of both policies.
    #[arg(long, default_value_t = 64)]
    hidden: usize,
    /// Message-passing steps of both policies.
    #[arg(long, default_value_t = 4)]
    propagation_steps: usize,
    /// Output networks of both policies (default: each policy's default, `shared`).
    #[arg(long, value_parser = ["shared", "separate"])]
    output: Option<String>,
    /// Root↔node skip edges for both policies (default: each policy's default, NerveNet off, CoordiGraph on).
    #[arg(long)]
    root_skip: Option<bool>,
    /// Threads (ours: rayon workers; PyTorch: torch.set_num_threads).
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Untimed steps first.
    #[arg(long, default_value_t = 5)]
    warmup: usize,
    /// Timed steps; the median is reported.
    #[arg(long, default_value_t = 30)]
    iterations: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Time ours only (no PyTorch comparison, no venv needed).
    #[arg(long)]
    skip_pytorch: bool,
    #[command(flatten)]
    python: PythonArgs,
}

/// Milliseconds per training step over the timed iterations.
#[derive(Debug, Clone, Copy)]
struct StepTimes {
    median_ms: f64,
    min_ms: f64,
}

/// The fixed inputs of the timed step.
struct StepData {
    features: Mat<f32>,
    actions: Mat<f32>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
}

impl StepData {
    fn random(batch: usize, input_dim: usize, action_dim: usize, rng: &mut impl Rng) -> Self {
        let mut normal = || rng.sample::<f32, _>(StandardNormal);
        StepData {
            features: Mat::from_fn(batch, input_dim, |_, _| normal()),
            actions: Mat::from_fn(batch, action_dim, |_, _| normal()),
            advantages: (0..batch).map(|_| normal()).collect(),
            returns: (0..batch).map(|_| normal()).collect(),
        }
    }
}

/// One thread's rows of the batch, its workspace and its gradient.
struct Shard<P: Policy> {
    rows: std::ops::Range<usize>,
    ws: P::Workspace<f32>,
    grads: ParamBuf<f32>,
    log_prob: Vec<f64>,
    dlogp: Vec<f64>,
    dmean: Mat<f32>,
    dlog_std: Mat<f32>,
    dvalue: Mat<f32>,
    loss: f64,
}

impl<P: Policy> Shard<P> {
    fn new(policy: &P, rows: std::ops::Range<usize>, params: &ParamBuf<f32>) -> Self {
        let n = rows.len();
        Shard {
            ws: policy.workspace(n),
            grads: params.zeros_like(),
            log_prob: vec![0.0; n],
            dlogp: vec![0.0; n],
            dmean: Mat::zeros(n, policy.action_dim()),
            dlog_std: Mat::zeros(1, policy.action_dim()),
            dvalue: Mat::zeros(n, 1),
            loss: 0.0,
            rows,
        }
    }

    /// Forward, this shard's share of the loss and its gradient, backward into `self.grads`.
    fn compute(&mut self, policy: &P, params: &ParamBuf<f32>, data: &StepData, total: usize) {
        let (start, n) = (self.rows.start, self.rows.len());
        let input = data.features.as_ref().subrows(start, n);
        let actions = data.actions.as_ref().subrows(start, n);
        let out: PolicyOutput<'_, f32> = policy.forward(params, &mut self.ws, input, Par::Seq);
        let dist = out.distribution();
        dist.log_prob(actions, &mut self.log_prob);
        let scale = 1.0 / total as f64;
        let mut loss = 0.0;
        for i in 0..n {
            let (adv, ret) = (
                data.advantages[start + i] as f64,
                data.returns[start + i] as f64,
            );
            let err = out.value[(i, 0)] as f64 - ret;
            loss += scale * (-self.log_prob[i] * adv + 0.5 * err * err);
            self.dlogp[i] = -scale * adv;
            self.dvalue[(i, 0)] = (scale * err) as f32;
        }
        self.loss = loss;
        self.dmean.fill(0.0);
        self.dlog_std.fill(0.0);
        dist.log_prob_backward(
            actions,
            &self.dlogp,
            self.dmean.as_mut(),
            self.dlog_std.as_mut(),
        );
        self.grads.fill_zero();
        let dout = OutputGrads {
            mean: self.dmean.as_ref(),
            log_std: self.dlog_std.as_ref(),
            value: self.dvalue.as_ref(),
        };
        policy.backward(params, &mut self.grads, &mut self.ws, input, dout, Par::Seq);
    }
}

/// Times `warmup + iterations` training steps of `policy` on a batch of `batch` random rows.
fn time_policy<P: Policy>(policy: &P, args: &PolicyBenchArgs) -> anyhow::Result<StepTimes> {
    let mut rng = env_rng(args.seed, 0);
    let mut params: ParamBuf<f32> = policy.new_params(&mut rng);
    let data = StepData::random(
        args.batch,
        policy.input_dim(),
        policy.action_dim(),
        &mut rng,
    );
    let mut grads = params.zeros_like();
    let mut adam = Adam::new(&params, AdamConfig::default());
    let shard_rows = args.batch.div_ceil(args.threads);
    let mut shards: Vec<Shard<P>> = (0..args.threads)
        .map(|s| (s * shard_rows).min(args.batch)..((s + 1) * shard_rows).min(args.batch))
        .filter(|rows| !rows.is_empty())
        .map(|rows| Shard::new(policy, rows, &params))
        .collect();
    let pool = thread_pool(args.threads).map_err(|e| anyhow::anyhow!("--threads: {e}"))?;

    let mut times_ms = Vec::with_capacity(args.iterations);
    for step in 0..args.warmup + args.iterations {
        let start = Instant::now();
        let params_ref = &params;
        let work = |shard: &mut Shard<P>| shard.compute(policy, params_ref, &data, args.batch);
        match &pool {
            None => shards.iter_mut().for_each(work),
            Some(pool) => pool.install(|| shards.par_iter_mut().for_each(work)),
        }
        grads.fill_zero();
        let mut loss = 0.0;
        for shard in &shards {
            grads.add_assign(&shard.grads);
            loss += shard.loss;
        }
        adam.step(&mut params, &grads);
        let elapsed = start.elapsed().as_secs_f64() * 1e3;
        if !loss.is_finite() {
            bail!("the benchmark loss became {loss} at step {step}");
        }
        if step >= args.warmup {
            times_ms.push(elapsed);
        }
    }
    times_ms.sort_by(f64::total_cmp);
    let mid = times_ms.len() / 2;
    let median_ms = if times_ms.len() % 2 == 1 {
        times_ms[mid]
    } else {
        0.5 * (times_ms[mid - 1] + times_ms[mid])
    };
    Ok(StepTimes {
        median_ms,
        min_ms: times_ms[0],
    })
}

fn activation_name(activation: ActivationName) -> &'static str {
    match activation {
        ActivationName::Tanh => "tanh",
        ActivationName::Relu => "relu",
        ActivationName::Elu => "elu",
    }
}

/// The PyTorch script's arguments for the same NerveNet, batch and timing (the graph comes on stdin).
fn pytorch_arguments(config: &NervenetConfig, args: &PolicyBenchArgs) -> Vec<String> {
    let network = config
        .network
        .iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join(",");
    let output = match config.output {
        OutputNetworks::Shared => "shared",
        OutputNetworks::Separate => "separate",
    };
    let mut out: Vec<String> = [
        ("--graph", "-".to_string()),
        ("--batch", args.batch.to_string()),
        ("--hidden", config.hidden.to_string()),
        ("--type-embedding", config.type_embedding.to_string()),
        ("--node-hidden", config.node_hidden.to_string()),
        ("--network", network),
        ("--output", output.to_string()),
        ("--propagation-steps", config.propagation_steps.to_string()),
        (
            "--activation",
            activation_name(config.activation).to_string(),
        ),
        ("--threads", args.threads.to_string()),
        ("--warmup", args.warmup.to_string()),
        ("--iterations", args.iterations.to_string()),
        ("--seed", args.seed.to_string()),
    ]
    .into_iter()
    .flat_map(|(flag, value)| [flag.to_string(), value])
    .collect();
    if config.root_skip {
        out.push("--root-skip".into());
    }
    out
}

/// Largest difference allowed between the two float64 forward passes (outputs are of order 1).
const TWIN_TOLERANCE: f64 = 1e-9;
/// Rows of the float64 twin check.
const TWIN_ROWS: usize = 8;

/// Loads one random parameter set of our NerveNet into the PyTorch twin and compares both forward passes in
/// float64 on random rows: the timings compare one network only if the two compute the same function. Returns
/// the largest difference.
fn check_pytorch_twin(
    script: &PythonScript,
    policy: &NervenetPolicy,
    torch_args: &[String],
    graph: &str,
    seed: u64,
) -> anyhow::Result<f64> {
    let mut rng = env_rng(seed, 1);
    let mut params: ParamBuf<f64> = ParamBuf::zeros(policy.layout());
    // Not our initialisation (its 0.01-gain heads make means tiny): every parameter of order 1, so any
    // difference in the computation shows.
    for v in params.as_mut_slice() {
        *v = 0.3 * rng.sample::<f64, _>(StandardNormal);
    }
    let features = Mat::<f64>::from_fn(TWIN_ROWS, policy.input_dim(), |_, _| {
        rng.sample::<f64, _>(StandardNormal)
    });
    let mut ws = policy.workspace::<f64>(TWIN_ROWS);
    let out = policy.forward(&params, &mut ws, features.as_ref(), Par::Seq);
    let matrix = |m: faer::MatRef<'_, f64>| -> Vec<Vec<f64>> {
        (0..m.nrows())
            .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
            .collect()
    };
    let named: serde_json::Map<String, serde_json::Value> = policy
        .layout()
        .entries()
        .iter()
        .map(|entry| {
            let param = policy
                .layout()
                .find(&entry.name)
                .expect("a layout entry's name");
            (entry.name.clone(), serde_json::json!(params.slice(param)))
        })
        .collect();
    let reference = serde_json::json!({
        "params": named,
        "features": matrix(features.as_ref()),
        "mean": matrix(out.mean),
        "value": (0..TWIN_ROWS).map(|i| out.value[(i, 0)]).collect::<Vec<_>>(),
    });
    let path = std::env::temp_dir().join(format!(
        "coordigraph-nervenet-twin-{}.json",
        std::process::id()
    ));
    std::fs::write(&path, reference.to_string())
        .with_context(|| format!("cannot write {}", path.display()))?;
    let mut check_args = torch_args.to_vec();
    check_args.extend(["--check".to_string(), path.display().to_string()]);
    let result = script.run_json(&check_args, Some(graph));
    // Removed whatever the outcome; a failure to remove a temporary file is not the benchmark's error.
    let _ = std::fs::remove_file(&path);
    let result = result?;
    let diff = result
        .number("max_abs_mean_diff")?
        .max(result.number("max_abs_value_diff")?);
    if diff.is_nan() || diff > TWIN_TOLERANCE {
        bail!(
            "the PyTorch NerveNet computes other outputs than ours from the same parameters (largest difference \
             {diff:e}, allowed {TWIN_TOLERANCE:e}): the timings would not compare one network"
        );
    }
    Ok(diff)
}

pub fn run(args: PolicyBenchArgs) -> anyhow::Result<()> {
    for (name, value) in [
        ("--batch", args.batch),
        ("--threads", args.threads),
        ("--iterations", args.iterations),
    ] {
        if value == 0 {
            bail!("{name} must be at least 1, got 0");
        }
    }
    // Checked before anything is timed, so a missing venv shows at once.
    let script = if args.skip_pytorch {
        None
    } else {
        Some(args.python.script("nervenet_bench.py")?)
    };
    let morphology = Arc::new(
        Morphology::for_env(&args.env, &serde_json::Value::Null)
            .with_context(|| format!("morphology graph of `{}`", args.env))?,
    );
    let output = match args.output.as_deref() {
        None => None,
        Some("shared") => Some(OutputNetworks::Shared),
        Some(_) => Some(OutputNetworks::Separate),
    };
    let mut nervenet_config = NervenetConfig {
        hidden: args.hidden,
        propagation_steps: args.propagation_steps,
        ..NervenetConfig::default()
    };
    let mut coordigraph_config = CoordigraphConfig {
        hidden: args.hidden,
        propagation_steps: args.propagation_steps,
        ..CoordigraphConfig::default()
    };
    if let Some(output) = output {
        nervenet_config.output = output;
        coordigraph_config.output = output;
    }
    if let Some(root_skip) = args.root_skip {
        nervenet_config.root_skip = root_skip;
        coordigraph_config.root_skip = root_skip;
    }
    let nervenet = NervenetPolicy::new(&nervenet_config, morphology.clone(), 0.0)?;
    let coordigraph = CoordigraphPolicy::new(&coordigraph_config, morphology.clone(), 0.0)?;

    println!(
        "{} graph ({} nodes, {} edges), batch {}, hidden {}, {} propagation steps, {} threads: forward + loss \
         gradient + backward + Adam, median of {} steps after {} warm-up",
        args.env,
        morphology.num_nodes(),
        morphology.edges(nervenet_config.root_skip).len(),
        args.batch,
        args.hidden,
        args.propagation_steps,
        args.threads,
        args.iterations,
        args.warmup
    );
    println!(
        "{:<46} {:>9} {:>11} {:>9}",
        "policy", "params", "median ms", "min ms"
    );
    let row = |name: &str, params: usize, t: StepTimes| {
        println!(
            "{:<46} {:>9} {:>11.2} {:>9.2}",
            name, params, t.median_ms, t.min_ms
        );
    };
    let ours = time_policy(&nervenet, &args)?;
    row("nervenet (ours)", nervenet.num_params(), ours);
    let ours_coordigraph = time_policy(&coordigraph, &args)?;
    row(
        "coordigraph (ours)",
        coordigraph.num_params(),
        ours_coordigraph,
    );

    if let Some(script) = script {
        let graph = serde_json::to_string(&*morphology)?;
        let torch_args = pytorch_arguments(&nervenet_config, &args);
        let diff = check_pytorch_twin(&script, &nervenet, &torch_args, &graph, args.seed)?;
        let torch = script.run_json(&torch_args, Some(&graph))?;
        let torch_params = torch.number("params")? as usize;
        if torch_params != nervenet.num_params() {
            bail!(
                "the PyTorch NerveNet has {torch_params} parameters, ours {}: the two networks differ, so the \
                 timings are not comparable",
                nervenet.num_params()
            );
        }
        let torch_times = StepTimes {
            median_ms: torch.number("median_ms")?,
            min_ms: torch.number("min_ms")?,
        };
        row(
            &format!("nervenet ({})", torch.label("implementation")),
            torch_params,
            torch_times,
        );
        println!(
            "checked first: with the same parameters, the PyTorch NerveNet's action means and values equal ours \
             to {diff:.1e} (float64, {TWIN_ROWS} rows)"
        );
        println!(
            "PyTorch / ours (NerveNet, median) = {:.2}",
            torch_times.median_ms / ours.median_ms
        );
    }
    Ok(())
}
