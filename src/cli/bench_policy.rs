//! `coordigraph bench policy`: one training step of the graph policies — forward, the loss gradient, backward and
//! an Adam step on one batch — timed for our NerveNet and CoordiGraph and, in the same run, for the same two
//! networks written in PyTorch (scripts/bench/python/nervenet_bench.py and coordigraph_bench.py), with the
//! ratios. Each PyTorch twin is first checked to compute our outputs from our parameters (float64).
//!
//! Both sides time the same step: `L = −mean_i(log π(a_i|s_i)·A_i) + 0.5·mean_i((V(s_i) − R_i)²)` on fixed
//! random features, actions, advantages and returns, backward, Adam; warm-up steps, then the median. Ours splits
//! the batch into one shard per thread, each run with `Par::Seq` on a rayon worker, and sums the shard gradients
//! (as the PPO update does); PyTorch runs its intra-op threads.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{anyhow, bail, Context};
use clap::Args;
use faer::{Mat, Par};
use rand::Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;

use super::python_bench::{PythonArgs, PythonScript};
use crate::envs::{env_rng, thread_pool};
use crate::graph::Morphology;
use crate::nn::{Adam, AdamConfig, ParamBuf};
use crate::policy::config::{
    CoordigraphConfig, CriticNetwork, GramNorm, NervenetConfig, OutputNetworks, TorqueHead,
    TorqueScale,
};
use crate::policy::{
    ActivationName, CoordigraphPolicy, NervenetPolicy, OutputGrads, Policy, PolicyConfig,
    PolicyOutput,
};
use crate::run::{EnvSection, TrainConfig};

#[derive(Debug, Args)]
pub struct PolicyBenchArgs {
    /// Environment whose morphology graph the policies run on (default: the env of `--nervenet-config` /
    /// `--coordigraph-config`, which must agree, else `centipede_six`).
    #[arg(long)]
    env: Option<String>,
    /// Training config whose `policy` section (kind `nervenet`) sets our NerveNet and its twin (default:
    /// NerveNet's defaults). The flags below override it.
    #[arg(long, value_name = "FILE")]
    nervenet_config: Option<PathBuf>,
    /// Training config whose `policy` section (kind `coordigraph`) sets our CoordiGraph and its twin (default:
    /// CoordiGraph's defaults). The flags below override it.
    #[arg(long, value_name = "FILE")]
    coordigraph_config: Option<PathBuf>,
    /// Samples per training step.
    #[arg(long, default_value_t = 512)]
    batch: usize,
    /// Node state width H of both policies (default: each config's, 64 without one).
    #[arg(long)]
    hidden: Option<usize>,
    /// Message-passing steps of both policies (default: each config's, 4 without one).
    #[arg(long)]
    propagation_steps: Option<usize>,
    /// Hidden width of both policies' per-node networks (default: each config's, 64 without one).
    #[arg(long)]
    node_hidden: Option<usize>,
    /// Hidden widths of both policies' output and value networks, e.g. `64,64` (default: each config's, `64,64`
    /// without one).
    #[arg(long, value_delimiter = ',', num_args = 1..)]
    network: Option<Vec<usize>>,
    /// CoordiGraph's k, the channels of Z' and the side of its Gram matrix (default: the config's, 32 without
    /// one).
    #[arg(long)]
    matrix_embedding: Option<usize>,
    /// Output networks of both policies (default: each config's; without one, `shared`).
    #[arg(long, value_parser = ["shared", "separate"])]
    output: Option<String>,
    /// Root↔node skip edges for both policies (default: each config's; without one, NerveNet off, CoordiGraph on).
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

fn output_name(output: OutputNetworks) -> &'static str {
    match output {
        OutputNetworks::Shared => "shared",
        OutputNetworks::Separate => "separate",
    }
}

fn critic_name(critic: CriticNetwork) -> &'static str {
    match critic {
        CriticNetwork::Shared => "shared",
        CriticNetwork::Separate => "separate",
    }
}

fn torque_name(torque: TorqueHead) -> &'static str {
    match torque {
        TorqueHead::Invariant => "invariant",
        TorqueHead::Axis => "axis",
    }
}

fn gram_norm_name(gram_norm: GramNorm) -> &'static str {
    match gram_norm {
        GramNorm::Input => "input",
        GramNorm::Output => "output",
    }
}

fn torque_scale_name(torque_scale: TorqueScale) -> &'static str {
    match torque_scale {
        TorqueScale::Raw => "raw",
        TorqueScale::Gram => "gram",
    }
}

fn widths(network: &[usize]) -> String {
    network
        .iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join(",")
}

/// The arguments both PyTorch scripts take alike: the graph on stdin, the batch and the timing, the output and
/// value networks' hidden widths and activation, then `network` (each script's own).
fn common_arguments(
    args: &PolicyBenchArgs,
    network: &[usize],
    activation: ActivationName,
    own: Vec<(&str, String)>,
) -> Vec<String> {
    [
        ("--graph", "-".to_string()),
        ("--batch", args.batch.to_string()),
        ("--network", widths(network)),
        ("--activation", activation_name(activation).to_string()),
        ("--threads", args.threads.to_string()),
        ("--warmup", args.warmup.to_string()),
        ("--iterations", args.iterations.to_string()),
        ("--seed", args.seed.to_string()),
    ]
    .into_iter()
    .chain(own)
    .flat_map(|(flag, value)| [flag.to_string(), value])
    .collect()
}

/// The PyTorch script's arguments for the same NerveNet, batch and timing (the graph comes on stdin).
fn nervenet_arguments(config: &NervenetConfig, args: &PolicyBenchArgs) -> Vec<String> {
    let mut out = common_arguments(
        args,
        &config.network,
        config.activation,
        vec![
            ("--hidden", config.hidden.to_string()),
            ("--type-embedding", config.type_embedding.to_string()),
            ("--node-hidden", config.node_hidden.to_string()),
            ("--output", output_name(config.output).to_string()),
            ("--critic", critic_name(config.critic).to_string()),
            ("--propagation-steps", config.propagation_steps.to_string()),
        ],
    );
    if config.root_skip {
        out.push("--root-skip".into());
    }
    out
}

/// The PyTorch script's arguments for the same CoordiGraph, batch and timing (the graph comes on stdin). Every
/// key is passed, the switches as `--KEY` / `--no-KEY`, so the script's defaults never decide.
fn coordigraph_arguments(config: &CoordigraphConfig, args: &PolicyBenchArgs) -> Vec<String> {
    let mut out = common_arguments(
        args,
        &config.network,
        config.activation,
        vec![
            ("--hidden", config.hidden.to_string()),
            ("--node-hidden", config.node_hidden.to_string()),
            ("--matrix-embedding", config.matrix_embedding.to_string()),
            ("--output", output_name(config.output).to_string()),
            ("--critic", critic_name(config.critic).to_string()),
            ("--torque", torque_name(config.torque).to_string()),
            ("--gram-norm", gram_norm_name(config.gram_norm).to_string()),
            (
                "--torque-scale",
                torque_scale_name(config.torque_scale).to_string(),
            ),
            ("--propagation-steps", config.propagation_steps.to_string()),
        ],
    );
    for (key, on) in [
        ("root-skip", config.root_skip),
        ("directionality", config.directionality),
        ("subequivariant", config.subequivariant),
    ] {
        out.push(if on {
            format!("--{key}")
        } else {
            format!("--no-{key}")
        });
    }
    out
}

/// Largest difference allowed between the two float64 forward passes (issue 23; outputs are of order 1 to 10, and
/// the twins measure 1e-15 to 2e-11, the largest at the shipped NerveNet's 6 steps of width 256).
const TWIN_TOLERANCE: f64 = 1e-10;
/// Rows of the float64 twin check.
const TWIN_ROWS: usize = 8;

/// One of our policies and its PyTorch twin: the script and the arguments that build the same network.
struct Twin<'a, P: Policy> {
    /// The network's name in messages and the ratio line (`NerveNet`, `CoordiGraph`).
    name: &'static str,
    policy: &'a P,
    script: PythonScript,
    args: Vec<String>,
}

impl<P: Policy> Twin<'_, P> {
    /// Loads one random parameter set of ours into the PyTorch twin and compares both forward passes in float64
    /// on random rows: the timings compare one network only if the two compute the same function. Returns the
    /// largest difference in action means, values and (if the twin reports it) log σ.
    fn check(&self, graph: &str, seed: u64) -> anyhow::Result<f64> {
        let policy = self.policy;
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
            "log_std": (0..out.log_std.ncols()).map(|j| out.log_std[(0, j)]).collect::<Vec<_>>(),
            "value": (0..TWIN_ROWS).map(|i| out.value[(i, 0)]).collect::<Vec<_>>(),
        });
        let path = std::env::temp_dir().join(format!(
            "coordigraph-{}-twin-{}.json",
            self.name.to_lowercase(),
            std::process::id()
        ));
        std::fs::write(&path, reference.to_string())
            .with_context(|| format!("cannot write {}", path.display()))?;
        let mut check_args = self.args.clone();
        check_args.extend(["--check".to_string(), path.display().to_string()]);
        let result = self.script.run_json(&check_args, Some(graph));
        // Removed whatever the outcome; a failure to remove a temporary file is not the benchmark's error.
        let _ = std::fs::remove_file(&path);
        let result = result?;
        let mut keys = vec!["max_abs_mean_diff", "max_abs_value_diff"];
        if !result.json["max_abs_log_std_diff"].is_null() {
            keys.push("max_abs_log_std_diff");
        }
        let mut diff = 0.0_f64;
        for key in keys {
            let d = result.number(key)?;
            // A NaN anywhere must fail (`f64::max` would drop it).
            diff = if d.is_nan() || diff.is_nan() {
                f64::NAN
            } else {
                diff.max(d)
            };
        }
        if diff.is_nan() || diff > TWIN_TOLERANCE {
            bail!(
                "the PyTorch {} computes other outputs than ours from the same parameters (largest difference \
                 {diff:e}, allowed {TWIN_TOLERANCE:e}): the timings would not compare one network",
                self.name
            );
        }
        Ok(diff)
    }

    /// Checks the twin, times it, refuses it unless it has our parameter count, and prints its row, the check
    /// and the ratio line `PyTorch / ours (NAME, median) = R`.
    fn compare(
        &self,
        ours: StepTimes,
        graph: &str,
        seed: u64,
        row: impl Fn(&str, usize, StepTimes),
    ) -> anyhow::Result<()> {
        let diff = self.check(graph, seed)?;
        let torch = self.script.run_json(&self.args, Some(graph))?;
        let torch_params = torch.number("params")? as usize;
        if torch_params != self.policy.num_params() {
            bail!(
                "the PyTorch {} has {torch_params} parameters, ours {}: the two networks differ, so the timings \
                 are not comparable",
                self.name,
                self.policy.num_params()
            );
        }
        let torch_times = StepTimes {
            median_ms: torch.number("median_ms")?,
            min_ms: torch.number("min_ms")?,
        };
        row(
            &format!(
                "{} ({})",
                self.name.to_lowercase(),
                torch.label("implementation")
            ),
            torch_params,
            torch_times,
        );
        println!(
            "checked first: with the same parameters, the PyTorch {}'s action means and values equal ours to \
             {diff:.1e} (float64, {TWIN_ROWS} rows)",
            self.name
        );
        println!(
            "PyTorch / ours ({}, median) = {:.2}",
            self.name,
            torch_times.median_ms / ours.median_ms
        );
        Ok(())
    }
}

/// The `policy` section of the training config at `path`, which must be of `kind`, and its env.
fn policy_section(path: &Path, kind: &str) -> anyhow::Result<(PolicyConfig, EnvSection)> {
    let config = TrainConfig::from_file(path, &[])
        .with_context(|| format!("--{kind}-config {}", path.display()))?;
    if config.policy.kind() != kind {
        bail!(
            "--{kind}-config {}: its policy.kind is `{}`, not `{kind}`",
            path.display(),
            config.policy.kind()
        );
    }
    Ok((config.policy, config.env))
}

/// The env the policies run on and both policies' configs: from the config files if given, then the flags.
fn configs(
    args: &PolicyBenchArgs,
) -> anyhow::Result<(EnvSection, NervenetConfig, CoordigraphConfig)> {
    let mut envs: Vec<(String, EnvSection)> = Vec::new();
    let mut nervenet = NervenetConfig::default();
    let mut coordigraph = CoordigraphConfig::default();
    if let Some(path) = &args.nervenet_config {
        let (policy, env) = policy_section(path, "nervenet")?;
        if let PolicyConfig::Nervenet(config) = policy {
            nervenet = config;
        }
        envs.push((format!("--nervenet-config {}", path.display()), env));
    }
    if let Some(path) = &args.coordigraph_config {
        let (policy, env) = policy_section(path, "coordigraph")?;
        if let PolicyConfig::Coordigraph(config) = policy {
            coordigraph = config;
        }
        envs.push((format!("--coordigraph-config {}", path.display()), env));
    }
    let env = match (&args.env, envs.as_slice()) {
        (Some(name), _) => EnvSection {
            name: name.clone(),
            settings: serde_json::Value::Null,
        },
        (None, []) => EnvSection {
            name: "centipede_six".to_string(),
            settings: serde_json::Value::Null,
        },
        (None, [(_, env), rest @ ..]) => {
            if let Some((other, other_env)) = rest.iter().find(|(_, e)| e != env) {
                bail!(
                    "the configs name different envs (`{}` and `{}`, from {other}): pass --env",
                    env.name,
                    other_env.name
                );
            }
            env.clone()
        }
    };
    if let Some(hidden) = args.hidden {
        nervenet.hidden = hidden;
        coordigraph.hidden = hidden;
    }
    if let Some(steps) = args.propagation_steps {
        nervenet.propagation_steps = steps;
        coordigraph.propagation_steps = steps;
    }
    if let Some(width) = args.node_hidden {
        nervenet.node_hidden = width;
        coordigraph.node_hidden = width;
    }
    if let Some(network) = &args.network {
        nervenet.network = network.clone();
        coordigraph.network = network.clone();
    }
    if let Some(k) = args.matrix_embedding {
        coordigraph.matrix_embedding = k;
    }
    match args.output.as_deref() {
        None => {}
        Some("shared") => {
            nervenet.output = OutputNetworks::Shared;
            coordigraph.output = OutputNetworks::Shared;
        }
        Some(_) => {
            nervenet.output = OutputNetworks::Separate;
            coordigraph.output = OutputNetworks::Separate;
        }
    }
    if let Some(root_skip) = args.root_skip {
        nervenet.root_skip = root_skip;
        coordigraph.root_skip = root_skip;
    }
    nervenet
        .validate()
        .map_err(|e| anyhow!("NerveNet (after the command-line overrides): {e}"))?;
    coordigraph
        .validate()
        .map_err(|e| anyhow!("CoordiGraph (after the command-line overrides): {e}"))?;
    Ok((env, nervenet, coordigraph))
}

fn describe_nervenet(c: &NervenetConfig) -> String {
    format!(
        "hidden {}, type embedding {}, node hidden {}, network {:?}, output {}, root skip {}, {} propagation steps, \
         {}, critic {}",
        c.hidden,
        c.type_embedding,
        c.node_hidden,
        c.network,
        output_name(c.output),
        if c.root_skip { "on" } else { "off" },
        c.propagation_steps,
        activation_name(c.activation),
        critic_name(c.critic),
    )
}

fn describe_coordigraph(c: &CoordigraphConfig) -> String {
    format!(
        "hidden {}, node hidden {}, k {}, network {:?}, output {}, root skip {}, {} propagation steps, {}, \
         torque {}, gram_norm {}, torque_scale {}, critic {}{}{}",
        c.hidden,
        c.node_hidden,
        c.matrix_embedding,
        c.network,
        output_name(c.output),
        if c.root_skip { "on" } else { "off" },
        c.propagation_steps,
        activation_name(c.activation),
        torque_name(c.torque),
        gram_norm_name(c.gram_norm),
        torque_scale_name(c.torque_scale),
        critic_name(c.critic),
        if c.directionality { "" } else { ", no directionality" },
        if c.subequivariant { "" } else { ", not subequivariant" },
    )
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
    let (env, nervenet_config, coordigraph_config) = configs(&args)?;
    // Checked before anything is timed, so a missing venv or an unsupported setup shows at once.
    let scripts = if args.skip_pytorch {
        None
    } else {
        Some((
            args.python.script("nervenet_bench.py")?,
            args.python.script("coordigraph_bench.py")?,
        ))
    };
    let morphology = Arc::new(
        Morphology::for_env(&env.name, &env.settings)
            .with_context(|| format!("morphology graph of `{}`", env.name))?,
    );
    let nervenet = NervenetPolicy::new(&nervenet_config, morphology.clone(), 0.0)?;
    let coordigraph = CoordigraphPolicy::new(&coordigraph_config, morphology.clone(), 0.0)?;

    println!(
        "{} graph ({} nodes), batch {}, {} threads: forward + loss gradient + backward + Adam, median of {} steps \
         after {} warm-up",
        env.name,
        morphology.num_nodes(),
        args.batch,
        args.threads,
        args.iterations,
        args.warmup
    );
    println!(
        "nervenet ({} edges): {}",
        morphology.edges(nervenet_config.root_skip).len(),
        describe_nervenet(&nervenet_config)
    );
    println!(
        "coordigraph ({} edges): {}",
        morphology.edges(coordigraph_config.root_skip).len(),
        describe_coordigraph(&coordigraph_config)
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
    let ours_nervenet = time_policy(&nervenet, &args)?;
    row("nervenet (ours)", nervenet.num_params(), ours_nervenet);
    let ours_coordigraph = time_policy(&coordigraph, &args)?;
    row(
        "coordigraph (ours)",
        coordigraph.num_params(),
        ours_coordigraph,
    );

    if let Some((nervenet_script, coordigraph_script)) = scripts {
        let graph = serde_json::to_string(&*morphology)?;
        Twin {
            name: "NerveNet",
            policy: &nervenet,
            script: nervenet_script,
            args: nervenet_arguments(&nervenet_config, &args),
        }
        .compare(ours_nervenet, &graph, args.seed, row)?;
        Twin {
            name: "CoordiGraph",
            policy: &coordigraph,
            script: coordigraph_script,
            args: coordigraph_arguments(&coordigraph_config, &args),
        }
        .compare(ours_coordigraph, &graph, args.seed, row)?;
    }
    Ok(())
}
