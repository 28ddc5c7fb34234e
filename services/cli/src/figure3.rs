//! `gdgr figure3`: the paper's Figure 3. The goal-conditioned SAC+HER learning curve against
//! goal-directed SAC+HER trained from scratch for the fixed goal at cell (9,9) (world (4,-4)),
//! x = gradient updates, y = mean return of the deterministic policy.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use gdgr_core::{Cell, EnvConfig, GoalMode, Maze};
use gdgr_learn::{CurvePoint, LearnerConfig, Trainer};

use crate::exit::input;
use crate::train::{LEARNER_CONFIG, has_checkpoint};

#[derive(Args, Debug)]
pub struct Figure3Args {
    /// Run folder of the goal-conditioned training whose curve.csv is drawn (the shipped policy's).
    #[arg(long, default_value = "runs/four_rooms_fast")]
    pub gc_run: PathBuf,
    /// Gradient updates per goal-directed seed (the budget that fits this machine; the paper ran
    /// 2M). Runs resume from their checkpoints, so a larger budget continues earlier ones.
    #[arg(long, default_value_t = 40_000)]
    pub updates: u64,
    /// Seeds of the goal-directed runs, trained side by side (one thread each).
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub seeds: Vec<u64>,
    /// Hyperparameter preset for the goal-directed runs (the same as the GC run's by default).
    #[arg(long, default_value = "fast")]
    pub preset: String,
    /// Output folder: goal-directed run folders, figure3.svg and figure3.csv.
    #[arg(long, default_value = "runs/figure3")]
    pub out: PathBuf,
}

fn read_curve(path: &Path) -> anyhow::Result<Vec<CurvePoint>> {
    let mut r =
        csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    r.deserialize::<CurvePoint>()
        .enumerate()
        .map(|(i, row)| row.map_err(|e| input(format!("{}: row {}: {e}", path.display(), i + 2))))
        .collect()
}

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
        t.checkpoint()?;
    }
    Ok(t.curve().to_vec())
}

pub fn figure3(a: &Figure3Args) -> anyhow::Result<()> {
    if a.seeds.is_empty() || a.updates == 0 {
        return Err(input(
            "--seeds needs at least one seed and --updates at least 1",
        ));
    }
    let gc = read_curve(&a.gc_run.join("curve.csv"))?;
    let maze = Maze::builtin("four_rooms")?;
    let goal = maze.cell_center(Cell::new(9, 9));
    let cfg = if Path::new(LEARNER_CONFIG).is_file() {
        LearnerConfig::load(LEARNER_CONFIG, &a.preset).map_err(input)?
    } else {
        LearnerConfig::preset(&a.preset).map_err(input)?
    };
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    eprintln!(
        "training goal-directed SAC+HER for cell (9,9), seeds {:?}, {} updates each",
        a.seeds, a.updates
    );
    let t0 = std::time::Instant::now();
    let curves: Vec<anyhow::Result<Vec<CurvePoint>>> = std::thread::scope(|s| {
        let hs: Vec<_> = a
            .seeds
            .iter()
            .map(|&seed| {
                let (maze, cfg, dir) =
                    (&maze, &cfg, a.out.join(format!("goal_directed_seed{seed}")));
                s.spawn(move || goal_directed(maze, cfg, goal, seed, &dir, a.updates))
            })
            .collect();
        hs.into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("a training thread panicked")))
            })
            .collect()
    });
    let curves: Vec<Vec<CurvePoint>> = curves.into_iter().collect::<anyhow::Result<_>>()?;
    let pts = |c: &[CurvePoint]| {
        c.iter()
            .map(|p| (p.updates as f64, f64::from(p.mean_return)))
            .collect::<Vec<_>>()
    };
    let gc_pts = pts(&gc);
    let gd_pts: Vec<Vec<(f64, f64)>> = curves.iter().map(|c| pts(c)).collect();
    let names: Vec<String> = a
        .seeds
        .iter()
        .map(|s| format!("goal-directed SAC+HER, goal (9,9), seed {s}"))
        .collect();
    let mut series = vec![gdgr_plot::Series {
        name: "goal-conditioned SAC+HER (random goals)",
        points: &gc_pts,
    }];
    series.extend(
        names
            .iter()
            .zip(&gd_pts)
            .map(|(n, p)| gdgr_plot::Series { name: n, points: p }),
    );
    let svg = a.out.join("figure3.svg");
    gdgr_plot::line_chart_svg(
        &svg,
        "Figure 3: four rooms, mean return of the deterministic policy",
        "gradient updates",
        "mean return",
        &series,
        Some((-1000.0, 0.0)),
    )?;
    let mut w = csv::Writer::from_path(a.out.join("figure3.csv"))?;
    w.write_record(["curve", "updates", "mean_return", "success_rate"])?;
    let mut rows = vec![("goal_conditioned".to_string(), &gc)];
    rows.extend(
        a.seeds
            .iter()
            .zip(&curves)
            .map(|(s, c)| (format!("goal_directed_seed{s}"), c)),
    );
    for (name, c) in &rows {
        for p in c.iter() {
            w.write_record([
                name.clone(),
                p.updates.to_string(),
                p.mean_return.to_string(),
                p.success_rate.to_string(),
            ])?;
        }
    }
    w.flush()?;
    println!(
        "Figure 3 ({:.0} s of goal-directed training in this call)",
        t0.elapsed().as_secs_f64()
    );
    for (name, c) in &rows {
        if let Some(last) = c.last() {
            println!(
                "  {name:<22} {:>7} updates: mean return {:>7.1}, success {:.2}",
                last.updates, last.mean_return, last.success_rate
            );
        }
    }
    println!("  figure {}", svg.display());
    Ok(())
}
