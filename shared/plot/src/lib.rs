//! SVG figures: the maze with goals and trajectories, and line charts (learning curves,
//! posteriors over time).
//!
//! This crate draws what it is given. It never simulates, learns or reads a store.

#![forbid(unsafe_code)]

use std::path::Path;

use gdgr_core::Maze;
use plotters::coord::Shift;
use plotters::prelude::*;

/// A drawing error, naming the file.
#[derive(Debug, thiserror::Error)]
#[error("drawing {path}: {reason}")]
pub struct PlotError {
    pub path: String,
    pub reason: String,
}

fn perr(path: &Path) -> impl Fn(String) -> PlotError + '_ {
    move |reason| PlotError {
        path: path.display().to_string(),
        reason,
    }
}

/// The palette every figure uses, so a goal has the same colour in every picture.
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(0x1f, 0x77, 0xb4),
    RGBColor(0xd6, 0x27, 0x28),
    RGBColor(0x2c, 0xa0, 0x2c),
    RGBColor(0xff, 0x7f, 0x0e),
    RGBColor(0x94, 0x67, 0xbd),
    RGBColor(0x8c, 0x56, 0x4b),
    RGBColor(0xe3, 0x77, 0xc2),
    RGBColor(0x17, 0xbe, 0xcf),
];

/// Colour of series `i`.
pub fn color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// A labelled point to mark on the maze.
pub struct Marker<'a> {
    pub at: [f32; 2],
    pub label: &'a str,
}

/// One path drawn on the maze.
pub struct Path2<'a> {
    pub points: &'a [[f32; 2]],
    pub label: &'a str,
}

/// Draws the maze (walls grey), the goals (coloured discs with labels, goal i in `color(i)`),
/// the start (green ring) and trajectories (dark lines) into an SVG file.
pub fn maze_svg(
    path: &Path,
    maze: &Maze,
    title: &str,
    goals: &[Marker<'_>],
    start: Option<[f32; 2]>,
    trajectories: &[Path2<'_>],
) -> Result<(), PlotError> {
    let e = perr(path);
    let px = 60 * maze.width().max(maze.height()) as u32;
    let root = SVGBackend::new(path, (px, px + 40)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    draw_maze(&root, maze, title, goals, start, trajectories).map_err(&e)?;
    root.present().map_err(|x| e(x.to_string()))?;
    Ok(())
}

type Area<'b> = DrawingArea<SVGBackend<'b>, Shift>;

fn draw_maze(
    root: &Area<'_>,
    maze: &Maze,
    title: &str,
    goals: &[Marker<'_>],
    start: Option<[f32; 2]>,
    trajectories: &[Path2<'_>],
) -> Result<(), String> {
    let e = |x: String| x;
    let (lo, hi) = maze.bounds();
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .build_cartesian_2d(lo[0]..hi[0], lo[1]..hi[1])
        .map_err(|x| e(x.to_string()))?;
    for b in maze.wall_boxes() {
        let a = (b.center[0] - b.half[0], b.center[1] + b.half[1]);
        let c = (b.center[0] + b.half[0], b.center[1] - b.half[1]);
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [a, c],
                RGBColor(90, 90, 90).filled(),
            )))
            .map_err(|x| e(x.to_string()))?;
    }
    for t in trajectories {
        chart
            .draw_series(LineSeries::new(
                t.points.iter().map(|p| (p[0], p[1])),
                BLACK.stroke_width(2),
            ))
            .map_err(|x| e(x.to_string()))?;
        // Label at the middle of the path, where it rarely covers a goal or the start.
        if let Some(mid) = t.points.get(t.points.len() / 2) {
            chart
                .draw_series(std::iter::once(Text::new(
                    t.label.to_string(),
                    (mid[0] + 0.12, mid[1] - 0.12),
                    ("sans-serif", 12),
                )))
                .map_err(|x| e(x.to_string()))?;
        }
    }
    for (i, g) in goals.iter().enumerate() {
        let c = color(i);
        chart
            .draw_series([
                Circle::new((g.at[0], g.at[1]), 9, c.filled()).into_dyn(),
                Text::new(
                    g.label.to_string(),
                    (g.at[0] + 0.15, g.at[1] + 0.35),
                    ("sans-serif", 13),
                )
                .into_dyn(),
            ])
            .map_err(|x| e(x.to_string()))?;
    }
    if let Some(s) = start {
        chart
            .draw_series(std::iter::once(Circle::new(
                (s[0], s[1]),
                8,
                GREEN.stroke_width(3),
            )))
            .map_err(|x| e(x.to_string()))?;
    }
    Ok(())
}

/// One named line of a chart.
pub struct Series<'a> {
    pub name: &'a str,
    pub points: &'a [(f64, f64)],
}

/// A line chart with a legend, for learning curves and posteriors over time. Axis ranges cover all
/// points; `y_range` fixes the vertical range (e.g. `Some((0.0, 1.0))` for probabilities).
pub fn line_chart_svg(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
    y_range: Option<(f64, f64)>,
) -> Result<(), PlotError> {
    let e = perr(path);
    let root = SVGBackend::new(path, (800, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    draw_chart(&root, title, x_label, y_label, series, y_range).map_err(&e)?;
    root.present().map_err(|x| e(x.to_string()))?;
    Ok(())
}

/// The learning curve of a goal-conditioned training run, `(gradient updates, evaluation success
/// rate)` in order, as `path` (the run folder's `curve.svg`). No point: no file.
pub fn learning_curve_svg(
    path: &Path,
    points: impl IntoIterator<Item = (u64, f32)>,
) -> Result<(), PlotError> {
    let success: Vec<(f64, f64)> = points
        .into_iter()
        .map(|(updates, rate)| (updates as f64, f64::from(rate)))
        .collect();
    if success.is_empty() {
        return Ok(());
    }
    line_chart_svg(
        path,
        "goal-conditioned SAC+HER: evaluation success",
        "gradient updates",
        "success rate",
        &[Series {
            name: "success rate",
            points: &success,
        }],
        Some((0.0, 1.0)),
    )
}

fn draw_chart(
    root: &Area<'_>,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
    y_range: Option<(f64, f64)>,
) -> Result<(), String> {
    let e = |x: String| x;
    let all = series.iter().flat_map(|s| s.points.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in all.filter(|(x, y)| x.is_finite() && y.is_finite()) {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !x0.is_finite() {
        return Err(e("no finite point to draw".into()));
    }
    if let Some((a, b)) = y_range {
        (y0, y1) = (a, b);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    if y1 <= y0 {
        y1 = y0 + 1.0;
    }
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|x| e(x.to_string()))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .draw()
        .map_err(|x| e(x.to_string()))?;
    for (i, s) in series.iter().enumerate() {
        let c = color(i);
        chart
            .draw_series(LineSeries::new(s.points.iter().copied(), c.stroke_width(2)))
            .map_err(|x| e(x.to_string()))?
            .label(s.name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|x| e(x.to_string()))?;
    Ok(())
}

/// One recognition task in one figure: the maze with the goals, the start and the observed
/// trajectory on the left, the posterior of every goal over time on the right.
#[allow(clippy::too_many_arguments)]
pub fn task_svg(
    path: &Path,
    maze: &Maze,
    title: &str,
    goals: &[Marker<'_>],
    start: Option<[f32; 2]>,
    trajectory: &[Path2<'_>],
    posterior_title: &str,
    posterior: &[Series<'_>],
) -> Result<(), PlotError> {
    let e = perr(path);
    let px = 60 * maze.width().max(maze.height()) as u32;
    let root = SVGBackend::new(path, (px + 760, px + 40)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let (left, right) = root.split_horizontally(px);
    draw_maze(&left, maze, title, goals, start, trajectory).map_err(&e)?;
    draw_chart(
        &right,
        posterior_title,
        "observation",
        "P(goal | observations)",
        posterior,
        Some((0.0, 1.0)),
    )
    .map_err(&e)?;
    root.present().map_err(|x| e(x.to_string()))?;
    Ok(())
}

/// One curve of a reliability diagram: per non-empty confidence bin, `(mean confidence,
/// accuracy, number of cases)`, in bin order.
pub struct ReliabilitySeries<'a> {
    pub label: &'a str,
    pub points: Vec<(f64, f64, usize)>,
}

/// A reliability diagram: confidence (the top goal's probability) on x, accuracy on y, both in
/// `[0, 1]`; the diagonal `y = x` in dashed grey ("perfectly calibrated"); each series a line
/// through its bins, each bin a disc whose area grows with its number of cases (largest bin of the
/// figure: radius 8 px); a legend. Points with `n == 0` or a non-finite coordinate are not drawn;
/// no drawable point at all is an error.
pub fn reliability_svg(
    path: &Path,
    title: &str,
    series: &[ReliabilitySeries<'_>],
) -> Result<(), PlotError> {
    let e = perr(path);
    let root = SVGBackend::new(path, (640, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    draw_reliability(&root, title, series).map_err(&e)?;
    root.present().map_err(|x| e(x.to_string()))?;
    Ok(())
}

fn draw_reliability(
    root: &Area<'_>,
    title: &str,
    series: &[ReliabilitySeries<'_>],
) -> Result<(), String> {
    let e = |x: String| x;
    let drawable = |&(x, y, n): &(f64, f64, usize)| n > 0 && x.is_finite() && y.is_finite();
    let max_n = series
        .iter()
        .flat_map(|s| s.points.iter().filter(|p| drawable(p)))
        .map(|p| p.2)
        .max()
        .ok_or_else(|| e("no reliability point to draw".into()))?;
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..1f64, 0f64..1f64)
        .map_err(|x| e(x.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("confidence (probability of the top goal)")
        .y_desc("accuracy (top goal is the true one)")
        .draw()
        .map_err(|x| e(x.to_string()))?;
    let grey = RGBColor(120, 120, 120);
    chart
        .draw_series(DashedLineSeries::new(
            [(0.0, 0.0), (1.0, 1.0)],
            6,
            4,
            grey.stroke_width(1),
        ))
        .map_err(|x| e(x.to_string()))?
        .label("perfectly calibrated")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], grey.stroke_width(1)));
    for (i, s) in series.iter().enumerate() {
        let c = color(i);
        let pts: Vec<(f64, f64, usize)> = s.points.iter().copied().filter(drawable).collect();
        chart
            .draw_series(LineSeries::new(
                pts.iter().map(|&(x, y, _)| (x, y)),
                c.stroke_width(2),
            ))
            .map_err(|x| e(x.to_string()))?
            .label(s.label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
        chart
            .draw_series(pts.iter().map(|&(x, y, n)| {
                let r = 2.0 + 6.0 * (n as f64 / max_n as f64).sqrt();
                Circle::new((x, y), r.round() as u32, c.filled())
            }))
            .map_err(|x| e(x.to_string()))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|x| e(x.to_string()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_a_maze_and_a_chart() {
        let tmp = tempfile::Builder::new()
            .prefix("gdgr-plot-")
            .tempdir()
            .unwrap();
        let dir = tmp.path();
        let m = Maze::builtin("four_rooms").unwrap();
        let p = dir.join("maze.svg");
        let traj = [[-4.0, 4.0], [-3.0, 3.0], [0.0, 3.0]];
        maze_svg(
            &p,
            &m,
            "test",
            &[Marker {
                at: [4.0, -4.0],
                label: "g0",
            }],
            Some([-4.0, 4.0]),
            &[Path2 {
                points: &traj,
                label: "agent",
            }],
        )
        .unwrap();
        let svg = std::fs::read_to_string(&p).unwrap();
        assert!(
            svg.contains("<svg") && svg.contains("g0") && svg.contains("<polyline"),
            "{svg}"
        );
        let q = dir.join("chart.svg");
        line_chart_svg(
            &q,
            "c",
            "x",
            "y",
            &[Series {
                name: "s",
                points: &[(0.0, 0.0), (1.0, 2.0)],
            }],
            None,
        )
        .unwrap();
        assert!(std::fs::read_to_string(&q).unwrap().contains("<svg"));
        assert!(line_chart_svg(&q, "c", "x", "y", &[], None).is_err());
        let t = dir.join("task.svg");
        task_svg(
            &t,
            &m,
            "task",
            &[Marker {
                at: [4.0, -4.0],
                label: "g0",
            }],
            Some([-4.0, 4.0]),
            &[Path2 {
                points: &traj,
                label: "agent",
            }],
            "posterior",
            &[Series {
                name: "g0",
                points: &[(0.0, 0.5), (1.0, 0.9)],
            }],
        )
        .unwrap();
        let svg = std::fs::read_to_string(&t).unwrap();
        assert!(svg.contains("g0") && svg.contains("posterior"), "{svg}");
    }

    #[test]
    fn draws_a_reliability_diagram() {
        let tmp = tempfile::Builder::new()
            .prefix("gdgr-plot-rel-")
            .tempdir()
            .unwrap();
        let dir = tmp.path();
        let p = dir.join("reliability.svg");
        reliability_svg(
            &p,
            "calibration",
            &[
                ReliabilitySeries {
                    label: "learned model",
                    points: vec![(0.35, 0.2, 4), (0.55, 0.5, 10), (0.92, 0.97, 30)],
                },
                ReliabilitySeries {
                    label: "true model",
                    // An empty bin and a NaN are skipped, not drawn.
                    points: vec![(0.3, 0.3, 0), (0.6, f64::NAN, 3), (0.8, 0.78, 12)],
                },
            ],
        )
        .unwrap();
        let svg = std::fs::read_to_string(&p).unwrap();
        for label in [
            "calibration",
            "learned model",
            "true model",
            "perfectly calibrated",
        ] {
            assert!(svg.contains(label), "{label} missing from {svg}");
        }
        assert!(
            svg.contains("<polyline") && svg.contains("<circle"),
            "{svg}"
        );
        let empty = ReliabilitySeries {
            label: "nothing",
            points: vec![(0.5, 0.5, 0)],
        };
        assert!(reliability_svg(&dir.join("none.svg"), "none", &[empty]).is_err());
        assert!(reliability_svg(&dir.join("none.svg"), "none", &[]).is_err());
    }
}
