use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;

use crate::envs::make_env;
use crate::experiment::InitialState;
use anyhow::{bail, Context};
use clap::Args;

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// Environment name (see `coordigraph envs`).
    #[arg(long)]
    env: String,
    /// JSON file `{"qpos": [...], "qvel": [...]}` with the initial state.
    #[arg(long)]
    init: PathBuf,
    /// File with one JSON array of actions per line.
    #[arg(long)]
    actions: PathBuf,
    /// Environment settings as a JSON object, e.g. '{"contact_cost_weight": 5e-7}'.
    #[arg(long)]
    env_config: Option<String>,
}

pub fn run(args: ReplayArgs) -> anyhow::Result<()> {
    let mut env = make_env(
        &args.env,
        &super::parse_env_config(args.env_config.as_deref())?,
    )?;
    let init = InitialState::read(&args.init)?;
    let actions = std::fs::File::open(&args.actions)
        .with_context(|| format!("cannot read {}", args.actions.display()))?;
    let mut obs = vec![0.0; env.spec().obs_dim];
    env.set_state(&init.qpos, &init.qvel, &mut obs)
        .with_context(|| format!("initial state from {}", args.init.display()))?;
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    for (number, line) in BufReader::new(actions).lines().enumerate() {
        let line = line.with_context(|| format!("cannot read {}", args.actions.display()))?;
        if line.trim().is_empty() {
            continue;
        }
        let action: Vec<f64> = serde_json::from_str(&line).with_context(|| {
            format!(
                "{} line {}: not a JSON array of numbers",
                args.actions.display(),
                number + 1
            )
        })?;
        let t = env
            .step(&action, &mut obs)
            .with_context(|| format!("{} line {}", args.actions.display(), number + 1))?;
        let record = serde_json::json!({
            "obs": obs, "reward": t.reward, "terminated": t.terminated, "truncated": t.truncated,
        });
        if writeln!(out, "{record}").is_err() {
            bail!("stdout closed");
        }
    }
    Ok(())
}
