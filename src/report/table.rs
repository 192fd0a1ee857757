//! Results tables shaped like the paper's Table 2: for each model (CoordiGraph, traditional graph, MLP, in the
//! paper's order) a row per seed and a mean ± std row, a column per agent in the paper's column order. The cell
//! value is a run's "average reward": the mean return of its final evaluation episodes (`final_return_mean` in
//! `summary.json`). With `paper`, the paper's published means (and ours as a fraction of them) follow each model.
//! With variant keys (e.g. `policy.subequivariant`), runs of one model that differ in those config keys get rows
//! of their own, labelled `CoordiGraph (subequivariant=false)`: an ablation study reads as one table. With
//! `stats`, the robust statistics of [`super::comparison`] follow the table (docs/statistics.md). With
//! `diagnostics`, each model's mean row is followed by its update-size diagnostics: the approximate KL and the
//! clip fraction, each averaged over a run's training iterations (`metrics.csv`) and then over the cell's runs.
//! With [`MetricRows`], any other `metrics.csv` columns follow the same way (over all iterations or each run's last
//! N), e.g. the mean log σ or the explained variance that explain a difference in return.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use serde::Serialize;

use super::comparison::{render_markdown, stats_report};
use super::paper::{
    env_rank, model_name, model_rank, paper_mean, PAPER_RUNS_PER_MEAN, TABLE2_MEANS,
};
use super::stats::{mean, mean_std, Bootstrap};
use crate::run::metrics::{keys, read_metrics_csv, METRICS_CSV};
use crate::run::run_dir::CONFIG_JSON;
use crate::run::train::{load_summary, RunSummary};

/// Output formats of [`render`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TableFormat {
    Md,
    Csv,
    Json,
}

/// `metrics.csv` columns to print below each model's mean: each run's column averaged over its training
/// iterations (or its last `last`), then over the cell's runs.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct MetricRows {
    pub columns: Vec<String>,
    /// Average over each run's last `last` logged iterations instead of all of them.
    pub last: Option<usize>,
}

/// What to render.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TableOptions {
    pub format: TableFormat,
    /// Add the paper's Table 2 means beside ours.
    pub paper: bool,
    /// Add the statistics (IQM with bootstrap intervals, normalised aggregates, probability of improvement),
    /// their intervals made with these settings.
    pub stats: Option<Bootstrap>,
    /// Add rows of the mean approximate KL and clip fraction over training (read from each run's metrics.csv).
    pub diagnostics: bool,
    /// Add a row for each of these metrics.csv columns.
    pub metrics: MetricRows,
    /// A row per run (the default); without them each cell's mean row says how many runs it averages.
    pub runs: bool,
}

impl TableOptions {
    pub fn new(format: TableFormat) -> TableOptions {
        TableOptions {
            format,
            paper: false,
            stats: None,
            diagnostics: false,
            metrics: MetricRows::default(),
            runs: true,
        }
    }
}

/// Reads `summary.json` of each run directory.
pub fn load_summaries(dirs: &[PathBuf]) -> anyhow::Result<Vec<RunSummary>> {
    dirs.iter().map(|dir| load_summary(dir)).collect()
}

/// One agent's results for one model.
#[derive(Debug, Default, Serialize)]
pub(super) struct Cell {
    #[serde(skip_serializing_if = "Option::is_none")]
    mean: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    std: Option<f64>,
    /// (seed, average reward), by seed.
    pub(super) seeds: Vec<(u64, f64)>,
    /// The paper's mean, when asked for and published.
    #[serde(skip_serializing_if = "Option::is_none")]
    paper: Option<f64>,
    /// With diagnostics: the mean over the cell's runs of each run's mean approximate KL over training.
    #[serde(skip_serializing_if = "Option::is_none")]
    approx_kl: Option<f64>,
    /// With diagnostics: the same for the clip fraction.
    #[serde(skip_serializing_if = "Option::is_none")]
    clip_fraction: Option<f64>,
    /// With diagnostics: (seed, (mean KL, mean clip fraction)) of each run, sorted by seed as `seeds` is.
    #[serde(skip)]
    updates: Vec<(u64, (f64, f64))>,
    /// With metric rows: each column's mean over the cell's runs that logged it.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    metrics: BTreeMap<String, f64>,
    /// With metric rows: each run's mean of each column (None where it logged no value), in the columns' order.
    #[serde(skip)]
    metric_runs: Vec<Vec<Option<f64>>>,
}

/// A run's update-size diagnostics: the means over its training iterations of the approximate KL and the clip
/// fraction (iterations that logged no value, such as a resumed run's first row, are left out).
pub fn run_diagnostics(dir: &Path) -> anyhow::Result<(f64, f64)> {
    let path = dir.join(METRICS_CSV);
    let rows = read_metrics_csv(&path)
        .with_context(|| format!("--diagnostics: cannot read {}", path.display()))?;
    let mean_of = |key: &str| {
        let values: Vec<f64> = rows
            .iter()
            .filter_map(|row| row.get(key))
            .filter(|v| v.is_finite())
            .collect();
        mean(&values)
            .with_context(|| format!("--diagnostics: {} has no {key} values", path.display()))
    };
    Ok((mean_of(keys::APPROX_KL)?, mean_of(keys::CLIP_FRACTION)?))
}

/// Each of `rows.columns` averaged over the finite values a run's `metrics.csv` logged (in its last `rows.last`
/// rows, when set), `None` where it logged none; and whether its header has the column at all.
fn run_metric_means(dir: &Path, rows: &MetricRows) -> anyhow::Result<Vec<(Option<f64>, bool)>> {
    let path = dir.join(METRICS_CSV);
    let all = read_metrics_csv(&path)
        .with_context(|| format!("--metric: cannot read {}", path.display()))?;
    let window = &all[all.len() - rows.last.unwrap_or(all.len()).min(all.len())..];
    Ok(rows
        .columns
        .iter()
        .map(|column| {
            let present = all
                .first()
                .is_some_and(|row| row.keys().any(|k| k == column));
            let values: Vec<f64> = window
                .iter()
                .filter_map(|row| row.get(column))
                .filter(|v| v.is_finite())
                .collect();
            (mean(&values), present)
        })
        .collect())
}

/// A metric's value at four significant digits or so, whatever its scale (a KL of hundredths, a norm of tens).
fn metric_text(value: f64) -> String {
    match value.abs() {
        a if a >= 100.0 => format!("{value:.1}"),
        a if a >= 1.0 => format!("{value:.3}"),
        _ => format!("{value:.4}"),
    }
}

/// A row group: a policy kind and its variant label (empty without variant keys).
pub(super) type Model = (String, String);

/// The table's content: models in the paper's order, each with its cells by agent, and the agent columns.
pub(super) struct Grid {
    pub(super) envs: Vec<String>,
    pub(super) models: Vec<(Model, BTreeMap<String, Cell>)>,
}

/// `summaries[i]` goes in the row group of its policy and `variants[i]`.
pub(super) fn grid(
    summaries: &[RunSummary],
    variants: &[String],
    paper: bool,
    diagnostics: bool,
    metric_rows: &MetricRows,
) -> anyhow::Result<Grid> {
    let mut by_model: BTreeMap<Model, BTreeMap<String, Cell>> = BTreeMap::new();
    let mut column_seen = vec![false; metric_rows.columns.len()];
    let mut seen: BTreeMap<(&str, &str, &str, u64), &PathBuf> = BTreeMap::new();
    for (s, variant) in summaries.iter().zip(variants) {
        if let Some(first) = seen.insert((&s.policy, variant, &s.env, s.seed), &s.run_dir) {
            bail!(
                "two {} runs on {} with seed {}: {} and {} (a table takes one run per model, agent and seed; \
                 for a sweep, pass the runs of one setting, e.g. from `coordigraph sweep best`, or name the \
                 config keys they differ in with --variant)",
                s.policy,
                s.env,
                s.seed,
                first.display(),
                s.run_dir.display()
            );
        }
        let cell = by_model
            .entry((s.policy.clone(), variant.clone()))
            .or_default()
            .entry(s.env.clone())
            .or_default();
        cell.seeds.push((s.seed, s.final_return_mean));
        if diagnostics {
            cell.updates.push((s.seed, run_diagnostics(&s.run_dir)?));
        }
        if !metric_rows.columns.is_empty() {
            let means = run_metric_means(&s.run_dir, metric_rows)?;
            for (seen, (_, present)) in column_seen.iter_mut().zip(&means) {
                *seen |= present;
            }
            cell.metric_runs
                .push(means.into_iter().map(|(m, _)| m).collect());
        }
    }
    // A column no run logs is a typo, not a blank row.
    if let Some(at) = column_seen.iter().position(|seen| !seen) {
        let header = summaries
            .first()
            .and_then(|s| read_metrics_csv(s.run_dir.join(METRICS_CSV)).ok())
            .and_then(|rows| {
                rows.first()
                    .map(|r| r.keys().collect::<Vec<_>>().join(", "))
            })
            .unwrap_or_default();
        bail!(
            "--metric {}: none of the {} runs' {METRICS_CSV} has this column (the first run's columns: {header})",
            metric_rows.columns[at],
            summaries.len()
        );
    }
    let mut envs: Vec<String> = summaries.iter().map(|s| s.env.clone()).collect();
    envs.sort_by(|a, b| env_rank(a).cmp(&env_rank(b)));
    envs.dedup();
    // `render_variants` refuses `paper` with variant labels, so these rows are the unlabelled models.
    if paper {
        for (kind, _) in TABLE2_MEANS {
            by_model
                .entry((kind.to_string(), String::new()))
                .or_default();
        }
    }
    for ((policy, _), cells) in &mut by_model {
        for cell in cells.values_mut() {
            cell.seeds.sort_by_key(|(seed, _)| *seed);
            cell.updates.sort_by_key(|(seed, _)| *seed);
            let returns: Vec<f64> = cell.seeds.iter().map(|(_, r)| *r).collect();
            if let Some((mean, std)) = mean_std(&returns) {
                (cell.mean, cell.std) = (Some(mean), Some(std));
            }
            let kls: Vec<f64> = cell.updates.iter().map(|(_, (kl, _))| *kl).collect();
            let clips: Vec<f64> = cell.updates.iter().map(|(_, (_, c))| *c).collect();
            cell.approx_kl = mean(&kls);
            cell.clip_fraction = mean(&clips);
            for (j, column) in metric_rows.columns.iter().enumerate() {
                let values: Vec<f64> = cell.metric_runs.iter().filter_map(|run| run[j]).collect();
                if let Some(m) = mean(&values) {
                    cell.metrics.insert(column.clone(), m);
                }
            }
        }
        if paper {
            for env in &envs {
                if let Some(value) = paper_mean(policy, env) {
                    cells.entry(env.clone()).or_default().paper = Some(value);
                }
            }
        }
    }
    let mut models: Vec<(Model, BTreeMap<String, Cell>)> = by_model.into_iter().collect();
    models.sort_by(|((a, va), _), ((b, vb), _)| (model_rank(a), va).cmp(&(model_rank(b), vb)));
    Ok(Grid { envs, models })
}

/// Renders the table of `summaries`; fails when two runs fill the same (model, agent, seed) slot.
pub fn render(summaries: &[RunSummary], options: &TableOptions) -> anyhow::Result<String> {
    render_variants(summaries, &vec![String::new(); summaries.len()], options)
}

/// As [`render`], `summaries[i]` with the variant label `variants[i]` (see [`variant_labels`]): one row group per
/// model and label.
///
/// # Panics
/// If the two slices differ in length.
#[track_caller]
pub fn render_variants(
    summaries: &[RunSummary],
    variants: &[String],
    options: &TableOptions,
) -> anyhow::Result<String> {
    assert_eq!(summaries.len(), variants.len(), "one variant label per run");
    // The paper publishes its full models only: beside a variant row its mean would pass for that variant's.
    if options.paper {
        if let Some(variant) = variants.iter().find(|v| !v.is_empty()) {
            bail!(
                "--paper with --variant: the paper's means are for its full models, not for variants such as \
                 ({variant}); leave out --paper, or print the paper's numbers from the runs without --variant"
            );
        }
    }
    if options.stats.is_some() && options.format == TableFormat::Csv {
        bail!(
            "--stats with --format csv: the statistics are cells, aggregates and pairs of models, not one CSV \
             table; use --format json (machine-readable) or md"
        );
    }
    if !options.runs && options.format == TableFormat::Json {
        bail!(
            "--no-runs with --format json: the JSON table always lists every run (each cell's `seeds`); leave \
             out --no-runs"
        );
    }
    let report = match &options.stats {
        Some(bootstrap) => Some(stats_report(summaries, variants, bootstrap)?),
        None => None,
    };
    let Grid { envs, models } = grid(
        summaries,
        variants,
        options.paper,
        options.diagnostics,
        &options.metrics,
    )?;
    if options.format == TableFormat::Json {
        let object: BTreeMap<String, &BTreeMap<String, Cell>> = models
            .iter()
            .map(|((p, v), cells)| (variant_name(p, v), cells))
            .collect();
        let text = match report {
            // The table as without --stats under "table", the statistics beside it.
            Some(report) => serde_json::to_string_pretty(&serde_json::json!({
                "table": object,
                "bootstrap": report.bootstrap,
                "normalisation": report.normalisation,
                "stats": report.stats,
                "improvement": report.improvement,
                "notes": report.notes,
            })),
            None => serde_json::to_string_pretty(&object),
        };
        return Ok(text.expect("a table serialises") + "\n");
    }
    let mut rows: Vec<Vec<String>> = Vec::new();
    for ((policy, variant), cells) in &models {
        let name = variant_name(model_name(policy), variant);
        let row = |label: String, cell_text: &dyn Fn(&Cell) -> Option<String>| {
            std::iter::once(label)
                .chain(
                    envs.iter()
                        .map(|env| cells.get(env).and_then(cell_text).unwrap_or_default()),
                )
                .collect::<Vec<String>>()
        };
        let seeds = cells.values().map(|c| c.seeds.len()).max().unwrap_or(0);
        if options.runs {
            for k in 0..seeds {
                rows.push(row(format!("{name} run {}", k + 1), &|c| {
                    c.seeds.get(k).map(|(seed, r)| format!("{r:.1} (s{seed})"))
                }));
            }
        }
        if seeds > 0 {
            // Without the run rows, the count is what tells a five-seed cell from a one-seed one.
            let label = if options.runs {
                "mean ± std"
            } else {
                "mean ± std (runs)"
            };
            rows.push(row(format!("{name} {label}"), &|c| {
                let text = format!("{:.1} ± {:.1}", c.mean?, c.std?);
                Some(match options.runs {
                    true => text,
                    false => format!("{text} ({})", c.seeds.len()),
                })
            }));
            if options.diagnostics {
                rows.push(row(format!("{name} mean KL"), &|c| {
                    Some(format!("{:.4}", c.approx_kl?))
                }));
                rows.push(row(format!("{name} clip fraction"), &|c| {
                    Some(format!("{:.3}", c.clip_fraction?))
                }));
            }
            for column in &options.metrics.columns {
                let label = match options.metrics.last {
                    Some(n) => format!("{name} {column} (last {n})"),
                    None => format!("{name} {column}"),
                };
                rows.push(row(label, &|c| {
                    c.metrics.get(column).map(|&v| metric_text(v))
                }));
            }
        }
        if options.paper && cells.values().any(|c| c.paper.is_some()) {
            rows.push(row(
                format!("{name} paper (mean of {PAPER_RUNS_PER_MEAN})"),
                &|c| c.paper.map(|p| format!("{p:.0}")),
            ));
            if seeds > 0 {
                rows.push(row(format!("{name} ours / paper"), &|c| {
                    Some(format!("{:.2}", c.mean? / c.paper?))
                }));
            }
        }
    }
    let header: Vec<String> = std::iter::once("model".to_string())
        .chain(envs.iter().cloned())
        .collect();
    Ok(match options.format {
        TableFormat::Csv => std::iter::once(&header)
            .chain(&rows)
            .map(|r| r.join(",") + "\n")
            .collect(),
        TableFormat::Md | TableFormat::Json => {
            let line = |r: &Vec<String>| format!("| {} |\n", r.join(" | "));
            let rule = format!("|{}\n", "---|".repeat(header.len()));
            line(&header)
                + &rule
                + &rows.iter().map(line).collect::<String>()
                + &report.as_ref().map(render_markdown).unwrap_or_default()
        }
    })
}

/// A model's name with its variant label: `CoordiGraph (subequivariant=false)`, or just the name without one.
pub fn variant_name(name: &str, variant: &str) -> String {
    if variant.is_empty() {
        name.to_string()
    } else {
        format!("{name} ({variant})")
    }
}

/// A run's `config.json` as plain JSON, not as a [`crate::run::config::TrainConfig`]: a record keeps the config it
/// was trained with, which today's build may refuse to train, and reports need only some of its keys.
pub fn read_config_json(dir: &Path) -> anyhow::Result<serde_json::Value> {
    let path = dir.join(CONFIG_JSON);
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not JSON", path.display()))
}

/// Each run's variant label: `key=value` for each of `keys` (dotted config paths, labelled by their last part) that
/// its `config.json` has, joined by ", ". A key no run has is an error (a typo would otherwise merge the rows).
pub fn variant_labels(dirs: &[PathBuf], keys: &[String]) -> anyhow::Result<Vec<String>> {
    if keys.is_empty() {
        return Ok(vec![String::new(); dirs.len()]);
    }
    let mut labels = vec![Vec::new(); dirs.len()];
    let configs: Vec<serde_json::Value> = dirs
        .iter()
        .map(|dir| read_config_json(dir).context("--variant"))
        .collect::<anyhow::Result<_>>()?;
    for key in keys {
        let pointer = format!("/{}", key.replace('.', "/"));
        let short = key.rsplit('.').next().unwrap_or(key);
        let mut found = false;
        for (config, label) in configs.iter().zip(&mut labels) {
            if let Some(value) = config.pointer(&pointer) {
                found = true;
                let text = match value {
                    serde_json::Value::String(s) => s.clone(),
                    other => other.to_string(),
                };
                label.push(format!("{short}={text}"));
            }
        }
        if !found {
            bail!(
                "--variant {key}: none of the {} runs' {CONFIG_JSON} has this key",
                dirs.len()
            );
        }
    }
    Ok(labels.into_iter().map(|parts| parts.join(", ")).collect())
}

/// Loads and renders in one go, with a row group per model and combination of the `variants` keys.
pub fn table_of(
    dirs: &[PathBuf],
    options: &TableOptions,
    variants: &[String],
) -> anyhow::Result<String> {
    render_variants(
        &load_summaries(dirs)?,
        &variant_labels(dirs, variants)?,
        options,
    )
}
