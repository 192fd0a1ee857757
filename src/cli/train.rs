use std::path::PathBuf;

use clap::Args;

use crate::run::{
    act_on_state, evaluate_run, evaluate_run_headings, train_new, train_resume, HeadingsRecord,
    InitialState, RunLocation, RunSummary, TrainConfig,
};

#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("source").required(true).args(["config", "resume"])))]
pub struct TrainArgs {
    /// Training config (JSON), e.g. configs/default.json.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override a config key, e.g. `--set ppo.total_steps=200000` (value parsed as JSON, else a string).
    #[arg(long = "set", value_name = "KEY=VALUE", requires = "config")]
    overrides: Vec<String>,
    /// Run directory to create (default: runs/<name>-<env>-<policy>-s<seed>-<time>).
    #[arg(long, requires = "config")]
    out: Option<PathBuf>,
    /// Continue the run in this directory from its latest checkpoint.
    #[arg(long, conflicts_with_all = ["config", "overrides", "out"])]
    resume: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Run directory (its latest checkpoint and saved normaliser are used).
    #[arg(long)]
    run: PathBuf,
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Act with the mean of the policy instead of sampling.
    #[arg(long)]
    deterministic: bool,
    /// Evaluate zero-shot on this environment instead of the run's own (a graph policy on another agent of its
    /// family, e.g. a CentipedeFour run on `centipede_ten`); its default settings are used.
    #[arg(long)]
    env: Option<String>,
    /// Evaluate at each of these headings (degrees from +x towards +y, comma-separated), the body turned alike,
    /// and print the return per heading (3D agents: humanoid, centipede_*).
    #[arg(
        long,
        value_delimiter = ',',
        allow_negative_numbers = true,
        value_name = "DEG,..."
    )]
    headings: Option<Vec<f64>>,
    /// With --headings: also write the returns per heading to the run's headings.json (replacing an earlier one),
    /// which `archive` keeps in the record and `table --headings` reads.
    #[arg(long, requires = "headings")]
    save: bool,
}

#[derive(Debug, Args)]
pub struct ActArgs {
    /// Run directory (its config and normaliser; its newest valid checkpoint unless --checkpoint).
    #[arg(long)]
    run: PathBuf,
    /// JSON file `{"qpos": [...], "qvel": [...]}` with the state to act on (as `replay` reads).
    #[arg(long)]
    init: PathBuf,
    /// Use this checkpoint file of the run instead of the newest.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Change an environment setting, e.g. `--set env.settings.heading_deg=90` (value parsed as JSON).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
}

fn print_summary(summary: &RunSummary) {
    println!(
        "{} {} seed {}: {} iterations, {} steps, final return {:.1} ± {:.1} over {} episodes, {:.0} steps/s",
        summary.env,
        summary.policy,
        summary.seed,
        summary.iterations,
        summary.global_step,
        summary.final_return_mean,
        summary.final_return_std,
        summary.final_returns.len(),
        summary.steps_per_second
    );
    println!("run directory: {}", summary.run_dir.display());
}

pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    let summary = match (args.config, args.resume) {
        (Some(path), None) => {
            // A config error never starts a run: everything is checked before the directory is made.
            let config = TrainConfig::from_file(&path, &args.overrides)?;
            let location = match args.out {
                Some(dir) => RunLocation::Exact(dir),
                None => RunLocation::Under(PathBuf::from("runs")),
            };
            train_new(config, &location)?
        }
        (None, Some(dir)) => train_resume(&dir)?,
        _ => unreachable!("clap requires exactly one of --config and --resume"),
    };
    print_summary(&summary);
    Ok(())
}

pub fn eval(args: EvalArgs) -> anyhow::Result<()> {
    let kind = if args.deterministic {
        "deterministic"
    } else {
        "stochastic"
    };
    if let Some(headings) = &args.headings {
        let results = evaluate_run_headings(
            &args.run,
            args.episodes,
            args.deterministic,
            args.env.as_deref(),
            headings,
        )?;
        let on = args
            .env
            .as_ref()
            .map(|e| format!(" on {e}"))
            .unwrap_or_default();
        println!("{}{on}: return per heading", args.run.display());
        for (heading, result) in &results {
            println!(
                "heading {heading:>7.2}°  return {:.3} ± {:.3} over {} {kind} episodes",
                result.mean(),
                result.std(),
                result.returns.len()
            );
        }
        if args.save {
            let record = HeadingsRecord::new(
                args.env.as_deref(),
                args.deterministic,
                args.episodes,
                &results,
            );
            println!("saved {}", record.save(&args.run)?.display());
        }
        return Ok(());
    }
    let result = evaluate_run(
        &args.run,
        args.episodes,
        args.deterministic,
        args.env.as_deref(),
    )?;
    for (i, (ret, len)) in result.returns.iter().zip(&result.lengths).enumerate() {
        println!("episode {i:>4}  return {ret:>10.3}  length {len:>5}");
    }
    let on = args.env.map(|e| format!(" on {e}")).unwrap_or_default();
    println!(
        "{}{on}: return {:.3} ± {:.3} over {} {} episodes",
        args.run.display(),
        result.mean(),
        result.std(),
        result.returns.len(),
        kind
    );
    Ok(())
}

pub fn act(args: ActArgs) -> anyhow::Result<()> {
    let state = InitialState::read(&args.init)?;
    let out = act_on_state(
        &args.run,
        args.checkpoint.as_deref(),
        &state,
        &args.overrides,
    )?;
    println!(
        "{}",
        serde_json::to_string(&out).expect("finite numbers serialise")
    );
    Ok(())
}
