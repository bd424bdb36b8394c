//! [`SensorLog`]: a CSV sensor log, streamed row by row.

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use super::{Cell, cells, csv_error, csv_reader, data_error};
use crate::error::{Error, Result};
use crate::preset::Preset;

/// Which columns of a log are the horde's sensors, in the horde's order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LogColumns {
    /// The columns whose header cells are these names, each appearing once.
    Named(Vec<String>),
    /// The first `n` columns.
    First(usize),
}

impl LogColumns {
    /// The columns a preset reads: its sensors by name when it names them,
    /// else the first as many columns as it counts sensors.
    pub fn of(preset: &Preset) -> LogColumns {
        if preset.sensors_named {
            LogColumns::Named(preset.sensors.clone())
        } else {
            LogColumns::First(preset.sensors.len())
        }
    }
}

/// A recorded sensor log, read one row at a time.
///
/// The header row names the columns; columns the horde does not read may
/// hold anything. A sensor's cell is a number, or empty or `NA` for a
/// missing reading (NaN); anything else, or a row with another number of
/// cells than the header, is an [`Error::Data`] naming the file and the line.
pub struct SensorLog {
    path: PathBuf,
    reader: csv::Reader<Box<dyn Read + Send>>,
    record: csv::StringRecord,
    /// The column of each sensor.
    columns: Vec<usize>,
    names: Vec<String>,
    rows: u64,
    /// The line of the row read last (the header's before the first).
    line: u64,
    len_bytes: Option<u64>,
}

impl SensorLog {
    /// Opens the log at `path` and finds `columns` in its header.
    pub fn open(path: impl AsRef<Path>, columns: &LogColumns) -> Result<SensorLog> {
        let path = path.as_ref();
        let file = File::open(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let len = file.metadata().ok().map(|m| m.len());
        let mut log = SensorLog::from_reader(path, BufReader::new(file), columns)?;
        log.len_bytes = len;
        Ok(log)
    }

    /// A log read from `reader`; `path` names it in errors.
    pub fn from_reader(
        path: impl AsRef<Path>,
        reader: impl Read + Send + 'static,
        columns: &LogColumns,
    ) -> Result<SensorLog> {
        let path = path.as_ref().to_path_buf();
        let boxed: Box<dyn Read + Send> = Box::new(reader);
        let mut reader = csv_reader(boxed);
        let header = reader.headers().map_err(|e| csv_error(&path, e))?.clone();
        if header.is_empty() {
            return Err(data_error(&path, 1, "no header row naming the sensors"));
        }
        let (columns, names) = find_columns(&path, &header, columns)?;
        Ok(SensorLog {
            path,
            reader,
            record: csv::StringRecord::new(),
            columns,
            names,
            rows: 0,
            line: 1,
            len_bytes: None,
        })
    }

    /// The sensors' names, in the horde's order (as the header spells them).
    pub fn sensors(&self) -> &[String] {
        &self.names
    }

    /// The log's file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Rows read so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Bytes of the file read so far.
    pub fn bytes_read(&self) -> u64 {
        self.reader.position().byte()
    }

    /// The file's length in bytes, when it was opened from a file.
    pub fn len_bytes(&self) -> Option<u64> {
        self.len_bytes
    }

    /// Reads the next row's sensor readings into `out`, in the horde's order;
    /// false at the end of the log.
    pub fn read(&mut self, out: &mut Vec<f64>) -> Result<bool> {
        let more = self
            .reader
            .read_record(&mut self.record)
            .map_err(|e| csv_error(&self.path, e))?;
        if !more {
            return Ok(false);
        }
        self.line = self
            .record
            .position()
            .map_or(self.line + 1, csv::Position::line);
        let row = cells(&self.path, &self.record)?;
        out.clear();
        for (k, &column) in self.columns.iter().enumerate() {
            match row[column] {
                Cell(Some(v)) => out.push(v),
                Cell(None) => {
                    return Err(self.error(format!(
                        "sensor '{}' (column {}) reads '{}', which is not a number",
                        self.names[k],
                        column + 1,
                        &self.record[column]
                    )));
                }
            }
        }
        self.rows += 1;
        Ok(true)
    }

    /// An [`Error::Data`] at the line of the row read last (the header's
    /// before the first row).
    pub fn error(&self, why: impl Into<String>) -> Error {
        data_error(&self.path, self.line, why)
    }

    /// [`error`](Self::error) at `line` of the file.
    pub fn error_at(&self, line: u64, why: impl Into<String>) -> Error {
        data_error(&self.path, line, why)
    }

    /// The line of the file the last row read was on.
    pub fn line(&self) -> u64 {
        self.line
    }
}

/// Each sensor's column and name in `header`.
fn find_columns(
    path: &Path,
    header: &csv::StringRecord,
    columns: &LogColumns,
) -> Result<(Vec<usize>, Vec<String>)> {
    let listing = || header.iter().collect::<Vec<_>>().join(", ");
    match columns {
        LogColumns::First(n) if *n > header.len() => Err(data_error(
            path,
            1,
            format!(
                "the horde reads the first {n} columns, the header has {} ({})",
                header.len(),
                listing()
            ),
        )),
        LogColumns::First(n) => Ok((
            (0..*n).collect(),
            header.iter().take(*n).map(String::from).collect(),
        )),
        LogColumns::Named(names) => {
            let mut found = Vec::with_capacity(names.len());
            for name in names {
                let mut at = header.iter().enumerate().filter(|(_, h)| h == name);
                match (at.next(), at.next()) {
                    (Some((k, _)), None) => found.push(k),
                    (None, _) => {
                        return Err(data_error(
                            path,
                            1,
                            format!("no column '{name}' (the header has: {})", listing()),
                        ));
                    }
                    (Some((a, _)), Some((b, _))) => {
                        return Err(data_error(
                            path,
                            1,
                            format!(
                                "column '{name}' appears twice (columns {} and {})",
                                a + 1,
                                b + 1
                            ),
                        ));
                    }
                }
            }
            Ok((found, names.clone()))
        }
    }
}
