//! The concrete tasks of a sequence: listed tasks with their cells resolved, then the random ones.

use gdgr_core::{Cell, Maze, check_task_goals, parse_goal_cells};
use rand::Rng;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::config::TaskSequence;

/// A listed task that cannot run: its map is unknown or unreadable. The rest of the sequence
/// runs; the summary names it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RefusedTask {
    pub index: usize,
    pub name: String,
    pub map: String,
    /// Why, with the map's file, line and column when it is a bad map file.
    pub reason: String,
}

/// The tasks of a sequence that run, in order, and the listed ones refused for their map.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Plan {
    pub tasks: Vec<PlannedTask>,
    pub refused: Vec<RefusedTask>,
}

/// The domain hash of a maze under the default environment settings (every task's dynamics).
pub fn domain_of(maze: &Maze) -> u64 {
    gdgr_core::dynamics_hash(maze, &gdgr_core::EnvConfig::default())
}

/// One GR task T_t with its domain D_t, its dynamic goals DG_t and the agent's true goal.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlannedTask {
    /// Position in the sequence, from 0.
    pub index: usize,
    pub name: String,
    /// The map as the tasks file names it (a built-in name or a file path).
    pub map: String,
    /// The task's maze (its cells define the domain with the default dynamics).
    #[serde(skip)]
    pub maze: Maze,
    /// The domain's identity: `gdgr_core::dynamics_hash(maze, EnvConfig::default())`.
    pub domain_hash: u64,
    pub start: [f32; 2],
    pub goals: Vec<[f32; 2]>,
    /// The goals as gr_envs cells "XxY".
    pub goal_cells: Vec<String>,
    pub true_goal: usize,
}

fn cell_name(c: Cell) -> String {
    format!("{}x{}", c.x, c.y)
}

/// Resolves the listed tasks and draws the random ones (seeded by `seq.seed`) on `maze`, the
/// sequence's map. A listed task with its own `map` is planned on it (a relative path is tried
/// first beside the tasks file); a task whose map is unknown or unreadable is refused by name
/// and the others are planned. A bad cell of a task whose map was read is an error of the file.
pub fn plan(seq: &TaskSequence, maze: &Maze) -> anyhow::Result<Plan> {
    let mut out = Vec::new();
    let mut refused = Vec::new();
    for (i, t) in seq.tasks.iter().enumerate() {
        let what = format!("task {} ({:?})", i + 1, t.name);
        let index = i.to_string();
        let at = |key: &str, reason: String| {
            seq.error_at(&["task", &index, key], format!("{what}: {key}: {reason}"))
        };
        let own;
        let (map, maze) = match &t.map {
            None => (seq.map.clone(), maze),
            Some(spec) => match Maze::load_relative(spec, seq.base_dir()) {
                Ok(m) => {
                    own = m;
                    (spec.clone(), &own)
                }
                Err(e) => {
                    tracing::warn!(task = %t.name, map = %spec, error = %e, "refusing a task: its map");
                    refused.push(RefusedTask {
                        index: i,
                        name: t.name.clone(),
                        map: spec.clone(),
                        reason: format!("{what}: map: {e}"),
                    });
                    continue;
                }
            },
        };
        let start = parse_goal_cells(&t.start, maze).map_err(|e| at("start", e.to_string()))?;
        if start.len() != 1 {
            return Err(at("start", format!("must be one cell, got {:?}", t.start)));
        }
        let goals = parse_goal_cells(&t.goals, maze).map_err(|e| at("goals", e.to_string()))?;
        check_task_goals(&goals).map_err(|e| at("goals", e.to_string()))?;
        if t.true_goal >= goals.len() {
            return Err(at(
                "true_goal",
                format!(
                    "{} is not an index into its {} goals (0 to {})",
                    t.true_goal,
                    goals.len(),
                    goals.len() - 1
                ),
            ));
        }
        out.push(PlannedTask {
            index: out.len(),
            name: t.name.clone(),
            map,
            maze: maze.clone(),
            domain_hash: domain_of(maze),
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
            map: seq.map.clone(),
            maze: maze.clone(),
            domain_hash: domain_of(maze),
            start: maze.cell_center(start),
            goals: goal_cells.iter().map(|c| maze.cell_center(*c)).collect(),
            goal_cells: goal_cells.iter().map(|c| cell_name(*c)).collect(),
            true_goal: rng.random_range(0..n),
        });
    }
    Ok(Plan {
        tasks: out,
        refused,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plans_listed_then_random_tasks_reproducibly() {
        let seq = TaskSequence::embedded();
        let maze = Maze::builtin(&seq.map).unwrap();
        let a = plan(&seq, &maze).unwrap().tasks;
        assert_eq!(a.len(), seq.tasks.len() + seq.random.count);
        assert_eq!(a[0].name, "L1");
        assert_eq!(a[0].goals.len(), 3);
        assert_eq!(a, plan(&seq, &maze).unwrap().tasks);
        for t in &a {
            assert!(t.true_goal < t.goals.len());
            assert!(!t.goals.contains(&t.start), "{t:?}");
            for g in &t.goals {
                maze.check_free("goal", *g, 0.0).unwrap();
            }
        }
        let mut other = seq.clone();
        other.seed += 1;
        assert_ne!(a, plan(&other, &maze).unwrap().tasks);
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
        assert!(e.contains("true_goal: 3 is not an index"), "{e}");
    }

    /// A tasks file's goal errors name the file, the line and column of the task's key, the
    /// task, and why: a goal listed twice, one goal only (a recognition task needs 2).
    #[test]
    fn duplicate_and_single_goals_are_refused_at_their_place() {
        let file = |goals: &str| {
            format!(
                "map = \"four_rooms\"\n[random]\ncount = 0\n[[task]]\nname = \"A\"\nstart = \
                 \"1x1\"\ngoals = \"4x4,7x3\"\ntrue_goal = 0\n[[task]]\nname = \"B\"\nstart = \
                 \"1x1\"\ngoals = \"{goals}\"\ntrue_goal = 0\n"
            )
        };
        let maze = Maze::builtin("four_rooms").unwrap();
        let e = |goals: &str| {
            let seq = TaskSequence::parse(&file(goals), "t.toml").unwrap();
            format!("{:#}", plan(&seq, &maze).unwrap_err())
        };
        assert_eq!(
            e("4x4,7x3,4x4"),
            "t.toml: line 12, column 1: task 2 (\"B\"): goals: goal 3 (-1.00,1.00) repeats goal \
             1: a task lists each candidate goal once (a copy splits the posterior)"
        );
        let one = e("4x4");
        assert!(
            one.starts_with("t.toml: line 12, column 1: task 2 (\"B\"): goals: 1 candidate goal:"),
            "{one}"
        );
        let wall = e("4x4,5x1");
        assert!(wall.contains("line 12") && wall.contains("wall"), "{wall}");
        let seq = TaskSequence::parse(&file("4x4,9x9"), "t.toml").unwrap();
        assert_eq!(plan(&seq, &maze).unwrap().tasks.len(), 2);
    }

    /// Tasks of several domains: a built-in map per task, a map file relative to the tasks
    /// file, the same cells under another file name (the same domain), and a task naming an
    /// unknown map, refused by name while the rest is planned.
    #[test]
    fn tasks_name_their_maps_and_an_unknown_map_refuses_only_its_task() {
        let dir = std::env::temp_dir().join(format!("gdgr-plan-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("mazes")).unwrap();
        let corridor = "#######\n#.....#\n#.###.#\n#.....#\n#######\n";
        std::fs::write(dir.join("mazes/loop.txt"), corridor).unwrap();
        std::fs::write(dir.join("mazes/loop_copy.txt"), corridor).unwrap();
        let text = "map = \"four_rooms\"\n[random]\ncount = 0\n\
            [[task]]\nname = \"A\"\nstart = \"1x1\"\ngoals = \"4x4,7x3\"\ntrue_goal = 0\n\
            [[task]]\nname = \"B\"\nmap = \"mazes/loop.txt\"\nstart = \"1x1\"\ngoals = \"5x1,5x3\"\ntrue_goal = 1\n\
            [[task]]\nname = \"C\"\nmap = \"warehouse\"\nstart = \"1x1\"\ngoals = \"2x2,3x3\"\ntrue_goal = 0\n\
            [[task]]\nname = \"D\"\nmap = \"obstacles\"\nstart = \"1x1\"\ngoals = \"8x8,6x2\"\ntrue_goal = 0\n\
            [[task]]\nname = \"E\"\nmap = \"mazes/loop_copy.txt\"\nstart = \"5x3\"\ngoals = \"1x1,1x3\"\ntrue_goal = 0\n";
        let file = dir.join("tasks.toml");
        std::fs::write(&file, text).unwrap();
        let seq = TaskSequence::load(&file).unwrap();
        let four = Maze::builtin("four_rooms").unwrap();
        let p = plan(&seq, &four).unwrap();
        let names: Vec<&str> = p.tasks.iter().map(|t| t.name.as_str()).collect();
        assert_eq!(names, ["A", "B", "D", "E"]);
        assert_eq!(
            p.tasks.iter().map(|t| t.index).collect::<Vec<_>>(),
            [0, 1, 2, 3]
        );
        assert_eq!(p.refused.len(), 1);
        let r = &p.refused[0];
        assert_eq!((r.name.as_str(), r.map.as_str()), ("C", "warehouse"));
        assert!(
            r.reason.contains("task 3 (\"C\")")
                && r.reason.contains("\"warehouse\"")
                && r.reason.contains("four_rooms"),
            "{}",
            r.reason
        );
        assert_eq!(p.tasks[0].domain_hash, domain_of(&four));
        assert_eq!(p.tasks[1].maze.width(), 7);
        assert_ne!(p.tasks[1].domain_hash, p.tasks[0].domain_hash);
        assert_ne!(p.tasks[2].domain_hash, p.tasks[0].domain_hash);
        assert_eq!(
            p.tasks[3].domain_hash, p.tasks[1].domain_hash,
            "same cells, same domain"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
