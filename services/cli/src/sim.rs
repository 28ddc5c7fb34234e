//! `gdgr sim ...` and the demo behind `gdgr run`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::{Args, Subcommand};
use gdgr_core::{EnvConfig, GoalMode, Maze, StartMode, consts::DEFAULT_MAX_EPISODE_STEPS};
use gdgr_recognize::{Observation, write_observations_csv};
use gdgr_sim::expert::{Expert, ExpertParams};
use gdgr_sim::{PointMazeEnv, replay};

use crate::exit::input;

#[derive(Subcommand, Debug)]
pub enum SimCommand {
    /// Roll out the expert controller from a start to a goal; print a summary, write an SVG.
    Demo(DemoArgs),
    /// Replay recorded actions (CSV `seq,t,x,y,vx,vy,ax,ay`): each seq starts at rest at its first
    /// (x, y) and applies its actions in order; the simulated states are written in the same columns.
    Replay(ReplayArgs),
}

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Maze: a built-in (four_rooms, obstacles, empty or open, medium, large), a file path, or
    /// NAME for config/mazes/NAME.txt.
    #[arg(long, default_value = "four_rooms")]
    pub map: String,
    /// Start cell as COLxROW (gr_envs (x, y) convention).
    #[arg(long, default_value = "1x1", allow_hyphen_values = true)]
    pub start_cell: String,
    /// Goal cell as COLxROW.
    #[arg(long, default_value = "9x9", allow_hyphen_values = true)]
    pub goal_cell: String,
    /// Standard deviation of the expert's Gaussian action noise (>= 0).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub noise: f32,
    /// Seed of the reset noise and the action noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Episode step limit.
    #[arg(long, default_value_t = DEFAULT_MAX_EPISODE_STEPS)]
    pub max_steps: u32,
    /// Folder for the SVG (created if missing).
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Also write the trace as an observation CSV (`t,x,y,vx,vy,ax,ay`: the state before each
    /// action), the input format of `gdgr recognize` and `gdgr feed`.
    #[arg(long)]
    pub trace: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// Maze the sequences were recorded in.
    #[arg(long, default_value = "four_rooms")]
    pub map: String,
    /// Input CSV with columns seq,t,x,y,vx,vy,ax,ay.
    #[arg(long)]
    pub input: PathBuf,
    /// Output CSV, same columns, simulated states.
    #[arg(long)]
    pub output: PathBuf,
}

pub fn dispatch(cmd: SimCommand) -> anyhow::Result<()> {
    match cmd {
        SimCommand::Demo(a) => demo(&a),
        SimCommand::Replay(a) => replay_cmd(&a),
    }
}

pub fn load_maze(spec: &str) -> anyhow::Result<Maze> {
    Maze::load(spec).map_err(input)
}

fn one_cell(maze: &Maze, spec: &str, what: &str) -> anyhow::Result<[f32; 2]> {
    let goals =
        gdgr_core::parse_goal_cells(spec, maze).map_err(|e| input(format!("--{what}: {e}")))?;
    match goals.as_slice() {
        [g] => Ok(g.0),
        _ => Err(input(format!(
            "--{what} takes one cell, got {}",
            goals.len()
        ))),
    }
}

pub fn demo(a: &DemoArgs) -> anyhow::Result<()> {
    if !(a.noise.is_finite() && a.noise >= 0.0) {
        return Err(input(format!(
            "--noise {}: must be a finite standard deviation >= 0",
            a.noise
        )));
    }
    let maze = load_maze(&a.map)?;
    let start = one_cell(&maze, &a.start_cell, "start-cell")?;
    let goal = one_cell(&maze, &a.goal_cell, "goal-cell")?;
    let cfg = EnvConfig {
        max_episode_steps: a.max_steps,
        goal: GoalMode::Fixed(goal),
        start: StartMode::Fixed(start),
        ..EnvConfig::default()
    };
    let mut env = PointMazeEnv::new(&maze, cfg, a.seed).map_err(input)?;
    let params = ExpertParams {
        noise_std: a.noise,
        ..ExpertParams::default()
    };
    let mut expert = Expert::new(&maze, goal, params, a.seed).map_err(input)?;
    let t0 = Instant::now();
    let mut obs = env.reset();
    let start_actual = [obs.observation[0], obs.observation[1]];
    let mut traj = vec![start_actual];
    let mut rows: Vec<([f32; 4], [f32; 2])> = Vec::new();
    let (mut ret, mut success, mut steps, mut length) = (0.0f32, false, 0u32, 0.0f32);
    loop {
        let act = expert.act(obs.observation);
        rows.push((obs.observation, act));
        let r = env.step(act)?;
        let p = [r.obs.observation[0], r.obs.observation[1]];
        let q = traj.last().copied().unwrap_or(p);
        length += ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
        traj.push(p);
        ret += r.reward;
        steps += 1;
        success |= r.success;
        obs = r.obs;
        if r.terminated || r.truncated {
            break;
        }
    }
    let wall = t0.elapsed();
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let svg = a.out.join("demo.svg");
    let title = format!(
        "{}: expert {} -> {}",
        maze.name(),
        a.start_cell,
        a.goal_cell
    );
    gdgr_plot::maze_svg(
        &svg,
        &maze,
        &title,
        &[gdgr_plot::Marker {
            at: goal,
            label: "goal",
        }],
        Some(start_actual),
        &[gdgr_plot::Path2 {
            points: &traj,
            label: "expert",
        }],
    )?;
    if let Some(path) = &a.trace {
        let obs: Vec<Observation> = (0u64..)
            .zip(&rows)
            .map(|(t, (s, act))| Observation::new(t, *s, Some(*act)))
            .collect();
        write_observations_csv(path, &obs)?;
    }
    let last = traj.last().copied().unwrap_or(start_actual);
    let dist = ((last[0] - goal[0]).powi(2) + (last[1] - goal[1]).powi(2)).sqrt();
    println!("gdgr simulator demo");
    println!(
        "  map            {} ({}x{})",
        maze.name(),
        maze.width(),
        maze.height()
    );
    println!(
        "  start          cell {} -> ({:.3}, {:.3}) after reset noise",
        a.start_cell, start_actual[0], start_actual[1]
    );
    println!(
        "  goal           cell {} -> ({:.3}, {:.3})",
        a.goal_cell, goal[0], goal[1]
    );
    println!(
        "  agent          expert controller, action noise {}",
        a.noise
    );
    println!(
        "  outcome        {}",
        if success {
            "reached the goal"
        } else {
            "did not reach the goal"
        }
    );
    println!(
        "  steps          {steps} ({:.2} s simulated)",
        steps as f32 * gdgr_core::consts::DT
    );
    println!("  return         {ret}");
    println!("  path length    {length:.2} m");
    println!("  final distance {dist:.3} m");
    println!("  wall time      {:.2} ms", wall.as_secs_f64() * 1e3);
    println!("  figure         {}", svg.display());
    if success {
        Ok(())
    } else {
        Err(anyhow::anyhow!(
            "the expert did not reach the goal in {steps} steps"
        ))
    }
}

fn replay_cmd(a: &ReplayArgs) -> anyhow::Result<()> {
    let maze = load_maze(&a.map)?;
    let rows = replay::read_csv(&a.input).map_err(input)?;
    let out =
        replay::replay(&maze, &rows).map_err(|e| input(format!("{}: {e}", a.input.display())))?;
    replay::write_csv(&a.output, &out)?;
    let seqs = out
        .iter()
        .map(|r| r.seq)
        .collect::<std::collections::BTreeSet<_>>()
        .len();
    println!(
        "replayed {} rows in {seqs} sequences -> {}",
        out.len(),
        a.output.display()
    );
    Ok(())
}
