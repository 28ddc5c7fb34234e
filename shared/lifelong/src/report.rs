//! The job's summary table (text and markdown), its JSON, and one SVG per task.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use gdgr_core::Maze;
use gdgr_plot::{Marker, Path2, Series, line_chart_svg, task_svg};

use crate::client::{PREFIX_LEVELS, TaskResult};

/// Tasks in the trailing mean of `accuracy_by_task.svg`.
pub const ACCURACY_WINDOW: usize = 10;

/// "2 cache_hit, 1 refused (in_wall)" style summary of a task's decisions: each kind's name, a
/// refusal with its reason.
pub fn decision_summary(r: &TaskResult) -> String {
    let mut counts: Vec<(String, usize)> = Vec::new();
    for d in &r.decisions {
        let name = match d.refusal {
            Some(reason) => format!("{} ({reason})", d.kind),
            None => d.kind.to_string(),
        };
        match counts.iter_mut().find(|(k, _)| *k == name) {
            Some((_, n)) => *n += 1,
            None => counts.push((name, 1)),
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
        "| task | map | goals | decisions | recognized | true | correct | at 30/50/70% | ready (s) | settled | observations | attempts |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in results {
        let prefix: Vec<&str> = r
            .prefix_correct
            .iter()
            .map(|c| if *c { "yes" } else { "no" })
            .collect();
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {:.3} | {} | {} | {} |",
            r.task.name,
            r.task.map,
            r.task.goals.len(),
            decision_summary(r),
            goal_label(r, r.recognized),
            goal_label(r, Some(r.task.true_goal)),
            if r.error.is_some() {
                "error"
            } else if r.correct {
                "yes"
            } else {
                "no"
            },
            if prefix.is_empty() {
                "-".to_string()
            } else {
                prefix.join("/")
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
        "\n{correct} of {} tasks recognized correctly ({done} completed).",
        results.len()
    );
    s += &domain_table(results);
    if let Some(t) = prefix_table(results) {
        s += &t;
    }
    s
}

/// Per domain, in order of first appearance: its map, DomainAdaptationPhase's decision (when
/// it was made in this run: the first task's reply that was not a cache hit), the serving
/// policy's measured success, the best stored policy's zero-shot success, training spent, and
/// the tasks that found the domain known (cache hits).
pub fn domain_table(results: &[TaskResult]) -> String {
    let mut rows: Vec<(u64, &str, Vec<&crate::client::DomainRow>)> = Vec::new();
    for r in results {
        let Some(d) = &r.domain else { continue };
        match rows.iter_mut().find(|(h, ..)| *h == r.task.domain_hash) {
            Some(row) => row.2.push(d),
            None => rows.push((r.task.domain_hash, &r.task.map, vec![d])),
        }
    }
    let mut s = String::from(
        "\n| domain | map | decision | decided in this run | success | best zero-shot | updates trained | trained in | decision time (s) | first task's wait for training (s) | tasks | cache hits |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (h, map, ds) in &rows {
        let decided = ds.iter().find(|d| !d.cache_hit);
        let d = decided.unwrap_or(&ds[0]);
        let _ = writeln!(
            s,
            "| {h:016x} | {map} | {} | {} | {:.2} | {} | {} | {} | {} | {} | {} | {} |",
            d.decision,
            if decided.is_some() {
                "yes"
            } else {
                "no (known)"
            },
            d.success_rate,
            if d.decision == "imported" {
                "-".to_string()
            } else {
                format!("{:.2}", d.best_zero_shot)
            },
            d.train_updates,
            decided.map_or("-", |d| d.trainer.as_str()),
            decided.map_or("-".into(), |d| format!("{:.1}", d.millis / 1e3)),
            decided.map_or("-".into(), |d| format!("{:.1}", d.wait_secs)),
            ds.len(),
            ds.iter().filter(|d| d.cache_hit).count()
        );
    }
    s
}

/// Accuracy at each of [`PREFIX_LEVELS`] over the first and the second half of the completed
/// tasks (a recurring agent learned along the sequence should score higher in the second), with
/// a 95% Wilson interval; `None` below 4 completed tasks.
pub fn prefix_table(results: &[TaskResult]) -> Option<String> {
    let done: Vec<&TaskResult> = results
        .iter()
        .filter(|r| !r.prefix_correct.is_empty())
        .collect();
    if done.len() < 4 {
        return None;
    }
    let (a, b) = done.split_at(done.len() / 2);
    let mut s = String::from(
        "\nWhether the true goal led after 30/50/70% of each trace, read from the posteriors this \
         job received (`posterior/<task>` keeps the newest 8: at `rate_hz = 0` most are dropped \
         and these figures mean little; 1000 Hz keeps them):\n",
    );
    s += &format!(
        "\n| observed | tasks 1-{} | tasks {}-{} |\n|---|---|---|\n",
        a.len(),
        a.len() + 1,
        done.len()
    );
    for (k, level) in PREFIX_LEVELS.iter().enumerate() {
        let cell = |h: &[&TaskResult]| {
            let hits = h.iter().filter(|r| r.prefix_correct[k]).count();
            let (lo, hi) = wilson(hits, h.len());
            format!(
                "{:.2} [{lo:.2}, {hi:.2}] ({hits}/{})",
                hits as f64 / h.len() as f64,
                h.len()
            )
        };
        let _ = writeln!(s, "| {:.0}% | {} | {} |", level * 100.0, cell(a), cell(b));
    }
    Some(s)
}

/// 95% Wilson score interval of `hits` successes in `n` trials.
fn wilson(hits: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (n, p, z) = (n as f64, hits as f64 / n as f64, 1.96f64);
    let c = (p + z * z / (2.0 * n)) / (1.0 + z * z / n);
    let h = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / (1.0 + z * z / n);
    ((c - h).max(0.0), (c + h).min(1.0))
}

/// Accuracy by task index at each of [`PREFIX_LEVELS`], a trailing mean over `window` tasks, as
/// `path`; nothing below 2 completed tasks.
pub fn accuracy_by_task_svg(
    path: &Path,
    results: &[TaskResult],
    window: usize,
) -> anyhow::Result<()> {
    let done: Vec<(usize, &TaskResult)> = results
        .iter()
        .enumerate()
        .filter(|(_, r)| !r.prefix_correct.is_empty())
        .collect();
    if done.len() < 2 {
        return Ok(());
    }
    let curves: Vec<(String, Vec<(f64, f64)>)> = PREFIX_LEVELS
        .iter()
        .enumerate()
        .map(|(k, level)| {
            let pts = (0..done.len())
                .map(|j| {
                    let from = (j + 1).saturating_sub(window);
                    let w = &done[from..=j];
                    let hits = w.iter().filter(|(_, r)| r.prefix_correct[k]).count();
                    ((done[j].0 + 1) as f64, hits as f64 / w.len() as f64)
                })
                .collect();
            (format!("{:.0}% observed", level * 100.0), pts)
        })
        .collect();
    let series: Vec<Series<'_>> = curves
        .iter()
        .map(|(n, p)| Series { name: n, points: p })
        .collect();
    line_chart_svg(
        path,
        &format!("accuracy by task index (trailing mean of {window} tasks)"),
        "task",
        "accuracy",
        &series,
        Some((0.0, 1.0)),
    )
    .with_context(|| format!("writing {}", path.display()))
}

/// Writes `summary.md`, `summary.json`, `task-<k>-<name>.svg` and `accuracy_by_task.svg` into
/// `out`.
pub fn write_all(out: &Path, results: &[TaskResult]) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let md = out.join("summary.md");
    std::fs::write(&md, markdown(results)).with_context(|| format!("writing {}", md.display()))?;
    let js = out.join("summary.json");
    let json = serde_json::to_string_pretty(results)?;
    std::fs::write(&js, json).with_context(|| format!("writing {}", js.display()))?;
    for r in results {
        task_figure(out, &r.task.maze, r)?;
    }
    accuracy_by_task_svg(&out.join("accuracy_by_task.svg"), results, ACCURACY_WINDOW)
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
    let verdict = match (r.recognized, &r.error) {
        (_, Some(_)) => "failed".to_string(),
        (Some(g), None) => format!(
            "recognized g{g} ({})",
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_matches_known_values() {
        // 10 of 20: 0.50 [0.299, 0.701]; 0 of 10: [0, 0.278]; 10 of 10: [0.722, 1]
        let (lo, hi) = wilson(10, 20);
        assert!(
            (lo - 0.2993).abs() < 1e-3 && (hi - 0.7007).abs() < 1e-3,
            "{lo} {hi}"
        );
        let (lo, hi) = wilson(0, 10);
        assert!(lo == 0.0 && (hi - 0.2775).abs() < 1e-3, "{hi}");
        let (lo, hi) = wilson(10, 10);
        assert!((lo - 0.7225).abs() < 1e-3 && hi == 1.0, "{lo}");
        assert_eq!(wilson(0, 0), (0.0, 1.0));
    }
}
