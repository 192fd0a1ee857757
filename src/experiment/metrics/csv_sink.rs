//! An append-only CSV file of per-iteration rows whose first column is the iteration, and its truncation for
//! resuming. Rows are flushed one by one so a crash loses at most the row being written.

use std::fs::{self, File, OpenOptions};
use std::path::{Path, PathBuf};

use csv::StringRecord;

use super::MetricsError;

pub(super) struct CsvSink {
    path: PathBuf,
    writer: csv::Writer<File>,
    /// Set by the first row (or by the rows kept on resume); every later row must match it.
    header: Option<Vec<String>>,
}

impl CsvSink {
    /// Starts a new file; refuses to replace an existing one (run directories are never reused).
    pub(super) fn create(path: &Path) -> Result<CsvSink, MetricsError> {
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(MetricsError::io("create", path))?;
        Ok(Self::over(path, file, None))
    }

    /// Reopens `path` keeping exactly the complete rows up to the first one whose iteration exceeds
    /// `up_to_iteration` (or that is torn or unreadable), cutting the file there; returns the header and the kept
    /// rows.
    ///
    /// The kept bytes are the file's own, untouched, so a resumed file equals an uninterrupted one.
    pub(super) fn resume(
        path: &Path,
        up_to_iteration: u64,
    ) -> Result<(CsvSink, Vec<String>, Vec<StringRecord>), MetricsError> {
        let bytes = match fs::read(path) {
            Ok(bytes) => bytes,
            Err(error) if error.kind() == std::io::ErrorKind::NotFound => {
                return Ok((Self::create(path)?, Vec::new(), Vec::new()))
            }
            Err(error) => return Err(MetricsError::io("read", path)(error)),
        };
        let (keep_len, header, rows) = complete_rows_up_to(&bytes, up_to_iteration);
        let file = OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(MetricsError::io("open", path))?;
        file.set_len(keep_len as u64)
            .map_err(MetricsError::io("truncate", path))?;
        let established = (!rows.is_empty()).then(|| header.clone());
        Ok((Self::over(path, file, established), header, rows))
    }

    fn over(path: &Path, file: File, header: Option<Vec<String>>) -> CsvSink {
        CsvSink {
            path: path.to_path_buf(),
            writer: csv::Writer::from_writer(file),
            header,
        }
    }

    /// Appends one row; the first row also writes `header`, later rows must have the same one.
    pub(super) fn write(
        &mut self,
        header: Vec<String>,
        fields: &[String],
        iteration: u64,
    ) -> Result<(), MetricsError> {
        match &self.header {
            Some(expected) if *expected != header => {
                return Err(MetricsError::KeyMismatch {
                    iteration,
                    expected: expected[2..].to_vec(),
                    got: header[2..].to_vec(),
                })
            }
            Some(_) => {}
            None => {
                self.writer
                    .write_record(&header)
                    .map_err(self.csv_error())?;
                self.header = Some(header);
            }
        }
        self.writer.write_record(fields).map_err(self.csv_error())?;
        self.writer
            .flush()
            .map_err(MetricsError::io("write", &self.path))
    }

    fn csv_error(&self) -> impl FnOnce(csv::Error) -> MetricsError {
        let path = self.path.clone();
        move |source| MetricsError::Csv { path, source }
    }
}

/// Length of the prefix to keep, the header, and the rows in it.
fn complete_rows_up_to(
    bytes: &[u8],
    up_to_iteration: u64,
) -> (usize, Vec<String>, Vec<StringRecord>) {
    let complete = |end: u64| end > 0 && bytes[end as usize - 1] == b'\n';
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .from_reader(bytes);
    let mut record = StringRecord::new();
    let header = match reader.read_record(&mut record) {
        Ok(true) if complete(reader.position().byte()) => {
            record.iter().map(str::to_string).collect::<Vec<_>>()
        }
        _ => return (0, Vec::new(), Vec::new()),
    };
    let mut keep_len = reader.position().byte();
    let mut rows = Vec::new();
    loop {
        match reader.read_record(&mut record) {
            Ok(true) if complete(reader.position().byte()) && record.len() == header.len() => {}
            _ => break,
        }
        match record.get(0).and_then(|field| field.parse::<u64>().ok()) {
            Some(iteration) if iteration <= up_to_iteration => {}
            _ => break,
        }
        keep_len = reader.position().byte();
        rows.push(record.clone());
    }
    if rows.is_empty() {
        // No rows: back to an empty file, as an uninterrupted run has before its first row.
        keep_len = 0;
    }
    (keep_len as usize, header, rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = "iteration,global_step,x\n1,10,0.5\n2,20,\n3,30,1e-7\n";

    fn kept(bytes: &str, up_to: u64) -> (String, usize) {
        let (len, _, rows) = complete_rows_up_to(bytes.as_bytes(), up_to);
        (bytes[..len].to_string(), rows.len())
    }

    #[test]
    fn rows_after_the_iteration_are_cut() {
        assert_eq!(kept(FILE, 3), (FILE.to_string(), 3));
        assert_eq!(
            kept(FILE, 2),
            ("iteration,global_step,x\n1,10,0.5\n2,20,\n".to_string(), 2)
        );
        assert_eq!(kept(FILE, 0), (String::new(), 0));
    }

    #[test]
    fn torn_rows_and_headers_are_cut() {
        let torn = "iteration,global_step,x\n1,10,0.5\n2,20,0.2";
        assert_eq!(kept(torn, 9).1, 1);
        let short = "iteration,global_step,x\n1,10,0.5\n2,20\n";
        assert_eq!(kept(short, 9).1, 1);
        assert_eq!(kept("iteration,glob", 9), (String::new(), 0));
        assert_eq!(kept("", 9), (String::new(), 0));
        let garbage = "iteration,global_step,x\n1,10,0.5\nxx,20,0.2\n2,20,0.1\n";
        assert_eq!(kept(garbage, 9).1, 1);
    }

    #[test]
    fn a_new_file_never_replaces_an_old_one() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.csv");
        fs::write(&path, FILE).unwrap();
        assert!(CsvSink::create(&path).is_err());
        assert_eq!(fs::read_to_string(&path).unwrap(), FILE);
    }
}
