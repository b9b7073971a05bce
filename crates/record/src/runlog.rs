//! The CSV run log: a header row, SI units, one row per plant step (or every Nth), every value in
//! its shortest round-trip form so that it reads back to the same f64.

use std::io::{self, BufRead, Write};
use std::path::{Path, PathBuf};

use thiserror::Error;

/// The columns, in order.
pub const COLUMNS: [&str; 25] = [
    "t", "x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "dphi", "dtheta", "dpsi", "x_ref",
    "y_ref", "z_ref", "psi_ref", "u1", "u2", "u3", "u4", "w1", "w2", "w3", "w4",
];

/// One row: the state at `t`, the reference at `t`, and the thrust, moments (`u`) and rotor
/// speeds (`w`) applied to the body from `t` on.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RunRow {
    pub t: f64,
    pub state: [f64; 12],
    pub reference: [f64; 4],
    pub u: [f64; 4],
    pub w: [f64; 4],
}

impl RunRow {
    pub fn values(&self) -> [f64; 25] {
        let mut v = [0.0; 25];
        v[0] = self.t;
        v[1..13].copy_from_slice(&self.state);
        v[13..17].copy_from_slice(&self.reference);
        v[17..21].copy_from_slice(&self.u);
        v[21..25].copy_from_slice(&self.w);
        v
    }

    pub fn from_values(v: &[f64; 25]) -> Self {
        let mut r = RunRow {
            t: v[0],
            ..Default::default()
        };
        r.state.copy_from_slice(&v[1..13]);
        r.reference.copy_from_slice(&v[13..17]);
        r.u.copy_from_slice(&v[17..21]);
        r.w.copy_from_slice(&v[21..25]);
        r
    }
}

#[derive(Debug, Error)]
pub enum RunLogError {
    #[error("cannot write the run log {path}: {source}")]
    Write { path: PathBuf, source: io::Error },
    #[error("cannot read the run log {path}: {source}")]
    Read { path: PathBuf, source: io::Error },
    #[error("{path}: the header must be `{}`, found `{found}`", COLUMNS.join(","))]
    Header { path: PathBuf, found: String },
    #[error("{path}, line {line}: {message}")]
    Line {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error("{path}: no rows after the header")]
    Empty { path: PathBuf },
}

/// Writes the header line.
pub fn write_header(out: &mut impl Write) -> io::Result<()> {
    writeln!(out, "{}", COLUMNS.join(","))
}

/// Writes one row.
pub fn write_row(out: &mut impl Write, row: &RunRow) -> io::Result<()> {
    write_values(out, None, &row.values())
}

/// The header of a log of any model's signals: `t`, then the signals' names.
pub fn write_signal_header(out: &mut impl Write, names: &[&str]) -> io::Result<()> {
    writeln!(out, "t,{}", names.join(","))
}

/// One row of a log of any model's signals: `t`, then the values, as the header names them.
pub fn write_signal_row(out: &mut impl Write, t: f64, values: &[f64]) -> io::Result<()> {
    write_values(out, Some(t), values)
}

fn write_values(out: &mut impl Write, first: Option<f64>, values: &[f64]) -> io::Result<()> {
    let mut buf = ryu::Buffer::new();
    for (i, v) in first.iter().chain(values).enumerate() {
        if i > 0 {
            out.write_all(b",")?;
        }
        out.write_all(format_f64(&mut buf, *v).as_bytes())?;
    }
    out.write_all(b"\n")
}

/// Shortest round-trip text for `v` (`NaN`, `inf`, `-inf` for the non-finite).
fn format_f64(buf: &mut ryu::Buffer, v: f64) -> &str {
    if v.is_finite() {
        buf.format_finite(v)
    } else if v.is_nan() {
        "NaN"
    } else if v > 0.0 {
        "inf"
    } else {
        "-inf"
    }
}

/// Writes a whole log to `path`.
pub fn write_file(path: &Path, rows: &[RunRow]) -> Result<(), RunLogError> {
    let err = |source| RunLogError::Write {
        path: path.to_owned(),
        source,
    };
    let file = std::fs::File::create(path).map_err(err)?;
    let mut out = io::BufWriter::new(file);
    write_header(&mut out).map_err(err)?;
    for row in rows {
        write_row(&mut out, row).map_err(err)?;
    }
    out.flush().map_err(err)
}

/// Reads a log written by [`write_file`] (or by the plant process).
pub fn read_file(path: &Path) -> Result<Vec<RunRow>, RunLogError> {
    let file = std::fs::File::open(path).map_err(|source| RunLogError::Read {
        path: path.to_owned(),
        source,
    })?;
    read(io::BufReader::new(file), path)
}

pub fn read(input: impl BufRead, path: &Path) -> Result<Vec<RunRow>, RunLogError> {
    let mut lines = input.lines();
    let header = match lines.next() {
        Some(line) => line.map_err(|source| RunLogError::Read {
            path: path.to_owned(),
            source,
        })?,
        None => {
            return Err(RunLogError::Empty {
                path: path.to_owned(),
            });
        }
    };
    if header.trim_end() != COLUMNS.join(",") {
        return Err(RunLogError::Header {
            path: path.to_owned(),
            found: header,
        });
    }
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let line_no = i + 2;
        let line = line.map_err(|source| RunLogError::Read {
            path: path.to_owned(),
            source,
        })?;
        if line.trim().is_empty() {
            continue;
        }
        let bad = |message: String| RunLogError::Line {
            path: path.to_owned(),
            line: line_no,
            message,
        };
        let mut v = [0.0; 25];
        let mut n = 0;
        for field in line.split(',') {
            if n == 25 {
                return Err(bad(format!("more than {} columns", COLUMNS.len())));
            }
            v[n] = field.trim().parse().map_err(|_| {
                bad(format!(
                    "column `{}` is not a number: {field:?}",
                    COLUMNS[n]
                ))
            })?;
            n += 1;
        }
        if n != 25 {
            return Err(bad(format!("{n} columns, expected {}", COLUMNS.len())));
        }
        rows.push(RunRow::from_values(&v));
    }
    if rows.is_empty() {
        return Err(RunLogError::Empty {
            path: path.to_owned(),
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_read_back_to_the_same_f64() {
        let mut row = RunRow {
            t: 0.001,
            ..Default::default()
        };
        for (i, s) in row.state.iter_mut().enumerate() {
            *s = (i as f64 + 0.1).powf(-7.3) * if i % 2 == 0 { 1.0 } else { -1.0 };
        }
        row.reference = [1.0 / 3.0, 2e-300, 1e300, -0.0];
        row.u = [9.81, f64::MIN_POSITIVE, 0.1 + 0.2, 5e-324];
        row.w = [212.71845837, 300.829, 0.0, 1e-7];
        let mut buf = Vec::new();
        write_header(&mut buf).unwrap();
        write_row(&mut buf, &row).unwrap();
        let back = read(&buf[..], Path::new("mem")).unwrap();
        assert_eq!(back.len(), 1);
        for (a, b) in back[0].values().iter().zip(row.values()) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
    }

    #[test]
    fn bad_logs_are_refused_with_the_line_and_column_named() {
        let header = COLUMNS.join(",");
        let ok_row = vec!["0"; 25].join(",");
        let mut bad_col = vec!["0"; 25];
        bad_col[3] = "zz";
        for (body, expect) in [
            ("t,x\n".to_string(), "header"),
            (format!("{header}\n"), "no rows"),
            (
                format!("{header}\n{ok_row}\n{}\n", bad_col.join(",")),
                "line 3: column `z`",
            ),
            (format!("{header}\n0,1,2\n"), "line 2: 3 columns"),
        ] {
            let err = read(body.as_bytes(), Path::new("run.csv"))
                .unwrap_err()
                .to_string();
            assert!(err.contains(expect), "{body:?}: {err}");
        }
    }
}
