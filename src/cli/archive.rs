//! `coordigraph archive RUNS... --into DIR`.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::experiment::archive::{archive_run, Archived};
use crate::experiment::sweep::expand_run_dirs;

#[derive(Debug, Args)]
pub struct ArchiveArgs {
    /// Finished run directories, or sweep directories (their finished runs).
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Where the records go: one directory per run, named as the run's.
    #[arg(long, value_name = "DIR")]
    into: PathBuf,
}

pub fn run(args: ArchiveArgs) -> anyhow::Result<()> {
    let (dirs, notes) = expand_run_dirs(&args.runs)?;
    for note in notes {
        eprintln!("note: {note}");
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
