//! Observation files: trajectory files ([`gdgr_core::trajectory`]) read as observations.
//!
//! Columns, in any order: `x, y, vx, vy` (required), `t` (optional: the step index, a
//! non-negative integer, increasing; empty cell = the step after the previous row), `ax, ay`
//! (optional, both or neither; a row may leave both empty: no action observed at that step).
//! Other columns are ignored but for a trace id (`trace` or `seq`), which must be an integer.
//! Every error names the file, the line and the column.

use std::path::Path;

use gdgr_core::trajectory::{
    Columns, Field, Precision, TrajectoryReader, TrajectoryRow, TrajectoryWriter,
};

use crate::error::Result;
use crate::recognizer::Observation;

/// Reads observations from a CSV file (see the module docs for the format).
pub fn read_observations_csv(path: impl AsRef<Path>) -> Result<Vec<Observation>> {
    observations(TrajectoryReader::open(path.as_ref())?)
}

/// Reads observations from any reader; `name` labels errors.
pub fn read_observations(reader: impl std::io::Read, name: &str) -> Result<Vec<Observation>> {
    observations(TrajectoryReader::new(reader, name)?)
}

/// The rows as observations; on top of the trajectory format, steps must increase.
fn observations(reader: TrajectoryReader<impl std::io::Read>) -> Result<Vec<Observation>> {
    let mut rows = reader.rows::<f32>()?;
    let layout = rows.layout().clone();
    let mut out = Vec::new();
    let mut prev_step: Option<u64> = None;
    for row in &mut rows {
        let (line, row) = row?;
        let effective = row.t.unwrap_or_else(|| prev_step.map_or(0, |p| p + 1));
        if let Some(p) = prev_step
            && layout.columns().t
            && effective <= p
        {
            return Err(layout
                .field_error(
                    line,
                    Field::T,
                    format!("step {effective} does not come after step {p}: steps must increase"),
                )
                .into());
        }
        prev_step = Some(effective);
        out.push(Observation {
            step: row.t,
            state: row.state(),
            action: row.action(),
        });
    }
    Ok(out)
}

/// The columns observations are written in: `t,x,y,vx,vy` and `ax,ay` when any observation has an
/// action.
fn columns(obs: &[Observation]) -> Columns {
    Columns {
        id: None,
        t: true,
        action: obs.iter().any(|o| o.action.is_some()),
    }
}

/// Writes observations as CSV: `t,x,y,vx,vy` and `ax,ay` when any observation has an action
/// (empty cells where it has none; an empty `t` for a step of `None`). Floats are written in
/// their shortest exact form, so reading back gives the same values.
pub fn write_observations_csv(path: impl AsRef<Path>, obs: &[Observation]) -> Result<()> {
    let w = TrajectoryWriter::create(path.as_ref(), columns(obs), Precision::Shortest)?;
    write_rows(w, obs)
}

/// Writes observations to any writer; `name` labels errors.
pub fn write_observations(
    writer: impl std::io::Write,
    obs: &[Observation],
    name: &str,
) -> Result<()> {
    let w = TrajectoryWriter::new(writer, name, columns(obs), Precision::Shortest)?;
    write_rows(w, obs)
}

fn write_rows(mut w: TrajectoryWriter<impl std::io::Write>, obs: &[Observation]) -> Result<()> {
    for o in obs {
        w.write(&TrajectoryRow::new(None, o.step, o.state, o.action))?;
    }
    w.finish()?;
    Ok(())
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
        // Empty steps are "the one after the previous": 3, (4), 6 increase.
        let o = read("t,x,y,vx,vy\n3,1,2,3,4\n,1,2,3,4\n6,1,2,3,4\n").unwrap();
        assert_eq!(
            o.iter().map(|o| o.step).collect::<Vec<_>>(),
            [Some(3), None, Some(6)]
        );
        let obs = vec![
            Observation::new(0, [0.1, -3.3, 1e-7, 4.0], Some([0.333_333_34, -1.0])),
            Observation::new(4, [0.2, -3.2, 0.0, 0.0], None),
            Observation {
                step: None,
                state: [0.3, -3.1, 0.5, 0.0],
                action: None,
            },
        ];
        let mut buf = Vec::new();
        write_observations(&mut buf, &obs, "mem").unwrap();
        assert!(buf.starts_with(b"t,x,y,vx,vy,ax,ay\n0,0.1,-3.3,0.0000001,4,0.33333334,-1\n"));
        assert_eq!(read_observations(buf.as_slice(), "mem").unwrap(), obs);
        let mut buf = Vec::new();
        write_observations(&mut buf, &obs[1..], "mem").unwrap();
        assert!(buf.starts_with(b"t,x,y,vx,vy\n4,0.2,-3.2,0,0\n"));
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
                "t,x,y,vx,vy\n5,1,2,3,4\n,1,2,3,4\n6,1,2,3,4\n",
                "line 4, column t (1): step 6 does not come after step 6",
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
