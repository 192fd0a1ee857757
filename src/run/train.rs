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
use super::run_dir::{BuildRecord, CommandRecord, LoadedCheckpoint, Resume, RunDir, RunLocation};
use super::run_lock::RunLock;
use crate::envs::direction::turned_settings;
use crate::envs::EnvMaker;
use crate::graph::{GraphObserver, Morphology};
use crate::policy::{CoordigraphPolicy, MlpPolicy, NervenetPolicy, Policy, PolicyConfig};
use crate::ppo::{EvalResult, IterationMetrics, PpoError, Trainer};

/// The evaluation index of `coordigraph eval` (and of a run's final evaluation): which episodes it draws.
pub(super) const EVAL_INDEX: u64 = u64::MAX;

pub use super::run_dir::SUMMARY_JSON;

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

/// Reads one run directory's `summary.json` (a finished run's, or an archived record's).
pub fn load_summary(dir: &Path) -> anyhow::Result<RunSummary> {
    let path = dir.join(SUMMARY_JSON);
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "{} has no finished run ({} missing)",
            dir.display(),
            path.display()
        )
    })?;
    let mut summary: RunSummary = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a run summary", path.display()))?;
    // Where it was read from, not where it was trained: an archived record names its own directory.
    summary.run_dir = dir.to_path_buf();
    Ok(summary)
}

/// Starts a run in `location` from `config`. The run directory stays locked until training ends.
pub fn train_new(config: TrainConfig, location: &RunLocation) -> anyhow::Result<RunSummary> {
    check_init_from(&config)?;
    let threads = config.run.resolved_threads();
    let run_dir = RunDir::create(
        location,
        &config,
        &CommandRecord::current(),
        &BuildRecord::current(threads),
    )?;
    train_created(config, run_dir)
}

/// [`train_new`] in the directory `lock` holds.
pub fn train_new_locked(config: TrainConfig, lock: RunLock) -> anyhow::Result<RunSummary> {
    check_init_from(&config)?;
    let threads = config.run.resolved_threads();
    let run_dir = RunDir::create_locked(
        lock,
        &config,
        &CommandRecord::current(),
        &BuildRecord::current(threads),
    )?;
    train_created(config, run_dir)
}

/// `run.init_from` must name a run with a checkpoint; checked before the run directory is made, like every
/// other config error.
fn check_init_from(config: &TrainConfig) -> anyhow::Result<()> {
    if let Some(source) = &config.run.init_from {
        latest_checkpoint(source)
            .with_context(|| format!("run.init_from: {}", source.display()))?;
    }
    Ok(())
}

fn train_created(config: TrainConfig, run_dir: RunDir) -> anyhow::Result<RunSummary> {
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

/// Continues the run in `dir` from its latest valid checkpoint (or from the start if it has none). Refused at
/// once while another process trains it; the run directory stays locked until training ends.
pub fn train_resume(dir: &Path) -> anyhow::Result<RunSummary> {
    resume_run(RunDir::open_for_resume(dir)?)
}

/// [`train_resume`] of the directory `lock` holds.
pub fn train_resume_locked(lock: RunLock) -> anyhow::Result<RunSummary> {
    resume_run(RunDir::resume_locked(lock)?)
}

fn resume_run(resume: Resume) -> anyhow::Result<RunSummary> {
    let dir = resume.run_dir.path().to_path_buf();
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
    check_headings(headings_deg)?;
    headings_deg
        .iter()
        .map(|&heading| {
            evaluate_run_at(dir, episodes, deterministic, env, Some(heading))
                .map(|result| (heading, result))
        })
        .collect()
}

/// A headings list names at least one heading, each a finite number of degrees and each once: two that are the
/// same direction (0 and 360, or 90 and -270) would evaluate the same task twice.
fn check_headings(headings_deg: &[f64]) -> anyhow::Result<()> {
    if headings_deg.is_empty() {
        bail!("--headings needs at least one heading");
    }
    for (i, &heading) in headings_deg.iter().enumerate() {
        if !heading.is_finite() {
            bail!("--headings: {heading} is not a finite number of degrees");
        }
        if let Some(&earlier) = headings_deg[..i]
            .iter()
            .find(|&&earlier| (earlier - heading).rem_euclid(360.0) == 0.0)
        {
            bail!("--headings lists {earlier}° and {heading}°, the same direction: list each heading once");
        }
    }
    Ok(())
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
    let mut policy = RunPolicy::open(dir, None, env, "evaluate")?;
    if let Some(heading) = heading_deg {
        let config = &mut policy.config;
        config.env.settings = turned_settings(&config.env.name, &config.env.settings, heading)
            .with_context(|| format!("cannot evaluate at heading {heading}°"))?;
        config.validate().map_err(|message| {
            anyhow::anyhow!(
                "cannot evaluate {} at heading {heading}°: {message}",
                config.env.name
            )
        })?;
    }
    with_trainer(
        &policy.config,
        EvaluateCheckpoint {
            policy: &policy,
            episodes,
            deterministic,
        },
    )
    .with_context(|| policy.describe("evaluating"))
}

/// A run's trained policy, ready to be put into a trainer: the run's config (with the environment replaced for a
/// zero-shot transfer) and the checkpoint to load.
pub(super) struct RunPolicy {
    pub config: TrainConfig,
    pub checkpoint: LoadedCheckpoint,
    /// The other environment the policy is transferred to, if any.
    pub transferred_to: Option<String>,
}

impl RunPolicy {
    /// Opens the run in `dir` and its latest valid checkpoint, or `checkpoint` (a checkpoint file of this run's
    /// config). `verb` says what the caller wants to do with it, for the error when there is no checkpoint.
    pub fn open(
        dir: &Path,
        checkpoint: Option<&Path>,
        env: Option<&str>,
        verb: &str,
    ) -> anyhow::Result<RunPolicy> {
        let resume = RunDir::inspect(dir)?;
        let mut config = resume.config;
        let checkpoint = match checkpoint {
            Some(path) => {
                let loaded = Checkpoint::load(path)
                    .with_context(|| format!("cannot load checkpoint {}", path.display()))?;
                let expected = config.config_hash();
                if loaded.header.config_hash != expected {
                    bail!(
                        "checkpoint {} was not written by the config of {} (its config hash is {}, the run's {})",
                        path.display(),
                        dir.display(),
                        loaded.header.config_hash,
                        expected
                    );
                }
                LoadedCheckpoint {
                    path: path.to_path_buf(),
                    checkpoint: loaded,
                }
            }
            None => resume.checkpoint.ok_or_else(|| {
                anyhow::anyhow!(
                    "{} has no checkpoint to {verb}: the run has not saved one yet",
                    dir.display()
                )
            })?,
        };
        let transferred_to = env
            .filter(|&name| name != config.env.name)
            .map(str::to_string);
        if let Some(name) = &transferred_to {
            config.env = EnvSection {
                name: name.clone(),
                settings: serde_json::Value::Object(Default::default()),
            };
        }
        Ok(RunPolicy {
            config,
            checkpoint,
            transferred_to,
        })
    }

    /// Context for errors: "<doing> <checkpoint>" or "<doing> the policy of <checkpoint> on <env>".
    pub fn describe(&self, doing: &str) -> String {
        match &self.transferred_to {
            Some(name) => format!(
                "{doing} the policy of {} on {name}",
                self.checkpoint.path.display()
            ),
            None => format!("{doing} {}", self.checkpoint.path.display()),
        }
    }

    /// Loads the policy (and, on its own environment, the trainer state) into `trainer`.
    pub fn load_into<P: Policy>(&self, trainer: &mut Trainer<P>) -> anyhow::Result<()> {
        if self.transferred_to.is_some() {
            transfer(trainer, &self.checkpoint.checkpoint)
        } else {
            restore(trainer, &self.checkpoint.checkpoint)
        }
    }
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
    policy: &'a RunPolicy,
    episodes: usize,
    deterministic: bool,
}

impl TrainerJob for EvaluateCheckpoint<'_> {
    type Output = EvalResult;
    fn run<P: Policy>(self, mut trainer: Trainer<P>, _: &EnvMaker) -> anyhow::Result<EvalResult> {
        self.policy.load_into(&mut trainer)?;
        Ok(trainer.evaluate(self.episodes, self.deterministic, EVAL_INDEX)?)
    }
}

/// The newest valid checkpoint of the run in `dir` (warnings about skipped ones are printed).
fn latest_checkpoint(dir: &Path) -> anyhow::Result<LoadedCheckpoint> {
    let resume = RunDir::inspect(dir)?;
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
    for (name, value) in &m.diagnostics {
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
    let final_eval = trainer.evaluate(episodes, run.deterministic_eval, EVAL_INDEX)?;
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
    run_dir.write_summary(&summary)?;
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
