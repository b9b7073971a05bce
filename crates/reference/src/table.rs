//! Signals given as a table over time: a CSV file with a `t` column and one column per signal,
//! sampled linearly between its rows and held before the first and after the last (as FMPy
//! and most FMI tools read an input file). The inputs of an open-loop run.

use std::path::{Path, PathBuf};

use thiserror::Error;

/// Why an input table was refused; each names the file, and the line or column.
#[derive(Debug, Error)]
pub enum TableError {
    #[error("cannot read the input table {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
    #[error("{path}, line {line}: {message}")]
    Line {
        path: PathBuf,
        line: u64,
        message: String,
    },
}

/// Longest table accepted, so that a file cannot make us allocate without bound.
pub const MAX_ROWS: usize = 10_000_000;

/// The table: its times and, per signal asked for, its values, in the order asked.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalTable {
    t: Vec<f64>,
    columns: Vec<Vec<f64>>,
    /// The row at or before the last time sampled: a run samples forward, so each sample
    /// costs O(1).
    cursor: usize,
}

impl SignalTable {
    /// Reads `path`, whose header must be `t` and exactly the columns `names` (in any order).
    /// Times must be finite and strictly increasing, values finite.
    pub fn from_csv_file(path: &Path, names: &[&str]) -> Result<Self, TableError> {
        let format = |message: String| TableError::Format {
            path: path.to_owned(),
            message,
        };
        let mut reader = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_path(path)
            .map_err(|e| match e.into_kind() {
                csv::ErrorKind::Io(source) => TableError::Io {
                    path: path.to_owned(),
                    source,
                },
                other => format(format!("{other:?}")),
            })?;
        let header: Vec<String> = reader
            .headers()
            .map_err(|e| format(e.to_string()))?
            .iter()
            .map(str::to_owned)
            .collect();
        if header.first().map(String::as_str) != Some("t") {
            return Err(format(format!(
                "the first column must be `t` (s), not `{}`",
                header.first().map_or("", |s| s.as_str())
            )));
        }
        for (i, h) in header.iter().enumerate().skip(1) {
            if !names.contains(&h.as_str()) {
                return Err(format(format!(
                    "column `{h}` is not an input of the model (its inputs: {})",
                    names.join(", ")
                )));
            }
            if header[1..i].contains(h) {
                return Err(format(format!("column `{h}` is given twice")));
            }
        }
        let index: Vec<usize> = names
            .iter()
            .map(|n| {
                header
                    .iter()
                    .position(|h| h == n)
                    .ok_or_else(|| format(format!("no column for the input `{n}` (one per input)")))
            })
            .collect::<Result<_, _>>()?;
        let mut t = Vec::new();
        let mut columns = vec![Vec::new(); names.len()];
        for record in reader.records() {
            let record = record.map_err(|e| format(e.to_string()))?;
            let line = record.position().map_or(0, |p| p.line());
            let bad = |message: String| TableError::Line {
                path: path.to_owned(),
                line,
                message,
            };
            let value = |i: usize| -> Result<f64, TableError> {
                let text = record.get(i).unwrap_or("");
                match text.parse::<f64>() {
                    Ok(v) if v.is_finite() => Ok(v),
                    _ => Err(bad(format!(
                        "`{}` = `{text}` is not a finite number",
                        header[i]
                    ))),
                }
            };
            if t.len() == MAX_ROWS {
                return Err(bad(format!("more than {MAX_ROWS} rows")));
            }
            let time = value(0)?;
            if t.last().is_some_and(|&last| time <= last) {
                return Err(bad(format!(
                    "t = {time} does not come after the row before it"
                )));
            }
            t.push(time);
            for (column, &i) in columns.iter_mut().zip(&index) {
                column.push(value(i)?);
            }
        }
        if t.is_empty() {
            return Err(format("no rows".into()));
        }
        Ok(Self {
            t,
            columns,
            cursor: 0,
        })
    }

    /// Rows in the table.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// The signals at `t` into `out` (one per name asked for): linear between rows, the first
    /// row's before it, the last row's after it. Allocates nothing.
    pub fn sample(&mut self, t: f64, out: &mut [f64]) {
        if t < self.t[self.cursor] {
            self.cursor = 0;
        }
        while self.cursor + 1 < self.t.len() && self.t[self.cursor + 1] <= t {
            self.cursor += 1;
        }
        let k = self.cursor;
        let last = k + 1 >= self.t.len() || t <= self.t[k];
        for (o, column) in out.iter_mut().zip(&self.columns) {
            *o = if last {
                column[k]
            } else {
                let a = (t - self.t[k]) / (self.t[k + 1] - self.t[k]);
                column[k] + a * (column[k + 1] - column[k])
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(text: &str, names: &[&str]) -> Result<SignalTable, TableError> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("u.csv");
        std::fs::write(&path, text).unwrap();
        SignalTable::from_csv_file(&path, names)
    }

    #[test]
    fn a_table_is_linear_between_rows_and_held_beyond_them() {
        let mut t = table("t,b,a\n0,10,1\n1,20,3\n3,20,-1\n", &["a", "b"]).unwrap();
        let mut out = [0.0; 2];
        let mut at = |time: f64| {
            t.sample(time, &mut out);
            out
        };
        assert_eq!(at(-1.0), [1.0, 10.0]);
        assert_eq!(at(0.0), [1.0, 10.0]);
        assert_eq!(at(0.5), [2.0, 15.0]);
        assert_eq!(at(1.0), [3.0, 20.0]);
        assert_eq!(at(2.0), [1.0, 20.0]);
        assert_eq!(at(9.0), [-1.0, 20.0]);
        // Back in time: found again from the start.
        assert_eq!(at(0.25), [1.5, 12.5]);
    }

    #[test]
    fn bad_tables_are_refused_naming_the_line_or_column() {
        let e = |text: &str| table(text, &["u"]).unwrap_err().to_string();
        assert!(e("time,u\n0,1\n").contains("the first column must be `t`"));
        assert!(
            e("t,v\n0,1\n").contains("column `v` is not an input of the model (its inputs: u)")
        );
        assert!(e("t\n0\n").contains("no column for the input `u`"));
        assert!(e("t,u,u\n0,1,1\n").contains("column `u` is given twice"));
        assert!(e("t,u\n0,1\n0,2\n").contains("line 3: t = 0 does not come after"));
        assert!(e("t,u\n0,x\n").contains("line 2: `u` = `x` is not a finite number"));
        assert!(e("t,u\n0,NaN\n").contains("is not a finite number"));
        assert!(e("t,u\n").contains("no rows"));
        let missing = SignalTable::from_csv_file(Path::new("/nonexistent/u.csv"), &["u"]);
        assert!(
            missing
                .unwrap_err()
                .to_string()
                .contains("cannot read the input table /nonexistent/u.csv")
        );
    }
}
