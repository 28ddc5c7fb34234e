//! Rollout files and their replay. A rollout file is a trajectory file
//! ([`gdgr_core::trajectory`]) with the columns `seq,t,x,y,vx,vy,ax,ay` (the parity data's format;
//! the id column may be called `trace` instead, so a zoo trace file replays too). Replaying it:
//! each `seq` starts at rest at its first row's `(x, y)`, row `t`'s action takes the ball from row
//! `t` to row `t + 1`.

use std::path::Path;

use gdgr_core::Maze;
use gdgr_core::trajectory::{
    Columns, Field, IdColumn, Precision, TrajectoryError, TrajectoryReader, TrajectoryRow,
    TrajectoryWriter,
};

use crate::engine::ContactModel;
use crate::error::{Result, SimError};
use crate::physics::Physics;

/// One row: the state at step `t` of sequence `seq`, and the action applied from it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RolloutRow {
    pub seq: u32,
    pub t: u32,
    pub x: f64,
    pub y: f64,
    pub vx: f64,
    pub vy: f64,
    pub ax: f64,
    pub ay: f64,
}

impl RolloutRow {
    pub fn position(&self) -> [f64; 2] {
        [self.x, self.y]
    }
    pub fn action(&self) -> [f32; 2] {
        [self.ax as f32, self.ay as f32]
    }
}

/// The columns of a rollout file, in order.
pub const COLUMNS: [&str; 8] = ["seq", "t", "x", "y", "vx", "vy", "ax", "ay"];

/// The columns [`write_csv`] writes: [`COLUMNS`].
const WRITTEN: Columns = Columns {
    id: Some(IdColumn::Seq),
    t: true,
    action: true,
};

/// Reads a rollout file (header `seq,t,x,y,vx,vy,ax,ay`, in any order).
pub fn read_csv(path: &Path) -> Result<Vec<RolloutRow>> {
    rollout_rows(TrajectoryReader::open(path)?)
}

/// Reads rollout rows from any reader; `name` labels errors.
pub fn read_csv_from(reader: impl std::io::Read, name: &str) -> Result<Vec<RolloutRow>> {
    rollout_rows(TrajectoryReader::new(reader, name)?)
}

/// On top of the trajectory format: every column of [`COLUMNS`], no empty cell, at least one row.
fn rollout_rows(reader: TrajectoryReader<impl std::io::Read>) -> Result<Vec<RolloutRow>> {
    let names: Vec<&str> = reader.header().iter().map(|h| h.trim()).collect();
    let missing: Vec<&str> = COLUMNS
        .iter()
        .copied()
        .filter(|c| {
            let given = names.contains(c) || (*c == "seq" && names.contains(&"trace"));
            !given
        })
        .collect();
    if !missing.is_empty() {
        return Err(TrajectoryError::Line {
            path: reader.name().to_string(),
            line: 1,
            reason: format!(
                "the header lacks the column(s) {}: expected {}",
                missing.join(", "),
                COLUMNS.join(",")
            ),
        }
        .into());
    }
    let mut rows = reader.rows::<f64>()?;
    let layout = rows.layout().clone();
    let mut out = Vec::new();
    for row in &mut rows {
        let (line, r) = row?;
        let index = |f: Field, v: Option<u64>, what: &str| -> Result<u32> {
            let v = v.ok_or_else(|| {
                layout.field_error(line, f, format!("empty cell, expected {what}"))
            })?;
            u32::try_from(v).map_err(|_| {
                layout
                    .field_error(
                        line,
                        f,
                        format!("{what} {v} is out of range (at most {})", u32::MAX),
                    )
                    .into()
            })
        };
        let seq = index(Field::Trace, r.trace, "a sequence id")?;
        let t = index(Field::T, r.t, "a step index")?;
        let [ax, ay] = r.action().ok_or_else(|| {
            layout.field_error(
                line,
                Field::Ax,
                "empty cells, expected the action applied (ax, ay)",
            )
        })?;
        out.push(RolloutRow {
            seq,
            t,
            x: r.x,
            y: r.y,
            vx: r.vx,
            vy: r.vy,
            ax,
            ay,
        });
    }
    if out.is_empty() {
        return Err(layout.line_error(2, "no rows after the header").into());
    }
    Ok(out)
}

/// Writes rows with the header `seq,t,x,y,vx,vy,ax,ay`, floats in their shortest exact form.
pub fn write_csv(path: &Path, rows: &[RolloutRow]) -> Result<()> {
    let mut w = TrajectoryWriter::create(path, WRITTEN, Precision::Shortest)?;
    for r in rows {
        w.write(&TrajectoryRow::new(
            Some(r.seq.into()),
            Some(r.t.into()),
            [r.x, r.y, r.vx, r.vy],
            Some([r.ax, r.ay]),
        ))?;
    }
    w.finish()?;
    Ok(())
}

/// Splits rows into sequences: consecutive rows of one `seq` with `t` = 0, 1, 2, ...
pub fn sequences(rows: &[RolloutRow]) -> Result<Vec<&[RolloutRow]>> {
    let bad = |r: &RolloutRow, reason: String| SimError::Replay {
        path: String::new(),
        seq: r.seq,
        t: r.t,
        reason,
    };
    let mut out = Vec::new();
    let mut start = 0;
    for i in 0..rows.len() {
        let r = &rows[i];
        let new_seq = i == start || r.seq != rows[i - 1].seq;
        if new_seq && i != start {
            out.push(&rows[start..i]);
            start = i;
        }
        let expected = (i - start) as u32;
        if r.t != expected {
            return Err(bad(
                r,
                format!("expected t = {expected} (rows of a seq must be consecutive from t = 0)"),
            ));
        }
        for (what, v) in [
            ("x", r.x),
            ("y", r.y),
            ("vx", r.vx),
            ("vy", r.vy),
            ("ax", r.ax),
            ("ay", r.ay),
        ] {
            if !v.is_finite() {
                return Err(bad(r, format!("{what} = {v} is not finite")));
            }
        }
    }
    if start < rows.len() {
        out.push(&rows[start..]);
    }
    Ok(out)
}

/// Replays one sequence in `physics` from rest at its first position; returns the simulated rows
/// (same `seq`, `t` and actions; row `t` holds the state after `t` steps). `on_step(t, physics)` is
/// called at every simulated state, `t = 0` included.
pub fn replay_seq(
    physics: &mut Physics,
    seq: &[RolloutRow],
    mut on_step: impl FnMut(usize, &Physics),
) -> Result<Vec<RolloutRow>> {
    let Some(first) = seq.first() else {
        return Ok(Vec::new());
    };
    physics.set_state([first.x as f32, first.y as f32], [0.0, 0.0])?;
    let mut out = Vec::with_capacity(seq.len());
    let mut s = physics.state();
    for (t, r) in seq.iter().enumerate() {
        if t > 0 {
            s = physics.step(seq[t - 1].action())?;
        }
        on_step(t, physics);
        out.push(RolloutRow {
            seq: r.seq,
            t: r.t,
            x: f64::from(s[0]),
            y: f64::from(s[1]),
            vx: f64::from(s[2]),
            vy: f64::from(s[3]),
            ax: r.ax,
            ay: r.ay,
        });
    }
    Ok(out)
}

/// Replays every sequence of `rows` in `maze` with MuJoCo's contact model.
pub fn replay(maze: &Maze, rows: &[RolloutRow]) -> Result<Vec<RolloutRow>> {
    replay_with(maze, rows, ContactModel::Mujoco)
}

/// Replays every sequence of `rows` with the given contact model.
pub fn replay_with(
    maze: &Maze,
    rows: &[RolloutRow],
    model: ContactModel,
) -> Result<Vec<RolloutRow>> {
    let mut physics = Physics::with_model(maze, model);
    let mut out = Vec::with_capacity(rows.len());
    for seq in sequences(rows)? {
        out.extend(replay_seq(&mut physics, seq, |_, _| {})?);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn files_without_the_columns_or_rows_are_refused() {
        let e = read_csv_from("hello\n".as_bytes(), "f.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("f.csv") && e.contains("seq, t, x, y"), "{e}");
        let e = read_csv_from("seq,t,x,y,vx,vy,ax,ay\n".as_bytes(), "f.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("no rows"), "{e}");
        let e = read_csv_from(
            "seq,t,x,y,vx,vy,ax,ay\n0,0,a,4,0,0,1,0\n".as_bytes(),
            "f.csv",
        )
        .unwrap_err();
        assert!(e.to_string().contains("f.csv"), "{e}");
    }

    #[test]
    fn csv_round_trips_and_splits() {
        let text =
            "seq,t,x,y,vx,vy,ax,ay\n0,0,-4,4,0,0,1,0\n0,1,-3.99,4,0.2,0,1,0\n1,0,4,-4,0,0,0,-1\n";
        let rows = read_csv_from(text.as_bytes(), "inline").unwrap();
        assert_eq!(rows.len(), 3);
        let seqs = sequences(&rows).unwrap();
        assert_eq!(seqs.iter().map(|s| s.len()).collect::<Vec<_>>(), vec![2, 1]);
        let tmp = tempfile::Builder::new()
            .prefix("gdgr-sim-replay-")
            .tempdir()
            .unwrap();
        let path = tmp.path().join("replay.csv");
        write_csv(&path, &rows).unwrap();
        assert_eq!(read_csv(&path).unwrap(), rows);
    }

    #[test]
    fn bad_files_are_named() {
        let e = read_csv_from("seq,t,x\n0,0,1\n".as_bytes(), "short.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("short.csv"), "{e}");
        let rows =
            read_csv_from("seq,t,x,y,vx,vy,ax,ay\n0,1,0,0,0,0,0,0\n".as_bytes(), "x").unwrap();
        let e = sequences(&rows).unwrap_err().to_string();
        assert!(e.contains("expected t = 0"), "{e}");
        assert!(
            read_csv(Path::new("/no/such/file.csv"))
                .unwrap_err()
                .to_string()
                .contains("/no/such/file.csv")
        );
    }

    #[test]
    fn empty_cells_and_out_of_range_ids_are_named_by_line_and_column() {
        let cases = [
            (
                "seq,t,x,y,vx,vy,ax,ay\n,0,1,2,0,0,1,0\n",
                "line 2, column seq (1): empty cell",
            ),
            (
                "t,seq,x,y,vx,vy,ax,ay\n,0,1,2,0,0,1,0\n",
                "line 2, column t (1): empty cell",
            ),
            (
                "seq,t,x,y,vx,vy,ax,ay\n0,0,1,2,0,0,1,0\n0,1,1,2,0,0,,\n",
                "line 3, column ax (7): empty cells",
            ),
            (
                "seq,t,x,y,vx,vy,ax,ay\n4294967296,0,1,2,0,0,1,0\n",
                "column seq (1): a sequence id 4294967296 is out of range",
            ),
            (
                "seq,t,x,y,vx,vy,ax,ay\n0,0,1,2,0,NaN,1,0\n",
                "line 2, column vy (6): \"NaN\"",
            ),
        ];
        for (text, needle) in cases {
            let e = read_csv_from(text.as_bytes(), "r.csv")
                .unwrap_err()
                .to_string();
            assert!(
                e.starts_with("r.csv: ") && e.contains(needle),
                "{text:?}: {e}"
            );
        }
    }

    /// The committed parity data reads cell for cell; a zoo file (id column `trace`) reads as
    /// rollouts too and replays.
    #[test]
    fn committed_rollouts_and_zoo_traces_read() {
        let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data");
        let path = data.join("sim/mujoco_rollouts.csv");
        let rows = read_csv(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().skip(1).collect();
        assert_eq!(rows.len(), lines.len());
        for (r, l) in rows.iter().zip(&lines) {
            let c: Vec<&str> = l.split(',').collect();
            assert_eq!(
                (r.seq.to_string(), r.t.to_string()),
                (c[0].into(), c[1].into())
            );
            let v = [r.x, r.y, r.vx, r.vy, r.ax, r.ay];
            for (k, cell) in c[2..].iter().enumerate() {
                assert_eq!(v[k], cell.parse::<f64>().unwrap(), "{l}");
            }
        }
        assert!(sequences(&rows).unwrap().len() > 1);
        let zoo = read_csv(&data.join("zoo/four_rooms/pd-expert.csv")).unwrap();
        let seqs = sequences(&zoo).unwrap();
        assert!(seqs.len() > 1);
        let m = Maze::builtin("four_rooms").unwrap();
        let sim = replay(&m, seqs[0]).unwrap();
        assert_eq!(sim.len(), seqs[0].len());
        assert_eq!(
            (sim[0].x, sim[0].y),
            (
                f64::from(seqs[0][0].x as f32),
                f64::from(seqs[0][0].y as f32)
            )
        );
    }

    #[test]
    fn replay_starts_at_rest_and_applies_row_actions() {
        let m = Maze::builtin("four_rooms").unwrap();
        let text = "seq,t,x,y,vx,vy,ax,ay\n0,0,-4,4,0,0,1,0\n0,1,0,0,0,0,1,0\n0,2,0,0,0,0,0,0\n";
        let rows = read_csv_from(text.as_bytes(), "inline").unwrap();
        let sim = replay(&m, &rows).unwrap();
        assert_eq!((sim[0].x, sim[0].y, sim[0].vx), (-4.0, 4.0, 0.0));
        assert!(sim[1].vx > 0.0 && sim[2].vx > sim[1].vx);
        assert_eq!(sim[2].ax, 0.0);
    }
}
