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
    /// Goals in world metres, "x,y;x,y;..." (a leading '-' is a coordinate, not a flag).
    #[arg(long, conflicts_with = "goal_cells", allow_hyphen_values = true)]
    pub goals: Option<String>,
    /// Goals as gr_envs cells (column x, row y), "4x4,7x3,...".
    #[arg(long, allow_hyphen_values = true)]
    pub goal_cells: Option<String>,
}

/// How far [`GoalArgs::resolve`] checks the goals.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Check {
    /// Every goal in a free cell of the maze, and the rule of a recognition task
    /// ([`gdgr_core::check_task_goals`]: 2 to 32 goals, each once).
    Recognition,
    /// The syntax and each goal once: the adapter refuses goals in walls or outside the map
    /// itself, per goal; one goal is a task it adapts.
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
        let list = self.goals.as_deref().or(self.goal_cells.as_deref());
        let rule = if recognition {
            gdgr_core::check_task_goals(&g)
        } else {
            gdgr_core::check_distinct(&g)
        };
        rule.map_err(|e| input(format!("{flag} {:?}: {e}", list.unwrap_or_default())))?;
        Ok(g)
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Parser, Debug)]
    struct Cmd {
        #[command(flatten)]
        goals: GoalArgs,
    }

    fn parse(args: &[&str]) -> Result<GoalArgs, clap::Error> {
        Cmd::try_parse_from(args).map(|c| c.goals)
    }

    #[test]
    fn goals_may_start_with_a_minus() {
        let g = parse(&["test", "--goals", "-1,1;2,2"]).unwrap();
        assert_eq!(g.goals.as_deref(), Some("-1,1;2,2"));
        let g = parse(&["test", "--goals=-1,1;2,2"]).unwrap();
        assert_eq!(g.goals.as_deref(), Some("-1,1;2,2"));
        let g = parse(&["test", "--goals", "-1.5,-2;-3,4", "--map", "u_maze"]).unwrap();
        assert_eq!(g.goals.as_deref(), Some("-1.5,-2;-3,4"));
        assert_eq!(g.map, "u_maze");
        let g = parse(&["test", "--goal-cells", "-1x2,3x4"]).unwrap();
        assert_eq!(g.goal_cells.as_deref(), Some("-1x2,3x4"));
        assert!(g.goals.is_none() && g.given());
    }

    #[test]
    fn duplicates_are_refused_by_name_and_recognition_needs_two_goals() {
        let m = Maze::builtin("four_rooms").unwrap();
        let resolve = |args: &[&str], check| {
            let mut a = vec!["test"];
            a.extend_from_slice(args);
            parse(&a).unwrap().resolve(&m, check)
        };
        for check in [Check::Recognition, Check::Syntax] {
            let e = resolve(&["--goal-cells", "4x4,7x3,4x4"], check).unwrap_err();
            assert_eq!(
                e.to_string(),
                "--goal-cells \"4x4,7x3,4x4\": goal 3 (-1.00,1.00) repeats goal 1: a task lists \
                 each candidate goal once (a copy splits the posterior)"
            );
            let e = resolve(&["--goals", "1,1;2,2;1,1.0"], check).unwrap_err();
            assert!(
                e.to_string().contains("goal 3 (1.00,1.00) repeats goal 1"),
                "{e}"
            );
        }
        let e = resolve(&["--goal-cells", "4x4"], Check::Recognition).unwrap_err();
        assert!(
            e.to_string()
                .contains("1 candidate goal: a recognition task needs 2"),
            "{e}"
        );
        assert_eq!(
            resolve(&["--goal-cells", "4x4"], Check::Syntax)
                .unwrap()
                .len(),
            1
        );
        // a hyphen value parses, and the validation says why it is refused
        let e = resolve(&["--goal-cells", "-1x1,4x4"], Check::Recognition).unwrap_err();
        assert!(e.to_string().contains("outside the 11x11 maze"), "{e}");
    }

    #[test]
    fn goals_and_goal_cells_still_conflict() {
        let e = parse(&["test", "--goals", "-1,1;2,2", "--goal-cells", "4x4,7x3"]).unwrap_err();
        assert_eq!(e.kind(), clap::error::ErrorKind::ArgumentConflict);
    }
}
