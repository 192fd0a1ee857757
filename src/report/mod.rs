//! Reporting on finished runs, from their records (`summary.json`, `metrics.csv`, `config.json`) in run
//! directories or in `results/`: the paper's Table 2 layout (`table`), the robust statistics behind
//! `table --stats` and `plot --profile` (`stats`, assembled per table in `comparison`), the paper's reported
//! numbers (`paper`), the return per target heading (`headings`), learning curves over seeds (`curves`) and their figures (`plot`), and copying runs'
//! records into `results/` (`archive`).
//!
//! This layer reads what `run` writes and uses nothing above it; `sweep`, `regress` and the CLI use it.

pub mod archive;
pub mod comparison;
pub mod curves;
pub mod headings;
pub mod paper;
pub mod plot;
pub mod stats;
pub mod table;
