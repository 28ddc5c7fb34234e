//! `gdgr eval`: the recognizer on expert and GC-policy traces at every observability level,
//! beside each level's ceiling (`gdgr_recognizer::eval`). Writes CSV, markdown and SVG.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use gdgr_core::Maze;
use gdgr_learn::Policy;
use gdgr_recognizer::eval::{self, EvalConfig, LEVELS, Row};

use crate::exit::input;
use crate::train::SHIPPED_POLICY_DIR;

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// The small size for tests and CI (1 trace per gr_libs (task, goal), 8 random goal sets,
    /// per agent) instead of the full one (4 and 100).
    #[arg(long)]
    pub quick: bool,
    /// Seed of every trace, start and observed subset.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The GC policy evaluated (and the GC agent).
    #[arg(long, default_value = SHIPPED_POLICY_DIR)]
    pub policy: PathBuf,
    /// Override the recogniser's robust clamp (nats per observation), for ablations.
    #[arg(long)]
    pub clamp: Option<f64>,
    /// Override the penalty, in nats, for a goal the agent reached and went on from (0: off),
    /// for ablations; the ceiling keeps the default (the agents here stop at their goal).
    #[arg(long, value_name = "NATS")]
    pub passed_goal_penalty: Option<f64>,
    /// Output folder: eval.csv, eval.md, eval_prefix.svg, eval_subset.svg.
    #[arg(long, default_value = "runs/eval")]
    pub out: PathBuf,
}

fn plot(rows: &[Row], mode: &str, path: &std::path::Path) -> anyhow::Result<()> {
    let mut names = Vec::new();
    let mut points = Vec::new();
    let mut agents: Vec<String> = rows.iter().map(|r| r.agent.clone()).collect();
    agents.dedup();
    for agent in &agents {
        for ceiling in [false, true] {
            let pts: Vec<(f64, f64)> = rows
                .iter()
                .filter(|r| r.tasks == "all" && r.mode == mode && &r.agent == agent)
                .map(|r| {
                    let m = if ceiling { &r.ceiling } else { &r.ours };
                    (r.observability, m.accuracy)
                })
                .collect();
            names.push(format!(
                "{agent} {}",
                if ceiling { "ceiling" } else { "ours" }
            ));
            points.push(pts);
        }
    }
    let series: Vec<gdgr_plot::Series> = names
        .iter()
        .zip(&points)
        .map(|(n, p)| gdgr_plot::Series { name: n, points: p })
        .collect();
    gdgr_plot::line_chart_svg(
        path,
        &format!("Goal recognition accuracy, {mode} observability (four_rooms)"),
        "observability",
        "accuracy",
        &series,
        Some((0.0, 1.0)),
    )?;
    Ok(())
}

pub fn eval(a: &EvalArgs) -> anyhow::Result<()> {
    let (policy, meta) = Policy::load(&a.policy)
        .map_err(|e| input(format!("loading the policy in {}: {e}", a.policy.display())))?;
    let maze = Maze::parse(&meta.map, &meta.maze_ascii).map_err(input)?;
    let cfg = if a.quick {
        EvalConfig::quick(a.seed)
    } else {
        EvalConfig::full(a.seed)
    };
    let mut cfg = cfg;
    if let Some(c) = a.clamp {
        cfg.recognizer.clamp = c;
        cfg.recognizer
            .validate(1)
            .map_err(|e| input(format!("--clamp: {e}")))?;
    }
    if let Some(p) = a.passed_goal_penalty {
        cfg.recognizer.passed_goal_penalty = p;
        cfg.recognizer
            .validate(1)
            .map_err(|e| input(format!("--passed-goal-penalty: {e}")))?;
    }
    let n = cfg.n_traces();
    let bar = indicatif::ProgressBar::new(n as u64).with_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} eval [{bar:30}] {pos}/{len} traces, {elapsed} (eta {eta})",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    let t = std::time::Instant::now();
    let rows = eval::run(&cfg, &policy, &meta, &maze, |k| bar.set_position(k as u64))?;
    bar.finish_and_clear();
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let csv = a.out.join("eval.csv");
    std::fs::write(&csv, eval::csv(&rows)).with_context(|| format!("writing {}", csv.display()))?;
    let md = eval::markdown(&rows);
    let head = format!(
        "# gdgr eval ({}, seed {}, {n} traces, {:.0} s)\n\nLevels {:?}; ours = the GC policy `{}` with the recogniser's settings (clamp {}, passed-goal penalty {}, arrival margin {} at the end of a trace the view saw end); ceiling = the agent's true generative model, exact Bayes on actions.\n\n",
        if a.quick { "--quick" } else { "full" },
        a.seed,
        t.elapsed().as_secs_f64(),
        LEVELS,
        a.policy.display(),
        cfg.recognizer.clamp,
        cfg.recognizer.passed_goal_penalty,
        cfg.recognizer.arrival_margin
    );
    let mdp = a.out.join("eval.md");
    std::fs::write(&mdp, format!("{head}{md}"))
        .with_context(|| format!("writing {}", mdp.display()))?;
    for mode in ["prefix", "subset"] {
        plot(&rows, mode, &a.out.join(format!("eval_{mode}.svg")))?;
    }
    print!("{head}{md}");
    println!(
        "\nwrote {}, {}, eval_prefix.svg and eval_subset.svg in {}",
        csv.display(),
        mdp.display(),
        a.out.display()
    );
    Ok(())
}
