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
    let mut names: Vec<String> = PAPER_ENVS.iter().map(|s| s.to_string()).collect();
    names.extend(args.centipedes.iter().map(|n| format!("centipede_{n}")));
    if !args.json {
        println!(
            "{:<16} {:>7} {:>7} {:>7}  model",
            "name", "obs", "action", "dt"
        );
    }
    for name in names {
        let env = make_env(&name, &serde_json::Value::Null)?;
        let spec = env.spec();
        if args.json {
            let line = serde_json::json!({
                "name": spec.name, "obs_dim": spec.obs_dim, "action_dim": spec.action_dim, "dt": spec.dt,
                "frame_skip": spec.frame_skip, "max_episode_steps": spec.max_episode_steps, "model": spec.model_source,
            });
            println!("{line}");
        } else {
            println!(
                "{:<16} {:>7} {:>7} {:>7.3}  {}",
                spec.name, spec.obs_dim, spec.action_dim, spec.dt, spec.model_source
            );
        }
    }
    Ok(())
}
