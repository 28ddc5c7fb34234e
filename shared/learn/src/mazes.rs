//! The mazes of training across mazes (domain randomisation) and of its held-out evaluation,
//! named in one list syntax: built-in names, map files and generated seeds.

use gdgr_core::Maze;
use gdgr_core::maze::{MazeGenSpec, generate};

use crate::error::{LearnError, Result};

/// The mazes the shipped transferable policy (`policies/transfer`) was trained on: generated
/// seeds 1 to 20 (default [`MazeGenSpec`]), and the built-in four_rooms, empty and obstacles.
pub const TRANSFER_TRAINING_MAZES: &str = "gen:1-20,four_rooms,empty,obstacles";

/// The mazes held out of that training: the built-in medium and large, the user map of
/// `config/mazes/two_corridors.txt`, three generated seeds never trained on, and two generated
/// mazes larger than any trained on (20 x 20 and 32 x 32, the largest map).
pub const TRANSFER_HELD_OUT_MAZES: &str =
    "medium,large,config/mazes/two_corridors.txt,gen:1001-1003,gen:2001@20,gen:2002@32";

/// Parses a comma-separated maze list: each item a built-in name, a map file (as
/// [`Maze::load`]), `gen:N` (the maze [`generate`] makes of seed N with `spec`), `gen:A-B`
/// (seeds A to B), or either with `@S` (`gen:N@S`: `spec` with width and height S). Errors name
/// the item.
pub fn maze_list(list: &str, spec: &MazeGenSpec) -> Result<Vec<Maze>> {
    let mut out = Vec::new();
    for item in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let bad = |why: String| LearnError::Config(format!("maze list item {item:?}: {why}"));
        if let Some(seeds) = item.strip_prefix("gen:") {
            let (seeds, spec) = match seeds.split_once('@') {
                None => (seeds, spec.clone()),
                Some((seeds, side)) => {
                    let side: usize = side
                        .trim()
                        .parse()
                        .map_err(|e| bad(format!("side {side:?}: {e}")))?;
                    (
                        seeds,
                        MazeGenSpec {
                            width: [side, side],
                            height: [side, side],
                            ..spec.clone()
                        },
                    )
                }
            };
            let spec = &spec;
            let (a, b) = seeds.split_once('-').unwrap_or((seeds, seeds));
            let parse = |s: &str| {
                s.trim()
                    .parse::<u64>()
                    .map_err(|e| bad(format!("seed {s:?}: {e}")))
            };
            let (a, b) = (parse(a)?, parse(b)?);
            if a > b || b - a >= 4096 {
                return Err(bad(
                    "a seed range A-B needs A <= B and at most 4096 seeds".into()
                ));
            }
            for seed in a..=b {
                out.push(generate(spec, seed).map_err(|e| bad(e.to_string()))?);
            }
        } else {
            out.push(Maze::load(item).map_err(|e| bad(e.to_string()))?);
        }
    }
    if out.is_empty() {
        return Err(LearnError::Config(format!(
            "maze list {list:?} names no maze"
        )));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_name_builtins_files_and_seeds() {
        let g = MazeGenSpec::default();
        let m = maze_list("gen:3-5, medium,gen:9", &g).unwrap();
        let names: Vec<&str> = m.iter().map(|m| m.name()).collect();
        assert_eq!(names, ["gen-3", "gen-4", "gen-5", "medium", "gen-9"]);
        assert!(
            maze_list("gen:5-3", &g)
                .unwrap_err()
                .to_string()
                .contains("gen:5-3")
        );
        assert!(maze_list("gen:x", &g).is_err());
        let big = maze_list("gen:4@20", &g).unwrap();
        assert_eq!((big[0].width(), big[0].height()), (20, 20));
        assert!(
            maze_list("gen:4@40", &g)
                .unwrap_err()
                .to_string()
                .contains("gen:4@40")
        );
        assert!(
            maze_list("nowhere_maze", &g)
                .unwrap_err()
                .to_string()
                .contains("nowhere_maze")
        );
        assert!(maze_list(" , ", &g).is_err());
        // the held-out list never names a training maze
        let train = maze_list(TRANSFER_TRAINING_MAZES, &g).unwrap();
        let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../../");
        let held = TRANSFER_HELD_OUT_MAZES.replace("config/", &format!("{root}config/"));
        for h in maze_list(&held, &g).unwrap() {
            assert!(
                train.iter().all(|t| t.to_ascii() != h.to_ascii()),
                "{} is trained on",
                h.name()
            );
        }
    }
}
