//! Reward regression (`coordigraph regress`): trains every config of a folder (short fixed-seed runs, one per
//! agent × model), prints each cell's average reward beside its reference, and fails when a cell falls below
//! reference − tolerance. `--update` rewrites the reference from this run (and, with extra seeds, re-measures
//! the spread the tolerances come from) and prints what changed.
//!
//! The runs go through the sweep machinery (`SweepPlan::from_configs`, the local backend), so they run in
//! parallel within the core budget, each in its own process and run directory.
//!
//! The top of the library's layers: it uses `run` (the configs), `sweep` (to train the cells) and `report`
//! (the spread's statistics); only the CLI uses it.

pub mod expected;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

pub use expected::{diff, tolerance_rule, Expected, ExpectedCell, Spread};

use crate::run::config::TrainConfig;
use crate::sweep::{available_cores, default_jobs, run_local, SweepDir, SweepPlan, TaskStatus};

/// What `regress` runs against what.
#[derive(Debug, Clone)]
pub struct RegressOptions {
    /// Folder of training configs (`*.json`), one cell each.
    pub configs: PathBuf,
    /// The reference file.
    pub expected: PathBuf,
    /// Where the runs go; must not hold anything yet.
    pub out: PathBuf,
    pub jobs: Option<usize>,
    /// `--set` overrides applied to every config (e.g. to show that a broken setting fails).
    pub overrides: Vec<String>,
    /// Rewrite the reference instead of checking against it.
    pub update: bool,
    /// Seeds trained besides each config's own to measure the spread (with `update`, sets the tolerances).
    pub spread_seeds: Vec<u64>,
    /// Only these cells (`<env>/<policy>`); empty: every config of the folder. With `update`, the reference keeps
    /// the other cells as they are, so a new cell is measured without retraining the rest.
    pub cells: Vec<String>,
    /// The coordigraph binary the workers run.
    pub exe: PathBuf,
}

/// One cell's result in this run.
#[derive(Debug, Clone, PartialEq)]
pub struct CellResult {
    pub name: String,
    pub config: String,
    /// Average reward of the config's own seed.
    pub ours: f64,
    pub seconds: f64,
    pub spread: Option<Spread>,
}

/// The printed comparison and the cells that failed it (empty: the regression passed).
#[derive(Debug, Clone, PartialEq)]
pub struct RegressReport {
    pub text: String,
    pub failures: Vec<String>,
}

/// Runs the regression.
pub fn regress(options: &RegressOptions) -> anyhow::Result<RegressReport> {
    let configs = selected_configs(
        config_files(&options.configs)?,
        &options.cells,
        &options.overrides,
    )?;
    let mut entries = Vec::new();
    // (cell config file, index of its own-seed run, indices of all its runs)
    let mut cells_runs: Vec<(String, usize, Vec<usize>)> = Vec::new();
    for path in &configs {
        let own = entries.len();
        entries.push((path.clone(), options.overrides.clone()));
        let mut runs = vec![own];
        for seed in &options.spread_seeds {
            let mut overrides = options.overrides.clone();
            overrides.push(format!("run.seed={seed}"));
            runs.push(entries.len());
            entries.push((path.clone(), overrides));
        }
        let file = path
            .file_name()
            .map_or(String::new(), |f| f.to_string_lossy().into_owned());
        cells_runs.push((file, own, runs));
    }
    let plan = SweepPlan::from_configs("regression", &entries)?;
    for (file, own, runs) in &cells_runs {
        let seeds: Vec<u64> = runs.iter().map(|i| plan.runs[*i].seed).collect();
        if let Some(seed) = seeds
            .iter()
            .enumerate()
            .find(|(i, s)| seeds[..*i].contains(s))
            .map(|(_, s)| s)
        {
            bail!(
                "--spread-seeds: seed {seed} is {file}'s own seed or listed twice (own seed {})",
                plan.runs[*own].seed
            );
        }
    }
    let mut names: BTreeMap<String, &str> = BTreeMap::new();
    for (file, own, _) in &cells_runs {
        let run = &plan.runs[*own];
        if let Some(first) = names.insert(cell_name(&run.env, &run.policy), file) {
            bail!(
                "{first} and {file} in {} are both {}: one config per agent and model",
                options.configs.display(),
                cell_name(&run.env, &run.policy)
            );
        }
    }
    if options.out.exists() && std::fs::read_dir(&options.out)?.next().is_some() {
        bail!(
            "--out {} is not empty: a regression run starts from nothing (choose a new folder)",
            options.out.display()
        );
    }
    plan.write_manifest(&options.out)?;
    let sweep = SweepDir::new(&options.out);
    let jobs = options
        .jobs
        .unwrap_or_else(|| default_jobs(plan.max_threads(), available_cores()));
    let reports = run_local(&sweep, &plan, &options.exe, jobs)?;
    let failed: Vec<String> = reports
        .iter()
        .filter(|r| matches!(r.status, TaskStatus::Failed { .. }))
        .map(|r| format!("{} (log: {})", r.name, r.log.display()))
        .collect();
    if !failed.is_empty() {
        bail!("regression runs failed: {}", failed.join(", "));
    }
    let reward = |index: usize| -> f64 {
        match &reports[index].status {
            TaskStatus::Finished { final_return } => *final_return,
            other => {
                unreachable!("run {index} neither failed nor finished in a fresh folder: {other:?}")
            }
        }
    };
    let results: Vec<CellResult> = cells_runs
        .iter()
        .map(|(file, own, runs)| {
            let run = &plan.runs[*own];
            let seeds = runs.iter().map(|i| plan.runs[*i].seed).collect();
            CellResult {
                name: cell_name(&run.env, &run.policy),
                config: file.clone(),
                ours: reward(*own),
                seconds: reports[*own].seconds,
                spread: Spread::of(seeds, runs.iter().map(|i| reward(*i)).collect()),
            }
        })
        .collect();
    let old = if options.expected.exists() {
        Expected::load(&options.expected)?
    } else if options.update {
        Expected {
            notes: Vec::new(),
            tolerance_rule: String::new(),
            cells: BTreeMap::new(),
        }
    } else {
        bail!(
            "{} does not exist: create it with `coordigraph regress --update --spread-seeds 1,2`",
            options.expected.display()
        );
    };
    let mut text = format!(
        "regression: {} configs in {} against {}\n",
        results.len(),
        options.configs.display(),
        options.expected.display()
    );
    text.push_str(&compare_table(&results, &old));
    if options.update {
        let new = updated(&old, &results, !options.cells.is_empty())?;
        new.save(&options.expected)?;
        let _ = writeln!(text, "\nupdated {}:", options.expected.display());
        text.push_str(&diff(&old, &new));
        return Ok(RegressReport {
            text,
            failures: Vec::new(),
        });
    }
    let failures = failures(&old, &results, !options.cells.is_empty());
    if failures.is_empty() {
        let _ = writeln!(
            text,
            "\nregression passed: every cell is at or above reference − tolerance"
        );
    }
    Ok(RegressReport { text, failures })
}

/// `<env>/<policy kind>`.
pub fn cell_name(env: &str, policy: &str) -> String {
    format!("{env}/{policy}")
}

/// The `*.json` files of `dir`, sorted.
fn config_files(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot list the regression configs in {}", dir.display()))?
        .map(|entry| entry.map(|e| e.path()))
        .collect::<Result<_, _>>()?;
    files.retain(|p| p.extension().is_some_and(|e| e == "json"));
    files.sort();
    if files.is_empty() {
        bail!("{} holds no *.json configs", dir.display());
    }
    Ok(files)
}

/// The configs of the chosen cells (all when none are named); an unknown cell is an error naming the known ones.
fn selected_configs(
    files: Vec<PathBuf>,
    cells: &[String],
    overrides: &[String],
) -> anyhow::Result<Vec<PathBuf>> {
    if cells.is_empty() {
        return Ok(files);
    }
    let mut named = Vec::new();
    for path in files {
        let config = TrainConfig::from_file(&path, overrides)?;
        named.push((cell_name(&config.env.name, config.policy.kind()), path));
    }
    let mut chosen = Vec::new();
    for cell in cells {
        match named.iter().find(|(name, _)| name == cell) {
            Some((_, path)) if !chosen.contains(path) => chosen.push(path.clone()),
            Some(_) => bail!("--cells names {cell} twice"),
            None => bail!(
                "--cells: no config makes the cell {cell}; the cells are {}",
                named
                    .iter()
                    .map(|(name, _)| name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        }
    }
    chosen.sort();
    Ok(chosen)
}

fn compare_table(results: &[CellResult], expected: &Expected) -> String {
    let width = results
        .iter()
        .map(|r| r.name.len())
        .max()
        .unwrap_or(4)
        .max(4);
    let mut out = format!(
        "{:<width$}  {:>10}  {:>10}  {:>10}  {:>10}  {:<7}  {:>7}\n",
        "cell", "ours", "reference", "tolerance", "floor", "result", "seconds"
    );
    for r in results {
        let (reference, tolerance, floor, verdict) = match expected.cells.get(&r.name) {
            Some(cell) => (
                format!("{:.1}", cell.reference),
                format!("{:.1}", cell.tolerance),
                format!("{:.1}", cell.floor()),
                if r.ours >= cell.floor() {
                    "ok"
                } else {
                    "BELOW"
                },
            ),
            None => ("-".into(), "-".into(), "-".into(), "NEW"),
        };
        let _ = writeln!(
            out,
            "{:<width$}  {:>10.1}  {reference:>10}  {tolerance:>10}  {floor:>10}  {verdict:<7}  {:>7.1}",
            r.name, r.ours, r.seconds
        );
    }
    for r in results.iter().filter(|r| r.spread.is_some()) {
        let spread = r.spread.as_ref().expect("filtered");
        let returns: Vec<String> = spread.returns.iter().map(|v| format!("{v:.1}")).collect();
        let seeds: Vec<String> = spread.seeds.iter().map(u64::to_string).collect();
        let _ = writeln!(
            out,
            "spread {}: seeds {} → {} (sample std {:.1}, tolerance by the rule {:.1})",
            r.name,
            seeds.join(", "),
            returns.join(", "),
            spread.sample_std,
            spread.tolerance(r.ours)
        );
    }
    out
}

/// Cells below their floor or without a reference; with `subset` false, also reference cells no config produced.
fn failures(expected: &Expected, results: &[CellResult], subset: bool) -> Vec<String> {
    let mut failures = Vec::new();
    for r in results {
        match expected.cells.get(&r.name) {
            Some(cell) if r.ours < cell.floor() => failures.push(format!(
                "{}: average reward {:.1} is below its floor {:.1} (reference {:.1} − tolerance {:.1}; config {})",
                r.name,
                r.ours,
                cell.floor(),
                cell.reference,
                cell.tolerance,
                r.config
            )),
            Some(_) => {}
            None => failures.push(format!(
                "{}: no reference for this cell ({}); add it with `coordigraph regress --update --spread-seeds 1,2`",
                r.name, r.config
            )),
        }
    }
    for name in expected.cells.keys().filter(|_| !subset) {
        if !results.iter().any(|r| &r.name == name) {
            failures.push(format!(
                "{name}: the reference has this cell but no config produced it (config {} removed?)",
                expected.cells[name].config
            ));
        }
    }
    failures
}

/// The reference rewritten from `results`: tolerances from a measured spread, else kept from `old`. With `subset`,
/// the cells of `old` that were not run stay as they were; otherwise they are dropped.
fn updated(old: &Expected, results: &[CellResult], subset: bool) -> anyhow::Result<Expected> {
    let mut cells = if subset {
        old.cells.clone()
    } else {
        BTreeMap::new()
    };
    for r in results {
        let before = old.cells.get(&r.name);
        let tolerance = match (&r.spread, before) {
            (Some(spread), _) => spread.tolerance(r.ours),
            (None, Some(cell)) => cell.tolerance,
            (None, None) => bail!(
                "{}: a new cell needs a tolerance; run `coordigraph regress --update --spread-seeds 1,2` to \
                 measure the spread it comes from",
                r.name
            ),
        };
        cells.insert(
            r.name.clone(),
            ExpectedCell {
                config: r.config.clone(),
                reference: r.ours,
                tolerance,
                spread: r
                    .spread
                    .clone()
                    .or_else(|| before.and_then(|c| c.spread.clone())),
                seconds: Some((r.seconds * 10.0).round() / 10.0),
            },
        );
    }
    Ok(Expected {
        notes: old.notes.clone(),
        tolerance_rule: tolerance_rule(),
        cells,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(name: &str, ours: f64) -> CellResult {
        CellResult {
            name: name.into(),
            config: format!("{}.json", name.replace('/', "-")),
            ours,
            seconds: 1.0,
            spread: None,
        }
    }

    fn expected(cells: &[(&str, f64, f64)]) -> Expected {
        Expected {
            notes: vec!["kept".into()],
            tolerance_rule: String::new(),
            cells: cells
                .iter()
                .map(|(n, r, t)| {
                    (
                        n.to_string(),
                        ExpectedCell {
                            config: "c.json".into(),
                            reference: *r,
                            tolerance: *t,
                            spread: None,
                            seconds: None,
                        },
                    )
                })
                .collect(),
        }
    }

    #[test]
    fn a_cell_below_its_floor_fails_and_is_named() {
        let reference = expected(&[("hopper/mlp", 500.0, 100.0), ("walker2d/mlp", 300.0, 50.0)]);
        let ok = [result("hopper/mlp", 400.0), result("walker2d/mlp", 900.0)];
        assert!(
            failures(&reference, &ok, false).is_empty(),
            "exactly at the floor passes"
        );
        let low = [result("hopper/mlp", 399.9), result("walker2d/mlp", 249.9)];
        let found = failures(&reference, &low, false);
        assert_eq!(found.len(), 2);
        assert!(
            found[0].starts_with("hopper/mlp: average reward 399.9 is below its floor 400.0"),
            "{found:?}"
        );
        let table = compare_table(&low, &reference);
        assert!(table.contains("BELOW"), "{table}");
    }

    #[test]
    fn new_and_stale_cells_fail_the_check() {
        let reference = expected(&[("hopper/mlp", 500.0, 100.0)]);
        let found = failures(&reference, &[result("walker2d/mlp", 1.0)], false);
        assert_eq!(found.len(), 2, "{found:?}");
        assert!(found[0].contains("walker2d/mlp: no reference"));
        assert!(found[1].contains("hopper/mlp: the reference has this cell but no config"));
        let chosen = failures(&reference, &[result("walker2d/mlp", 1.0)], true);
        assert_eq!(
            chosen.len(),
            1,
            "a cell not chosen is not stale: {chosen:?}"
        );
    }

    #[test]
    fn an_update_takes_tolerances_from_the_spread_or_keeps_them() {
        let old = expected(&[("hopper/mlp", 500.0, 100.0)]);
        let mut measured = result("walker2d/mlp", 200.0);
        measured.spread = Spread::of(vec![0, 1, 2], vec![200.0, 210.0, 220.0]);
        let new = updated(
            &old,
            &[result("hopper/mlp", 450.0), measured.clone()],
            false,
        )
        .unwrap();
        assert_eq!(new.cells["hopper/mlp"].reference, 450.0);
        assert_eq!(new.cells["hopper/mlp"].tolerance, 100.0, "kept");
        assert_eq!(new.cells["walker2d/mlp"].tolerance, 30.0, "3 × std 10");
        assert_eq!(new.notes, ["kept"]);
        assert!(new.tolerance_rule.contains("max(3"));
        let only_new = updated(&old, &[measured], true).unwrap();
        assert_eq!(
            only_new.cells["hopper/mlp"].reference, 500.0,
            "not run: kept"
        );
        assert_eq!(only_new.cells["walker2d/mlp"].reference, 200.0);
        let dropped = updated(&old, &[result("walker2d/mlp", 1.0)], false);
        assert!(dropped.is_err(), "walker2d/mlp has no tolerance yet");
        let error = updated(&old, &[result("humanoid/mlp", 1.0)], false)
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("humanoid/mlp: a new cell needs a tolerance"),
            "{error}"
        );
    }
}
