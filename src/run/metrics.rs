//! Per-iteration training metrics, written as they come to three files in the run directory:
//!
//! * `metrics.csv`: iteration, global step and the named values, in the order of the first row. It holds no
//!   wall-clock time, so for a given seed it is the same file bit for bit, resumed or not.
//!   A row need not have every column: a key the file has and the row lacks is an empty cell, and a key the
//!   file lacks widens it (see [`MetricsLogger::log_at`]), so a run resumed by a binary that logs other
//!   metrics goes on in the same file.
//! * `timing.csv`: the wall-clock time each row was logged at.
//! * `metrics.mcap`: the same values on Foxglove-ready channels (see `mcap_sink`), log times from the clock.
//!
//! The CSV is the record: on resume the MCAP file is rebuilt from it.

mod csv_sink;
mod mcap_sink;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use csv::StringRecord;

use csv_sink::CsvSink;
use mcap_sink::McapSink;

pub use mcap_sink::{CHARTS_TOPIC, EVAL_TOPIC, LOSSES_TOPIC};

pub const METRICS_CSV: &str = "metrics.csv";
pub const TIMING_CSV: &str = "timing.csv";
pub const METRICS_MCAP: &str = "metrics.mcap";

/// The metric names the training loop logs, in this column order.
pub mod keys {
    pub const POLICY_LOSS: &str = "policy_loss";
    pub const VALUE_LOSS: &str = "value_loss";
    pub const ENTROPY: &str = "entropy";
    pub const APPROX_KL: &str = "approx_kl";
    pub const OLD_APPROX_KL: &str = "old_approx_kl";
    pub const CLIP_FRACTION: &str = "clip_fraction";
    pub const EXPLAINED_VARIANCE: &str = "explained_variance";
    /// Mean return of the episodes that finished during the iteration; empty when none did.
    pub const EPISODIC_RETURN: &str = "episodic_return";
    pub const EPISODIC_LENGTH: &str = "episodic_length";
    pub const LEARNING_RATE: &str = "learning_rate";
    pub const STEPS_PER_SECOND: &str = "steps_per_second";
    pub const GRAD_NORM: &str = "grad_norm";
    pub const KL_PENALTY: &str = "kl_penalty";
    /// Evaluation results; empty on iterations without an evaluation.
    pub const EVAL_RETURN_MEAN: &str = "eval_return_mean";
    pub const EVAL_RETURN_STD: &str = "eval_return_std";
    pub const EVAL_EPISODES: &str = "eval_episodes";
}

/// Every standard key, in column order.
/// `steps_per_second` is not among them: it depends on the machine, and `metrics.csv` must not.
pub const STANDARD_KEYS: [&str; 15] = [
    keys::POLICY_LOSS,
    keys::VALUE_LOSS,
    keys::ENTROPY,
    keys::APPROX_KL,
    keys::OLD_APPROX_KL,
    keys::CLIP_FRACTION,
    keys::EXPLAINED_VARIANCE,
    keys::EPISODIC_RETURN,
    keys::EPISODIC_LENGTH,
    keys::LEARNING_RATE,
    keys::GRAD_NORM,
    keys::KL_PENALTY,
    keys::EVAL_RETURN_MEAN,
    keys::EVAL_RETURN_STD,
    keys::EVAL_EPISODES,
];

/// Keys plotted on the losses channel; keys starting with [`EVAL_PREFIX`] go to `/eval`, the rest to charts.
pub const LOSS_KEYS: [&str; 9] = [
    keys::POLICY_LOSS,
    keys::VALUE_LOSS,
    keys::ENTROPY,
    keys::APPROX_KL,
    keys::OLD_APPROX_KL,
    keys::CLIP_FRACTION,
    keys::EXPLAINED_VARIANCE,
    keys::GRAD_NORM,
    keys::KL_PENALTY,
];

pub const EVAL_PREFIX: &str = "eval_";

/// The first two CSV columns.
const FIXED_COLUMNS: [&str; 2] = ["iteration", "global_step"];

/// One iteration's metrics: named values in a fixed order; `None` is an empty cell (e.g. no episode ended).
#[derive(Debug, Clone, PartialEq)]
pub struct MetricRow {
    pub iteration: u64,
    pub global_step: u64,
    pub values: Vec<(String, Option<f64>)>,
}

impl MetricRow {
    pub fn new(iteration: u64, global_step: u64) -> MetricRow {
        MetricRow {
            iteration,
            global_step,
            values: Vec::new(),
        }
    }

    /// A row with every key of [`STANDARD_KEYS`], all empty, to fill in with [`MetricRow::set`].
    pub fn standard(iteration: u64, global_step: u64) -> MetricRow {
        let mut row = MetricRow::new(iteration, global_step);
        row.values = STANDARD_KEYS
            .iter()
            .map(|key| (key.to_string(), None))
            .collect();
        row
    }

    /// Sets `key`, keeping its place if it is already there and appending it otherwise.
    pub fn set(&mut self, key: &str, value: impl Into<Option<f64>>) -> &mut MetricRow {
        let value = value.into();
        match self.values.iter_mut().find(|(name, _)| name == key) {
            Some(entry) => entry.1 = value,
            None => self.values.push((key.to_string(), value)),
        }
        self
    }

    /// The value of `key`, if the row has it and it is not empty.
    pub fn get(&self, key: &str) -> Option<f64> {
        self.values
            .iter()
            .find(|(name, _)| name == key)
            .and_then(|(_, value)| *value)
    }

    pub fn keys(&self) -> impl Iterator<Item = &str> {
        self.values.iter().map(|(name, _)| name.as_str())
    }

    /// Names must be lower-case identifiers, unique, and not the fixed columns, so they are valid CSV headers
    /// and JSON fields as they stand.
    fn check_keys(&self) -> Result<(), MetricsError> {
        for (index, key) in self.keys().enumerate() {
            let valid = !key.is_empty()
                && key
                    .chars()
                    .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
                && !FIXED_COLUMNS.contains(&key);
            if !valid {
                return Err(MetricsError::InvalidKey(key.to_string()));
            }
            if self.keys().take(index).any(|earlier| earlier == key) {
                return Err(MetricsError::DuplicateKey(key.to_string()));
            }
        }
        Ok(())
    }

    fn header(&self) -> Vec<String> {
        FIXED_COLUMNS
            .iter()
            .copied()
            .chain(self.keys())
            .map(str::to_string)
            .collect()
    }

    /// This row's values under `keys`, in their order: empty for a key the row lacks, and keys not in `keys`
    /// left out.
    fn aligned(&self, keys: &[String]) -> MetricRow {
        MetricRow {
            iteration: self.iteration,
            global_step: self.global_step,
            values: keys
                .iter()
                .map(|key| (key.clone(), self.get(key)))
                .collect(),
        }
    }

    fn fields(&self) -> Vec<String> {
        let mut fields = vec![self.iteration.to_string(), self.global_step.to_string()];
        fields.extend(self.values.iter().map(|(_, value)| format_value(*value)));
        fields
    }

    fn from_record(
        header: &[String],
        record: &StringRecord,
        path: &Path,
    ) -> Result<MetricRow, MetricsError> {
        let bad = |message: String| MetricsError::Parse {
            path: path.to_path_buf(),
            message,
        };
        let integer = |index: usize| {
            record[index].parse::<u64>().map_err(|_| {
                bad(format!(
                    "{} {:?} is not an unsigned integer",
                    header[index], &record[index]
                ))
            })
        };
        let mut row = MetricRow::new(integer(0)?, integer(1)?);
        for (key, text) in header.iter().zip(record.iter()).skip(FIXED_COLUMNS.len()) {
            let value = match text {
                "" => None,
                text => Some(text.parse::<f64>().map_err(|_| {
                    bad(format!(
                        "iteration {}: {key} {text:?} is not a number",
                        row.iteration
                    ))
                })?),
            };
            row.values.push((key.clone(), value));
        }
        Ok(row)
    }
}

/// Shortest text that parses back to the same `f64` (Rust's `Debug`, which switches to exponent notation for
/// very small and very large magnitudes); empty for `None`.
fn format_value(value: Option<f64>) -> String {
    value.map(|value| format!("{value:?}")).unwrap_or_default()
}

/// The run's config and build record (their JSON texts), stored in the MCAP file as metadata.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunMetadata {
    pub config_json: String,
    pub build_json: String,
}

/// Why metrics could not be written or read back.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    #[error("cannot {action} {}", path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}", path.display())]
    Csv { path: PathBuf, source: csv::Error },
    #[error("{}", path.display())]
    Mcap {
        path: PathBuf,
        source: mcap::McapError,
    },
    #[error("{}: {message}", path.display())]
    Parse { path: PathBuf, message: String },
    #[error("metric key {0:?} must be a non-empty lower-case identifier other than iteration and global_step")]
    InvalidKey(String),
    #[error("metric key {0:?} appears twice in a row")]
    DuplicateKey(String),
}

impl MetricsError {
    fn io(action: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> MetricsError {
        let path = path.to_path_buf();
        move |source| MetricsError::Io {
            action,
            path,
            source,
        }
    }
}

/// Writes metric rows to `metrics.csv`, `timing.csv` and `metrics.mcap` in a run directory.
pub struct MetricsLogger {
    dir: PathBuf,
    metadata: RunMetadata,
    metrics: CsvSink,
    timing: CsvSink,
    mcap: McapSink,
    rows: u64,
    last_iteration: Option<u64>,
}

impl MetricsLogger {
    /// Starts the metric files in `dir`; refuses if `metrics.csv` or `timing.csv` already exist.
    pub fn create(dir: &Path, metadata: &RunMetadata) -> Result<MetricsLogger, MetricsError> {
        let metrics = CsvSink::create(&dir.join(METRICS_CSV))?;
        let timing = CsvSink::create(&dir.join(TIMING_CSV))?;
        let mcap = McapSink::create(&dir.join(METRICS_MCAP), metadata)?;
        Ok(MetricsLogger {
            dir: dir.to_path_buf(),
            metadata: metadata.clone(),
            metrics,
            timing,
            mcap,
            rows: 0,
            last_iteration: None,
        })
    }

    /// Reopens the metric files of an interrupted run that resumes from the checkpoint of `up_to_iteration`
    /// (0 when starting over): keeps exactly the rows with iteration ≤ it, and rebuilds `metrics.mcap` from them
    /// with their recorded times.
    ///
    /// The training loop must log an iteration's row before writing its checkpoint, so that every checkpoint's
    /// rows are on disk.
    pub fn resume(
        dir: &Path,
        up_to_iteration: u64,
        metadata: &RunMetadata,
    ) -> Result<MetricsLogger, MetricsError> {
        let metrics_path = dir.join(METRICS_CSV);
        let (metrics, header, records) = CsvSink::resume(&metrics_path, up_to_iteration)?;
        let (timing, _, timing_records) = CsvSink::resume(&dir.join(TIMING_CSV), up_to_iteration)?;
        let rows = match records.is_empty() {
            true => Vec::new(),
            false => rows_with_header(&metrics_path, &header, &records)?,
        };
        let mcap = McapSink::rebuild(
            &dir.join(METRICS_MCAP),
            metadata,
            timed(&rows, &log_times(&timing_records)),
        )?;
        Ok(MetricsLogger {
            dir: dir.to_path_buf(),
            metadata: metadata.clone(),
            metrics,
            timing,
            mcap,
            rows: rows.len() as u64,
            last_iteration: rows.last().map(|row| row.iteration),
        })
    }

    /// Logs a row at the current wall-clock time.
    pub fn log(&mut self, row: &MetricRow) -> Result<(), MetricsError> {
        let now = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |since| since.as_nanos() as u64);
        self.log_at(row, now)
    }

    /// Logs a row as of `unix_time_ns`, under the file's columns: the first row sets them; a later row's value
    /// goes under its key's column, a column the row has no key for gets an empty cell, and a key the file has
    /// no column for widens it first. The new column takes the place the row gives it (after the key before
    /// it), the columns already there keep their order, and earlier rows get empty cells in it: `metrics.csv`
    /// is rewritten atomically with the wider header and `metrics.mcap` rebuilt from it. A row with an invalid or
    /// repeated key is rejected before anything is written.
    pub fn log_at(&mut self, row: &MetricRow, unix_time_ns: u64) -> Result<(), MetricsError> {
        row.check_keys()?;
        let keys = match self.metrics.header() {
            None => row.keys().map(str::to_string).collect(),
            Some(header) => {
                let columns = &header[FIXED_COLUMNS.len()..];
                let keys = widened_keys(columns, row);
                if keys.len() > columns.len() {
                    self.widen(&keys)?;
                }
                keys
            }
        };
        let row = row.aligned(&keys);
        self.metrics.write(&row.header(), &row.fields())?;
        self.timing.write(
            &["iteration", "global_step", "unix_time_ns"].map(String::from),
            &[
                row.iteration.to_string(),
                row.global_step.to_string(),
                unix_time_ns.to_string(),
            ],
        )?;
        self.mcap.write(&row, unix_time_ns)?;
        self.rows += 1;
        self.last_iteration = Some(row.iteration);
        Ok(())
    }

    /// Rewrites `metrics.csv` with the metric columns `keys` (a superset of its own) and rebuilds `metrics.mcap`
    /// from it, so that its channels carry the new keys too.
    fn widen(&mut self, keys: &[String]) -> Result<(), MetricsError> {
        let header = FIXED_COLUMNS
            .iter()
            .map(|column| column.to_string())
            .chain(keys.iter().cloned())
            .collect();
        self.metrics.widen(header)?;
        let rows = read_metrics_csv(self.dir.join(METRICS_CSV))?;
        let timing_path = self.dir.join(TIMING_CSV);
        let timing_records = csv::Reader::from_path(&timing_path)
            .and_then(|mut reader| reader.records().collect::<Result<Vec<_>, _>>())
            .map_err(|source| MetricsError::Csv {
                path: timing_path,
                source,
            })?;
        self.mcap = McapSink::rebuild(
            &self.dir.join(METRICS_MCAP),
            &self.metadata,
            timed(&rows, &log_times(&timing_records)),
        )?;
        Ok(())
    }

    /// Rows in the files, including those kept on resume.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    pub fn last_iteration(&self) -> Option<u64> {
        self.last_iteration
    }

    /// Completes the MCAP file with its summary and index (dropping the logger does too, silently).
    pub fn finish(mut self) -> Result<(), MetricsError> {
        self.mcap.finish()
    }
}

/// Reads a `metrics.csv` back into rows.
pub fn read_metrics_csv(path: impl AsRef<Path>) -> Result<Vec<MetricRow>, MetricsError> {
    let path = path.as_ref();
    let csv_error = |source| MetricsError::Csv {
        path: path.to_path_buf(),
        source,
    };
    let mut reader = csv::Reader::from_path(path).map_err(csv_error)?;
    let header: Vec<String> = reader
        .headers()
        .map_err(csv_error)?
        .iter()
        .map(str::to_string)
        .collect();
    let records = reader
        .records()
        .collect::<Result<Vec<_>, _>>()
        .map_err(csv_error)?;
    rows_with_header(path, &header, &records)
}

/// `columns` with the keys of `row` they lack: each new key right after the key the row has before it (first
/// when it is the row's first), so the columns keep their order and a resumed run's header is the one a fresh
/// run of the binary that logs the row would write (as far as the columns it no longer logs allow).
fn widened_keys(columns: &[String], row: &MetricRow) -> Vec<String> {
    let mut keys = columns.to_vec();
    let mut next = 0;
    for key in row.keys() {
        match keys.iter().position(|column| column == key) {
            Some(at) => next = at + 1,
            None => {
                keys.insert(next, key.to_string());
                next += 1;
            }
        }
    }
    keys
}

/// Iteration → log time, from `timing.csv`'s records.
fn log_times(timing_records: &[StringRecord]) -> BTreeMap<u64, u64> {
    timing_records
        .iter()
        .filter_map(|record| Some((record[0].parse().ok()?, record.get(2)?.parse().ok()?)))
        .collect()
}

/// Each row with its log time; a row whose time was lost (a crash between the two files) is placed at the
/// previous row's time.
fn timed<'a>(
    rows: &'a [MetricRow],
    times: &'a BTreeMap<u64, u64>,
) -> impl Iterator<Item = (&'a MetricRow, u64)> + 'a {
    rows.iter().scan(0, move |last_time, row| {
        *last_time = times.get(&row.iteration).copied().unwrap_or(*last_time);
        Some((row, *last_time))
    })
}

/// Rows from records whose header is the fixed columns plus metric keys.
fn rows_with_header(
    path: &Path,
    header: &[String],
    records: &[StringRecord],
) -> Result<Vec<MetricRow>, MetricsError> {
    if header.len() < FIXED_COLUMNS.len() || header[..2] != FIXED_COLUMNS {
        return Err(MetricsError::Parse {
            path: path.to_path_buf(),
            message: format!("header {header:?} does not start with iteration,global_step"),
        });
    }
    records
        .iter()
        .map(|record| MetricRow::from_record(header, record, path))
        .collect()
}

#[cfg(test)]
mod tests;
