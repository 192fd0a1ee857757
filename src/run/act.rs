//! One forward pass of a trained run's policy on a given simulator state (`coordigraph act`): what the policy
//! would do there, e.g. to compare a state with its turned copy.

use std::path::Path;

use anyhow::{bail, Context};
use faer::{Mat, Par};
use serde::{Deserialize, Serialize};

use super::config::{EnvSection, TrainConfig};
use super::train::{with_trainer, RunPolicy, TrainerJob};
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
    let mut policy = RunPolicy::open(dir, checkpoint, None, "act with")?;
    let value = serde_json::to_value(&policy.config).expect("a config serialises");
    let trained = policy.config.env.clone();
    policy.config = TrainConfig::from_value(value, overrides)?;
    let inputs = |env: &EnvSection| -> anyhow::Result<usize> {
        let maker = EnvMaker::new(&env.name).with_overrides(env.settings.clone());
        Ok(maker.build()?.spec().obs_dim)
    };
    // Without overrides the environment is the trained one: no need to build it twice more.
    if !overrides.is_empty() {
        let (before, after) = (inputs(&trained)?, inputs(&policy.config.env)?);
        if before != after {
            bail!(
            "{}: the observation changes from the {before} inputs the policy was trained on to {after}; act \
             takes settings that keep the policy's inputs (e.g. heading_deg)",
                overrides.join(" ")
            );
        }
    }
    with_trainer(
        &policy.config,
        ActJob {
            policy: &policy,
            state,
        },
    )
    .with_context(|| policy.describe("acting with"))
}

struct ActJob<'a> {
    policy: &'a RunPolicy,
    state: &'a InitialState,
}

impl TrainerJob for ActJob<'_> {
    type Output = ActOutput;

    fn run<P: Policy>(
        self,
        mut trainer: Trainer<P>,
        maker: &EnvMaker,
    ) -> anyhow::Result<ActOutput> {
        self.policy.load_into(&mut trainer)?;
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
