//! Round trips where a format has a writer: what is written reads back the same.

use gdgr_core::trajectory::{
    Columns, IdColumn, Precision, Real, TrajectoryReader, TrajectoryRow, TrajectoryWriter,
};
use gdgr_core::{Maze, parse_cells, parse_points};
use gdgr_fuzz::wire::Wire;
use gdgr_msg::{FeedObservation, RecognitionTask};
use proptest::prelude::*;

fn columns() -> impl Strategy<Value = Columns> {
    (
        prop_oneof![
            Just(None),
            Just(Some(IdColumn::Trace)),
            Just(Some(IdColumn::Seq))
        ],
        any::<bool>(),
        any::<bool>(),
    )
        .prop_map(|(id, t, action)| Columns { id, t, action })
}

/// Finite floats of every magnitude, and the zeros.
fn finite64() -> impl Strategy<Value = f64> + Clone {
    prop_oneof![
        any::<f64>().prop_filter("finite", |v| v.is_finite()),
        -1e3..1e3f64,
        Just(0.0),
        Just(-0.0),
    ]
}

fn finite32() -> impl Strategy<Value = f32> + Clone {
    prop_oneof![
        any::<f32>().prop_filter("finite", |v| v.is_finite()),
        -1e3..1e3f32,
        Just(-0.0),
    ]
}

fn rows<F: Real + 'static>(
    f: impl Strategy<Value = F> + Clone + 'static,
) -> impl Strategy<Value = Vec<TrajectoryRow<F>>> {
    let row = (
        proptest::option::of(any::<u64>()),
        proptest::option::of(any::<u64>()),
        [f.clone(), f.clone(), f.clone(), f.clone()],
        proptest::option::of([f.clone(), f]),
    )
        .prop_map(|(trace, t, s, a)| TrajectoryRow::new(trace, t, s, a));
    proptest::collection::vec(row, 0..40)
}

/// What a file of `columns` keeps of a row: the columns it has.
fn kept<F: Real>(c: Columns, r: &TrajectoryRow<F>) -> TrajectoryRow<F> {
    TrajectoryRow::new(
        r.trace.filter(|_| c.id.is_some()),
        r.t.filter(|_| c.t),
        r.state(),
        r.action().filter(|_| c.action),
    )
}

fn round_trip<F: Real>(c: Columns, rows: &[TrajectoryRow<F>]) -> Vec<TrajectoryRow<F>> {
    let mut w = TrajectoryWriter::new(Vec::new(), "mem", c, Precision::Shortest).unwrap();
    for r in rows {
        w.write(r).unwrap();
    }
    let bytes = w.finish().unwrap();
    TrajectoryReader::new(&bytes[..], "mem")
        .unwrap()
        .rows::<F>()
        .unwrap()
        .map(|r| r.unwrap().1)
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn trajectory_f64_rows_read_back_as_written(c in columns(), rows in rows(finite64())) {
        let want: Vec<_> = rows.iter().map(|r| kept(c, r)).collect();
        prop_assert_eq!(round_trip(c, &rows), want);
    }

    #[test]
    fn trajectory_f32_rows_read_back_as_written(c in columns(), rows in rows(finite32())) {
        let want: Vec<_> = rows.iter().map(|r| kept(c, r)).collect();
        prop_assert_eq!(round_trip(c, &rows), want);
    }

    #[test]
    fn goal_points_format_then_parse(goals in proptest::collection::vec([finite32(), finite32()], 1..12)) {
        let text = goals
            .iter()
            .map(|g| format!("{},{}", g[0], g[1]))
            .collect::<Vec<_>>()
            .join(";");
        let parsed: Vec<[f32; 2]> = parse_points(&text).unwrap().into_iter().map(|g| g.0).collect();
        prop_assert_eq!(parsed, goals);
    }

    #[test]
    fn goal_cells_format_then_parse(cells in proptest::collection::vec((-20i64..40, -20i64..40), 1..12)) {
        let m = Maze::builtin("four_rooms").unwrap();
        let text = cells.iter().map(|(x, y)| format!("{x}x{y}")).collect::<Vec<_>>().join(",");
        let parsed: Vec<[f32; 2]> = parse_cells(&text, &m).unwrap().into_iter().map(|g| g.0).collect();
        let want: Vec<[f32; 2]> = cells.iter().map(|&(x, y)| m.cell_center_of(x, y)).collect();
        prop_assert_eq!(parsed, want);
    }

    #[test]
    fn maze_ascii_then_parse(w in 1usize..16, h in 1usize..16, bits in proptest::collection::vec(any::<bool>(), 256)) {
        let mut text = String::new();
        for y in 0..h {
            for x in 0..w {
                // cell (0, 0) free: a map needs one
                text.push(if (x, y) != (0, 0) && bits[y * 16 + x] { '#' } else { '.' });
            }
            text.push('\n');
        }
        let m = Maze::parse("p", &text).unwrap();
        prop_assert_eq!((m.width(), m.height()), (w, h));
        let again = Maze::parse("p", &m.to_ascii()).unwrap();
        prop_assert_eq!(again, m);
    }

    #[test]
    fn wire_bytes_decode_then_encode(bytes in proptest::collection::vec(any::<u8>(), 0..800)) {
        // Decoding reads exactly size_of::<T>() bytes (zeros past the end) and encoding writes
        // them back: the byte view of the #[repr(C)] layout.
        for (n, back) in [
            (size_of::<FeedObservation>(), FeedObservation::from_bytes(&bytes).to_bytes()),
            (size_of::<RecognitionTask>(), RecognitionTask::from_bytes(&bytes).to_bytes()),
        ] {
            let mut want = bytes.clone();
            want.resize(n, 0);
            prop_assert_eq!(back, want);
        }
    }
}
