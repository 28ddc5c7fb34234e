//! The job's summary table (text and markdown), its JSON, and one SVG per task.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use gdgr_core::Maze;
use gdgr_plot::{Marker, Path2, Series, task_svg};

use crate::client::TaskResult;

/// "2 cache, 1 zero-shot" style summary of a task's decisions.
pub fn decision_summary(r: &TaskResult) -> String {
    let mut counts: Vec<(String, usize)> = Vec::new();
    for d in &r.decisions {
        let name = match d.kind.as_str() {
            "CacheHit" => "cache",
            "ZeroShot" => "zero-shot",
            "FineTuned" => "fine-tuned",
            "Refused" => "refused",
            other => other,
        };
        match counts.iter_mut().find(|(k, _)| k == name) {
            Some((_, n)) => *n += 1,
            None => counts.push((name.to_string(), 1)),
        }
    }
    counts
        .iter()
        .map(|(k, n)| format!("{n} {k}"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn goal_label(r: &TaskResult, i: Option<usize>) -> String {
    match i {
        Some(i) => format!(
            "g{i} {}",
            r.task.goal_cells.get(i).map_or("?", String::as_str)
        ),
        None => "-".into(),
    }
}

/// The summary as a markdown table.
pub fn markdown(results: &[TaskResult]) -> String {
    let mut s = String::from(
        "| task | goals | decisions | recognised | true | correct | ready (s) | settled | observations | attempts |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in results {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {:.3} | {} | {} | {} |",
            r.task.name,
            r.task.goals.len(),
            decision_summary(r),
            goal_label(r, r.recognised),
            goal_label(r, Some(r.task.true_goal)),
            if r.error.is_some() {
                "error"
            } else if r.correct {
                "yes"
            } else {
                "no"
            },
            r.ready_secs,
            r.settled_fraction
                .map_or("-".into(), |f| format!("{:.2}", f)),
            r.history.len(),
            r.attempts,
        );
    }
    let done = results.iter().filter(|r| r.error.is_none()).count();
    let correct = results.iter().filter(|r| r.correct).count();
    let _ = writeln!(
        s,
        "\n{correct} of {} tasks recognised correctly ({done} completed).",
        results.len()
    );
    s
}

/// Writes `summary.md`, `summary.json` and `task-<k>-<name>.svg` into `out`.
pub fn write_all(out: &Path, maze: &Maze, results: &[TaskResult]) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let md = out.join("summary.md");
    std::fs::write(&md, markdown(results)).with_context(|| format!("writing {}", md.display()))?;
    let js = out.join("summary.json");
    let json = serde_json::to_string_pretty(results)?;
    std::fs::write(&js, json).with_context(|| format!("writing {}", js.display()))?;
    for r in results {
        task_figure(out, maze, r)?;
    }
    Ok(())
}

/// The maze with the goals, start and trajectory beside the posterior over time.
pub fn task_figure(out: &Path, maze: &Maze, r: &TaskResult) -> anyhow::Result<()> {
    let path = out.join(format!("task-{:02}-{}.svg", r.task.index + 1, r.task.name));
    let labels: Vec<String> = (0..r.task.goals.len())
        .map(|i| {
            let mark = if i == r.task.true_goal { " (true)" } else { "" };
            format!("g{i}{mark}")
        })
        .collect();
    let markers: Vec<Marker> = r
        .task
        .goals
        .iter()
        .zip(&labels)
        .map(|(g, l)| Marker { at: *g, label: l })
        .collect();
    let traj = [Path2 {
        points: &r.trajectory,
        label: "agent",
    }];
    let series_points: Vec<Vec<(f64, f64)>> = (0..r.task.goals.len())
        .map(|g| {
            r.history
                .iter()
                .enumerate()
                .map(|(i, (_, p))| (i as f64, p.get(g).copied().unwrap_or(0.0) as f64))
                .collect()
        })
        .collect();
    let series: Vec<Series> = series_points
        .iter()
        .zip(&labels)
        .map(|(p, l)| Series { name: l, points: p })
        .collect();
    let verdict = match (r.recognised, &r.error) {
        (_, Some(_)) => "failed".to_string(),
        (Some(g), None) => format!(
            "recognised g{g} ({})",
            if r.correct { "correct" } else { "wrong" }
        ),
        (None, None) => "no answer".into(),
    };
    let title = format!("{} ({} goals): {verdict}", r.task.name, r.task.goals.len());
    if r.history.is_empty() {
        // Nothing to chart: draw the maze alone.
        gdgr_plot::maze_svg(&path, maze, &title, &markers, Some(r.task.start), &traj)?;
    } else {
        task_svg(
            &path,
            maze,
            &title,
            &markers,
            Some(r.task.start),
            &traj,
            "posterior over the live feed",
            &series,
        )?;
    }
    Ok(())
}
