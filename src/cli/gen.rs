use std::path::PathBuf;

use clap::Subcommand;

use crate::envs::centipede::{centipede_xml, write_centipede_xml};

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
        GenCommand::Centipede {
            legs,
            out: Some(path),
        } => Ok(write_centipede_xml(legs, &path)?),
        GenCommand::Centipede { legs, out: None } => {
            print!("{}", centipede_xml(legs)?);
            Ok(())
        }
    }
}
