//! `coordigraph table RUNS... [--format md|csv|json] [--paper] [--diagnostics] [--metric COLUMN ... [--last N]]
//! [--no-runs] [--stats [--bootstrap N] [--seed S]]`, and `coordigraph table RUNS... --headings [--variant KEY]`.

use std::path::PathBuf;

use clap::Args;

use crate::report::headings::headings_table;
use crate::report::stats::Bootstrap;
use crate::report::table::{table_of, MetricRows, TableFormat, TableOptions};
use crate::sweep::expand_run_dirs;

#[derive(Debug, Args)]
pub struct TableArgs {
    /// Run directories (each with a summary.json), sweep directories or directories of runs or records
    /// (their finished runs).
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    #[arg(long, value_enum, default_value = "md")]
    format: TableFormat,
    /// Put the paper's Table 2 means (and ours as a fraction of them) beside ours.
    #[arg(long)]
    paper: bool,
    /// A config key whose value gets rows of its own, e.g. `--variant policy.subequivariant` (repeatable).
    #[arg(long = "variant", value_name = "KEY")]
    variants: Vec<String>,
    /// Add each model's update-size diagnostics below its mean: the approximate KL and the clip fraction, each
    /// averaged over a run's training iterations (its metrics.csv) and then over the cell's runs.
    #[arg(long)]
    diagnostics: bool,
    /// Add a row below each model's mean for this metrics.csv column (repeatable), e.g. `--metric mean_log_std`:
    /// each run's column averaged over its training iterations, then over the cell's runs.
    #[arg(long = "metric", value_name = "COLUMN")]
    metrics: Vec<String>,
    /// Leave out the row per run: each model keeps its mean ± std (with the number of runs it averages) and the
    /// rows the other options add.
    #[arg(long)]
    no_runs: bool,
    /// Average the --metric columns over each run's last N iterations instead of all of them.
    #[arg(long, value_name = "N", requires = "metrics", value_parser = clap::value_parser!(u64).range(1..))]
    last: Option<u64>,
    /// Add the statistics: per agent and model n, mean, std, median and the interquartile mean (IQM) with its
    /// 95% bootstrap interval; across agents, the IQM of scores normalised by the paper's traditional-graph mean;
    /// the probability of improvement P(A > B) for each pair of models (docs/statistics.md).
    #[arg(long)]
    stats: bool,
    /// Bootstrap resamples per interval (with --stats).
    #[arg(long, value_name = "N", default_value_t = Bootstrap::DEFAULT_RESAMPLES, requires = "stats")]
    bootstrap: usize,
    /// Seed of the bootstrap resampling: the same seed prints the same intervals (with --stats).
    #[arg(long, value_name = "S", default_value_t = Bootstrap::DEFAULT_SEED, requires = "stats")]
    seed: u64,
    /// Instead of Table 2: each model's return at each target heading, read from the runs' headings.json
    /// (written by `eval --headings ... --save`), and its worst heading's return over its best.
    #[arg(long, conflicts_with_all = ["paper", "diagnostics", "stats", "metrics", "no_runs"])]
    headings: bool,
}

pub fn run(args: TableArgs) -> anyhow::Result<()> {
    let stats = if args.stats {
        Some(
            Bootstrap::new(args.bootstrap, args.seed)
                .map_err(|e| anyhow::anyhow!("--bootstrap: {e}"))?,
        )
    } else {
        None
    };
    let (dirs, notes) = expand_run_dirs(&args.runs)?;
    for note in notes {
        eprintln!("note: {note}");
    }
    if dirs.is_empty() {
        anyhow::bail!("no finished runs among {} argument(s)", args.runs.len());
    }
    if args.headings {
        if args.format != TableFormat::Md {
            anyhow::bail!("--headings prints Markdown only; leave out --format");
        }
        print!("{}", headings_table(&dirs, &args.variants)?);
        return Ok(());
    }
    let options = TableOptions {
        format: args.format,
        paper: args.paper,
        stats,
        diagnostics: args.diagnostics,
        metrics: MetricRows {
            columns: args.metrics,
            last: args.last.map(|n| n as usize),
        },
        runs: !args.no_runs,
    };
    print!("{}", table_of(&dirs, &options, &args.variants)?);
    Ok(())
}
