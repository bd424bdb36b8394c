//! Demons' predictions as a CSV file: which demons, writing, reading back.
//!
//! The header is `row`, then one column per demon, `ID: NAME`; each line
//! holds a log row's index and the predictions the horde made on that row's
//! observation, written with Rust's shortest exact formatting, so that they
//! read back bit for bit.

use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::{Path, PathBuf};
use std::str::FromStr;

use super::{Cell, RowTaken, cells, csv_error, csv_reader, data_error};
use crate::error::{Error, Result};
use crate::horde::{DemonId, Horde};

/// Demons chosen by id (`12`), id range (`0..12`, end excluded) or name
/// pattern (`temp*`: `*` matches any run of characters, `?` any one;
/// without either the whole name must match), as a comma-separated list.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DemonSelection(Vec<Selector>);

#[derive(Clone, Debug, PartialEq, Eq)]
enum Selector {
    Id(usize),
    Range(usize, usize),
    Pattern(String),
}

impl FromStr for DemonSelection {
    type Err = Error;

    fn from_str(text: &str) -> Result<Self> {
        let mut items = Vec::new();
        for item in text.split(',').map(str::trim) {
            if item.is_empty() {
                return Err(Error::invalid(
                    "demon selection",
                    format!("'{text}' has an empty item"),
                ));
            }
            let range = item
                .split_once("..")
                .and_then(|(a, b)| Some((a.parse().ok()?, b.parse().ok()?)));
            items.push(match (item.parse(), range) {
                (Ok(id), _) => Selector::Id(id),
                (_, Some((a, b))) => Selector::Range(a, b),
                _ => Selector::Pattern(item.to_string()),
            });
        }
        Ok(DemonSelection(items))
    }
}

impl DemonSelection {
    /// The ids, ascending, of the demons (given by name, in id order) that
    /// any item selects; an item that selects none is an error naming it.
    pub fn select<S: AsRef<str>>(&self, names: &[S]) -> Result<Vec<usize>> {
        let mut chosen = vec![false; names.len()];
        for item in &self.0 {
            let mut any = false;
            let mut pick = |k: usize| {
                chosen[k] = true;
                any = true;
            };
            match item {
                Selector::Id(id) if *id < names.len() => pick(*id),
                Selector::Range(a, b) if a < b && *b <= names.len() => (*a..*b).for_each(pick),
                Selector::Pattern(p) => (0..names.len())
                    .filter(|&k| glob(p, names[k].as_ref()))
                    .for_each(pick),
                _ => {}
            }
            if !any {
                let what = match item {
                    Selector::Id(id) => format!("{id}"),
                    Selector::Range(a, b) => format!("{a}..{b}"),
                    Selector::Pattern(p) => format!("'{p}'"),
                };
                return Err(Error::invalid(
                    "demon selection",
                    format!("{what} selects none of the {} demons", names.len()),
                ));
            }
        }
        Ok((0..names.len()).filter(|&k| chosen[k]).collect())
    }
}

/// Whether `pattern` (`*` any run, `?` any one character) matches all of `text`.
fn glob(pattern: &str, text: &str) -> bool {
    let (p, t): (Vec<char>, Vec<char>) = (pattern.chars().collect(), text.chars().collect());
    let (mut i, mut j) = (0, 0);
    // The latest `*`, and the text position it is tried up to.
    let mut star: Option<(usize, usize)> = None;
    while j < t.len() {
        if i < p.len() && (p[i] == '?' || p[i] == t[j]) {
            i += 1;
            j += 1;
        } else if i < p.len() && p[i] == '*' {
            star = Some((i, j));
            i += 1;
        } else if let Some((si, sj)) = star {
            i = si + 1;
            j = sj + 1;
            star = Some((si, sj + 1));
        } else {
            return false;
        }
    }
    p[i..].iter().all(|&c| c == '*')
}

/// Writes chosen demons' predictions every `every` rows the horde predicted on.
pub struct PredictionWriter {
    path: PathBuf,
    writer: csv::Writer<BufWriter<File>>,
    ids: Vec<DemonId>,
    every: u64,
    cell: String,
    rows: u64,
}

impl PredictionWriter {
    /// Creates the file at `path` and writes its header: `row`, then `ID: NAME`
    /// for each of `ids` (demons of `horde`). `every` is at least 1.
    pub fn create(
        path: impl AsRef<Path>,
        horde: &Horde,
        ids: &[DemonId],
        every: u64,
    ) -> Result<PredictionWriter> {
        let path = path.as_ref().to_path_buf();
        if every == 0 {
            return Err(Error::invalid("predictions: every", "must be at least 1"));
        }
        if let Some(id) = ids.iter().find(|id| id.0 >= horde.len()) {
            return Err(Error::invalid(
                "predictions",
                format!("demon {} does not exist ({} demons)", id.0, horde.len()),
            ));
        }
        let file = File::create(&path).map_err(|source| Error::Io {
            path: path.clone(),
            source,
        })?;
        let mut writer = csv::Writer::from_writer(BufWriter::new(file));
        let header = std::iter::once("row".to_string()).chain(
            ids.iter()
                .map(|&id| format!("{}: {}", id.0, horde.name(id).unwrap_or_default())),
        );
        writer
            .write_record(header)
            .map_err(|e| csv_error(&path, e))?;
        Ok(PredictionWriter {
            path,
            writer,
            ids: ids.to_vec(),
            every,
            cell: String::new(),
            rows: 0,
        })
    }

    /// Writes the chosen demons' predictions on `taken` (`predictions` by
    /// demon index, as [`Horde::predictions`] holds them) if the horde
    /// predicted on it and its row is a multiple of `every`.
    pub fn record(&mut self, taken: RowTaken, predictions: &[f64]) -> Result<()> {
        if !taken.predicted || !taken.row.is_multiple_of(self.every) {
            return Ok(());
        }
        let io = |e| csv_error(&self.path, e);
        self.writer.write_field(taken.row.to_string()).map_err(io)?;
        for &id in &self.ids {
            use std::fmt::Write;
            self.cell.clear();
            let v = predictions.get(id.index()).copied().unwrap_or(f64::NAN);
            let _ = write!(self.cell, "{v}");
            self.writer
                .write_field(&self.cell)
                .map_err(|e| csv_error(&self.path, e))?;
        }
        self.writer
            .write_record(None::<&[u8]>)
            .map_err(|e| csv_error(&self.path, e))?;
        self.rows += 1;
        Ok(())
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Flushes the file.
    pub fn finish(mut self) -> Result<()> {
        self.writer.flush().map_err(|source| Error::Io {
            path: self.path.clone(),
            source,
        })
    }
}

/// Reads a predictions file written by [`PredictionWriter`], one row at a time.
pub struct PredictionReader {
    path: PathBuf,
    reader: csv::Reader<BufReader<File>>,
    record: csv::StringRecord,
    demons: Vec<(usize, String)>,
    last_row: Option<u64>,
}

impl PredictionReader {
    /// Opens `path` and reads its header.
    pub fn open(path: impl AsRef<Path>) -> Result<PredictionReader> {
        let path = path.as_ref().to_path_buf();
        let file = File::open(&path).map_err(|source| Error::Io {
            path: path.clone(),
            source,
        })?;
        let mut reader = csv_reader(BufReader::new(file));
        let header = reader.headers().map_err(|e| csv_error(&path, e))?.clone();
        if header.get(0) != Some("row") {
            return Err(data_error(
                &path,
                1,
                "the header's first cell is not 'row': not a predictions file",
            ));
        }
        let mut demons = Vec::with_capacity(header.len() - 1);
        for (k, cell) in header.iter().enumerate().skip(1) {
            let parsed = cell
                .split_once(": ")
                .and_then(|(id, name)| Some((id.parse().ok()?, name.to_string())));
            let Some(demon) = parsed else {
                return Err(data_error(
                    &path,
                    1,
                    format!("column {} is '{cell}', not 'ID: NAME'", k + 1),
                ));
            };
            demons.push(demon);
        }
        Ok(PredictionReader {
            path,
            reader,
            record: csv::StringRecord::new(),
            demons,
            last_row: None,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The line of the row read last (the header's, 1, before the first).
    pub fn line(&self) -> u64 {
        self.record.position().map_or(1, csv::Position::line)
    }

    /// Each column's demon: its id and name, as the header gives them.
    pub fn demons(&self) -> &[(usize, String)] {
        &self.demons
    }

    /// Reads the next line's predictions into `out`, one per column, and
    /// returns its log row; `None` at the end. Rows must ascend.
    pub fn read(&mut self, out: &mut Vec<f64>) -> Result<Option<u64>> {
        let more = self
            .reader
            .read_record(&mut self.record)
            .map_err(|e| csv_error(&self.path, e))?;
        if !more {
            return Ok(None);
        }
        let line = self.line();
        let values = cells(&self.path, &self.record)?;
        let row = match values[0] {
            Cell(Some(v)) if v >= 0.0 && v.fract() == 0.0 && v < 2f64.powi(53) => v as u64,
            _ => {
                return Err(data_error(
                    &self.path,
                    line,
                    format!("row '{}' is not a row index", &self.record[0]),
                ));
            }
        };
        if self.last_row.is_some_and(|last| row <= last) {
            return Err(data_error(
                &self.path,
                line,
                format!(
                    "row {row} does not come after row {}",
                    self.last_row.unwrap_or(0)
                ),
            ));
        }
        self.last_row = Some(row);
        out.clear();
        for (k, cell) in values.iter().enumerate().skip(1) {
            let Cell(Some(v)) = *cell else {
                return Err(data_error(
                    &self.path,
                    line,
                    format!(
                        "the prediction of demon {} is '{}', not a number",
                        self.demons[k - 1].0,
                        &self.record[k]
                    ),
                ));
            };
            out.push(v);
        }
        Ok(Some(row))
    }
}

#[cfg(test)]
mod tests {
    use super::glob;

    #[test]
    fn glob_matches_runs_and_single_characters_and_whole_names() {
        assert!(glob("temp*", "temp at gamma 0.9"));
        assert!(glob("*gamma 0.9", "temp at gamma 0.9"));
        assert!(!glob("*gamma 0.9", "temp at gamma 0.95"));
        assert!(glob("t?mp*0.9*", "temp at gamma 0.95"));
        assert!(glob("temp", "temp"));
        assert!(!glob("temp", "temp at gamma 0"));
        assert!(glob("*", ""));
        assert!(glob("a*b*c", "aXbYbZc"));
        assert!(!glob("a*b*c", "aXbYbZ"));
    }
}
