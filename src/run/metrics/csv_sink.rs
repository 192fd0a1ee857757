//! An append-only CSV file of per-iteration rows whose first column is the iteration, its truncation for
//! resuming, and its atomic rewrite with more columns. Rows are flushed one by one so a crash loses at most the
//! row being written.

use std::fs::{self, File, OpenOptions};
use std::path::{Path, PathBuf};

use csv::StringRecord;

use super::MetricsError;
use crate::run::atomic_file::write_atomic;

pub(super) struct CsvSink {
    path: PathBuf,
    writer: csv::Writer<File>,
    /// Set by the first row (or by the rows kept on resume); later rows come in its order, and
    /// [`CsvSink::widen`] adds columns to it.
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

    /// The columns, once the first row (or the rows kept on resume) has set them.
    pub(super) fn header(&self) -> Option<&[String]> {
        self.header.as_deref()
    }

    /// Appends one row whose fields are in the order of `header`; the first row also writes `header`. Later rows
    /// must come with the established header (widen the file first with [`CsvSink::widen`]).
    pub(super) fn write(
        &mut self,
        header: &[String],
        fields: &[String],
    ) -> Result<(), MetricsError> {
        match &self.header {
            Some(established) => debug_assert_eq!(established, header, "{}", self.path.display()),
            None => {
                self.writer.write_record(header).map_err(self.csv_error())?;
                self.header = Some(header.to_vec());
            }
        }
        self.writer.write_record(fields).map_err(self.csv_error())?;
        self.writer
            .flush()
            .map_err(MetricsError::io("write", &self.path))
    }

    /// Replaces the file by one with the columns of `header`, which must hold every column the file has: each
    /// row keeps its values under their column names, with empty cells in the new columns. Before the first row
    /// there is nothing to rewrite (that row writes its own header).
    ///
    /// The new file is written beside the old one, synced and renamed over it, so a crash leaves either file
    /// whole; later rows are appended to the new one.
    pub(super) fn widen(&mut self, header: Vec<String>) -> Result<(), MetricsError> {
        let Some(established) = self.header.clone() else {
            return Ok(());
        };
        if let Some(lost) = established.iter().find(|old| !header.contains(old)) {
            return Err(MetricsError::Parse {
                path: self.path.clone(),
                message: format!(
                    "widening the header to {header:?} would drop its column {lost:?}"
                ),
            });
        }
        let source: Vec<Option<usize>> = header
            .iter()
            .map(|column| established.iter().position(|old| old == column))
            .collect();
        self.writer
            .flush()
            .map_err(MetricsError::io("write", &self.path))?;
        let bytes = fs::read(&self.path).map_err(MetricsError::io("read", &self.path))?;
        let mut reader = csv::Reader::from_reader(bytes.as_slice());
        let on_disk = reader.headers().map_err(self.csv_error())?;
        if on_disk.iter().ne(established.iter()) {
            return Err(MetricsError::Parse {
                path: self.path.clone(),
                message: format!(
                    "header {:?} is not the {established:?} it was written with",
                    on_disk.iter().collect::<Vec<_>>()
                ),
            });
        }
        let mut widened = csv::Writer::from_writer(Vec::new());
        widened.write_record(&header).map_err(self.csv_error())?;
        for record in reader.records() {
            // The reader refuses rows of another length than the header's.
            let record = record.map_err(self.csv_error())?;
            let fields = source
                .iter()
                .map(|index| index.map_or("", |index| &record[index]));
            widened.write_record(fields).map_err(self.csv_error())?;
        }
        let widened = widened
            .into_inner()
            .map_err(|error| MetricsError::io("write", &self.path)(error.into_error()))?;
        write_atomic(&self.path, &widened).map_err(MetricsError::io("rewrite", &self.path))?;
        let file = OpenOptions::new()
            .append(true)
            .open(&self.path)
            .map_err(MetricsError::io("open", &self.path))?;
        self.writer = csv::Writer::from_writer(file);
        self.header = Some(header);
        Ok(())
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

    fn strings(fields: &[&str]) -> Vec<String> {
        fields.iter().map(|field| field.to_string()).collect()
    }

    #[test]
    fn widening_moves_each_value_under_its_column_and_appends_after() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.csv");
        fs::write(&path, FILE).unwrap();
        let (mut sink, _, rows) = CsvSink::resume(&path, 9).unwrap();
        assert_eq!(rows.len(), 3);
        let header = strings(&["iteration", "global_step", "w", "x", "y"]);
        sink.widen(header.clone()).unwrap();
        sink.write(&header, &strings(&["4", "40", "1", "2", "3"]))
            .unwrap();
        assert_eq!(
            fs::read_to_string(&path).unwrap(),
            "iteration,global_step,w,x,y\n1,10,,0.5,\n2,20,,,\n3,30,,1e-7,\n4,40,1,2,3\n"
        );
        assert!(!dir.path().join("m.csv.tmp").exists());
    }

    #[test]
    fn widening_never_drops_a_column_or_rewrites_a_file_changed_under_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.csv");
        fs::write(&path, FILE).unwrap();
        let (mut sink, _, _) = CsvSink::resume(&path, 9).unwrap();
        let error = sink
            .widen(strings(&["iteration", "global_step", "y"]))
            .unwrap_err();
        assert!(
            error.to_string().contains("drop its column \"x\""),
            "{error}"
        );
        fs::write(&path, "iteration,global_step,z\n1,10,0.5\n").unwrap();
        let error = sink
            .widen(strings(&["iteration", "global_step", "x", "y"]))
            .unwrap_err();
        assert!(error.to_string().contains("is not the"), "{error}");
        assert_eq!(
            fs::read_to_string(&path).unwrap(),
            "iteration,global_step,z\n1,10,0.5\n"
        );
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
