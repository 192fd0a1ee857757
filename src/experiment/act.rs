//! One forward pass of a trained run's policy on a given simulator state (`coordigraph act`): what the policy
//! would do there, e.g. to compare a state with its turned copy.

use std::path::Path;

use anyhow::{bail, Context};
use faer::{Mat, Par};
use serde::{Deserialize, Serialize};

use super::checkpoint::Checkpoint;
use super::config::TrainConfig;
use super::run_dir::RunDir;
use super::train::{restore, with_trainer, TrainerJob};
use crate::envs::EnvMaker;
use crate::policy::Policy;
use crate::ppo::Trainer;

/// A simulator state as `replay` and `act` read it: `{"qpos": [...], "qvel": [...]}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialState {
    pub qpos: Vec<f64>,
    pub qvel: Vec<f64>,
}

impl InitialState {
    /// Reads a state file.
    pub fn read(path: &Path) -> anyhow::Result<InitialState> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| {
            format!(
                "{} is not a {{\"qpos\": [...], \"qvel\": [...]}} object of numbers",
                path.display()
            )
        })
    }

    /// Checks that every entry is finite (lengths are the environment's to check).
    pub fn check_finite(&self) -> anyhow::Result<()> {
        for (name, values) in [("qpos", &self.qpos), ("qvel", &self.qvel)] {
            if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                bail!("{name}[{i}] is {v}: a state must be finite");
            }
        }
        Ok(())
    }
}

/// What the policy gives on one state: action means, log σ (both in action order) and the value estimate (in
/// the units of the rewards the critic was trained on, i.e. scaled when `norm_reward` is on).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActOutput {
    pub mean: Vec<f64>,
    pub log_std: Vec<f64>,
    pub value: f64,
}

/// Runs the policy of the run in `dir` (its newest valid checkpoint, or the file `checkpoint`) on `state`, with
/// the run's observation normaliser. `overrides` are `env.settings.KEY=VALUE` changes to the run's environment
/// (e.g. `env.settings.heading_deg=90`); they must keep the observation the policy reads.
pub fn act_on_state(
    dir: &Path,
    checkpoint: Option<&Path>,
    state: &InitialState,
    overrides: &[String],
) -> anyhow::Result<ActOutput> {
    state.check_finite()?;
    if let Some(arg) = overrides.iter().find(|o| !o.starts_with("env.settings.")) {
        bail!("--set {arg}: act changes environment settings only (env.settings.KEY=VALUE)");
    }
    let resume = RunDir::open_for_resume(dir)?;
    for warning in &resume.warnings {
        eprintln!("warning: {warning}");
    }
    let expected_hash = resume.config.config_hash();
    let (checkpoint, source) = match checkpoint {
        Some(path) => {
            let loaded = Checkpoint::load(path)
                .with_context(|| format!("cannot load checkpoint {}", path.display()))?;
            if loaded.header.config_hash != expected_hash {
                bail!(
                    "{} is not a checkpoint of the run in {} (its config hash is {}, the run's {expected_hash})",
                    path.display(),
                    dir.display(),
                    loaded.header.config_hash
                );
            }
            (loaded, path.to_path_buf())
        }
        None => match resume.checkpoint {
            Some(loaded) => (loaded.checkpoint, loaded.path),
            None => bail!("{} has no checkpoint yet", dir.display()),
        },
    };
    let value = serde_json::to_value(&resume.config).expect("a config serialises");
    let config = TrainConfig::from_value(value, overrides)?;
    with_trainer(
        &config,
        ActJob {
            checkpoint: &checkpoint,
            state,
        },
    )
    .with_context(|| format!("acting with the policy of {}", source.display()))
}

struct ActJob<'a> {
    checkpoint: &'a Checkpoint,
    state: &'a InitialState,
}

impl TrainerJob for ActJob<'_> {
    type Output = ActOutput;

    fn run<P: Policy>(
        self,
        mut trainer: Trainer<P>,
        maker: &EnvMaker,
    ) -> anyhow::Result<ActOutput> {
        restore(&mut trainer, self.checkpoint)?;
        let mut env = maker.build()?;
        let dim = env.spec().obs_dim;
        let mut obs = vec![0.0; dim];
        env.set_state(&self.state.qpos, &self.state.qvel, &mut obs)
            .context("the state does not fit the environment")?;
        let mut flat = vec![0.0f32; dim];
        trainer.state().obs_norm.normalize_into(&obs, &mut flat);
        let input = Mat::from_fn(1, dim, |_, j| flat[j]);
        let policy = trainer.policy();
        let mut workspace = policy.workspace(1);
        let out = policy.forward(trainer.params(), &mut workspace, input.as_ref(), Par::Seq);
        Ok(ActOutput {
            mean: first_row(out.mean),
            log_std: first_row(out.log_std),
            value: f64::from(out.value[(0, 0)]),
        })
    }
}

fn first_row(m: faer::MatRef<'_, f32>) -> Vec<f64> {
    (0..m.ncols()).map(|j| f64::from(m[(0, j)])).collect()
}
