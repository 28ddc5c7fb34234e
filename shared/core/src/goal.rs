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

/// Parses `"x,y;x,y;..."` (world metres) and checks every goal lies in a free cell of `maze`.
pub fn parse_goals(input: &str, maze: &Maze) -> Result<Vec<Goal>> {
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
        maze.check_free("goal", xy, 0.0)?;
        out.push(Goal(xy));
    }
    Ok(out)
}

/// Parses `"4x4,7x3"` (gr_envs cells) into cell-centre goals, checking each cell is free.
pub fn parse_goal_cells(input: &str, maze: &Maze) -> Result<Vec<Goal>> {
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
            .parse::<usize>()
            .map_err(|e| syntax(i + 1, item, format!("column {a:?}: {e}")))?;
        let y = b
            .trim()
            .parse::<usize>()
            .map_err(|e| syntax(i + 1, item, format!("row {b:?}: {e}")))?;
        let cell = Cell::new(x, y);
        if x >= maze.width() || y >= maze.height() {
            return Err(syntax(
                i + 1,
                item,
                format!(
                    "cell {cell} is outside the {}x{} maze {}",
                    maze.width(),
                    maze.height(),
                    maze.name()
                ),
            ));
        }
        if maze.is_wall(cell) {
            return Err(syntax(
                i + 1,
                item,
                format!("cell {cell} is a wall in maze {}", maze.name()),
            ));
        }
        out.push(Goal(maze.cell_center(cell)));
    }
    Ok(out)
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
        ] {
            let e = parse_goal_cells(bad, &m).unwrap_err().to_string();
            assert!(e.contains(needle), "{bad}: {e}");
        }
    }
}
