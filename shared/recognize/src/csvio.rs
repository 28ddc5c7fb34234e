//! Observation files: CSV with a header.
//!
//! Columns, in any order: `x, y, vx, vy` (required), `t` (optional: the step index, a
//! non-negative integer, increasing; empty cell = the step after the previous row), `ax, ay`
//! (optional, both or neither; a row may leave both empty: no action observed at that step).
//! Other columns are ignored (e.g. `seq`). Every error names the line and the column.

use std::path::Path;

use crate::error::{RecognizeError, Result};
use crate::recognizer::Observation;

const REQUIRED: [&str; 4] = ["x", "y", "vx", "vy"];

struct Columns {
    t: Option<usize>,
    state: [usize; 4],
    action: Option<[usize; 2]>,
}

fn header_columns(path: &str, headers: &csv::StringRecord) -> Result<Columns> {
    let err = |reason: String| RecognizeError::CsvHeader {
        path: path.to_string(),
        reason,
    };
    let names: Vec<&str> = headers.iter().map(str::trim).collect();
    let find = |name: &str| -> Result<Option<usize>> {
        let hits: Vec<usize> = names
            .iter()
            .enumerate()
            .filter(|(_, n)| **n == name)
            .map(|(i, _)| i)
            .collect();
        match hits.as_slice() {
            [] => Ok(None),
            [i] => Ok(Some(*i)),
            _ => Err(err(format!(
                "line 1: column {name:?} appears {} times (columns {})",
                hits.len(),
                hits.iter()
                    .map(|i| (i + 1).to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ))),
        }
    };
    let mut state = [0; 4];
    let mut missing = Vec::new();
    for (k, name) in REQUIRED.iter().enumerate() {
        match find(name)? {
            Some(i) => state[k] = i,
            None => missing.push(*name),
        }
    }
    if !missing.is_empty() {
        return Err(err(format!(
            "line 1: missing column{} {} (the header must name x, y, vx, vy; optional t, ax, ay); found {:?}",
            if missing.len() > 1 { "s" } else { "" },
            missing.join(", "),
            names
        )));
    }
    let action = match (find("ax")?, find("ay")?) {
        (Some(a), Some(b)) => Some([a, b]),
        (None, None) => None,
        (Some(_), None) => {
            return Err(err(
                "line 1: column ax without column ay (give both or neither)".into(),
            ));
        }
        (None, Some(_)) => {
            return Err(err(
                "line 1: column ay without column ax (give both or neither)".into(),
            ));
        }
    };
    Ok(Columns {
        t: find("t")?,
        state,
        action,
    })
}

/// Reads observations from a CSV file (see the module docs for the format).
pub fn read_observations_csv(path: impl AsRef<Path>) -> Result<Vec<Observation>> {
    let path = path.as_ref();
    let file = std::fs::File::open(path).map_err(|source| RecognizeError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    read_observations(file, &path.display().to_string())
}

/// Reads observations from any reader; `name` labels errors.
pub fn read_observations(reader: impl std::io::Read, name: &str) -> Result<Vec<Observation>> {
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(false)
        .from_reader(reader);
    let csv_err = |e: csv::Error| match e.position() {
        Some(p) => RecognizeError::CsvLine {
            path: name.to_string(),
            line: p.line(),
            reason: e.to_string(),
        },
        None => RecognizeError::Csv {
            path: name.to_string(),
            source: e,
        },
    };
    let headers = rdr.headers().map_err(csv_err)?.clone();
    if headers.is_empty() || headers.iter().all(|h| h.trim().is_empty()) {
        return Err(RecognizeError::CsvHeader {
            path: name.to_string(),
            reason: "line 1: no header; the first line must name the columns (x,y,vx,vy and optional t,ax,ay)".into(),
        });
    }
    let cols = header_columns(name, &headers)?;
    let col_name = |i: usize| format!("{} ({})", headers.get(i).unwrap_or("?").trim(), i + 1);
    let mut out = Vec::new();
    let mut prev_step: Option<u64> = None;
    for rec in rdr.records() {
        let rec = rec.map_err(csv_err)?;
        let line = rec.position().map_or(0, |p| p.line());
        let field_err = |i: usize, reason: String| RecognizeError::CsvField {
            path: name.to_string(),
            line,
            column: col_name(i),
            reason,
        };
        let cell = |i: usize| rec.get(i).unwrap_or("").trim();
        let num = |i: usize| -> Result<f32> {
            let s = cell(i);
            if s.is_empty() {
                return Err(field_err(i, "empty cell, expected a number".into()));
            }
            let v: f32 = s
                .parse()
                .map_err(|_| field_err(i, format!("{s:?} is not a number")))?;
            if !v.is_finite() {
                return Err(field_err(i, format!("{s:?} is not a finite number")));
            }
            Ok(v)
        };
        let step = match cols.t {
            None => None,
            Some(i) => {
                let s = cell(i);
                if s.is_empty() {
                    None
                } else {
                    Some(s.parse::<u64>().map_err(|_| {
                        field_err(i, format!("{s:?} is not a step index (an integer >= 0)"))
                    })?)
                }
            }
        };
        let state = [
            num(cols.state[0])?,
            num(cols.state[1])?,
            num(cols.state[2])?,
            num(cols.state[3])?,
        ];
        let action = match cols.action {
            None => None,
            Some([a, b]) => match (cell(a).is_empty(), cell(b).is_empty()) {
                (true, true) => None,
                (false, false) => Some([num(a)?, num(b)?]),
                (true, false) => {
                    return Err(field_err(
                        a,
                        "empty while ay is given (give both or neither)".into(),
                    ));
                }
                (false, true) => {
                    return Err(field_err(
                        b,
                        "empty while ax is given (give both or neither)".into(),
                    ));
                }
            },
        };
        let effective = step.unwrap_or_else(|| prev_step.map_or(0, |p| p + 1));
        if let (Some(p), Some(i)) = (prev_step, cols.t)
            && effective <= p
        {
            return Err(field_err(
                i,
                format!("step {effective} does not come after step {p}: steps must increase"),
            ));
        }
        prev_step = Some(effective);
        out.push(Observation {
            step,
            state,
            action,
        });
    }
    Ok(out)
}

/// Writes observations as CSV: `t,x,y,vx,vy` and `ax,ay` when any observation has an action
/// (empty cells where it has none; an empty `t` for a step of `None`). Floats are written in
/// their shortest exact form, so reading back gives the same values.
pub fn write_observations_csv(path: impl AsRef<Path>, obs: &[Observation]) -> Result<()> {
    let path = path.as_ref();
    let file = std::fs::File::create(path).map_err(|source| RecognizeError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    write_observations(file, obs, &path.display().to_string())
}

/// Writes observations to any writer; `name` labels errors.
pub fn write_observations(
    writer: impl std::io::Write,
    obs: &[Observation],
    name: &str,
) -> Result<()> {
    let with_action = obs.iter().any(|o| o.action.is_some());
    let mut w = csv::Writer::from_writer(writer);
    let cerr = |e: csv::Error| RecognizeError::Csv {
        path: name.to_string(),
        source: e,
    };
    let mut header = vec!["t", "x", "y", "vx", "vy"];
    if with_action {
        header.extend(["ax", "ay"]);
    }
    w.write_record(&header).map_err(cerr)?;
    for o in obs {
        let mut row = vec![o.step.map_or(String::new(), |s| s.to_string())];
        row.extend(o.state.iter().map(|v| v.to_string()));
        if with_action {
            match o.action {
                Some(a) => row.extend(a.iter().map(|v| v.to_string())),
                None => row.extend([String::new(), String::new()]),
            }
        }
        w.write_record(&row).map_err(cerr)?;
    }
    w.flush().map_err(|source| RecognizeError::Io {
        path: name.into(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(s: &str) -> Result<Vec<Observation>> {
        read_observations(s.as_bytes(), "obs.csv")
    }

    #[test]
    fn reads_any_column_order_optional_columns_and_round_trips() {
        let o = read("vy,x,seq,y,vx,t\n0.5,1,7,2,0.25,3\n0,1.5,7,2,0,5\n").unwrap();
        assert_eq!(o.len(), 2);
        assert_eq!(o[0], Observation::new(3, [1.0, 2.0, 0.25, 0.5], None));
        assert_eq!(o[1].step, Some(5));
        let o = read("x,y,vx,vy,ax,ay\n1,2,3,4,0.5,-1\n1,2,3,4,,\n").unwrap();
        assert_eq!(o[0].action, Some([0.5, -1.0]));
        assert_eq!(o[0].step, None);
        assert_eq!(o[1].action, None);
        let obs = vec![
            Observation::new(0, [0.1, -3.3, 1e-7, 4.0], Some([0.333_333_34, -1.0])),
            Observation::new(4, [0.2, -3.2, 0.0, 0.0], None),
        ];
        let mut buf = Vec::new();
        write_observations(&mut buf, &obs, "mem").unwrap();
        assert_eq!(read_observations(buf.as_slice(), "mem").unwrap(), obs);
    }

    #[test]
    fn errors_name_line_and_column() {
        let cases = [
            ("x,y,vx\n1,2,3\n", "missing column vy"),
            ("x,y,vx,vy,ax\n1,2,3,4,5\n", "ax without column ay"),
            (
                "x,y,vx,vy\n1,2,3,4\n1,abc,3,4\n",
                "line 3, column y (2): \"abc\" is not a number",
            ),
            (
                "x,y,vx,vy\n1,2,NaN,4\n",
                "line 2, column vx (3): \"NaN\" is not a finite number",
            ),
            (
                "x,y,vx,vy\n1,2,inf,4\n",
                "line 2, column vx (3): \"inf\" is not a finite number",
            ),
            ("t,x,y,vx,vy\n-1,1,2,3,4\n", "line 2, column t (1)"),
            (
                "t,x,y,vx,vy\n5,1,2,3,4\n5,1,2,3,4\n",
                "line 3, column t (1): step 5 does not come after step 5",
            ),
            (
                "x,y,vx,vy,ax,ay\n1,2,3,4,,0.5\n",
                "line 2, column ax (5): empty while ay",
            ),
            ("x,y,vx,vy\n1,2,3\n", "line 2"),
            ("x,x,y,vx,vy\n", "column \"x\" appears 2 times"),
            ("x,y,vx,vy\n1,2,,4\n", "line 2, column vx (3): empty cell"),
            ("", "no header"),
        ];
        for (text, needle) in cases {
            let e = read(text).unwrap_err().to_string();
            assert!(e.contains(needle), "{text:?}: {e}");
            assert!(e.starts_with("obs.csv"), "{e}");
        }
    }
}
