//! A run's returns at several target headings (`coordigraph eval --headings ... --save`), kept as
//! `headings.json` in the run directory. A record has no checkpoints to evaluate, so this file is what lets a
//! direction table be printed from records: `archive` copies it with the rest of the record.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use serde::{Deserialize, Serialize};

use super::atomic_file::write_atomic;
use crate::ppo::EvalResult;

/// The file name of a run's heading evaluation.
pub const HEADINGS_JSON: &str = "headings.json";

/// One `eval --headings` of a run: how it was evaluated and the returns at each heading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeadingsRecord {
    /// The environment evaluated on when it is not the run's own (`eval --env`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub env: Option<String>,
    pub deterministic: bool,
    /// Episodes per heading.
    pub episodes: usize,
    /// In the order they were asked for.
    pub headings: Vec<HeadingReturns>,
}

/// The evaluation at one heading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeadingReturns {
    /// Degrees from +x towards +y.
    pub heading_deg: f64,
    pub mean: f64,
    /// Population standard deviation of `returns`.
    pub std: f64,
    pub returns: Vec<f64>,
}

impl HeadingsRecord {
    /// The record of `evaluate_run_headings`' `results`.
    pub fn new(
        env: Option<&str>,
        deterministic: bool,
        episodes: usize,
        results: &[(f64, EvalResult)],
    ) -> HeadingsRecord {
        HeadingsRecord {
            env: env.map(str::to_string),
            deterministic,
            episodes,
            headings: results
                .iter()
                .map(|(heading, result)| HeadingReturns {
                    heading_deg: *heading,
                    mean: result.mean(),
                    std: result.std(),
                    returns: result.returns.clone(),
                })
                .collect(),
        }
    }

    /// Writes the record to `dir/headings.json` atomically (replacing an earlier one) and returns its path.
    pub fn save(&self, dir: &Path) -> anyhow::Result<PathBuf> {
        let path = dir.join(HEADINGS_JSON);
        let text =
            serde_json::to_string_pretty(self).context("a heading record serialises")? + "\n";
        write_atomic(&path, text.as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))?;
        Ok(path)
    }

    /// Reads `dir/headings.json`; a run without one is named with the command that makes it.
    pub fn load(dir: &Path) -> anyhow::Result<HeadingsRecord> {
        let path = dir.join(HEADINGS_JSON);
        let text = match std::fs::read_to_string(&path) {
            Ok(text) => text,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => bail!(
                "{} has no {HEADINGS_JSON}: evaluate it first with `coordigraph eval --run {} --headings \
                 0,90,180,270 --save` (a run directory: a record has no checkpoints)",
                dir.display(),
                dir.display()
            ),
            Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
        };
        let record: HeadingsRecord = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a heading record", path.display()))?;
        if record.headings.is_empty() {
            bail!("{} has no headings", path.display());
        }
        Ok(record)
    }

    /// The headings in the order they were evaluated.
    pub fn degrees(&self) -> Vec<f64> {
        self.headings.iter().map(|h| h.heading_deg).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(returns: &[f64]) -> EvalResult {
        EvalResult {
            returns: returns.to_vec(),
            lengths: vec![10; returns.len()],
        }
    }

    #[test]
    fn saves_and_loads_the_returns_per_heading() {
        let dir = tempfile::tempdir().unwrap();
        let record = HeadingsRecord::new(
            None,
            true,
            2,
            &[(0.0, result(&[1.0, 3.0])), (90.0, result(&[2.0, 2.0]))],
        );
        assert_eq!(record.headings[0].mean, 2.0);
        assert_eq!(record.headings[0].std, 1.0);
        assert_eq!(record.headings[1].std, 0.0);
        let path = record.save(dir.path()).unwrap();
        assert_eq!(path, dir.path().join(HEADINGS_JSON));
        assert_eq!(HeadingsRecord::load(dir.path()).unwrap(), record);
        assert_eq!(record.degrees(), vec![0.0, 90.0]);
        // Saved without the env it was not given.
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(!text.contains("\"env\""), "{text}");
    }

    #[test]
    fn a_missing_or_empty_record_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let err = HeadingsRecord::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains("has no headings.json"), "{err}");
        assert!(err.contains("--headings 0,90,180,270 --save"), "{err}");
        let empty = HeadingsRecord::new(Some("centipede_six"), false, 1, &[]);
        empty.save(dir.path()).unwrap();
        let err = format!("{:#}", HeadingsRecord::load(dir.path()).unwrap_err());
        assert!(err.contains("has no headings"), "{err}");
    }
}
