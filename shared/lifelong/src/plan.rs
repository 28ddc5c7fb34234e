//! The concrete tasks of a sequence: listed tasks with their cells resolved, then the random ones.

use anyhow::Context;
use gdgr_core::{Cell, Maze, parse_goal_cells};
use rand::Rng;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::config::TaskSequence;

/// One GR task T_t with its dynamic goals DG_t and the agent's true goal.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlannedTask {
    /// Position in the sequence, from 0.
    pub index: usize,
    pub name: String,
    pub start: [f32; 2],
    pub goals: Vec<[f32; 2]>,
    /// The goals as gr_envs cells "XxY".
    pub goal_cells: Vec<String>,
    pub true_goal: usize,
}

fn cell_name(c: Cell) -> String {
    format!("{}x{}", c.x, c.y)
}

/// Resolves the listed tasks and draws the random ones (seeded by `seq.seed`).
pub fn plan(seq: &TaskSequence, maze: &Maze) -> anyhow::Result<Vec<PlannedTask>> {
    let mut out = Vec::new();
    for (i, t) in seq.tasks.iter().enumerate() {
        let what = || format!("task {} ({:?})", i + 1, t.name);
        let start =
            parse_goal_cells(&t.start, maze).with_context(|| format!("{}: start", what()))?;
        anyhow::ensure!(
            start.len() == 1,
            "{}: start must be one cell, got {:?}",
            what(),
            t.start
        );
        let goals =
            parse_goal_cells(&t.goals, maze).with_context(|| format!("{}: goals", what()))?;
        anyhow::ensure!(
            (1..=gdgr_msg::MAX_GOALS).contains(&goals.len()),
            "{}: 1 to {} goals, got {}",
            what(),
            gdgr_msg::MAX_GOALS,
            goals.len()
        );
        anyhow::ensure!(
            t.true_goal < goals.len(),
            "{}: true_goal {} is not an index into its {} goals",
            what(),
            t.true_goal,
            goals.len()
        );
        out.push(PlannedTask {
            index: i,
            name: t.name.clone(),
            start: start[0].0,
            goals: goals.iter().map(|g| g.0).collect(),
            goal_cells: t.goals.split(',').map(|s| s.trim().to_string()).collect(),
            true_goal: t.true_goal,
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seq.seed);
    let free = maze.free_cells();
    let r = &seq.random;
    anyhow::ensure!(
        r.count == 0 || free.len() > r.max_goals,
        "map {} has {} free cells: too few for random tasks of {} goals plus a start",
        maze.name(),
        free.len(),
        r.max_goals
    );
    for k in 0..r.count {
        let n = rng.random_range(r.min_goals..=r.max_goals);
        let mut cells = free.clone();
        cells.shuffle(&mut rng);
        let goal_cells = &cells[..n];
        let start = cells[n];
        out.push(PlannedTask {
            index: out.len(),
            name: format!("R{}", k + 1),
            start: maze.cell_center(start),
            goals: goal_cells.iter().map(|c| maze.cell_center(*c)).collect(),
            goal_cells: goal_cells.iter().map(|c| cell_name(*c)).collect(),
            true_goal: rng.random_range(0..n),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plans_listed_then_random_tasks_reproducibly() {
        let seq = TaskSequence::embedded();
        let maze = Maze::builtin(&seq.map).unwrap();
        let a = plan(&seq, &maze).unwrap();
        assert_eq!(a.len(), seq.tasks.len() + seq.random.count);
        assert_eq!(a[0].name, "L1");
        assert_eq!(a[0].goals.len(), 3);
        assert_eq!(a, plan(&seq, &maze).unwrap());
        for t in &a {
            assert!(t.true_goal < t.goals.len());
            assert!(!t.goals.contains(&t.start), "{t:?}");
            for g in &t.goals {
                maze.check_free("goal", *g, 0.0).unwrap();
            }
        }
        let mut other = seq.clone();
        other.seed += 1;
        assert_ne!(a, plan(&other, &maze).unwrap());
    }

    #[test]
    fn bad_cells_are_named() {
        let mut seq = TaskSequence::embedded();
        seq.tasks[1].goals = "4x4,0x0".into();
        let maze = Maze::builtin(&seq.map).unwrap();
        let e = format!("{:#}", plan(&seq, &maze).unwrap_err());
        assert!(e.contains("task 2") && e.contains("goals"), "{e}");
        let mut seq = TaskSequence::embedded();
        seq.tasks[0].true_goal = 3;
        let e = format!("{:#}", plan(&seq, &maze).unwrap_err());
        assert!(e.contains("true_goal 3"), "{e}");
    }
}
