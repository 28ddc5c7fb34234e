//! Goals and the two ways users write goal lists: world metres `"x,y;x,y"` or gr_envs cells
//! `"4x4,7x3"` (cell (x, y) = column x, row y).

use serde::{Deserialize, Serialize};

use crate::error::{CoreError, Result};
use crate::maze::{Cell, Maze};

/// A goal position in world metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Goal(pub [f32; 2]);

impl std::fmt::Display for Goal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "({:.2},{:.2})", self.0[0], self.0[1])
    }
}

fn syntax_error(input: &str, index: usize, item: &str, reason: String) -> CoreError {
    CoreError::GoalSyntax {
        input: input.to_string(),
        index,
        item: item.to_string(),
        reason,
    }
}

/// Parses `"x,y;x,y;..."` (world metres) without checking the points against a maze.
pub fn parse_points(input: &str) -> Result<Vec<Goal>> {
    let syntax = |index, item: &str, reason: String| syntax_error(input, index, item, reason);
    let mut out = Vec::new();
    for (i, item) in input.split(';').map(str::trim).enumerate() {
        if item.is_empty() {
            return Err(syntax(
                i + 1,
                item,
                "empty item; write goals as \"x,y;x,y\"".into(),
            ));
        }
        let parts: Vec<&str> = item.split(',').map(str::trim).collect();
        if parts.len() != 2 {
            return Err(syntax(
                i + 1,
                item,
                format!("expected two numbers \"x,y\", got {}", parts.len()),
            ));
        }
        let mut xy = [0.0f32; 2];
        for (k, p) in parts.iter().enumerate() {
            xy[k] = p
                .parse::<f32>()
                .map_err(|e| syntax(i + 1, item, format!("{p:?} is not a number: {e}")))?;
            if !xy[k].is_finite() {
                return Err(syntax(i + 1, item, format!("{p:?} is not finite")));
            }
        }
        out.push(Goal(xy));
    }
    Ok(out)
}

/// Parses `"x,y;x,y;..."` (world metres) and checks every goal lies in a free cell of `maze`.
pub fn parse_goals(input: &str, maze: &Maze) -> Result<Vec<Goal>> {
    let goals = parse_points(input)?;
    for g in &goals {
        maze.check_free("goal", g.0, 0.0)?;
    }
    Ok(goals)
}

/// Every item of `"4x4,7x3"` as (1-based index, item, column, row); any integers.
fn cell_items(input: &str) -> Result<Vec<(usize, &str, i64, i64)>> {
    let syntax = |index, item: &str, reason: String| syntax_error(input, index, item, reason);
    let mut out = Vec::new();
    for (i, item) in input.split(',').map(str::trim).enumerate() {
        let Some((a, b)) = item.split_once(['x', 'X']) else {
            return Err(syntax(
                i + 1,
                item,
                "expected a cell as \"COLxROW\", e.g. 4x4".into(),
            ));
        };
        let x = a
            .trim()
            .parse::<i64>()
            .map_err(|e| syntax(i + 1, item, format!("column {a:?}: {e}")))?;
        let y = b
            .trim()
            .parse::<i64>()
            .map_err(|e| syntax(i + 1, item, format!("row {b:?}: {e}")))?;
        out.push((i + 1, item, x, y));
    }
    Ok(out)
}

/// Parses `"4x4,7x3"` (gr_envs cells: column x, row y) into cell centres of `maze`, without
/// checking that the cells are free or inside it (a cell outside gets the centre it would have).
pub fn parse_cells(input: &str, maze: &Maze) -> Result<Vec<Goal>> {
    Ok(cell_items(input)?
        .into_iter()
        .map(|(_, _, x, y)| Goal(maze.cell_center_of(x, y)))
        .collect())
}

/// Parses `"4x4,7x3"` (gr_envs cells) into cell-centre goals, checking each cell is free.
pub fn parse_goal_cells(input: &str, maze: &Maze) -> Result<Vec<Goal>> {
    let mut out = Vec::new();
    for (index, item, x, y) in cell_items(input)? {
        let syntax = |reason: String| syntax_error(input, index, item, reason);
        let inside =
            (0..maze.width() as i64).contains(&x) && (0..maze.height() as i64).contains(&y);
        if !inside {
            return Err(syntax(format!(
                "cell ({x},{y}) is outside the {}x{} maze {}",
                maze.width(),
                maze.height(),
                maze.name()
            )));
        }
        let cell = Cell::new(x as usize, y as usize);
        if maze.is_wall(cell) {
            return Err(syntax(format!(
                "cell {cell} is a wall in maze {}",
                maze.name()
            )));
        }
        out.push(Goal(maze.cell_center(cell)));
    }
    Ok(out)
}

/// The first repeated goal as 0-based (first, second) positions: two goals within
/// [`SAME_GOAL_DISTANCE`](crate::consts::SAME_GOAL_DISTANCE) of each other.
pub fn first_duplicate(points: &[[f32; 2]]) -> Option<(usize, usize)> {
    let same = |a: &[f32; 2], b: &[f32; 2]| {
        (a[0] - b[0]).hypot(a[1] - b[1]) < crate::consts::SAME_GOAL_DISTANCE
    };
    (1..points.len()).find_map(|j| {
        (0..j)
            .find(|&i| same(&points[i], &points[j]))
            .map(|i| (i, j))
    })
}

/// Refuses a list that names a goal twice, naming both positions (1-based) and the goal.
pub fn check_distinct(goals: &[Goal]) -> Result<()> {
    let points: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
    match first_duplicate(&points) {
        None => Ok(()),
        Some((i, j)) => Err(CoreError::DuplicateGoal {
            first: i + 1,
            second: j + 1,
            goal: goals[j],
        }),
    }
}

/// The one rule for the candidate goals of a recognition task: [`MIN_TASK_GOALS`] to
/// [`MAX_TASK_GOALS`] of them, each once.
///
/// [`MIN_TASK_GOALS`]: crate::consts::MIN_TASK_GOALS
/// [`MAX_TASK_GOALS`]: crate::consts::MAX_TASK_GOALS
pub fn check_task_goals(goals: &[Goal]) -> Result<()> {
    use crate::consts::{MAX_TASK_GOALS, MIN_TASK_GOALS};
    if !(MIN_TASK_GOALS..=MAX_TASK_GOALS).contains(&goals.len()) {
        return Err(CoreError::GoalCount {
            n: goals.len(),
            min: MIN_TASK_GOALS,
            max: MAX_TASK_GOALS,
        });
    }
    check_distinct(goals)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_both_forms() {
        let m = Maze::builtin("four_rooms").unwrap();
        let g = parse_goals("1,1; -4,4", &m).unwrap();
        assert_eq!(g, vec![Goal([1.0, 1.0]), Goal([-4.0, 4.0])]);
        let c = parse_goal_cells("4x4,7x3,9x9", &m).unwrap();
        assert_eq!(
            c,
            vec![Goal([-1.0, 1.0]), Goal([2.0, 2.0]), Goal([4.0, -4.0])]
        );
    }

    #[test]
    fn refuses_bad_goals_by_name() {
        let m = Maze::builtin("four_rooms").unwrap();
        for (bad, needle) in [
            ("1,1;", "item 2"),
            ("1", "two numbers"),
            ("a,1", "not a number"),
            ("0,4", "inside a wall"),
            ("7,0", "outside"),
            ("NaN,1", "not finite"),
        ] {
            let e = parse_goals(bad, &m).unwrap_err().to_string();
            assert!(e.contains(needle), "{bad}: {e}");
        }
        for (bad, needle) in [
            ("5x1", "wall"),
            ("12x3", "outside"),
            ("4-4", "COLxROW"),
            ("ax4", "column"),
            ("-1x3", "outside"),
        ] {
            let e = parse_goal_cells(bad, &m).unwrap_err().to_string();
            assert!(e.contains(needle), "{bad}: {e}");
        }
    }

    #[test]
    fn a_task_lists_two_or_more_goals_each_once() {
        let m = Maze::builtin("four_rooms").unwrap();
        let g = parse_goal_cells("4x4,7x3,9x9", &m).unwrap();
        check_task_goals(&g).unwrap();
        let e = check_task_goals(&g[..1]).unwrap_err().to_string();
        assert!(
            e.contains("1 candidate goal:") && e.contains("needs 2 to 32"),
            "{e}"
        );
        assert!(check_task_goals(&[]).is_err());
        let dup = parse_goal_cells("4x4,7x3,4x4", &m).unwrap();
        let e = check_task_goals(&dup).unwrap_err().to_string();
        assert!(e.starts_with("goal 3 (-1.00,1.00) repeats goal 1"), "{e}");
        let near = parse_points("1,1;2,2;1.0001,1").unwrap();
        assert_eq!(
            first_duplicate(&near.iter().map(|g| g.0).collect::<Vec<_>>()),
            Some((0, 2))
        );
        check_distinct(&parse_points("1,1;1.01,1").unwrap()).unwrap();
        // adaptation takes one goal; a repeat is refused there too
        check_distinct(&g[..1]).unwrap();
    }

    #[test]
    fn unchecked_forms_parse_syntax_only() {
        let m = Maze::builtin("four_rooms").unwrap();
        // inside a wall and outside the map: accepted, the centre a cell outside would have
        assert_eq!(
            parse_points("0,4; 7,0").unwrap(),
            vec![Goal([0.0, 4.0]), Goal([7.0, 0.0])]
        );
        let c = parse_cells("4x4,5x1,-1x0", &m).unwrap();
        assert_eq!(c[0], Goal(m.cell_center(Cell::new(4, 4))));
        assert_eq!(c[1], Goal(m.cell_center(Cell::new(5, 1))));
        let w = m.cell_center(Cell::new(0, 0));
        assert_eq!(c[2], Goal([w[0] - crate::consts::CELL_SIZE, w[1]]));
        assert!(
            parse_points("1,1;")
                .unwrap_err()
                .to_string()
                .contains("item 2")
        );
        assert!(
            parse_cells("4-4", &m)
                .unwrap_err()
                .to_string()
                .contains("COLxROW")
        );
    }
}
