use std::io::{self, Write};
use std::time::Instant;

use anyhow::{anyhow, bail};
use clap::{Args, ValueEnum};
use rand::Rng;

use crate::envs::{env_rng, thread_pool, EnvMaker, EnvSpec, VecEnv};

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum SimplePolicy {
    /// Uniform actions inside the control range.
    Random,
    /// All-zero actions.
    Zero,
}

#[derive(Debug, Args)]
pub struct RolloutArgs {
    /// Environment name (see `coordigraph envs`).
    #[arg(long)]
    env: String,
    #[arg(long, value_enum, default_value = "random")]
    policy: SimplePolicy,
    /// Number of episodes to finish.
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Master seed: environment slot i resets from stream i, actions come from a stream of their own.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Environments stepped in parallel.
    #[arg(long, default_value_t = 1)]
    num_envs: usize,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Environment settings as a JSON object.
    #[arg(long)]
    env_config: Option<String>,
}

/// Fills `actions` (N × action_dim) for `policy`.
pub fn simple_actions(
    policy: SimplePolicy,
    spec: &EnvSpec,
    rng: &mut impl Rng,
    actions: &mut [f64],
) {
    match policy {
        SimplePolicy::Random => spec.random_actions(rng, actions),
        SimplePolicy::Zero => actions.fill(0.0),
    }
}

pub fn run(args: RolloutArgs) -> anyhow::Result<()> {
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let maker = EnvMaker::new(&args.env)
        .with_overrides(super::parse_env_config(args.env_config.as_deref())?);
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let pool = thread_pool(threads).map_err(|message| anyhow!("--threads {threads}: {message}"))?;
    let mut envs = VecEnv::with_pool(&maker, args.num_envs, args.seed, pool.clone())?;
    // As the trainer does, the loop runs inside the pool: each step is then a fork-join among the pool's running
    // workers instead of a hand-off from this thread (a wake-up per step, and rayon's injector allocating a block
    // every 63 hand-offs), so the steps/s printed is the rate training sees.
    let mut run_episodes = || {
        let stdout = io::stdout();
        let mut out = stdout.lock();
        super::envs::stdout_closed_is_success(roll_out(&args, &mut envs, &mut out))
    };
    match pool {
        Some(pool) => pool.install(run_episodes),
        None => run_episodes(),
    }
}

/// Runs the episodes, printing one line per episode and a summary to `out`; an error writing `out` stops the run.
fn roll_out(args: &RolloutArgs, envs: &mut VecEnv, out: &mut impl Write) -> anyhow::Result<()> {
    let spec = envs.spec().clone();
    // Stream u64::MAX is never an environment slot.
    let mut rng = env_rng(args.seed, u64::MAX);
    let mut actions = vec![0.0; envs.len() * spec.action_dim];
    let mut returns = Vec::with_capacity(args.episodes);
    let (mut steps, mut warnings) = (0u64, 0u64);
    let start = Instant::now();
    while returns.len() < args.episodes {
        simple_actions(args.policy, &spec, &mut rng, &mut actions);
        warnings += envs
            .step(&actions)?
            .iter()
            .map(|t| t.info.sim_warnings as u64)
            .sum::<u64>();
        steps += envs.len() as u64;
        for episode in envs.finished_episodes() {
            if returns.len() < args.episodes {
                writeln!(
                    out,
                    "episode {:>4}  return {:>10.3}  length {:>5}  {}",
                    returns.len(),
                    episode.episode_return,
                    episode.length,
                    if episode.terminated {
                        "terminated"
                    } else {
                        "truncated"
                    }
                )?;
                returns.push(episode.episode_return);
            }
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    let mean = returns.iter().sum::<f64>() / returns.len() as f64;
    let std =
        (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / returns.len() as f64).sqrt();
    writeln!(
        out,
        "{}: {} episodes, return {mean:.3} ± {std:.3}; {steps} steps in {seconds:.3} s = {:.0} steps/s \
         ({} envs, {} threads); MuJoCo warnings: {warnings}",
        spec.name,
        returns.len(),
        steps as f64 / seconds,
        envs.len(),
        envs.threads()
    )?;
    out.flush()?;
    Ok(())
}
