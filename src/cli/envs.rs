use std::io::{self, Write};

use clap::Args;

use crate::envs::{make_env, PAPER_ENVS};

#[derive(Debug, Args)]
pub struct EnvsArgs {
    /// Also list these generated Centipedes (leg counts), e.g. `--centipedes 8,12`.
    #[arg(long, value_delimiter = ',')]
    centipedes: Vec<usize>,
    /// Print JSON lines instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(args: EnvsArgs) -> anyhow::Result<()> {
    let stdout = io::stdout();
    let mut out = stdout.lock();
    stdout_closed_is_success(list(&args, &mut out))
}

fn list(args: &EnvsArgs, out: &mut impl Write) -> anyhow::Result<()> {
    let mut names: Vec<String> = PAPER_ENVS.iter().map(|s| s.to_string()).collect();
    names.extend(args.centipedes.iter().map(|n| format!("centipede_{n}")));
    if !args.json {
        writeln!(
            out,
            "{:<16} {:>7} {:>7} {:>7}  model",
            "name", "obs", "action", "dt"
        )?;
    }
    for name in names {
        let env = make_env(&name, &serde_json::Value::Null)?;
        let spec = env.spec();
        if args.json {
            let line = serde_json::json!({
                "name": spec.name, "obs_dim": spec.obs_dim, "action_dim": spec.action_dim, "dt": spec.dt,
                "frame_skip": spec.frame_skip, "max_episode_steps": spec.max_episode_steps, "model": spec.model_source,
            });
            writeln!(out, "{line}")?;
        } else {
            writeln!(
                out,
                "{:<16} {:>7} {:>7} {:>7.3}  {}",
                spec.name, spec.obs_dim, spec.action_dim, spec.dt, spec.model_source
            )?;
        }
    }
    out.flush()?;
    Ok(())
}

/// Treats a closed stdout (`coordigraph envs --json | head -2`) as the reader having seen enough, not as a failure.
///
/// Rust ignores SIGPIPE, so a write to a closed pipe returns `BrokenPipe` (and `println!` would panic on it). Only
/// an `io::Error` returned as such — a write to stdout with `?` — counts; errors of the crate's own types that
/// carry an I/O cause (a model file that cannot be read) are left alone.
pub(super) fn stdout_closed_is_success(result: anyhow::Result<()>) -> anyhow::Result<()> {
    match result {
        Err(error)
            if error
                .downcast_ref::<io::Error>()
                .is_some_and(|e| e.kind() == io::ErrorKind::BrokenPipe) =>
        {
            Ok(())
        }
        other => other,
    }
}
