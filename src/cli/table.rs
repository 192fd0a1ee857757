//! `coordigraph table RUNS... [--format md|csv|json] [--paper]`.

use std::path::PathBuf;

use clap::Args;

use crate::experiment::sweep::expand_run_dirs;
use crate::experiment::table::{table_of, TableFormat, TableOptions};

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
}

pub fn run(args: TableArgs) -> anyhow::Result<()> {
    let (dirs, notes) = expand_run_dirs(&args.runs)?;
    for note in notes {
        eprintln!("note: {note}");
    }
    if dirs.is_empty() {
        anyhow::bail!("no finished runs among {} argument(s)", args.runs.len());
    }
    let options = TableOptions {
        format: args.format,
        paper: args.paper,
    };
    print!("{}", table_of(&dirs, &options, &args.variants)?);
    Ok(())
}
