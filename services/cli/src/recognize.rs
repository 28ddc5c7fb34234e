//! `gdgr recognize`: RecognitionInferencePhase offline over an observation file, one update per
//! observation, exactly as the live recognizer will run it.

use std::path::PathBuf;

use clap::{ArgGroup, Args, ValueEnum};
use gdgr_core::{EnvConfig, Goal, GoalMode, Maze};
use gdgr_learn::{Policy, PolicyGoalModel};
use gdgr_recognize::{
    ExpertModel, ExpertModelConfig, GoalModel, Recognizer, RecognizerConfig, read_observations_csv,
};

use crate::exit::input;
use crate::goals::{Check, GoalArgs};
use crate::train::SHIPPED_POLICY_DIR;

#[derive(Args, Debug)]
#[command(group(ArgGroup::new("goal_list").args(["goals", "goal_cells"]).required(true)))]
pub struct RecognizeArgs {
    // the maze the observations were recorded in, and the candidate goals
    #[command(flatten)]
    pub task: GoalArgs,
    /// CSV with a header: `t` (optional step index; gaps allowed), `x,y,vx,vy` (state), `ax,ay`
    /// (action, optional), world metres in the Gymnasium-Robotics PointMaze frame. The last row
    /// ends the episode (as `gdgr feed` marks it): a goal within reach of it is where the agent
    /// arrived.
    #[arg(long)]
    pub observations: PathBuf,
    /// Which goal-conditioned model scores the candidates.
    #[arg(long, value_enum, default_value_t = ModelKind::Policy)]
    pub model: ModelKind,
    /// Policy folder for `--model policy` (the shipped policy by default).
    #[arg(long, default_value = SHIPPED_POLICY_DIR)]
    pub policy: PathBuf,
    /// Action noise the expert model assumes, for `--model expert`.
    #[arg(long, default_value_t = 0.1)]
    pub expert_noise: f32,
    /// Print one JSON object: goal_index (0-based, in the order given), posterior, ranking, ...
    #[arg(long)]
    pub json: bool,
}

#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelKind {
    /// The goal-conditioned SAC policy conditioned on each candidate goal.
    Policy,
    /// The expert controller (path planner + PD) with Gaussian noise: the true model of expert traces.
    Expert,
}

/// Builds the chosen model for `goals` in `maze`.
pub fn build_model(
    kind: ModelKind,
    maze: &Maze,
    goals: &[Goal],
    policy_dir: &std::path::Path,
    noise: f32,
) -> anyhow::Result<Box<dyn GoalModel>> {
    Ok(match kind {
        ModelKind::Policy => {
            let (policy, meta) = Policy::load(policy_dir).map_err(|e| {
                input(format!(
                    "loading the policy in {}: {e}",
                    policy_dir.display()
                ))
            })?;
            let env = EnvConfig {
                goal: GoalMode::Random,
                ..meta.env.clone()
            };
            meta.check_matches(maze, &env).map_err(input)?;
            Box::new(PolicyGoalModel::new(policy, &meta, maze.clone()))
        }
        ModelKind::Expert => {
            let cfg = ExpertModelConfig {
                noise_std: noise,
                ..ExpertModelConfig::default()
            };
            Box::new(ExpertModel::new(maze, goals, cfg).map_err(input)?)
        }
    })
}

pub fn recognize(a: &RecognizeArgs) -> anyhow::Result<()> {
    let maze = a.task.maze()?;
    let goals = a.task.resolve(&maze, Check::Recognition)?;
    let obs = read_observations_csv(&a.observations).map_err(input)?;
    let model = build_model(a.model, &maze, &goals, &a.policy, a.expert_noise)?;
    // the live recognizer's settings for the policy (same answer as the live path)
    let config = match a.model {
        ModelKind::Policy => RecognizerConfig::for_learned_policy(),
        ModelKind::Expert => RecognizerConfig::default(),
    };
    let mut rec = Recognizer::for_maze(&maze, &goals, config).map_err(input)?;
    let t = std::time::Instant::now();
    let mut skipped = 0usize;
    let mut last_taken = false;
    for o in obs.iter().copied() {
        last_taken = match rec.observe(model.as_ref(), o) {
            Ok(_) => true,
            Err(e) => {
                tracing::warn!(error = %e, "observation skipped");
                skipped += 1;
                false
            }
        };
    }
    // The file's last row ends the episode, as `gdgr feed` marks it END_OF_TRACE.
    if last_taken {
        rec.end_of_trace();
    }
    let micros = t.elapsed().as_secs_f64() * 1e6 / obs.len().max(1) as f64;
    if rec.n_observations() == 0 {
        return Err(input(format!(
            "{}: no usable observation ({skipped} skipped)",
            a.observations.display()
        )));
    }
    if a.json {
        let v = serde_json::json!({
            "goal_index": rec.argmax(),
            "goal": goals[rec.argmax()].0,
            "posterior": rec.posterior(),
            "ranking": rec.ranking(),
            "entropy": rec.entropy(),
            "observations": rec.n_observations(),
            "skipped": skipped,
            "model": model.name(),
            "micros_per_observation": micros,
        });
        println!("{v}");
    } else {
        println!(
            "{} observations ({skipped} skipped), model {}, {micros:.0} us per observation",
            rec.n_observations(),
            model.name()
        );
        println!(
            "{:>4}  {:>16}  {:>9}  {:>4}",
            "goal", "position", "posterior", "rank"
        );
        for (rank, &i) in rec.ranking().iter().enumerate() {
            println!(
                "{i:>4}  {:>16}  {:>9.4}  {:>4}",
                goals[i].to_string(),
                rec.posterior()[i],
                rank + 1
            );
        }
        println!("recognised goal: {} {}", rec.argmax(), goals[rec.argmax()]);
    }
    Ok(())
}
