//! The candidate goals of a task on the command line: `--map` with `--goals` (world metres) or
//! `--goal-cells` (gr_envs cells), shared by `gdgr recognize`, `gdgr adapt` and `gdgr feed`.

use clap::Args;
use gdgr_core::{Goal, Maze};

use crate::exit::input;

#[derive(Args, Debug, Clone)]
pub struct GoalArgs {
    /// Maze of the task (the one the GC policy was trained on).
    #[arg(long, default_value = "four_rooms")]
    pub map: String,
    /// Goals in world metres, "x,y;x,y;...".
    #[arg(long, conflicts_with = "goal_cells")]
    pub goals: Option<String>,
    /// Goals as gr_envs cells (column x, row y), "4x4,7x3,...".
    #[arg(long)]
    pub goal_cells: Option<String>,
}

/// How far [`GoalArgs::resolve`] checks the goals.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Check {
    /// Every goal in a free cell of the maze, and at least 2 of them (a recognition task).
    Recognition,
    /// The syntax only: the adapter refuses goals in walls or outside the map itself, per goal.
    Syntax,
}

impl GoalArgs {
    /// Whether goals were given at all.
    pub fn given(&self) -> bool {
        self.goals.is_some() || self.goal_cells.is_some()
    }

    /// The maze of `--map` (bad input if it does not load).
    pub fn maze(&self) -> anyhow::Result<Maze> {
        Maze::load(&self.map).map_err(input)
    }

    /// The goals in `maze`, checked as `check` says; bad input names the flag at fault.
    pub fn resolve(&self, maze: &Maze, check: Check) -> anyhow::Result<Vec<Goal>> {
        let recognition = check == Check::Recognition;
        let g = match (&self.goals, &self.goal_cells) {
            (Some(g), None) if recognition => gdgr_core::parse_goals(g, maze),
            (Some(g), None) => gdgr_core::parse_points(g),
            (None, Some(c)) if recognition => gdgr_core::parse_goal_cells(c, maze),
            (None, Some(c)) => gdgr_core::parse_cells(c, maze),
            _ => {
                return Err(input(
                    "give the goals with either --goals \"x,y;x,y\" or --goal-cells 4x4,7x3",
                ));
            }
        };
        let flag = if self.goals.is_some() {
            "--goals"
        } else {
            "--goal-cells"
        };
        let g = g.map_err(|e| input(format!("{flag}: {e}")))?;
        if recognition && g.len() < 2 {
            return Err(input(format!(
                "recognition needs at least 2 candidate goals, got {}",
                g.len()
            )));
        }
        Ok(g)
    }
}
