use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use crate::envs::make_env;
use crate::run::InitialState;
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

/// The actions of a trajectory file, one JSON array per line (blank lines skipped), with their line numbers.
pub(super) fn read_actions(
    path: &Path,
) -> anyhow::Result<impl Iterator<Item = anyhow::Result<(usize, Vec<f64>)>> + '_> {
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    Ok(BufReader::new(file)
        .lines()
        .enumerate()
        .filter_map(move |(index, line)| {
            let number = index + 1;
            let line = match line {
                Ok(line) => line,
                Err(error) => {
                    return Some(Err(anyhow::Error::new(error)
                        .context(format!("cannot read {}", path.display()))))
                }
            };
            if line.trim().is_empty() {
                return None;
            }
            Some(
                serde_json::from_str::<Vec<f64>>(&line)
                    .with_context(|| {
                        format!(
                            "{} line {number}: not a JSON array of numbers",
                            path.display()
                        )
                    })
                    .map(|action| (number, action)),
            )
        }))
}

pub fn run(args: ReplayArgs) -> anyhow::Result<()> {
    let mut env = make_env(
        &args.env,
        &super::parse_env_config(args.env_config.as_deref())?,
    )?;
    let init = InitialState::read(&args.init)?;
    let actions = read_actions(&args.actions)?;
    let mut obs = vec![0.0; env.spec().obs_dim];
    env.set_state(&init.qpos, &init.qvel, &mut obs)
        .with_context(|| format!("initial state from {}", args.init.display()))?;
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    for action in actions {
        let (number, action) = action?;
        let t = env
            .step(&action, &mut obs)
            .with_context(|| format!("{} line {number}", args.actions.display()))?;
        let record = serde_json::json!({
            "obs": obs, "reward": t.reward, "terminated": t.terminated, "truncated": t.truncated,
        });
        if writeln!(out, "{record}").is_err() {
            bail!("stdout closed");
        }
    }
    Ok(())
}
