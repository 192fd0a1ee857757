//! Re-training a run (or its record in `results/`) from its own `config.json` and comparing the new run's
//! `metrics.csv` with the record's, row by row and column by column: whether a record is what this build computes.
//!
//! Training is deterministic for a config and seed on any thread count, so a build that computes the same function
//! gives the same `metrics.csv` to the last digit; the first value that differs says where two builds part. Columns
//! only one side logs (a newer build's added diagnostic) are named and left out of the comparison.

use std::path::Path;

use anyhow::{bail, Context};

use super::metrics::{read_metrics_csv, MetricRow, METRICS_CSV};
use super::run_dir::{RunLocation, CONFIG_JSON, SUMMARY_JSON};
use super::train::{load_summary, train_new, train_resume, RunSummary};
use super::TrainConfig;

/// The first value that differs between a record's `metrics.csv` and a new run's.
#[derive(Debug, Clone, PartialEq)]
pub struct Difference {
    /// The row's iteration (the record's).
    pub iteration: u64,
    pub column: String,
    pub record: Option<f64>,
    pub run: Option<f64>,
}

/// Two `metrics.csv` files compared row by row over the columns both have.
#[derive(Debug, Clone, PartialEq)]
pub struct MetricsComparison {
    pub record_rows: usize,
    pub run_rows: usize,
    /// Rows equal in every shared column before the first difference (all the rows both have when none differs).
    pub identical_rows: usize,
    pub first_difference: Option<Difference>,
    /// The shared columns, `iteration` and `global_step` included.
    pub shared_columns: usize,
    pub only_in_record: Vec<String>,
    pub only_in_run: Vec<String>,
}

impl MetricsComparison {
    /// Every shared value of every row equal, and as many rows on both sides.
    pub fn identical(&self) -> bool {
        self.first_difference.is_none() && self.record_rows == self.run_rows
    }
}

/// Equal as logged: both empty, or the same number (bit for bit; NaN equals NaN, as both files print it alike).
fn same(a: Option<f64>, b: Option<f64>) -> bool {
    match (a, b) {
        (None, None) => true,
        (Some(a), Some(b)) => a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
        _ => false,
    }
}

fn columns(rows: &[MetricRow]) -> Vec<String> {
    rows.first()
        .map(|row| row.values.iter().map(|(key, _)| key.clone()).collect())
        .unwrap_or_default()
}

/// Compares `run` with `record` row by row (the rows both have) over the columns both log.
pub fn compare_metrics(record: &[MetricRow], run: &[MetricRow]) -> MetricsComparison {
    let (record_columns, run_columns) = (columns(record), columns(run));
    let shared: Vec<&String> = record_columns
        .iter()
        .filter(|c| run_columns.contains(c))
        .collect();
    let only = |a: &[String], b: &[String]| -> Vec<String> {
        a.iter().filter(|c| !b.contains(c)).cloned().collect()
    };
    let value = |row: &MetricRow, column: &str| {
        row.values
            .iter()
            .find(|(key, _)| key == column)
            .and_then(|(_, v)| *v)
    };
    let mut identical_rows = 0;
    let mut first_difference = None;
    'rows: for (a, b) in record.iter().zip(run) {
        let fixed = [
            ("iteration", a.iteration, b.iteration),
            ("global_step", a.global_step, b.global_step),
        ];
        for (column, x, y) in fixed {
            if x != y {
                first_difference = Some(Difference {
                    iteration: a.iteration,
                    column: column.to_string(),
                    record: Some(x as f64),
                    run: Some(y as f64),
                });
                break 'rows;
            }
        }
        for column in &shared {
            let (x, y) = (value(a, column), value(b, column));
            if !same(x, y) {
                first_difference = Some(Difference {
                    iteration: a.iteration,
                    column: column.to_string(),
                    record: x,
                    run: y,
                });
                break 'rows;
            }
        }
        identical_rows += 1;
    }
    MetricsComparison {
        record_rows: record.len(),
        run_rows: run.len(),
        identical_rows,
        first_difference,
        shared_columns: shared.len() + 2,
        only_in_record: only(&record_columns, &run_columns),
        only_in_run: only(&run_columns, &record_columns),
    }
}

/// A record re-trained: both summaries and their metrics compared.
#[derive(Debug)]
pub struct Reproduction {
    pub record: RunSummary,
    pub run: RunSummary,
    pub metrics: MetricsComparison,
}

impl Reproduction {
    /// The metrics identical and the final evaluation's returns too.
    pub fn reproduced(&self) -> bool {
        self.metrics.identical()
            && self.record.final_returns.len() == self.run.final_returns.len()
            && self
                .record
                .final_returns
                .iter()
                .zip(&self.run.final_returns)
                .all(|(&a, &b)| same(Some(a), Some(b)))
    }
}

/// Trains `record`'s config afresh in `out` (on `threads` threads when given: results do not depend on them) and
/// compares the new run with the record. A run already in `out` with the same config is resumed, or, if it has
/// finished, compared as it is, so an interrupted reproduction goes on where it stopped.
pub fn reproduce(
    record: &Path,
    out: &Path,
    threads: Option<usize>,
) -> anyhow::Result<Reproduction> {
    let config_path = record.join(CONFIG_JSON);
    if !config_path.is_file() {
        bail!(
            "{} is not a run or record: {CONFIG_JSON} is missing",
            record.display()
        );
    }
    let record_summary = load_summary(record).with_context(|| {
        format!(
            "{} has no finished run to reproduce ({SUMMARY_JSON})",
            record.display()
        )
    })?;
    let record_metrics = read_metrics_csv(record.join(METRICS_CSV))?;
    let overrides: Vec<String> = threads
        .map(|t| vec![format!("run.threads={t}")])
        .unwrap_or_default();
    let config = TrainConfig::from_file(&config_path, &overrides)?;
    let run_summary = if out.join(CONFIG_JSON).is_file() {
        let mut existing = TrainConfig::from_file(out.join(CONFIG_JSON), &[])?;
        existing.run.threads = config.run.threads;
        if existing.config_hash() != config.config_hash() {
            bail!(
                "{} holds another run: its {CONFIG_JSON} differs from {}'s (beyond run.threads); choose another --out",
                out.display(),
                config_path.display()
            );
        }
        if out.join(SUMMARY_JSON).is_file() {
            load_summary(out)?
        } else {
            train_resume(out)?
        }
    } else {
        train_new(config, &RunLocation::Exact(out.to_path_buf()))?
    };
    let run_metrics = read_metrics_csv(out.join(METRICS_CSV))?;
    Ok(Reproduction {
        metrics: compare_metrics(&record_metrics, &run_metrics),
        record: record_summary,
        run: run_summary,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(iteration: u64, values: &[(&str, Option<f64>)]) -> MetricRow {
        MetricRow {
            iteration,
            global_step: iteration * 100,
            values: values.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
        }
    }

    #[test]
    fn identical_rows_over_the_shared_columns_compare_equal() {
        let record = [
            row(1, &[("a", Some(1.5)), ("old", Some(2.0)), ("e", None)]),
            row(2, &[("a", Some(f64::NAN)), ("old", Some(3.0)), ("e", None)]),
        ];
        let run = [
            row(1, &[("a", Some(1.5)), ("e", None), ("new", Some(9.0))]),
            row(2, &[("a", Some(f64::NAN)), ("e", None), ("new", Some(8.0))]),
        ];
        let c = compare_metrics(&record, &run);
        assert!(c.identical(), "{c:?}");
        assert_eq!(c.identical_rows, 2);
        assert_eq!(c.shared_columns, 4);
        assert_eq!(c.only_in_record, ["old"]);
        assert_eq!(c.only_in_run, ["new"]);
    }

    #[test]
    fn the_first_difference_is_named_with_its_row_and_column() {
        let record = [
            row(1, &[("a", Some(1.0)), ("b", Some(2.0))]),
            row(2, &[("a", Some(1.0)), ("b", Some(2.0))]),
            row(3, &[("a", Some(0.0)), ("b", Some(5.0))]),
        ];
        // The last digit of b in row 2, then a's sign of zero in row 3: the first one counts.
        let run = [
            row(1, &[("a", Some(1.0)), ("b", Some(2.0))]),
            row(2, &[("a", Some(1.0)), ("b", Some(2.000_000_000_000_000_4))]),
            row(3, &[("a", Some(-0.0)), ("b", Some(5.0))]),
        ];
        let c = compare_metrics(&record, &run);
        assert!(!c.identical());
        assert_eq!(c.identical_rows, 1);
        let d = c.first_difference.unwrap();
        assert_eq!((d.iteration, d.column.as_str()), (2, "b"));
        assert_eq!(d.record, Some(2.0));
        // An empty value against a number differs; so does a missing row.
        let c = compare_metrics(&record[..1], &[row(1, &[("a", None), ("b", Some(2.0))])]);
        assert_eq!(c.first_difference.unwrap().column, "a");
        let c = compare_metrics(&record, &run[..1]);
        assert!(c.first_difference.is_none() && !c.identical(), "{c:?}");
        assert_eq!((c.identical_rows, c.record_rows, c.run_rows), (1, 3, 1));
        // The step counter is compared too.
        let mut shifted = record.clone();
        shifted[1].global_step += 1;
        let d = compare_metrics(&record, &shifted).first_difference.unwrap();
        assert_eq!((d.iteration, d.column.as_str()), (2, "global_step"));
    }
}
