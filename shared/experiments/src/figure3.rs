//! The paper's Figure 3 (`gdgr figure3`): the goal-conditioned SAC+HER learning curve against
//! goal-directed SAC+HER trained from scratch for the fixed goal at cell (9,9) (world (4,-4)) of
//! four rooms; x = gradient updates, y = mean return of the deterministic policy.
//!
//! The goal-conditioned curve is read from its run folder's `curve.csv`; each goal-directed seed
//! trains (inline, gdgr-learn's one training loop) in its own run folder under the output
//! folder, resuming from its checkpoints, so a larger budget continues earlier runs. Writes
//! `figure3.svg` and `figure3.csv` (`curve,updates,mean_return,success_rate`).

use std::path::{Path, PathBuf};

use anyhow::Context;
use gdgr_core::{Cell, EnvConfig, GoalMode, Maze};
use gdgr_learn::run_dir::has_checkpoint;
use gdgr_learn::{CurvePoint, LearnerConfig, Trainer};

/// The settings of one Figure 3 run.
#[derive(Debug, Clone)]
pub struct Figure3Spec {
    /// The goal-conditioned run's learning curve (its `curve.csv`, [`gdgr_learn::run_dir::read_curve`]).
    pub gc_curve: Vec<CurvePoint>,
    /// Hyperparameters of the goal-directed runs.
    pub cfg: LearnerConfig,
    /// Gradient updates per goal-directed seed.
    pub updates: u64,
    /// Seeds of the goal-directed runs, trained side by side (one thread each).
    pub seeds: Vec<u64>,
    /// Output folder: `goal_directed_seed<S>/` run folders, `figure3.svg`, `figure3.csv`.
    pub out: PathBuf,
}

/// What a Figure 3 run produced.
#[derive(Debug, Clone)]
pub struct Figure3Report {
    /// (curve name, its points): `goal_conditioned`, then `goal_directed_seed<S>` per seed.
    pub curves: Vec<(String, Vec<CurvePoint>)>,
    pub svg: PathBuf,
    pub csv: PathBuf,
    /// Seconds of goal-directed training in this call.
    pub train_secs: f64,
}

impl Figure3Report {
    /// The lines `gdgr figure3` prints.
    pub fn summary(&self) -> String {
        let mut s = format!(
            "Figure 3 ({:.0} s of goal-directed training in this call)\n",
            self.train_secs
        );
        for (name, c) in &self.curves {
            if let Some(last) = c.last() {
                s.push_str(&format!(
                    "  {name:<22} {:>7} updates: mean return {:>7.1}, success {:.2}\n",
                    last.updates, last.mean_return, last.success_rate
                ));
            }
        }
        s.push_str(&format!("  figure {}", self.svg.display()));
        s
    }
}

/// Trains (or resumes) one goal-directed run on `goal` to `updates` in `dir`; its curve.
fn goal_directed(
    maze: &Maze,
    cfg: &LearnerConfig,
    goal: [f32; 2],
    seed: u64,
    dir: &Path,
    updates: u64,
) -> anyhow::Result<Vec<CurvePoint>> {
    let mut t = if has_checkpoint(dir) {
        Trainer::resume(dir)?
    } else {
        let env = EnvConfig {
            goal: GoalMode::Fixed(goal),
            ..EnvConfig::default()
        };
        Trainer::new(cfg.clone(), maze.clone(), env, seed)?.with_run_dir(dir)?
    };
    if t.updates() < updates {
        t.run_updates(updates - t.updates(), &mut |_| {})?;
    }
    Ok(t.curve().to_vec())
}

/// Runs Figure 3 with `spec` (at least one seed and one update; the caller checks).
pub fn run(spec: &Figure3Spec) -> anyhow::Result<Figure3Report> {
    anyhow::ensure!(
        !spec.seeds.is_empty() && spec.updates > 0,
        "Figure 3 needs at least one seed and one update"
    );
    let maze = Maze::builtin("four_rooms")?;
    let goal = maze.cell_center(Cell::new(9, 9));
    std::fs::create_dir_all(&spec.out)
        .with_context(|| format!("creating {}", spec.out.display()))?;
    eprintln!(
        "training goal-directed SAC+HER for cell (9,9), seeds {:?}, {} updates each",
        spec.seeds, spec.updates
    );
    let t0 = std::time::Instant::now();
    let trained: Vec<anyhow::Result<Vec<CurvePoint>>> = std::thread::scope(|s| {
        let hs: Vec<_> = spec
            .seeds
            .iter()
            .map(|&seed| {
                let (maze, cfg) = (&maze, &spec.cfg);
                let dir = spec.out.join(format!("goal_directed_seed{seed}"));
                s.spawn(move || goal_directed(maze, cfg, goal, seed, &dir, spec.updates))
            })
            .collect();
        hs.into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("a training thread panicked")))
            })
            .collect()
    });
    let mut curves = vec![("goal_conditioned".to_string(), spec.gc_curve.clone())];
    for (seed, c) in spec.seeds.iter().zip(trained) {
        curves.push((format!("goal_directed_seed{seed}"), c?));
    }
    let train_secs = t0.elapsed().as_secs_f64();

    let pts: Vec<Vec<(f64, f64)>> = curves
        .iter()
        .map(|(_, c)| {
            c.iter()
                .map(|p| (p.updates as f64, f64::from(p.mean_return)))
                .collect()
        })
        .collect();
    let mut names = vec!["goal-conditioned SAC+HER (random goals)".to_string()];
    names.extend(
        spec.seeds
            .iter()
            .map(|s| format!("goal-directed SAC+HER, goal (9,9), seed {s}")),
    );
    let series: Vec<gdgr_plot::Series> = names
        .iter()
        .zip(&pts)
        .map(|(n, p)| gdgr_plot::Series { name: n, points: p })
        .collect();
    let svg = spec.out.join("figure3.svg");
    gdgr_plot::line_chart_svg(
        &svg,
        "Figure 3: four rooms, mean return of the deterministic policy",
        "gradient updates",
        "mean return",
        &series,
        Some((-1000.0, 0.0)),
    )?;

    let csv = spec.out.join("figure3.csv");
    let mut w =
        csv::Writer::from_path(&csv).with_context(|| format!("writing {}", csv.display()))?;
    w.write_record(["curve", "updates", "mean_return", "success_rate"])?;
    for (name, c) in &curves {
        for p in c {
            w.write_record([
                name.clone(),
                p.updates.to_string(),
                p.mean_return.to_string(),
                p.success_rate.to_string(),
            ])?;
        }
    }
    w.flush()?;
    Ok(Figure3Report {
        curves,
        svg,
        csv,
        train_secs,
    })
}
