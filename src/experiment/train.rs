//! Training runs from a config: the loop that ties the PPO trainer to run directories, metrics, checkpoints,
//! evaluation and progress output. Used by `coordigraph train` and `coordigraph eval`.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{bail, Context};
use serde::{Deserialize, Serialize};

use super::checkpoint::Checkpoint;
use super::config::{EnvSection, TrainConfig};
use super::metrics::{keys, MetricRow, MetricsLogger};
use super::progress::{Progress, ProgressUpdate};
use super::run_dir::{BuildRecord, CommandRecord, LoadedCheckpoint, RunDir, RunLocation};
use crate::envs::direction::turned_settings;
use crate::envs::EnvMaker;
use crate::graph::{GraphObserver, Morphology};
use crate::policy::{CoordigraphPolicy, MlpPolicy, NervenetPolicy, Policy, PolicyConfig};
use crate::ppo::{EvalResult, IterationMetrics, PpoError, Trainer};

/// The result file of a finished run.
pub const SUMMARY_JSON: &str = "summary.json";

/// What a finished run reports (also written to `summary.json` in its directory).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    pub run_dir: PathBuf,
    pub env: String,
    pub policy: String,
    pub seed: u64,
    pub iterations: u64,
    pub global_step: u64,
    /// Mean return of the final evaluation episodes: the project's "average reward".
    pub final_return_mean: f64,
    pub final_return_std: f64,
    pub final_returns: Vec<f64>,
    /// Training throughput over this invocation (environment steps per wall-clock second).
    pub steps_per_second: f64,
}

/// Starts a run in `location` from `config`.
pub fn train_new(config: TrainConfig, location: &RunLocation) -> anyhow::Result<RunSummary> {
    if let Some(source) = &config.run.init_from {
        // Checked before the run directory is made, like every other config error.
        latest_checkpoint(source)
            .with_context(|| format!("run.init_from: {}", source.display()))?;
    }
    let threads = config.run.resolved_threads();
    let run_dir = RunDir::create(
        location,
        &config,
        &CommandRecord::current(),
        &BuildRecord::current(threads),
    )?;
    eprintln!("run directory: {}", run_dir.path().display());
    with_trainer(
        &config,
        Drive {
            config: &config,
            run_dir: &run_dir,
            checkpoint: None,
        },
    )
}

/// Continues the run in `dir` from its latest valid checkpoint (or from the start if it has none).
pub fn train_resume(dir: &Path) -> anyhow::Result<RunSummary> {
    let resume = RunDir::open_for_resume(dir)?;
    for warning in &resume.warnings {
        eprintln!("warning: {warning}");
    }
    let config = resume.config;
    let threads = config.run.resolved_threads();
    let from = resume
        .checkpoint
        .as_ref()
        .map(|c| c.checkpoint.header.iteration);
    resume.run_dir.record_resume(
        &CommandRecord::current(),
        &BuildRecord::current(threads),
        from,
    )?;
    match &resume.checkpoint {
        Some(loaded) => eprintln!("resuming {} from {}", dir.display(), loaded.path.display()),
        None => eprintln!(
            "resuming {}: no checkpoint yet, starting from iteration 0",
            dir.display()
        ),
    }
    let checkpoint = resume.checkpoint.map(|c| c.checkpoint);
    with_trainer(
        &config,
        Drive {
            config: &config,
            run_dir: &resume.run_dir,
            checkpoint: checkpoint.as_ref(),
        },
    )
}

/// Evaluates the latest checkpoint of the run in `dir`, with the normaliser it was trained with: on its own
/// environment, or zero-shot on `env` (another agent the policy fits, e.g. a CentipedeFour graph policy on
/// CentipedeTen, with that environment's default settings).
pub fn evaluate_run(
    dir: &Path,
    episodes: usize,
    deterministic: bool,
    env: Option<&str>,
) -> anyhow::Result<EvalResult> {
    evaluate_run_at(dir, episodes, deterministic, env, None)
}

/// [`evaluate_run`] at each heading of `headings_deg` (degrees from +x towards +y), the body turned alike: the
/// environment's settings get `direction: fixed`, `heading_deg`, `initial_yaw: match`, and keep the observation's
/// layout (see `envs::direction::turned_settings`). Every heading uses the same evaluation seeds, so its episodes
/// start from the same noise, turned. Only the 3D agents have headings.
pub fn evaluate_run_headings(
    dir: &Path,
    episodes: usize,
    deterministic: bool,
    env: Option<&str>,
    headings_deg: &[f64],
) -> anyhow::Result<Vec<(f64, EvalResult)>> {
    if headings_deg.is_empty() {
        bail!("--headings needs at least one heading");
    }
    headings_deg
        .iter()
        .map(|&heading| {
            evaluate_run_at(dir, episodes, deterministic, env, Some(heading))
                .map(|result| (heading, result))
                .with_context(|| format!("at heading {heading}°"))
        })
        .collect()
}

fn evaluate_run_at(
    dir: &Path,
    episodes: usize,
    deterministic: bool,
    env: Option<&str>,
    heading_deg: Option<f64>,
) -> anyhow::Result<EvalResult> {
    if episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let resume = RunDir::open_for_resume(dir)?;
    let Some(loaded) = resume.checkpoint else {
        bail!("{} has no checkpoint to evaluate", dir.display());
    };
    let mut config = resume.config;
    let transfer_to = env.filter(|&name| name != config.env.name);
    if let Some(name) = transfer_to {
        config.env = EnvSection {
            name: name.to_string(),
            settings: serde_json::Value::Object(Default::default()),
        };
    }
    if let Some(heading) = heading_deg {
        config.env.settings = turned_settings(&config.env.name, &config.env.settings, heading)?;
        config.validate().map_err(|message| {
            anyhow::anyhow!(
                "cannot evaluate {} at heading {heading}°: {message}",
                config.env.name
            )
        })?;
    }
    with_trainer(
        &config,
        EvaluateCheckpoint {
            checkpoint: &loaded.checkpoint,
            episodes,
            deterministic,
            transferred: transfer_to.is_some(),
        },
    )
    .with_context(|| match transfer_to {
        Some(name) => format!(
            "evaluating the policy of {} on {name}",
            loaded.path.display()
        ),
        None => format!("evaluating {}", loaded.path.display()),
    })
}

/// Work that needs a trainer for the configured policy. A trait rather than a closure because it is generic over
/// the policy type (training is statically dispatched per policy kind).
pub(super) trait TrainerJob {
    type Output;
    /// Runs with `trainer`; `maker` builds environments like the trainer's (observing what the policy reads).
    fn run<P: Policy>(self, trainer: Trainer<P>, maker: &EnvMaker) -> anyhow::Result<Self::Output>;
}

/// Builds the configured policy, its environments and a trainer, and runs `job` with them.
pub(super) fn with_trainer<J: TrainerJob>(
    config: &TrainConfig,
    job: J,
) -> anyhow::Result<J::Output> {
    let maker = EnvMaker::new(&config.env.name).with_overrides(config.env.settings.clone());
    let init_log_std = config.ppo.init_log_std;
    match &config.policy {
        PolicyConfig::Mlp(mlp) => {
            let spec = maker.build()?.spec().clone();
            let policy = MlpPolicy::new(mlp, spec.obs_dim, spec.action_dim, init_log_std)?;
            job.run(build_trainer(config, policy, maker.clone())?, &maker)
        }
        PolicyConfig::Nervenet(nervenet) => {
            let (morphology, maker) = observe_graph(maker)?;
            let policy = NervenetPolicy::new(nervenet, morphology, init_log_std)?;
            job.run(build_trainer(config, policy, maker.clone())?, &maker)
        }
        PolicyConfig::Coordigraph(coordigraph) => {
            let (morphology, maker) = observe_graph(maker)?;
            let policy = CoordigraphPolicy::new(coordigraph, morphology, init_log_std)?;
            job.run(build_trainer(config, policy, maker.clone())?, &maker)
        }
    }
}

/// The agent's morphology graph, and a maker whose environments observe its graph features (what graph
/// policies read instead of the flat observation).
fn observe_graph(maker: EnvMaker) -> anyhow::Result<(Arc<Morphology>, EnvMaker)> {
    let observer = GraphObserver::for_maker(&maker)
        .with_context(|| format!("cannot build the morphology graph of `{}`", maker.name))?;
    let morphology = observer.morphology().clone();
    Ok((morphology, maker.with_observer(Arc::new(observer))))
}

fn build_trainer<P: Policy>(
    config: &TrainConfig,
    policy: P,
    maker: EnvMaker,
) -> anyhow::Result<Trainer<P>> {
    Ok(Trainer::new(
        config.ppo.clone(),
        policy,
        maker,
        config.run.seed,
        config.run.resolved_threads(),
    )?)
}

/// `drive` as a [`TrainerJob`].
struct Drive<'a> {
    config: &'a TrainConfig,
    run_dir: &'a RunDir,
    checkpoint: Option<&'a Checkpoint>,
}

impl TrainerJob for Drive<'_> {
    type Output = RunSummary;
    fn run<P: Policy>(self, trainer: Trainer<P>, _: &EnvMaker) -> anyhow::Result<RunSummary> {
        drive(self.config, trainer, self.run_dir, self.checkpoint)
    }
}

/// Evaluation of a checkpoint as a [`TrainerJob`].
struct EvaluateCheckpoint<'a> {
    checkpoint: &'a Checkpoint,
    episodes: usize,
    deterministic: bool,
    /// On another environment than the checkpoint's: only the policy and its statistics are loaded.
    transferred: bool,
}

impl TrainerJob for EvaluateCheckpoint<'_> {
    type Output = EvalResult;
    fn run<P: Policy>(self, mut trainer: Trainer<P>, _: &EnvMaker) -> anyhow::Result<EvalResult> {
        if self.transferred {
            transfer(&mut trainer, self.checkpoint)?;
        } else {
            restore(&mut trainer, self.checkpoint)?;
        }
        Ok(trainer.evaluate(self.episodes, self.deterministic, u64::MAX)?)
    }
}

/// The newest valid checkpoint of the run in `dir` (warnings about skipped ones are printed).
fn latest_checkpoint(dir: &Path) -> anyhow::Result<LoadedCheckpoint> {
    let resume = RunDir::open_for_resume(dir)?;
    for warning in &resume.warnings {
        eprintln!("warning: {warning}");
    }
    resume
        .checkpoint
        .ok_or_else(|| anyhow::anyhow!("{} has no checkpoint yet", dir.display()))
}

fn transfer<P: Policy>(trainer: &mut Trainer<P>, checkpoint: &Checkpoint) -> anyhow::Result<()> {
    Ok(trainer.load_transfer(&|name| checkpoint.section(name).ok().map(<[u8]>::to_vec))?)
}

pub(super) fn restore<P: Policy>(
    trainer: &mut Trainer<P>,
    checkpoint: &Checkpoint,
) -> anyhow::Result<()> {
    trainer
        .load_sections(&|name| checkpoint.section(name).ok().map(<[u8]>::to_vec))
        .context("checkpoint does not fit this run's trainer")
}

fn metric_row(m: &IterationMetrics, eval: Option<&EvalResult>) -> MetricRow {
    let mut row = MetricRow::standard(m.iteration, m.global_step);
    for (name, value) in &m.values {
        row.set(name, value.is_finite().then_some(*value));
    }
    row.set(keys::EVAL_RETURN_MEAN, eval.map(EvalResult::mean));
    row.set(keys::EVAL_RETURN_STD, eval.map(EvalResult::std));
    row.set(keys::EVAL_EPISODES, eval.map(|e| e.returns.len() as f64));
    row
}

fn save<P: Policy>(
    config: &TrainConfig,
    run_dir: &RunDir,
    trainer: &Trainer<P>,
) -> anyhow::Result<()> {
    let state = trainer.state();
    let mut checkpoint = Checkpoint::new(state.iteration, state.global_step, config.config_hash());
    for (name, bytes) in trainer.save_sections()? {
        checkpoint.insert(name, bytes);
    }
    run_dir.save_checkpoint(&checkpoint)?;
    Ok(())
}

/// The training loop: iterate, log, evaluate, checkpoint; then the final evaluation and summary.
fn drive<P: Policy>(
    config: &TrainConfig,
    mut trainer: Trainer<P>,
    run_dir: &RunDir,
    checkpoint: Option<&Checkpoint>,
) -> anyhow::Result<RunSummary> {
    let run = &config.run;
    let metadata = run_dir.metadata()?;
    let mut logger = match checkpoint {
        Some(checkpoint) => {
            restore(&mut trainer, checkpoint)?;
            MetricsLogger::resume(run_dir.path(), checkpoint.header.iteration, &metadata)?
        }
        None => {
            if let Some(source) = &run.init_from {
                let loaded = latest_checkpoint(source)
                    .with_context(|| format!("run.init_from: {}", source.display()))?;
                transfer(&mut trainer, &loaded.checkpoint).with_context(|| {
                    format!(
                        "run.init_from: the policy of {} does not fit this run",
                        loaded.path.display()
                    )
                })?;
                eprintln!("starting from the policy of {}", loaded.path.display());
            }
            MetricsLogger::resume(run_dir.path(), 0, &metadata)?
        }
    };
    let total = trainer.total_iterations();
    let mut progress = Progress::new(total, config.ppo.total_steps, run.log_every);
    let start = std::time::Instant::now();
    let first_step = trainer.state().global_step;
    while !trainer.finished() {
        let metrics = match trainer.iteration() {
            Ok(metrics) => metrics,
            Err(error @ PpoError::NonFinite { .. }) => {
                return Err(anyhow::Error::new(error).context(format!(
                    "training stopped; the last good checkpoint in {} is kept",
                    run_dir.checkpoints_dir().display()
                )))
            }
            Err(error) => return Err(error.into()),
        };
        let iteration = metrics.iteration;
        let eval = if run.eval_every > 0 && iteration % run.eval_every == 0 {
            Some(trainer.evaluate(run.eval_episodes, run.deterministic_eval, iteration)?)
        } else {
            None
        };
        logger.log(&metric_row(&metrics, eval.as_ref()))?;
        let finite = |key: &str| metrics.get(key).filter(|v| v.is_finite());
        progress.update(&ProgressUpdate {
            iteration,
            global_step: metrics.global_step,
            episodic_return: finite(keys::EPISODIC_RETURN),
            episodic_length: finite(keys::EPISODIC_LENGTH),
            steps_per_second: metrics.get(keys::STEPS_PER_SECOND).unwrap_or(0.0),
            learning_rate: metrics.get(keys::LEARNING_RATE).unwrap_or(0.0),
            approx_kl: finite(keys::APPROX_KL),
        });
        if let Some(eval) = &eval {
            progress.println(&format!(
                "eval at iteration {iteration}: return {:.1} ± {:.1} over {} episodes",
                eval.mean(),
                eval.std(),
                eval.returns.len()
            ));
        }
        let last = trainer.finished();
        if last || (run.checkpoint_every > 0 && iteration % run.checkpoint_every == 0) {
            save(config, run_dir, &trainer)?;
        }
    }
    progress.finish();
    logger.finish()?;
    let seconds = start.elapsed().as_secs_f64();
    let steps = trainer.state().global_step - first_step;
    let episodes = run.final_eval_episodes.max(1);
    let final_eval = trainer.evaluate(episodes, run.deterministic_eval, u64::MAX)?;
    let summary = RunSummary {
        run_dir: run_dir.path().to_path_buf(),
        env: config.env.name.clone(),
        policy: config.policy.kind().to_string(),
        seed: run.seed,
        iterations: trainer.state().iteration,
        global_step: trainer.state().global_step,
        final_return_mean: final_eval.mean(),
        final_return_std: final_eval.std(),
        final_returns: final_eval.returns,
        steps_per_second: if seconds > 0.0 {
            steps as f64 / seconds
        } else {
            0.0
        },
    };
    let path = run_dir.path().join(SUMMARY_JSON);
    let text = serde_json::to_string_pretty(&summary).expect("a summary serialises");
    std::fs::write(&path, text + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(summary)
}

/// Training throughput next to the raw environment rate, measured in one run (`coordigraph bench train`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainingSpeed {
    /// Environment steps per second of the same vectorised environment under random actions.
    pub env_steps_per_second: f64,
    /// Environment steps per second of PPO training (rollouts and updates).
    pub train_steps_per_second: f64,
    /// Share of training time spent collecting rollouts.
    pub collect_fraction: f64,
}

/// Times `iterations` PPO iterations of `config` and the same number of random-action environment steps.
pub fn time_training(config: &TrainConfig, iterations: u64) -> anyhow::Result<TrainingSpeed> {
    let steps = iterations * config.ppo.batch_size() as u64;
    let maker = EnvMaker::new(&config.env.name).with_overrides(config.env.settings.clone());
    let threads = config.run.resolved_threads();
    let mut envs = crate::envs::VecEnv::new(&maker, config.ppo.num_envs, config.run.seed, threads)?;
    let spec = envs.spec().clone();
    let mut rng = crate::envs::env_rng(config.run.seed, u64::MAX);
    let mut actions = vec![0.0; envs.len() * spec.action_dim];
    let start = std::time::Instant::now();
    for _ in 0..steps / envs.len() as u64 {
        spec.random_actions(&mut rng, &mut actions);
        envs.step(&actions)?;
    }
    let env_steps_per_second = steps as f64 / start.elapsed().as_secs_f64();
    with_trainer(
        config,
        TimeIterations {
            iterations,
            steps,
            env_steps_per_second,
        },
    )
}

/// The training half of [`time_training`] as a [`TrainerJob`].
struct TimeIterations {
    iterations: u64,
    steps: u64,
    env_steps_per_second: f64,
}

impl TrainerJob for TimeIterations {
    type Output = TrainingSpeed;
    fn run<P: Policy>(
        self,
        mut trainer: Trainer<P>,
        _: &EnvMaker,
    ) -> anyhow::Result<TrainingSpeed> {
        let (mut collect, start) = (0.0, std::time::Instant::now());
        for _ in 0..self.iterations {
            collect += trainer.iteration()?.get("collect_seconds").unwrap_or(0.0);
        }
        let seconds = start.elapsed().as_secs_f64();
        Ok(TrainingSpeed {
            env_steps_per_second: self.env_steps_per_second,
            train_steps_per_second: self.steps as f64 / seconds,
            collect_fraction: collect / seconds,
        })
    }
}
