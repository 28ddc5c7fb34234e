//! Trajectory files: the one CSV reader and the one writer of every trajectory gdgr reads or
//! writes (the observation files of `gdgr recognize` and `gdgr feed`, the rollout files of
//! `gdgr sim replay` and the MuJoCo parity data, the traces of the zoo's `gdgr-zoo/1`).
//!
//! A trajectory file is a CSV file with a header; its columns, in any order:
//! - `x, y, vx, vy` (required): the state, world metres and metres per second;
//! - `trace` or `seq` (optional, not both): the trace id, an integer >= 0;
//! - `t` (optional): the step index, an integer >= 0;
//! - `ax, ay` (optional, both or neither): the action taken in that state.
//!
//! Other columns are ignored. An empty cell of an optional column reads as `None` (a row may leave
//! both `ax` and `ay` empty: no action observed); numbers must be finite. Cells and header names
//! may be padded with spaces.
//!
//! The reader checks only this. Each format adds its own rules on top (the zoo's exact header and
//! contiguous traces, the replay's consecutive steps, the recognizer's increasing steps) and
//! reports them with [`Layout::field_error`], so that every error names the file, the line and the
//! column. Bad input is an error, never a panic.
//!
//! The writer writes the fixed header of its [`Columns`] (`[trace|seq,]t,x,y,vx,vy[,ax,ay]`) and
//! every float in one [`Precision`]: its shortest exact form (reads back to the same value) or a
//! fixed number of decimals.

use std::fmt;
use std::io::{Read, Write};
use std::marker::PhantomData;
use std::path::Path;

use serde::{Deserialize, Deserializer};

/// Errors of reading or writing a trajectory file. Each names the file (or the label a reader or
/// writer was given) and, where there is one, the line (1 = the header) and the column.
#[derive(Debug, thiserror::Error)]
pub enum TrajectoryError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: line {line}: {reason}")]
    Line {
        path: String,
        line: u64,
        reason: String,
    },
    #[error("{path}: line {line}, column {column}: {reason}")]
    Field {
        path: String,
        line: u64,
        /// Name and 1-based position, e.g. `vx (3)`.
        column: String,
        reason: String,
    },
    /// A CSV error the csv crate gives no position for.
    #[error("{path}: {reason}")]
    Csv { path: String, reason: String },
}

pub type Result<T, E = TrajectoryError> = std::result::Result<T, E>;

/// A float a trajectory is read or written in: `f32` or `f64`. A cell is parsed straight into it
/// (never through the other width), so a file reads to exactly the values its writer meant.
pub trait Real:
    Copy + PartialEq + fmt::Debug + fmt::Display + serde::de::DeserializeOwned + sealed::Sealed
{
    fn is_finite(self) -> bool;
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for f64 {}
}

impl Real for f32 {
    fn is_finite(self) -> bool {
        f32::is_finite(self)
    }
}

impl Real for f64 {
    fn is_finite(self) -> bool {
        f64::is_finite(self)
    }
}

/// One row of a trajectory file: the state at step `t` of trace `trace`, and the action taken in
/// it. The optional fields are `None` where the file has no such column or leaves the cell empty.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(bound(deserialize = "F: Real"))]
pub struct TrajectoryRow<F = f64> {
    /// The trace id: column `trace` (or `seq`).
    #[serde(default, deserialize_with = "integer")]
    pub trace: Option<u64>,
    /// The step index.
    #[serde(default, deserialize_with = "integer")]
    pub t: Option<u64>,
    pub x: F,
    pub y: F,
    pub vx: F,
    pub vy: F,
    /// The action; the reader gives both components or neither.
    #[serde(default)]
    pub ax: Option<F>,
    #[serde(default)]
    pub ay: Option<F>,
}

impl<F: Real> TrajectoryRow<F> {
    pub fn new(trace: Option<u64>, t: Option<u64>, state: [F; 4], action: Option<[F; 2]>) -> Self {
        Self {
            trace,
            t,
            x: state[0],
            y: state[1],
            vx: state[2],
            vy: state[3],
            ax: action.map(|a| a[0]),
            ay: action.map(|a| a[1]),
        }
    }

    /// `[x, y, vx, vy]`.
    pub fn state(&self) -> [F; 4] {
        [self.x, self.y, self.vx, self.vy]
    }

    /// `[ax, ay]` when both are given.
    pub fn action(&self) -> Option<[F; 2]> {
        Some([self.ax?, self.ay?])
    }
}

/// An integer >= 0 in decimal digits (no `0x` prefix, unlike csv's own integers); empty = `None`.
fn integer<'de, D: Deserializer<'de>>(d: D) -> std::result::Result<Option<u64>, D::Error> {
    let cell: Option<String> = Option::deserialize(d)?;
    cell.map(|s| s.parse::<u64>())
        .transpose()
        .map_err(|_| serde::de::Error::custom("not an integer >= 0"))
}

/// A column a trajectory file may have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Field {
    Trace,
    T,
    X,
    Y,
    Vx,
    Vy,
    Ax,
    Ay,
}

impl Field {
    /// In the order of the written header.
    pub const ALL: [Field; 8] = [
        Field::Trace,
        Field::T,
        Field::X,
        Field::Y,
        Field::Vx,
        Field::Vy,
        Field::Ax,
        Field::Ay,
    ];

    /// The field's name in [`TrajectoryRow`] (and its column's, but for `trace`, which a file may
    /// call `seq`).
    pub fn name(self) -> &'static str {
        match self {
            Field::Trace => "trace",
            Field::T => "t",
            Field::X => "x",
            Field::Y => "y",
            Field::Vx => "vx",
            Field::Vy => "vy",
            Field::Ax => "ax",
            Field::Ay => "ay",
        }
    }

    fn slot(self) -> usize {
        self as usize
    }

    /// What a cell of this column must hold, for error messages.
    fn expected(self) -> &'static str {
        match self {
            Field::Trace => "a trace id (an integer >= 0)",
            Field::T => "a step index (an integer >= 0)",
            _ => "a number",
        }
    }
}

/// The name of the trace-id column.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IdColumn {
    /// `trace` (the zoo's name).
    Trace,
    /// `seq` (the rollout files' name).
    Seq,
}

impl IdColumn {
    pub fn name(self) -> &'static str {
        match self {
            IdColumn::Trace => "trace",
            IdColumn::Seq => "seq",
        }
    }
}

/// Which optional columns a file has (read) or gets (written); `x, y, vx, vy` are always there.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Columns {
    pub id: Option<IdColumn>,
    pub t: bool,
    /// `ax` and `ay`.
    pub action: bool,
}

impl Columns {
    /// The header the writer writes: `[trace|seq,]t,x,y,vx,vy[,ax,ay]`.
    pub fn header(&self) -> Vec<&'static str> {
        let mut h = Vec::with_capacity(8);
        h.extend(self.id.map(IdColumn::name));
        if self.t {
            h.push("t");
        }
        h.extend(["x", "y", "vx", "vy"]);
        if self.action {
            h.extend(["ax", "ay"]);
        }
        h
    }
}

/// Where a file's columns are, resolved from its header; builds errors that name the file, the
/// line and the column.
#[derive(Debug, Clone)]
pub struct Layout {
    name: String,
    /// The header's names, trimmed.
    header: Vec<String>,
    /// The position of each [`Field`]'s column, by [`Field::slot`].
    at: [Option<usize>; 8],
    columns: Columns,
}

impl Layout {
    fn resolve(name: &str, raw: &[String]) -> Result<Self> {
        let err = |reason: String| TrajectoryError::Line {
            path: name.to_string(),
            line: 1,
            reason,
        };
        let header: Vec<String> = raw.iter().map(|h| h.trim().to_string()).collect();
        if header.iter().all(String::is_empty) {
            return Err(err(
                "no header; the first line must name the columns (x,y,vx,vy and \
                 optional trace or seq, t, ax, ay)"
                    .into(),
            ));
        }
        let find = |col: &str| -> Result<Option<usize>> {
            let hits: Vec<usize> = (0..header.len()).filter(|&i| header[i] == col).collect();
            match hits.as_slice() {
                [] => Ok(None),
                [i] => Ok(Some(*i)),
                _ => Err(err(format!(
                    "column {col:?} appears {} times (columns {})",
                    hits.len(),
                    hits.iter()
                        .map(|i| (i + 1).to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ))),
            }
        };
        let mut at = [None; 8];
        let mut missing = Vec::new();
        for f in [Field::X, Field::Y, Field::Vx, Field::Vy] {
            at[f.slot()] = find(f.name())?;
            if at[f.slot()].is_none() {
                missing.push(f.name());
            }
        }
        if !missing.is_empty() {
            return Err(err(format!(
                "missing column{} {} (the header must name x, y, vx, vy; optional trace or seq, t, \
                 ax, ay); found {header:?}",
                if missing.len() > 1 { "s" } else { "" },
                missing.join(", "),
            )));
        }
        let id = match (find("trace")?, find("seq")?) {
            (Some(a), Some(b)) => {
                return Err(err(format!(
                    "columns trace ({}) and seq ({}) both name the trace id (give one)",
                    a + 1,
                    b + 1
                )));
            }
            (Some(a), None) => Some((IdColumn::Trace, a)),
            (None, Some(b)) => Some((IdColumn::Seq, b)),
            (None, None) => None,
        };
        at[Field::Trace.slot()] = id.map(|(_, i)| i);
        at[Field::T.slot()] = find("t")?;
        match (find("ax")?, find("ay")?) {
            (Some(_), None) => {
                return Err(err(
                    "column ax without column ay (give both or neither)".into()
                ));
            }
            (None, Some(_)) => {
                return Err(err(
                    "column ay without column ax (give both or neither)".into()
                ));
            }
            (a, b) => {
                at[Field::Ax.slot()] = a;
                at[Field::Ay.slot()] = b;
            }
        }
        let columns = Columns {
            id: id.map(|(c, _)| c),
            t: at[Field::T.slot()].is_some(),
            action: at[Field::Ax.slot()].is_some(),
        };
        Ok(Self {
            name: name.to_string(),
            header,
            at,
            columns,
        })
    }

    /// The file's name, as errors give it.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The optional columns the file has.
    pub fn columns(&self) -> Columns {
        self.columns
    }

    /// The header's names (trimmed), in the file's order.
    pub fn header(&self) -> &[String] {
        &self.header
    }

    /// `name (position)` of `field`'s column, e.g. `vx (3)`; just the name if the file lacks it.
    pub fn column(&self, field: Field) -> String {
        match self.at[field.slot()] {
            Some(i) => format!("{} ({})", self.header[i], i + 1),
            None => field.name().to_string(),
        }
    }

    /// An error at `field` of the row on `line`.
    pub fn field_error(
        &self,
        line: u64,
        field: Field,
        reason: impl Into<String>,
    ) -> TrajectoryError {
        TrajectoryError::Field {
            path: self.name.clone(),
            line,
            column: self.column(field),
            reason: reason.into(),
        }
    }

    /// An error on `line` as a whole.
    pub fn line_error(&self, line: u64, reason: impl Into<String>) -> TrajectoryError {
        TrajectoryError::Line {
            path: self.name.clone(),
            line,
            reason: reason.into(),
        }
    }

    /// The field whose column is at position `i`.
    fn field_at(&self, i: usize) -> Option<Field> {
        Field::ALL
            .into_iter()
            .find(|f| self.at[f.slot()] == Some(i))
    }

    /// The header serde reads rows with: each known column under its field's name (`seq` under
    /// `trace`), every other column under a name no field has (ignored).
    fn serde_header(&self) -> csv::StringRecord {
        (0..self.header.len())
            .map(|i| self.field_at(i).map_or("", Field::name))
            .collect()
    }
}

/// A csv error as a [`TrajectoryError`] of the file `name`.
fn csv_error(name: &str, e: csv::Error) -> TrajectoryError {
    let line = e.position().map(csv::Position::line);
    let reason = e.to_string();
    match (e.into_kind(), line) {
        (csv::ErrorKind::Io(source), _) => TrajectoryError::Io {
            path: name.to_string(),
            source,
        },
        (_, Some(line)) => TrajectoryError::Line {
            path: name.to_string(),
            line,
            reason,
        },
        (_, None) => TrajectoryError::Csv {
            path: name.to_string(),
            reason,
        },
    }
}

/// Reads a trajectory file: [`new`](Self::new) or [`open`](Self::open) reads the header,
/// [`rows`](Self::rows) checks it and gives the rows.
pub struct TrajectoryReader<R> {
    name: String,
    csv: csv::Reader<R>,
    header: Vec<String>,
}

impl TrajectoryReader<std::fs::File> {
    /// Opens `path` and reads its header; errors name the path.
    pub fn open(path: &Path) -> Result<Self> {
        let name = path.display().to_string();
        let file = std::fs::File::open(path).map_err(|source| TrajectoryError::Io {
            path: name.clone(),
            source,
        })?;
        Self::new(file, &name)
    }
}

impl<R: Read> TrajectoryReader<R> {
    /// Reads the header from `reader`; `name` labels errors.
    pub fn new(reader: R, name: &str) -> Result<Self> {
        let mut csv = csv::ReaderBuilder::new()
            .has_headers(true)
            .flexible(true)
            .trim(csv::Trim::Fields)
            .from_reader(reader);
        let header = csv
            .headers()
            .map_err(|e| csv_error(name, e))?
            .iter()
            .map(str::to_string)
            .collect();
        Ok(Self {
            name: name.to_string(),
            csv,
            header,
        })
    }

    /// The header exactly as written (empty for an empty file), for formats that fix it.
    pub fn header(&self) -> &[String] {
        &self.header
    }

    /// The label errors give.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Checks the header (see the module docs) and gives the rows with their line numbers.
    pub fn rows<F: Real>(self) -> Result<TrajectoryRows<R, F>> {
        let layout = Layout::resolve(&self.name, &self.header)?;
        Ok(TrajectoryRows {
            serde_header: layout.serde_header(),
            layout,
            records: self.csv.into_records(),
            _real: PhantomData,
        })
    }
}

/// The rows of a trajectory file, each `(line, row)` or the error of its line. Iteration goes on
/// after an error; callers usually stop at the first.
pub struct TrajectoryRows<R, F> {
    layout: Layout,
    serde_header: csv::StringRecord,
    records: csv::StringRecordsIntoIter<R>,
    _real: PhantomData<F>,
}

impl<R: Read, F: Real> TrajectoryRows<R, F> {
    /// The file's columns, and the errors that name them.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    fn row(&self, rec: csv::StringRecord) -> Result<(u64, TrajectoryRow<F>)> {
        let layout = &self.layout;
        let line = rec.position().map_or(0, csv::Position::line);
        let n = layout.header.len();
        if rec.len() != n {
            return Err(layout.line_error(
                line,
                format!(
                    "{} field{}, expected {n} ({})",
                    rec.len(),
                    if rec.len() == 1 { "" } else { "s" },
                    layout.header.join(",")
                ),
            ));
        }
        let cell = |f: Field| layout.at[f.slot()].and_then(|i| rec.get(i)).unwrap_or("");
        let row: TrajectoryRow<F> = rec.deserialize(Some(&self.serde_header)).map_err(|e| {
            // csv names the field of a float that does not parse, not that of an integer
            // (parsed by `integer`, whose error serde gives no position): the integer cell that
            // does not parse is the one.
            let at = match e.kind() {
                csv::ErrorKind::Deserialize { err, .. } => err
                    .field()
                    .and_then(|i| layout.field_at(i as usize))
                    .or_else(|| {
                        [Field::Trace, Field::T].into_iter().find(|&f| {
                            let c = cell(f);
                            !c.is_empty() && c.parse::<u64>().is_err()
                        })
                    }),
                _ => None,
            };
            match at {
                Some(f) if cell(f).is_empty() => {
                    layout.field_error(line, f, format!("empty cell, expected {}", f.expected()))
                }
                Some(f) => {
                    layout.field_error(line, f, format!("{:?} is not {}", cell(f), f.expected()))
                }
                None => csv_error(&layout.name, e),
            }
        })?;
        let numbers = [
            (Field::X, Some(row.x)),
            (Field::Y, Some(row.y)),
            (Field::Vx, Some(row.vx)),
            (Field::Vy, Some(row.vy)),
            (Field::Ax, row.ax),
            (Field::Ay, row.ay),
        ];
        for (f, v) in numbers {
            if v.is_some_and(|v| !v.is_finite()) {
                return Err(layout.field_error(
                    line,
                    f,
                    format!("{:?} is not a finite number", cell(f)),
                ));
            }
        }
        match (row.ax, row.ay) {
            (None, Some(_)) => Err(layout.field_error(
                line,
                Field::Ax,
                "empty while ay is given (give both or neither)",
            )),
            (Some(_), None) => Err(layout.field_error(
                line,
                Field::Ay,
                "empty while ax is given (give both or neither)",
            )),
            _ => Ok((line, row)),
        }
    }
}

impl<R: Read, F: Real> Iterator for TrajectoryRows<R, F> {
    type Item = Result<(u64, TrajectoryRow<F>)>;

    fn next(&mut self) -> Option<Self::Item> {
        let rec = self.records.next()?;
        Some(
            rec.map_err(|e| csv_error(&self.layout.name, e))
                .and_then(|rec| self.row(rec)),
        )
    }
}

/// How the writer writes floats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Precision {
    /// The shortest decimal that reads back to the same value (no exponent).
    Shortest,
    /// This many decimals, never `-0.000`.
    Decimals(usize),
}

impl Precision {
    /// One float as a cell.
    pub fn format<F: Real>(self, v: F) -> String {
        match self {
            Precision::Shortest => v.to_string(),
            Precision::Decimals(n) => {
                let s = format!("{v:.n$}");
                match s.strip_prefix('-') {
                    Some(rest) if rest.bytes().all(|b| b == b'0' || b == b'.') => rest.to_string(),
                    _ => s,
                }
            }
        }
    }
}

/// Writes a trajectory file: the header of its [`Columns`], then one line per row.
pub struct TrajectoryWriter<W: Write> {
    name: String,
    csv: csv::Writer<W>,
    columns: Columns,
    precision: Precision,
    /// The line the next row goes on.
    line: u64,
}

impl TrajectoryWriter<std::fs::File> {
    /// Creates (or truncates) `path` and writes the header; errors name the path.
    pub fn create(path: &Path, columns: Columns, precision: Precision) -> Result<Self> {
        let name = path.display().to_string();
        let file = std::fs::File::create(path).map_err(|source| TrajectoryError::Io {
            path: name.clone(),
            source,
        })?;
        Self::new(file, &name, columns, precision)
    }
}

impl<W: Write> TrajectoryWriter<W> {
    /// Writes the header to `writer`; `name` labels errors.
    pub fn new(writer: W, name: &str, columns: Columns, precision: Precision) -> Result<Self> {
        let mut csv = csv::Writer::from_writer(writer);
        csv.write_record(columns.header())
            .map_err(|e| csv_error(name, e))?;
        Ok(Self {
            name: name.to_string(),
            csv,
            columns,
            precision,
            line: 2,
        })
    }

    /// Writes one row: the columns of the writer's [`Columns`] (an empty cell for a `None`).
    /// Refuses a value that is not finite (the reader would refuse it).
    pub fn write<F: Real>(&mut self, row: &TrajectoryRow<F>) -> Result<()> {
        let numbers = [
            (Field::X, Some(row.x)),
            (Field::Y, Some(row.y)),
            (Field::Vx, Some(row.vx)),
            (Field::Vy, Some(row.vy)),
            (Field::Ax, row.ax.filter(|_| self.columns.action)),
            (Field::Ay, row.ay.filter(|_| self.columns.action)),
        ];
        if let Some((f, Some(v))) = numbers
            .iter()
            .find(|(_, v)| v.is_some_and(|v| !v.is_finite()))
        {
            return Err(TrajectoryError::Line {
                path: self.name.clone(),
                line: self.line,
                reason: format!(
                    "refusing to write {} = {v}: a trajectory file holds finite numbers",
                    f.name()
                ),
            });
        }
        let int = |v: Option<u64>| v.map_or_else(String::new, |v| v.to_string());
        let float = |v: Option<F>| v.map_or_else(String::new, |v| self.precision.format(v));
        let mut rec = Vec::with_capacity(8);
        if self.columns.id.is_some() {
            rec.push(int(row.trace));
        }
        if self.columns.t {
            rec.push(int(row.t));
        }
        rec.extend(row.state().map(|v| float(Some(v))));
        if self.columns.action {
            rec.extend([float(row.ax), float(row.ay)]);
        }
        self.csv
            .write_record(&rec)
            .map_err(|e| csv_error(&self.name, e))?;
        self.line += 1;
        Ok(())
    }

    /// Flushes and gives back the inner writer.
    pub fn finish(self) -> Result<W> {
        let name = self.name;
        self.csv.into_inner().map_err(|e| TrajectoryError::Io {
            path: name,
            source: e.into_error(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn read<F: Real>(text: &str) -> Result<(Layout, Vec<TrajectoryRow<F>>)> {
        let rows = TrajectoryReader::new(text.as_bytes(), "f.csv")?.rows::<F>()?;
        let layout = rows.layout().clone();
        let rows = rows.map(|r| r.map(|(_, row)| row)).collect::<Result<_>>()?;
        Ok((layout, rows))
    }

    fn write<F: Real>(columns: Columns, precision: Precision, rows: &[TrajectoryRow<F>]) -> String {
        let mut w = TrajectoryWriter::new(Vec::new(), "mem", columns, precision).unwrap();
        for r in rows {
            w.write(r).unwrap();
        }
        String::from_utf8(w.finish().unwrap()).unwrap()
    }

    #[test]
    fn reads_any_column_order_ignores_other_columns_and_takes_seq_for_trace() {
        let (layout, rows) =
            read::<f32>(" vy , x,note,seq,y,vx,t\n0.5,1,hi,7,2,0.25,3\n0,1.5,,7,2,0,\n").unwrap();
        assert_eq!(
            layout.columns(),
            Columns {
                id: Some(IdColumn::Seq),
                t: true,
                action: false
            }
        );
        assert_eq!(
            rows[0],
            TrajectoryRow::new(Some(7), Some(3), [1.0, 2.0, 0.25, 0.5], None)
        );
        assert_eq!(rows[1].t, None);
        assert_eq!(layout.column(Field::Trace), "seq (4)");
        let (layout, rows) =
            read::<f64>("x,y,vx,vy,ax,ay,trace\n1,2,3,4,,,0\n1,2,3,4,0.5,-1,0\n").unwrap();
        assert_eq!(layout.columns().id, Some(IdColumn::Trace));
        assert_eq!(rows[0].action(), None);
        assert_eq!(rows[1].action(), Some([0.5, -1.0]));
    }

    #[test]
    fn errors_name_the_file_the_line_and_the_column() {
        let cases = [
            ("", "line 1: no header"),
            ("x,y,vx\n1,2,3\n", "line 1: missing column vy"),
            ("y,vx\n", "line 1: missing columns x, vy"),
            (
                "x,x,y,vx,vy\n",
                "line 1: column \"x\" appears 2 times (columns 1, 2)",
            ),
            ("x,y,vx,vy,ax\n", "line 1: column ax without column ay"),
            ("x,y,vx,vy,ay\n", "line 1: column ay without column ax"),
            (
                "trace,seq,x,y,vx,vy\n",
                "columns trace (1) and seq (2) both name the trace id",
            ),
            (
                "x,y,vx,vy\n1,2,3,4\n1,2,3\n",
                "line 3: 3 fields, expected 4 (x,y,vx,vy)",
            ),
            (
                "x,y,vx,vy\n1,2,3,4\n1,abc,3,4\n",
                "line 3, column y (2): \"abc\" is not a number",
            ),
            (
                "x,y,vx,vy\n1,2,,4\n",
                "line 2, column vx (3): empty cell, expected a number",
            ),
            (
                "x,y,vx,vy\n1,2,NaN,4\n",
                "line 2, column vx (3): \"NaN\" is not a finite number",
            ),
            (
                "x,y,vx,vy\n1,2,3,-inf\n",
                "line 2, column vy (4): \"-inf\" is not a finite number",
            ),
            (
                "t,x,y,vx,vy\n-1,1,2,3,4\n",
                "line 2, column t (1): \"-1\" is not a step index",
            ),
            (
                "t,x,y,vx,vy\n0x10,1,2,3,4\n",
                "line 2, column t (1): \"0x10\" is not a step index",
            ),
            (
                "x,y,vx,vy,trace\n1,2,3,4,2.5\n",
                "column trace (5): \"2.5\" is not a trace id",
            ),
            (
                "x,y,vx,vy,ax,ay\n1,2,3,4,,0.5\n",
                "line 2, column ax (5): empty while ay is given",
            ),
            (
                "x,y,vx,vy,ax,ay\n1,2,3,4,0.5,\n",
                "line 2, column ay (6): empty while ax is given",
            ),
            (
                "x,y,vx,vy,ax,ay\n1,2,3,4,0.5,inf\n",
                "column ay (6): \"inf\" is not a finite",
            ),
        ];
        for (text, needle) in cases {
            let e = read::<f32>(text).map(|_| ()).unwrap_err().to_string();
            assert!(e.starts_with("f.csv: "), "{text:?}: {e}");
            assert!(e.contains(needle), "{text:?}: {e}");
        }
        let e = TrajectoryReader::open(Path::new("/no/such/trajectory.csv"))
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("/no/such/trajectory.csv: "), "{e}");
    }

    #[test]
    fn the_writer_writes_its_header_and_precision_and_refuses_non_finite_numbers() {
        let rows = [
            TrajectoryRow::new(
                Some(3),
                Some(0),
                [0.1f32, -3.3, 1e-7, 4.0],
                Some([1.0, -0.000001]),
            ),
            TrajectoryRow::new(Some(3), None, [0.2f32, 0.0, -0.0, 2.5], None),
        ];
        let all = Columns {
            id: Some(IdColumn::Trace),
            t: true,
            action: true,
        };
        assert_eq!(
            write(all, Precision::Shortest, &rows),
            "trace,t,x,y,vx,vy,ax,ay\n3,0,0.1,-3.3,0.0000001,4,1,-0.000001\n3,,0.2,0,-0,2.5,,\n"
        );
        assert_eq!(
            write(all, Precision::Decimals(5), &rows[..1]),
            "trace,t,x,y,vx,vy,ax,ay\n3,0,0.10000,-3.30000,0.00000,4.00000,1.00000,0.00000\n"
        );
        let state_only = Columns {
            id: None,
            t: false,
            action: false,
        };
        assert_eq!(
            write(state_only, Precision::Shortest, &rows[..1]),
            "x,y,vx,vy\n0.1,-3.3,0.0000001,4\n"
        );
        let mut w = TrajectoryWriter::new(Vec::new(), "out.csv", all, Precision::Shortest).unwrap();
        w.write(&rows[0]).unwrap();
        let bad = TrajectoryRow::new(None, None, [0.0f64, f64::NAN, 0.0, 0.0], None);
        let e = w.write(&bad).unwrap_err().to_string();
        assert!(
            e.contains("out.csv: line 3: refusing to write y = NaN"),
            "{e}"
        );
        assert_eq!(Precision::Decimals(2).format(-0.001f64), "0.00");
        assert_eq!(Precision::Decimals(2).format(-0.25f32), "-0.25");
        assert_eq!(Precision::Decimals(5).format(0.123456f32), "0.12346");
    }

    /// Every trajectory file committed under tests/data reads, and each cell reads to the value
    /// `str::parse` gives it in both widths (what every reader of the project did before).
    #[test]
    fn committed_files_read_cell_for_cell() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data");
        let mut files = Vec::new();
        let mut dirs = vec![root];
        while let Some(d) = dirs.pop() {
            for e in std::fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    dirs.push(p);
                } else if p.extension().is_some_and(|x| x == "csv") {
                    files.push(p);
                }
            }
        }
        assert!(files.len() >= 2, "{files:?}");
        let mut kinds = std::collections::BTreeSet::new();
        for p in &files {
            let text = std::fs::read_to_string(p).unwrap();
            let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
            let rows32: Vec<TrajectoryRow<f32>> = TrajectoryReader::open(p)
                .unwrap()
                .rows()
                .unwrap()
                .map(|r| r.map(|(_, row)| row))
                .collect::<Result<_>>()
                .unwrap_or_else(|e| panic!("{e}"));
            let (layout, rows64) = read::<f64>(&text).unwrap();
            kinds.insert(format!("{:?}", layout.columns()));
            let lines: Vec<&str> = text.lines().skip(1).collect();
            assert_eq!(rows32.len(), lines.len(), "{}", p.display());
            assert_eq!(rows64.len(), lines.len(), "{}", p.display());
            for ((line, r32), r64) in lines.iter().zip(&rows32).zip(&rows64) {
                for (col, cell) in header.iter().zip(line.split(',')) {
                    let (v32, v64) = match *col {
                        "x" => (r32.x, r64.x),
                        "y" => (r32.y, r64.y),
                        "vx" => (r32.vx, r64.vx),
                        "vy" => (r32.vy, r64.vy),
                        "ax" => (r32.ax.unwrap(), r64.ax.unwrap()),
                        "ay" => (r32.ay.unwrap(), r64.ay.unwrap()),
                        "t" => {
                            assert_eq!(r64.t, Some(cell.parse().unwrap()));
                            continue;
                        }
                        _ => {
                            assert_eq!(r64.trace, Some(cell.parse().unwrap()), "{col}");
                            continue;
                        }
                    };
                    assert_eq!(v32, cell.parse::<f32>().unwrap(), "{}: {line}", p.display());
                    assert_eq!(v64, cell.parse::<f64>().unwrap(), "{}: {line}", p.display());
                }
            }
        }
        // The rollout files (seq) and the zoo's (trace) are both there.
        assert_eq!(kinds.len(), 2, "{kinds:?}");
    }

    fn real32() -> impl Strategy<Value = f32> + Clone {
        prop::num::f32::NORMAL | prop::num::f32::SUBNORMAL | prop::num::f32::ZERO
    }

    fn real64() -> impl Strategy<Value = f64> + Clone {
        prop::num::f64::NORMAL | prop::num::f64::SUBNORMAL | prop::num::f64::ZERO
    }

    fn rows_of<F: Real + 'static>(
        real: impl Strategy<Value = F> + Clone + 'static,
    ) -> impl Strategy<Value = (Columns, Vec<TrajectoryRow<F>>)> {
        let id = prop_oneof![
            Just(None),
            Just(Some(IdColumn::Trace)),
            Just(Some(IdColumn::Seq))
        ];
        (id, any::<bool>(), any::<bool>()).prop_flat_map(move |(id, t, action)| {
            let columns = Columns { id, t, action };
            let row = (
                prop::option::of(any::<u64>()),
                prop::option::of(any::<u64>()),
                [real.clone(), real.clone(), real.clone(), real.clone()],
                prop::option::of([real.clone(), real.clone()]),
            )
                .prop_map(move |(trace, step, state, act)| {
                    TrajectoryRow::new(
                        trace.filter(|_| id.is_some()),
                        step.filter(|_| t),
                        state,
                        act.filter(|_| action),
                    )
                });
            (Just(columns), prop::collection::vec(row, 0..20))
        })
    }

    proptest! {
        /// What the writer writes (shortest form) the reader reads back exactly, in both widths.
        #[test]
        fn write_then_read_round_trips(
            (columns, rows) in rows_of(real32()),
            (columns64, rows64) in rows_of(real64()),
        ) {
            let (layout, back) = read::<f32>(&write(columns, Precision::Shortest, &rows)).unwrap();
            prop_assert_eq!(layout.columns(), columns);
            prop_assert_eq!(back, rows);
            let (layout, back) = read::<f64>(&write(columns64, Precision::Shortest, &rows64)).unwrap();
            prop_assert_eq!(layout.columns(), columns64);
            prop_assert_eq!(back, rows64);
        }

        /// With fixed decimals a value reads back to within half a unit of the last decimal, and
        /// writing what was read gives the same text.
        #[test]
        fn fixed_decimals_round_trip_to_the_decimal_and_rewrite_identically(
            (columns, rows) in rows_of(-50.0f32..50.0),
        ) {
            let text = write(columns, Precision::Decimals(5), &rows);
            let (_, back) = read::<f32>(&text).unwrap();
            prop_assert_eq!(back.len(), rows.len());
            for (a, b) in rows.iter().zip(&back) {
                for (u, v) in a.state().iter().zip(b.state()) {
                    prop_assert!((u - v).abs() <= 5e-6 + 4e-6, "{} vs {}", u, v);
                }
                prop_assert_eq!(a.action().is_some(), b.action().is_some());
            }
            prop_assert_eq!(write(columns, Precision::Decimals(5), &back), text);
        }
    }
}

/// Why a logged state cannot be a Point Maze ball: its centre inside a wall cell, or a velocity
/// component beyond [`MAX_PLAUSIBLE_VELOCITY`](crate::consts::MAX_PLAUSIBLE_VELOCITY). Readers
/// of observation files skip such rows with a warning and count them by this reason (a state
/// outside the map is the recognizer's own refusal).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Implausible {
    InWall { cell: crate::Cell },
    TooFast { vx: f32, vy: f32 },
}

impl fmt::Display for Implausible {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InWall { cell } => write!(f, "the position is inside the wall cell {cell}"),
            Self::TooFast { vx, vy } => write!(
                f,
                "velocity ({vx}, {vy}) m/s: beyond {} m/s per axis, out of reach of the ball",
                crate::consts::MAX_PLAUSIBLE_VELOCITY
            ),
        }
    }
}

/// The reason `state` (`[x, y, vx, vy]`) cannot be a ball in `maze`, if any.
pub fn implausible_state(maze: &crate::Maze, state: [f32; 4]) -> Option<Implausible> {
    let [x, y, vx, vy] = state;
    if let Some(cell) = maze.world_to_cell([x, y])
        && maze.is_wall(cell)
    {
        return Some(Implausible::InWall { cell });
    }
    let limit = crate::consts::MAX_PLAUSIBLE_VELOCITY;
    // NaN is not plausible either
    if !(vx.abs() <= limit && vy.abs() <= limit) {
        return Some(Implausible::TooFast { vx, vy });
    }
    None
}

#[cfg(test)]
mod plausibility_tests {
    use super::*;

    #[test]
    fn in_wall_and_absurd_speeds_are_named() {
        let m = crate::Maze::builtin("four_rooms").unwrap();
        assert_eq!(implausible_state(&m, [1.0, 1.0, 4.9, -5.2]), None);
        // (0, 4) is the wall between the two upper rooms
        assert!(matches!(
            implausible_state(&m, [0.0, 4.0, 0.0, 0.0]),
            Some(Implausible::InWall { .. })
        ));
        let fast = implausible_state(&m, [1.0, 1.0, 1e30, 0.0]).unwrap();
        assert!(fast.to_string().contains("beyond 10 m/s"), "{fast}");
        assert!(implausible_state(&m, [1.0, 1.0, 0.0, f32::NAN]).is_some());
        // outside the map: the recognizer's refusal, not this one
        assert_eq!(implausible_state(&m, [40.0, 1.0, 0.0, 0.0]), None);
    }
}
