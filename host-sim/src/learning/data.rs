//! Demonstration files.
//!
//! ## Pose demonstrations (`--space pose`, the default)
//! One CSV file per demonstration, comma-separated, with exactly this header:
//!
//! ```text
//! t,x,y,z,qw,qx,qy,qz
//! 0.00,0.43,0.08,0.45,0.0,1.0,0.0,0.0
//! ```
//!
//! - `t`: time in seconds (any origin), strictly increasing down the file;
//! - `x, y, z`: TCP position in the remote arm's base frame, metres;
//! - `qw, qx, qy, qz`: TCP orientation as a unit quaternion, scalar first (the project's
//!   convention, `shared::manifold::s3`); `q` and `−q` are the same orientation.
//!
//! Quaternions whose norm is within [`shared::manifold::UNIT_TOLERANCE`] (1e-3) of 1 are
//! **renormalised** (that much comes from rounding in files and f32 round trips); others are
//! **rejected** ([`LearnError::NonUnitQuaternion`]), as a quaternion that far off was never
//! meant to be a rotation. Fields may be surrounded by spaces. Every bad row is an error that
//! names the file and the 1-based line (the header is line 1): a wrong number of fields or a
//! non-number ([`LearnError::Csv`]), NaN/∞ ([`LearnError::NonFinite`]), a non-increasing
//! time ([`LearnError::TimeNotIncreasing`]). A file with no data row is
//! [`LearnError::NoData`].
//!
//! ## Plain numeric files (`--space euclidean`)
//! Any number of columns with a header row naming them; every row must have as many finite
//! numbers as the header has names, and every file of a folder the same header width.
//!
//! A folder is read as all its `*.csv` files in file-name order.

use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use shared::Pose;

use super::error::{LearnError, Result};

/// The required header of a pose demonstration.
pub(crate) const POSE_HEADER: [&str; 8] = ["t", "x", "y", "z", "qw", "qx", "qy", "qz"];

/// One recorded demonstration: time stamps and TCP poses.
#[derive(Debug, Clone, PartialEq)]
pub struct Demo {
    /// Where it came from (file name or generator index), for messages.
    pub name: String,
    /// Time stamps, seconds, strictly increasing.
    pub t: Vec<f64>,
    /// TCP poses.
    pub poses: Vec<Pose<f64>>,
}

impl Demo {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }
    /// True without samples.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }
}

/// The `*.csv` files of `dir`, sorted by name.
///
/// # Errors
/// [`LearnError::Io`], and [`LearnError::NoData`] when there is none.
pub(crate) fn csv_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| LearnError::io(dir, e))?;
    let mut files = Vec::new();
    for entry in rd {
        let p = entry.map_err(|e| LearnError::io(dir, e))?.path();
        if p.is_file() && p.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv")) {
            files.push(p);
        }
    }
    files.sort();
    if files.is_empty() {
        return Err(LearnError::NoData { path: dir.into() });
    }
    Ok(files)
}

/// Header and rows of a numeric CSV file, every value checked finite.
/// Rows come with their 1-based line numbers.
fn read_table(
    path: &Path,
    expected: Option<&[&str]>,
) -> Result<(Vec<String>, Vec<(u64, Vec<f64>)>)> {
    let file = File::open(path).map_err(|e| LearnError::io(path, e))?;
    read_table_from(file, path, expected)
}

/// [`read_table`] on the contents of a file already read (`path` only names it in errors):
/// the one parser behind the file readers and their from-bytes forms.
fn read_table_from(
    input: impl Read,
    path: &Path,
    expected: Option<&[&str]>,
) -> Result<(Vec<String>, Vec<(u64, Vec<f64>)>)> {
    let mut rd = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(input);
    let csv_err = |line: u64, e: csv::Error| LearnError::Csv {
        path: path.into(),
        line,
        reason: e.to_string(),
    };
    let header: Vec<String> = rd
        .headers()
        .map_err(|e| csv_err(1, e))?
        .iter()
        .map(str::to_string)
        .collect();
    if let Some(exp) = expected {
        if header.iter().map(String::as_str).ne(exp.iter().copied()) {
            return Err(LearnError::BadHeader {
                path: path.into(),
                expected: exp.join(","),
                found: header.join(","),
            });
        }
    } else if header.is_empty() || header.iter().all(|h| h.is_empty()) {
        return Err(LearnError::NoData { path: path.into() });
    }
    let mut rows = Vec::new();
    let mut record = csv::StringRecord::new();
    loop {
        let line = rd.position().line();
        match rd.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => return Err(csv_err(line, e)),
        }
        let line = record.position().map_or(line, |p| p.line());
        if record.len() != header.len() {
            return Err(LearnError::Csv {
                path: path.into(),
                line,
                reason: format!("{} fields, expected {}", record.len(), header.len()),
            });
        }
        let mut row = Vec::with_capacity(header.len());
        for (field, name) in record.iter().zip(&header) {
            let v: f64 = field.parse().map_err(|_| LearnError::Csv {
                path: path.into(),
                line,
                reason: format!("column `{name}`: `{field}` is not a number"),
            })?;
            if !v.is_finite() {
                return Err(LearnError::NonFinite {
                    path: path.into(),
                    line,
                    column: name.clone(),
                });
            }
            row.push(v);
        }
        rows.push((line, row));
    }
    if rows.is_empty() {
        return Err(LearnError::NoData { path: path.into() });
    }
    Ok((header, rows))
}

/// Reads one pose demonstration (format in the module doc).
///
/// # Errors
/// The typed errors of the module doc.
pub fn read_demo(path: &Path) -> Result<Demo> {
    let (_, rows) = read_table(path, Some(&POSE_HEADER))?;
    demo_from_rows(path, &rows)
}

/// [`read_demo`] on the bytes of a file (`path` names it in errors and in [`Demo::name`]).
///
/// # Errors
/// As [`read_demo`], without [`LearnError::Io`] for opening the file.
pub fn parse_demo(bytes: &[u8], path: &Path) -> Result<Demo> {
    let (_, rows) = read_table_from(bytes, path, Some(&POSE_HEADER))?;
    demo_from_rows(path, &rows)
}

fn demo_from_rows(path: &Path, rows: &[(u64, Vec<f64>)]) -> Result<Demo> {
    let mut t = Vec::with_capacity(rows.len());
    let mut poses = Vec::with_capacity(rows.len());
    for (line, r) in rows {
        let line = *line;
        if let Some(&prev) = t.last()
            && r[0] <= prev
        {
            return Err(LearnError::TimeNotIncreasing {
                path: path.into(),
                line,
                t: r[0],
                previous: prev,
            });
        }
        let q = Quaternion::new(r[4], r[5], r[6], r[7]);
        let norm = q.norm();
        if (norm - 1.0).abs() > shared::manifold::UNIT_TOLERANCE {
            return Err(LearnError::NonUnitQuaternion {
                path: path.into(),
                line,
                norm,
                tolerance: shared::manifold::UNIT_TOLERANCE,
            });
        }
        t.push(r[0]);
        poses.push(Pose::new(
            Vector3::new(r[1], r[2], r[3]),
            UnitQuaternion::new_unchecked(q / norm),
        ));
    }
    Ok(Demo {
        name: path.display().to_string(),
        t,
        poses,
    })
}

/// Reads every `*.csv` of `dir` as a pose demonstration.
///
/// # Errors
/// As [`csv_files`] and [`read_demo`].
pub fn read_demo_dir(dir: &Path) -> Result<Vec<Demo>> {
    csv_files(dir)?.iter().map(|p| read_demo(p)).collect()
}

/// Writes a demonstration in the pose format (full `f64` precision).
///
/// # Errors
/// [`LearnError::Io`].
pub(crate) fn write_demo(path: &Path, demo: &Demo) -> Result<()> {
    let io = |e| LearnError::io(path, e);
    let mut w = std::io::BufWriter::new(File::create(path).map_err(io)?);
    write_demo_to(&mut w, demo).map_err(io)?;
    w.flush().map_err(io)
}

/// [`write_demo`] into any writer (the file writer, and the fuzz target's round trip).
///
/// # Errors
/// The writer's.
pub(crate) fn write_demo_to(w: &mut impl Write, demo: &Demo) -> std::io::Result<()> {
    writeln!(w, "{}", POSE_HEADER.join(","))?;
    for (t, p) in demo.t.iter().zip(&demo.poses) {
        let a = p.to_array();
        writeln!(
            w,
            "{t},{},{},{},{},{},{},{}",
            a[0], a[1], a[2], a[3], a[4], a[5], a[6]
        )?;
    }
    Ok(())
}

/// Numeric samples of any width: column names and row-major values.
#[derive(Debug, Clone, PartialEq)]
pub struct Numeric {
    /// Column names from the header.
    pub columns: Vec<String>,
    /// Row-major values, `columns.len()` per row.
    pub values: Vec<f64>,
}

impl Numeric {
    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.values.len() / self.columns.len().max(1)
    }
}

/// Reads one plain numeric CSV file (module doc).
///
/// # Errors
/// [`LearnError::Csv`], [`LearnError::NonFinite`], [`LearnError::NoData`], [`LearnError::Io`].
pub fn read_numeric(path: &Path) -> Result<Numeric> {
    let (columns, rows) = read_table(path, None)?;
    Ok(Numeric {
        columns,
        values: rows.into_iter().flat_map(|(_, r)| r).collect(),
    })
}

/// [`read_numeric`] on the bytes of a file (`path` only names it in errors).
///
/// # Errors
/// As [`read_numeric`], without [`LearnError::Io`] for opening the file.
pub fn parse_numeric(bytes: &[u8], path: &Path) -> Result<Numeric> {
    let (columns, rows) = read_table_from(bytes, path, None)?;
    Ok(Numeric {
        columns,
        values: rows.into_iter().flat_map(|(_, r)| r).collect(),
    })
}

/// Reads `path` — one file, or every `*.csv` of a folder (concatenated, same width).
///
/// # Errors
/// As [`read_numeric`], and [`LearnError::WidthMismatch`].
pub fn read_numeric_path(path: &Path) -> Result<Numeric> {
    let files = if path.is_dir() {
        csv_files(path)?
    } else {
        vec![path.to_path_buf()]
    };
    let mut out: Option<Numeric> = None;
    for f in &files {
        let n = read_numeric(f)?;
        match &mut out {
            None => out = Some(n),
            Some(o) => {
                if o.columns.len() != n.columns.len() {
                    return Err(LearnError::WidthMismatch {
                        path: f.clone(),
                        expected: o.columns.len(),
                        found: n.columns.len(),
                    });
                }
                o.values.extend(n.values);
            }
        }
    }
    out.ok_or(LearnError::NoData { path: path.into() })
}

/// Writes numeric rows with a header.
///
/// # Errors
/// [`LearnError::Io`].
pub(crate) fn write_numeric(path: &Path, columns: &[String], values: &[f64]) -> Result<()> {
    let io = |e| LearnError::io(path, e);
    let mut w = std::io::BufWriter::new(File::create(path).map_err(io)?);
    write_numeric_to(&mut w, columns, values).map_err(io)?;
    w.flush().map_err(io)
}

/// [`write_numeric`] into any writer.
///
/// # Errors
/// The writer's.
pub(crate) fn write_numeric_to(
    w: &mut impl Write,
    columns: &[String],
    values: &[f64],
) -> std::io::Result<()> {
    writeln!(w, "{}", columns.join(","))?;
    for row in values.chunks(columns.len().max(1)) {
        let s: Vec<String> = row.iter().map(|v| v.to_string()).collect();
        writeln!(w, "{}", s.join(","))?;
    }
    Ok(())
}
