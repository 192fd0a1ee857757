use std::time::Instant;

use anyhow::{bail, Context};
use clap::{Args, Subcommand};

mod flops;

use super::python_bench::PythonArgs;
use super::rollout::{simple_actions, SimplePolicy};
use crate::envs::{env_rng, EnvMaker, VecEnv};
use crate::policy::{ActivationName, PolicyConfig};
use crate::sim::time_raw_steps;

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Environment stepping against the raw `mj_step` rate of the same model, on 1 and 2 threads.
    Env(EnvBenchArgs),
    /// PPO training throughput against the raw environment step rate of the same setup, in one run.
    Train(TrainBenchArgs),
    /// One training step (forward, backward, Adam) of our NerveNet and CoordiGraph against the same two networks
    /// in PyTorch, in one run.
    Policy(super::bench_policy::PolicyBenchArgs),
    /// The FLOP account of one CoordiGraph training step: time per part beside its operations and the GEMM
    /// rate at its shape, and the sgemm ceiling, in one run.
    Flops(flops::FlopsBenchArgs),
}

#[derive(Debug, Args)]
pub struct TrainBenchArgs {
    /// Training config to time (its policy, PPO settings and thread count); the default is the MLP, which
    /// `--compare-sb3` needs.
    #[arg(long, default_value = "configs/mlp/hopper.json")]
    config: std::path::PathBuf,
    /// Config overrides, as for `coordigraph train`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
    /// PPO iterations to time.
    #[arg(long, default_value_t = 20)]
    iterations: u64,
    /// Then time Stable-Baselines3's PPO on the gymnasium twin of the env for the same number of steps, same
    /// threads and network (scripts/bench/python/sb3_ppo_bench.py), and print the ratio.
    #[arg(long)]
    compare_sb3: bool,
    #[command(flatten)]
    python: PythonArgs,
}

/// The gymnasium id of the v4 environment our env reproduces (Stable-Baselines3 trains on it).
fn gymnasium_id(env: &str) -> Option<&'static str> {
    Some(match env {
        "hopper" => "Hopper-v4",
        "walker2d" => "Walker2d-v4",
        "half_cheetah" => "HalfCheetah-v4",
        "humanoid" => "Humanoid-v4",
        _ => return None,
    })
}

/// Checks that SB3 can run the config's setup, and gives its arguments (env, network, steps, threads, seed).
fn sb3_arguments(config: &crate::run::TrainConfig, steps: u64) -> anyhow::Result<Vec<String>> {
    let env = gymnasium_id(&config.env.name).with_context(|| {
        format!(
            "--compare-sb3: env `{}` has no gymnasium twin (allowed: hopper, walker2d, half_cheetah, humanoid)",
            config.env.name
        )
    })?;
    let PolicyConfig::Mlp(mlp) = &config.policy else {
        bail!(
            "--compare-sb3 compares the MLP policy (SB3's MlpPolicy); the config's policy.kind is `{}`",
            config.policy.kind()
        );
    };
    let widths = |w: &[usize]| w.iter().map(usize::to_string).collect::<Vec<_>>().join(",");
    let activation = match mlp.activation {
        ActivationName::Tanh => "tanh",
        ActivationName::Relu => "relu",
        ActivationName::Elu => "elu",
    };
    Ok([
        ("--env", env.to_string()),
        ("--actor-hidden", widths(&mlp.actor_hidden)),
        ("--critic-hidden", widths(&mlp.critic_hidden)),
        ("--activation", activation.to_string()),
        ("--steps", steps.to_string()),
        ("--threads", config.run.resolved_threads().to_string()),
        ("--seed", config.run.seed.to_string()),
    ]
    .into_iter()
    .flat_map(|(flag, value)| [flag.to_string(), value])
    .collect())
}

fn bench_train(args: TrainBenchArgs) -> anyhow::Result<()> {
    let config = crate::run::TrainConfig::from_file(&args.config, &args.overrides)?;
    // Checked before the (long) timing of ours, so a setup error shows at once.
    let steps = args.iterations * config.ppo.batch_size() as u64;
    let sb3 = if args.compare_sb3 {
        Some((
            args.python.script("sb3_ppo_bench.py")?,
            sb3_arguments(&config, steps)?,
        ))
    } else {
        None
    };
    let speed = crate::run::train::time_training(&config, args.iterations)?;
    println!(
        "{} {} ({} threads, {} envs × {} steps, {} iterations): env {:.0} steps/s (random actions), \
         training {:.0} steps/s = {:.3} of the env rate; {:.0}% of training time collecting rollouts",
        config.env.name,
        config.policy.kind(),
        config.run.resolved_threads(),
        config.ppo.num_envs,
        config.ppo.num_steps,
        args.iterations,
        speed.env_steps_per_second,
        speed.train_steps_per_second,
        speed.train_steps_per_second / speed.env_steps_per_second,
        100.0 * speed.collect_fraction
    );
    if let Some((script, sb3_args)) = sb3 {
        let sb3 = script.run_json(&sb3_args, None)?;
        let sb3_rate = sb3.number("steps_per_second")?;
        println!(
            "{} on {} ({} threads, {} env × {} steps, minibatch {}, {} epochs, torch {}, MuJoCo library {}): \
             training {:.0} steps/s over {} steps; {:.0}% of training time collecting rollouts",
            sb3.label("implementation"),
            sb3.label("env"),
            sb3.label("threads"),
            sb3.label("n_envs"),
            sb3.label("n_steps"),
            sb3.label("batch_size"),
            sb3.label("n_epochs"),
            sb3.label("torch"),
            sb3.label("mujoco_libraries"),
            sb3_rate,
            sb3.label("steps"),
            100.0 * sb3.number("collect_fraction")?
        );
        println!(
            "training speed ours / Stable-Baselines3 = {:.2}",
            speed.train_steps_per_second / sb3_rate
        );
    }
    Ok(())
}

#[derive(Debug, Args)]
pub struct EnvBenchArgs {
    /// Environments to time.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "hopper,half_cheetah,centipede_four"
    )]
    envs: Vec<String>,
    /// Environment steps per measurement.
    #[arg(long, default_value_t = 20_000)]
    steps: usize,
    /// Environments in the vectorised measurements.
    #[arg(long, default_value_t = 16)]
    parallel_envs: usize,
    /// Repetitions; the best of them is reported (the least disturbed by the rest of the machine).
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// Environment steps per second of `envs` stepped with random actions for about `steps` steps in total.
fn vec_rate(envs: &mut VecEnv, steps: usize, seed: u64) -> anyhow::Result<(f64, f64)> {
    let spec = envs.spec().clone();
    let mut rng = env_rng(seed, u64::MAX);
    let mut actions = vec![0.0; envs.len() * spec.action_dim];
    let rounds = steps.div_ceil(envs.len());
    let (mut episodes, mut episode_steps) = (0usize, 0usize);
    let start = Instant::now();
    for _ in 0..rounds {
        simple_actions(SimplePolicy::Random, &spec, &mut rng, &mut actions);
        envs.step(&actions)?;
        for episode in envs.finished_episodes() {
            episodes += 1;
            episode_steps += episode.length;
        }
    }
    let rate = (rounds * envs.len()) as f64 / start.elapsed().as_secs_f64();
    let mean_length = if episodes == 0 {
        rounds as f64
    } else {
        episode_steps as f64 / episodes as f64
    };
    Ok((rate, mean_length))
}

fn best_of<T>(
    repeats: usize,
    mut measure: impl FnMut() -> anyhow::Result<(f64, T)>,
) -> anyhow::Result<(f64, T)> {
    let mut best = measure()?;
    for _ in 1..repeats {
        let next = measure()?;
        if next.0 > best.0 {
            best = next;
        }
    }
    Ok(best)
}

pub fn run(command: BenchCommand) -> anyhow::Result<()> {
    let args = match command {
        BenchCommand::Env(args) => args,
        BenchCommand::Train(args) => return bench_train(args),
        BenchCommand::Policy(args) => return super::bench_policy::run(args),
        BenchCommand::Flops(args) => return flops::run(args),
    };
    println!(
        "{:<15} {:>11} {:>11} {:>7} {:>12} {:>12} {:>7}",
        "env", "raw/skip/s", "env 1t/s", "ratio", "vec 1t/s", "vec 2t/s", "2t/1t"
    );
    for name in &args.envs {
        let maker = EnvMaker::new(name);
        let mut single = VecEnv::new(&maker, 1, args.seed, 1)?;
        let spec = single.spec().clone();
        let (env_rate, mean_length) = best_of(args.repeats, || {
            vec_rate(&mut single, args.steps, args.seed)
        })?;
        let data = single.env(0).data();
        let model = data.model().clone();
        // A state the environment's reset produced: the raw loop starts its "episodes" there.
        let (qpos, qvel) = (data.qpos().to_vec(), data.qvel().to_vec());
        // The raw loop resets as often as the random policy's episodes end, so both visit similar states.
        let reset_every = (mean_length.round() as usize).max(1) * spec.frame_skip;
        let (raw_rate, ()) = best_of(args.repeats, || {
            let raw_steps = args.steps * spec.frame_skip;
            let elapsed = time_raw_steps(
                &model,
                (&qpos, &qvel),
                raw_steps,
                spec.frame_skip,
                reset_every,
                args.seed,
            )?;
            Ok((raw_steps as f64 / elapsed.as_secs_f64(), ()))
        })?;
        let raw_env_rate = raw_rate / spec.frame_skip as f64;
        let mut one = VecEnv::new(&maker, args.parallel_envs, args.seed, 1)?;
        let (one_rate, _) = best_of(args.repeats, || vec_rate(&mut one, args.steps, args.seed))?;
        let mut two = VecEnv::new(&maker, args.parallel_envs, args.seed, 2)?;
        let (two_rate, _) = best_of(args.repeats, || vec_rate(&mut two, args.steps, args.seed))?;
        println!(
            "{:<15} {:>11.0} {:>11.0} {:>7.3} {:>12.0} {:>12.0} {:>7.3}",
            name,
            raw_env_rate,
            env_rate,
            env_rate / raw_env_rate,
            one_rate,
            two_rate,
            two_rate / one_rate
        );
    }
    println!(
        "raw/skip/s: mj_step calls per second / frame_skip (same model, random controls, resets every mean episode \
         length); ratio = env 1t / raw; vec: {} envs; best of {} runs of {} steps",
        args.parallel_envs, args.repeats, args.steps
    );
    Ok(())
}
