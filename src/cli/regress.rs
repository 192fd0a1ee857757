//! `coordigraph regress [--update] [--dir configs/regression] [--expected tests/regression/expected.json]`.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::regress::{regress, RegressOptions};

#[derive(Debug, Args)]
pub struct RegressArgs {
    /// Folder of regression configs (one per agent and model).
    #[arg(long, default_value = "configs/regression")]
    dir: PathBuf,
    /// The reference table.
    #[arg(long, default_value = "tests/regression/expected.json")]
    expected: PathBuf,
    /// Where the runs go (default: runs/regression/<date-time>); must be new or empty.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Runs trained at once (default: cores / run.threads).
    #[arg(long)]
    jobs: Option<usize>,
    /// Override a key of every config, e.g. `--set ppo.lr=1e-9` to see the check fail.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
    /// Rewrite the reference from this run and print what changed.
    #[arg(long)]
    update: bool,
    /// Also train these seeds of every config to measure the spread (with --update: sets the tolerances).
    #[arg(long, value_delimiter = ',')]
    spread_seeds: Vec<u64>,
    /// Only these cells, e.g. `--cells humanoid/nervenet,humanoid/coordigraph` (with --update, the other cells'
    /// references are kept as they are).
    #[arg(long, value_delimiter = ',', value_name = "ENV/POLICY")]
    cells: Vec<String>,
}

pub fn run(args: RegressArgs) -> anyhow::Result<()> {
    let out = args.out.unwrap_or_else(|| {
        PathBuf::from("runs/regression")
            .join(chrono::Local::now().format("%Y%m%d-%H%M%S").to_string())
    });
    let options = RegressOptions {
        configs: args.dir,
        expected: args.expected,
        out,
        jobs: args.jobs,
        overrides: args.overrides,
        update: args.update,
        spread_seeds: args.spread_seeds,
        cells: args.cells,
        exe: std::env::current_exe().context("cannot find the coordigraph binary")?,
    };
    let report = regress(&options)?;
    print!("{}", report.text);
    if !report.failures.is_empty() {
        anyhow::bail!(
            "reward regression in {} cell(s):\n  {}",
            report.failures.len(),
            report.failures.join("\n  ")
        );
    }
    Ok(())
}
