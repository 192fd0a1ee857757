//! Results tables shaped like the paper's Table 2: a row per seed and a mean ± std row for each model, a column
//! per agent. The cell value is a run's "average reward": the mean return of its final evaluation episodes
//! (`final_return_mean` in `summary.json`).

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::Context;
use serde::Serialize;

use super::train::{RunSummary, SUMMARY_JSON};
use crate::envs::PAPER_ENVS;

/// Output formats of [`render`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TableFormat {
    Md,
    Csv,
    Json,
}

/// Reads `summary.json` of each run directory.
pub fn load_summaries(dirs: &[PathBuf]) -> anyhow::Result<Vec<RunSummary>> {
    dirs.iter()
        .map(|dir| {
            let path = dir.join(SUMMARY_JSON);
            let text = std::fs::read_to_string(&path).with_context(|| {
                format!(
                    "{} has no finished run ({} missing)",
                    dir.display(),
                    path.display()
                )
            })?;
            serde_json::from_str(&text)
                .with_context(|| format!("{} is not a run summary", path.display()))
        })
        .collect()
}

#[derive(Debug, Serialize)]
struct Cell {
    mean: f64,
    std: f64,
    seeds: Vec<(u64, f64)>,
}

/// Policy → env → cell, with envs in the paper's order then any others alphabetically.
fn cells(summaries: &[RunSummary]) -> (Vec<String>, BTreeMap<String, BTreeMap<String, Cell>>) {
    let mut table: BTreeMap<String, BTreeMap<String, Cell>> = BTreeMap::new();
    for s in summaries {
        let cell = table
            .entry(s.policy.clone())
            .or_default()
            .entry(s.env.clone())
            .or_insert(Cell {
                mean: 0.0,
                std: 0.0,
                seeds: Vec::new(),
            });
        cell.seeds.push((s.seed, s.final_return_mean));
    }
    for cell in table.values_mut().flat_map(|envs| envs.values_mut()) {
        cell.seeds.sort_by_key(|(seed, _)| *seed);
        let n = cell.seeds.len() as f64;
        cell.mean = cell.seeds.iter().map(|(_, r)| r).sum::<f64>() / n;
        cell.std = (cell
            .seeds
            .iter()
            .map(|(_, r)| (r - cell.mean).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
    }
    let mut envs: Vec<String> = PAPER_ENVS
        .iter()
        .filter(|e| summaries.iter().any(|s| s.env == **e))
        .map(|e| e.to_string())
        .collect();
    let mut others: Vec<String> = summaries
        .iter()
        .map(|s| s.env.clone())
        .filter(|e| !envs.contains(e))
        .collect();
    others.sort();
    others.dedup();
    envs.extend(others);
    (envs, table)
}

/// Renders the table of `summaries`.
pub fn render(summaries: &[RunSummary], format: TableFormat) -> String {
    let (envs, table) = cells(summaries);
    if format == TableFormat::Json {
        return serde_json::to_string_pretty(&table).expect("a table serialises") + "\n";
    }
    let max_seeds = table
        .values()
        .flat_map(|e| e.values())
        .map(|c| c.seeds.len())
        .max()
        .unwrap_or(0);
    let mut rows: Vec<Vec<String>> = Vec::new();
    for (policy, by_env) in &table {
        for k in 0..max_seeds {
            let mut row = vec![format!("{policy} run {}", k + 1)];
            for env in &envs {
                row.push(
                    by_env
                        .get(env)
                        .and_then(|c| c.seeds.get(k))
                        .map_or(String::new(), |(seed, r)| format!("{r:.1} (s{seed})")),
                );
            }
            rows.push(row);
        }
        let mut row = vec![format!("{policy} mean ± std")];
        for env in &envs {
            row.push(
                by_env
                    .get(env)
                    .map_or(String::new(), |c| format!("{:.1} ± {:.1}", c.mean, c.std)),
            );
        }
        rows.push(row);
    }
    let header: Vec<String> = std::iter::once("model".to_string())
        .chain(envs.iter().cloned())
        .collect();
    match format {
        TableFormat::Csv => std::iter::once(&header)
            .chain(&rows)
            .map(|r| r.join(",") + "\n")
            .collect(),
        _ => {
            let line = |r: &Vec<String>| format!("| {} |\n", r.join(" | "));
            let rule = format!("|{}\n", "---|".repeat(header.len()));
            line(&header) + &rule + &rows.iter().map(line).collect::<String>()
        }
    }
}

/// Loads and renders in one go.
pub fn table_of(dirs: &[PathBuf], format: TableFormat) -> anyhow::Result<String> {
    Ok(render(&load_summaries(dirs)?, format))
}
