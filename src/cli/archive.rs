//! `coordigraph archive RUNS... --into DIR`.

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::Args;

use crate::report::archive::{archive_run, Archived};
use crate::run::train::SUMMARY_JSON;
use crate::sweep::expand_run_dirs;

#[derive(Debug, Args)]
pub struct ArchiveArgs {
    /// Finished run directories, sweep directories or directories of runs (their finished runs).
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Where the records go: one directory per run, named as the run's.
    #[arg(long, value_name = "DIR")]
    into: PathBuf,
    /// Leave out runs without a summary.json (still training, or stopped) instead of refusing them all.
    #[arg(long)]
    skip_unfinished: bool,
}

pub fn run(args: ArchiveArgs) -> anyhow::Result<()> {
    let (dirs, notes) = expand_run_dirs(&args.runs)?;
    for note in notes {
        eprintln!("note: {note}");
    }
    let (dirs, unfinished): (Vec<_>, Vec<_>) = dirs
        .into_iter()
        .partition(|dir| dir.join(SUMMARY_JSON).is_file());
    if !unfinished.is_empty() {
        let names: Vec<String> = unfinished.iter().map(|d| d.display().to_string()).collect();
        if !args.skip_unfinished {
            bail!(
                "{} of the runs are not finished (no {SUMMARY_JSON}): {}; nothing was archived \
                 (--skip-unfinished leaves them out)",
                unfinished.len(),
                names.join(", ")
            );
        }
        eprintln!(
            "note: left out {} unfinished run(s): {}",
            unfinished.len(),
            names.join(", ")
        );
    }
    let (mut written, mut unchanged) = (0, 0);
    for dir in &dirs {
        match archive_run(dir, &args.into)
            .with_context(|| format!("cannot archive {}", dir.display()))?
        {
            Archived::Written(record) => {
                written += 1;
                println!("archived {} -> {}", dir.display(), record.display());
            }
            Archived::Unchanged(_) => unchanged += 1,
        }
    }
    println!(
        "{written} record(s) written, {unchanged} already in {}",
        args.into.display()
    );
    Ok(())
}
