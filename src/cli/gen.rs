use std::path::PathBuf;

use anyhow::Context;
use clap::Subcommand;

use crate::envs::centipede::centipede_xml;

#[derive(Debug, Subcommand)]
pub enum GenCommand {
    /// NerveNet's Centipede with N legs (N even), as MJCF.
    Centipede {
        /// Number of legs (even, at least 2).
        #[arg(long)]
        legs: usize,
        /// Write to this file instead of standard output.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

pub fn run(command: GenCommand) -> anyhow::Result<()> {
    match command {
        GenCommand::Centipede { legs, out } => {
            let xml = centipede_xml(legs)?;
            match out {
                Some(path) => std::fs::write(&path, xml).with_context(|| format!("cannot write {}", path.display())),
                None => {
                    print!("{xml}");
                    Ok(())
                }
            }
        }
    }
}
