//! A small reader for the run directories' CSV logs: a header row naming the columns, then
//! comma-separated rows (no quoting; the trainer writes none). A last line without its
//! newline (a run killed mid-write) is ignored; any other malformed row is an error naming
//! the file, line and column.

use std::path::{Path, PathBuf};

use super::ReportError;
use super::error::io;

/// A parsed CSV file.
pub struct Csv {
    pub path: PathBuf,
    columns: Vec<String>,
    /// (1-based line number, fields).
    rows: Vec<(usize, Vec<String>)>,
}

/// One row with typed access by column name.
pub struct Row<'a> {
    csv: &'a Csv,
    line: usize,
    fields: &'a [String],
}

impl Csv {
    /// Reads `path`; `required` columns must be in the header.
    pub fn read(path: &Path, required: &[&str]) -> Result<Csv, ReportError> {
        let text = std::fs::read_to_string(path).map_err(io(path, "cannot read"))?;
        Self::parse(path, &text, required)
    }

    /// Parses CSV text; `path` names the source in errors.
    pub fn parse(path: &Path, text: &str, required: &[&str]) -> Result<Csv, ReportError> {
        let err = |line: usize, msg: String| ReportError::Csv {
            path: path.to_path_buf(),
            line,
            msg,
        };
        let mut lines = text.split_inclusive('\n').enumerate();
        let header = match lines.next() {
            Some((_, h)) if !h.trim().is_empty() => h.trim_end_matches(['\n', '\r']),
            _ => return Err(err(1, "empty file (no header row)".into())),
        };
        let columns: Vec<String> = header.split(',').map(|s| s.trim().to_string()).collect();
        for r in required {
            if !columns.iter().any(|c| c == r) {
                return Err(err(1, format!("missing column `{r}` in the header")));
            }
        }
        let mut rows = Vec::new();
        for (i, raw) in lines {
            let complete = raw.ends_with('\n');
            let line = raw.trim_end_matches(['\n', '\r']);
            if line.trim().is_empty() {
                continue;
            }
            let fields: Vec<String> = line.split(',').map(|s| s.trim().to_string()).collect();
            if fields.len() != columns.len() {
                if !complete {
                    break; // a row cut off by a kill
                }
                return Err(err(
                    i + 1,
                    format!("{} fields, the header has {}", fields.len(), columns.len()),
                ));
            }
            rows.push((i + 1, fields));
        }
        Ok(Csv {
            path: path.to_path_buf(),
            columns,
            rows,
        })
    }

    pub fn rows(&self) -> impl Iterator<Item = Row<'_>> {
        self.rows.iter().map(|(line, fields)| Row {
            csv: self,
            line: *line,
            fields,
        })
    }

    pub fn len(&self) -> usize {
        self.rows.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// Whether the header names `col` (for columns added later than the file's writer).
    pub fn has(&self, col: &str) -> bool {
        self.index(col).is_some()
    }

    fn index(&self, col: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == col)
    }
}

impl Row<'_> {
    fn err(&self, msg: String) -> ReportError {
        ReportError::Csv {
            path: self.csv.path.clone(),
            line: self.line,
            msg,
        }
    }

    /// The raw text of `col` (missing column: an error).
    pub fn str(&self, col: &str) -> Result<&str, ReportError> {
        self.csv
            .index(col)
            .map(|i| self.fields[i].as_str())
            .ok_or_else(|| self.err(format!("no column `{col}`")))
    }

    /// `col` parsed as `T`.
    pub fn get<T: std::str::FromStr>(&self, col: &str) -> Result<T, ReportError> {
        let s = self.str(col)?;
        s.parse()
            .map_err(|_| self.err(format!("column `{col}`: cannot parse `{s}`")))
    }

    /// `col` as a finite number, or `None` when empty.
    pub fn opt_f64(&self, col: &str) -> Result<Option<f64>, ReportError> {
        let s = self.str(col)?;
        if s.is_empty() {
            return Ok(None);
        }
        self.f64_of(col, s).map(Some)
    }

    /// `col` as a finite number.
    pub fn f64(&self, col: &str) -> Result<f64, ReportError> {
        let s = self.str(col)?;
        self.f64_of(col, s)
    }

    fn f64_of(&self, col: &str, s: &str) -> Result<f64, ReportError> {
        match s.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(self.err(format!("column `{col}`: `{s}` is not a finite number"))),
        }
    }

    /// `col` as a 0/1 flag.
    pub fn flag(&self, col: &str) -> Result<bool, ReportError> {
        match self.str(col)? {
            "0" => Ok(false),
            "1" => Ok(true),
            s => Err(self.err(format!("column `{col}`: `{s}` is not 0 or 1"))),
        }
    }
}
