//! Maze maps: ASCII grids of walls and free cells, and the cell <-> world coordinate frames.
//!
//! A cell is `(x, y)` = (column, row), row 0 at the top: the convention of gr_envs. Its centre is at
//! world `x_w = (x + 0.5) * s - W * s / 2`, `y_w = H * s / 2 - (y + 0.5) * s` for a `W x H` map of
//! cell size `s` (1 m): the Gymnasium-Robotics PointMaze frame, centred on the origin.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::consts::{CELL_SIZE, MAX_MAZE_SIDE, WALL_HALF_EXTENT};
use crate::error::{CoreError, Result};

/// A cell as (column, row), the gr_envs `(x, y)` convention.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Cell {
    pub x: usize,
    pub y: usize,
}

impl Cell {
    pub const fn new(x: usize, y: usize) -> Self {
        Self { x, y }
    }
}

impl std::fmt::Display for Cell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "({},{})", self.x, self.y)
    }
}

/// An axis-aligned wall rectangle in world metres (several wall cells merged).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WallBox {
    pub center: [f32; 2],
    pub half: [f32; 2],
}

impl WallBox {
    /// Signed distance from `p` to the box surface (negative inside).
    pub fn signed_distance(&self, p: [f32; 2]) -> f32 {
        let dx = (p[0] - self.center[0]).abs() - self.half[0];
        let dy = (p[1] - self.center[1]).abs() - self.half[1];
        let outside = (dx.max(0.0).powi(2) + dy.max(0.0).powi(2)).sqrt();
        outside + dx.max(dy).min(0.0)
    }
}

const FOUR_ROOMS: &str = "\
###########
#....#....#
#.........#
#....#....#
#....#....#
##.#####.##
#....#....#
#....#....#
#.........#
#....#....#
###########
";

const OBSTACLES: &str = "\
###########
#.........#
#.###.....#
#.###.....#
#.###.....#
#.........#
#.........#
#.........#
#.........#
#.........#
###########
";

const EMPTY: &str = "\
###########
#.........#
#.........#
#.........#
#.........#
#.........#
#.........#
#.........#
#.........#
#.........#
###########
";

/// Gymnasium-Robotics' `MEDIUM_MAZE` (8 x 8).
const MEDIUM: &str = "\
########
#..##..#
#..#...#
##...###
#..#...#
#.#..#.#
#...#..#
########
";

/// Gymnasium-Robotics' `LARGE_MAZE` (12 x 9).
const LARGE: &str = "\
############
#....#.....#
#.##.#.#.#.#
#......#...#
#.####.###.#
#..#.#.....#
##.#.#.#.###
#..#...#...#
############
";

/// The built-in maps, by name.
pub const BUILTIN_MAZES: [(&str, &str); 5] = [
    ("four_rooms", FOUR_ROOMS),
    ("obstacles", OBSTACLES),
    ("empty", EMPTY),
    ("medium", MEDIUM),
    ("large", LARGE),
];

/// Other names of built-in maps: (alias, built-in name).
pub const MAZE_ALIASES: [(&str, &str); 1] = [("open", "empty")];

/// Every name [`Maze::builtin`] accepts, built-in names first, then aliases.
pub fn builtin_names() -> Vec<&'static str> {
    BUILTIN_MAZES
        .iter()
        .map(|(n, _)| *n)
        .chain(MAZE_ALIASES.iter().map(|(a, _)| *a))
        .collect()
}

/// Whether `name` is a built-in map's name or alias.
pub fn is_builtin(name: &str) -> bool {
    builtin_names().contains(&name)
}

/// Largest map file read, bytes: every row of a [`MAX_MAZE_SIDE`]-wide map with generous
/// trailing white space and blank lines.
pub const MAX_MAZE_FILE_BYTES: u64 = 64 * 1024;

/// Folder searched for `NAME.txt` when a maze name is neither built in nor a path.
pub const MAZE_DIR: &str = "config/mazes";

/// A rectangular maze of wall and free cells.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Maze {
    name: String,
    width: usize,
    height: usize,
    /// Row-major, `walls[y * width + x]`.
    walls: Vec<bool>,
}

impl Maze {
    /// Parses an ASCII map: `#` wall, `.` free, one line per row, all rows of equal length, at
    /// most [`MAX_MAZE_SIDE`] cells each way. Blank lines at the start or end and trailing white
    /// space are ignored. Errors name `name` and the line and column.
    pub fn parse(name: &str, text: &str) -> Result<Self> {
        Self::parse_from(name, name, text)
    }

    /// [`Maze::parse`] with errors naming `origin` (a file: `file PATH`) instead of the name.
    fn parse_from(name: &str, origin: &str, text: &str) -> Result<Self> {
        let err = |reason: String| CoreError::Maze {
            name: origin.to_string(),
            reason,
        };
        let at = |line: usize, column: usize, reason: String| CoreError::MazeAt {
            name: origin.to_string(),
            line,
            column,
            reason,
        };
        let lines: Vec<(usize, &str)> = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim_end()))
            .skip_while(|(_, l)| l.is_empty())
            .collect();
        let last = lines
            .iter()
            .rposition(|(_, l)| !l.is_empty())
            .map_or(0, |i| i + 1);
        let lines = &lines[..last];
        if lines.is_empty() {
            return Err(err("the map is empty".into()));
        }
        if lines.len() > MAX_MAZE_SIDE {
            return Err(at(
                lines[MAX_MAZE_SIDE].0,
                0,
                format!(
                    "the map has {} rows, more than the limit of {MAX_MAZE_SIDE}",
                    lines.len()
                ),
            ));
        }
        let width = lines[0].1.chars().count();
        let mut walls = Vec::with_capacity(width * lines.len());
        for &(line, row) in lines {
            let n = row.chars().count();
            if n > MAX_MAZE_SIDE {
                return Err(at(
                    line,
                    MAX_MAZE_SIDE + 1,
                    format!("the row is {n} cells wide, more than the limit of {MAX_MAZE_SIDE}"),
                ));
            }
            if n != width {
                return Err(at(
                    line,
                    n.min(width) + 1,
                    format!(
                        "the row has {n} cells but line {} has {width}: the map must be rectangular",
                        lines[0].0
                    ),
                ));
            }
            for (column, ch) in row.chars().enumerate() {
                match ch {
                    '#' => walls.push(true),
                    '.' => walls.push(false),
                    _ => {
                        return Err(CoreError::MazeChar {
                            name: origin.to_string(),
                            line,
                            column: column + 1,
                            ch,
                        });
                    }
                }
            }
        }
        if !walls.iter().any(|w| !w) {
            return Err(err("the map has no free cell ('.')".into()));
        }
        Ok(Self {
            name: name.to_string(),
            width,
            height: lines.len(),
            walls,
        })
    }

    /// A built-in map by name or alias ([`builtin_names`]); an unknown name is refused listing
    /// the known ones.
    pub fn builtin(name: &str) -> Result<Self> {
        let real = MAZE_ALIASES
            .iter()
            .find(|(a, _)| *a == name)
            .map_or(name, |(_, n)| *n);
        let (_, text) = BUILTIN_MAZES
            .iter()
            .find(|(n, _)| *n == real)
            .ok_or_else(|| CoreError::UnknownMaze(name.to_string()))?;
        Self::parse(real, text)
    }

    /// A map file: its name is the file's stem, errors name the file, line and column. A file
    /// larger than [`MAX_MAZE_FILE_BYTES`] is refused unread (a log or a picture given by
    /// mistake).
    pub fn from_file(path: &Path) -> Result<Self> {
        let io = |source| CoreError::MazeFile {
            path: path.to_path_buf(),
            source,
        };
        let len = std::fs::metadata(path).map_err(io)?.len();
        if len > MAX_MAZE_FILE_BYTES {
            return Err(CoreError::Maze {
                name: format!("file {}", path.display()),
                reason: format!(
                    "{len} bytes, more than a map of at most {MAX_MAZE_SIDE}x{MAX_MAZE_SIDE} cells can be ({MAX_MAZE_FILE_BYTES} bytes)"
                ),
            });
        }
        let text = std::fs::read_to_string(path).map_err(io)?;
        let name = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("map")
            .to_string();
        Self::parse_from(&name, &format!("file {}", path.display()), &text)
    }

    /// A map by name or path: a built-in name, an existing file, or `config/mazes/NAME.txt`.
    pub fn load(spec: &str) -> Result<Self> {
        Self::load_relative(spec, None)
    }

    /// [`Maze::load`] with a relative path tried first under `base` (the folder of the file that
    /// named the map). A name that is neither built in nor a file is refused listing the
    /// built-in names.
    pub fn load_relative(spec: &str, base: Option<&Path>) -> Result<Self> {
        if is_builtin(spec) {
            return Self::builtin(spec);
        }
        let direct = Path::new(spec);
        let mut candidates = Vec::new();
        if let Some(b) = base.filter(|_| direct.is_relative()) {
            candidates.push(b.join(direct));
        }
        candidates.push(direct.to_path_buf());
        candidates.push(Path::new(MAZE_DIR).join(format!("{spec}.txt")));
        match candidates.into_iter().find(|p| p.is_file()) {
            Some(p) => Self::from_file(&p),
            None => Err(CoreError::UnknownMaze(spec.to_string())),
        }
    }

    pub fn name(&self) -> &str {
        &self.name
    }
    pub fn width(&self) -> usize {
        self.width
    }
    pub fn height(&self) -> usize {
        self.height
    }

    /// The map as ASCII, one row per line (the inverse of [`Maze::parse`]).
    pub fn to_ascii(&self) -> String {
        let mut s = String::with_capacity((self.width + 1) * self.height);
        for y in 0..self.height {
            for x in 0..self.width {
                s.push(if self.walls[y * self.width + x] {
                    '#'
                } else {
                    '.'
                });
            }
            s.push('\n');
        }
        s
    }

    /// Whether `cell` is a wall; cells outside the map count as walls.
    pub fn is_wall(&self, cell: Cell) -> bool {
        cell.x >= self.width || cell.y >= self.height || self.walls[cell.y * self.width + cell.x]
    }

    /// Every free cell, row by row.
    pub fn free_cells(&self) -> Vec<Cell> {
        (0..self.height)
            .flat_map(|y| (0..self.width).map(move |x| Cell::new(x, y)))
            .filter(|c| !self.is_wall(*c))
            .collect()
    }

    /// World coordinates of a cell's centre.
    pub fn cell_center(&self, cell: Cell) -> [f32; 2] {
        self.cell_center_of(cell.x as i64, cell.y as i64)
    }

    /// The centre of the cell at column `x`, row `y`, for any integers: a cell outside the map
    /// gets the centre it would have.
    pub fn cell_center_of(&self, x: i64, y: i64) -> [f32; 2] {
        [
            (x as f32 + 0.5) * CELL_SIZE - self.width as f32 * CELL_SIZE / 2.0,
            self.height as f32 * CELL_SIZE / 2.0 - (y as f32 + 0.5) * CELL_SIZE,
        ]
    }

    /// The cell containing a world point, or `None` outside the map or for a non-finite point.
    pub fn world_to_cell(&self, p: [f32; 2]) -> Option<Cell> {
        if !p[0].is_finite() || !p[1].is_finite() {
            return None;
        }
        let fx = (p[0] + self.width as f32 * CELL_SIZE / 2.0) / CELL_SIZE;
        let fy = (self.height as f32 * CELL_SIZE / 2.0 - p[1]) / CELL_SIZE;
        if fx < 0.0 || fy < 0.0 || fx >= self.width as f32 || fy >= self.height as f32 {
            return None;
        }
        Some(Cell::new(fx as usize, fy as usize))
    }

    /// World bounds of the map: `([min_x, min_y], [max_x, max_y])`.
    pub fn bounds(&self) -> ([f32; 2], [f32; 2]) {
        let hw = self.width as f32 * CELL_SIZE / 2.0;
        let hh = self.height as f32 * CELL_SIZE / 2.0;
        ([-hw, -hh], [hw, hh])
    }

    /// Checks that `p` is finite, inside the map and in a free cell with at least `clearance`
    /// metres to every wall. `what` names the point in the error ("goal", "start", ...).
    pub fn check_free(&self, what: &'static str, p: [f32; 2], clearance: f32) -> Result<()> {
        let bad = |why| CoreError::BadPoint {
            what,
            x: p[0],
            y: p[1],
            why,
            maze: self.name.clone(),
        };
        if !p[0].is_finite() || !p[1].is_finite() {
            return Err(bad("not finite"));
        }
        let cell = self
            .world_to_cell(p)
            .ok_or_else(|| bad("outside the map"))?;
        if self.is_wall(cell) {
            return Err(bad("inside a wall"));
        }
        if clearance > 0.0 && self.distance_to_walls(p) < clearance {
            return Err(bad("closer to a wall than the ball's radius"));
        }
        Ok(())
    }

    /// Distance from `p` to the nearest wall surface (negative inside a wall).
    pub fn distance_to_walls(&self, p: [f32; 2]) -> f32 {
        self.wall_boxes()
            .iter()
            .map(|b| b.signed_distance(p))
            .fold(f32::INFINITY, f32::min)
    }

    /// Wall cells merged into few rectangles: horizontal runs per row, then runs with the same span
    /// in consecutive rows joined. Covers exactly the wall cells.
    pub fn wall_boxes(&self) -> Vec<WallBox> {
        // (x0, x1 exclusive, y0, y1 exclusive)
        let mut open: Vec<(usize, usize, usize, usize)> = Vec::new();
        let mut done = Vec::new();
        for y in 0..self.height {
            let mut runs = Vec::new();
            let mut x = 0;
            while x < self.width {
                if self.walls[y * self.width + x] {
                    let x0 = x;
                    while x < self.width && self.walls[y * self.width + x] {
                        x += 1;
                    }
                    runs.push((x0, x));
                } else {
                    x += 1;
                }
            }
            let mut next = Vec::new();
            for r in open.drain(..) {
                if let Some(i) = runs.iter().position(|&(a, b)| a == r.0 && b == r.1) {
                    runs.remove(i);
                    next.push((r.0, r.1, r.2, y + 1));
                } else {
                    done.push(r);
                }
            }
            next.extend(runs.into_iter().map(|(a, b)| (a, b, y, y + 1)));
            open = next;
        }
        done.extend(open);
        done.into_iter()
            .map(|(x0, x1, y0, y1)| {
                let a = self.cell_center(Cell::new(x0, y0));
                let b = self.cell_center(Cell::new(x1 - 1, y1 - 1));
                WallBox {
                    center: [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0],
                    half: [
                        (x1 - x0) as f32 * WALL_HALF_EXTENT,
                        (y1 - y0) as f32 * WALL_HALF_EXTENT,
                    ],
                }
            })
            .collect()
    }

    /// A stable 64-bit FNV-1a fingerprint of the grid (name excluded): equal grids, equal hashes.
    pub fn fingerprint(&self) -> u64 {
        crate::hash::fnv1a(self.to_ascii().as_bytes())
    }
}

/// Settings of [`generate`]: random connected mazes for training across mazes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MazeGenSpec {
    /// Smallest and largest width, cells, walls of the border included (3 to [`MAX_MAZE_SIDE`]).
    pub width: [usize; 2],
    /// Smallest and largest height, cells, border included.
    pub height: [usize; 2],
    /// Smallest and largest share of the interior cells that are walls (0 to 0.6).
    pub density: [f32; 2],
    /// Longest straight wall segment placed at once, cells (at least 1): long segments make
    /// corridors and rooms, 1 scattered pillars.
    pub max_segment: usize,
}

impl Default for MazeGenSpec {
    /// Mazes of the built-in maps' sizes and wall shares (8 to 12 cells a side, 15-35% walls).
    fn default() -> Self {
        Self {
            width: [8, 12],
            height: [8, 12],
            density: [0.15, 0.35],
            max_segment: 5,
        }
    }
}

/// Largest wall share [`generate`] accepts: denser grids are mostly walls that cannot be placed
/// without disconnecting the free cells.
pub const MAX_GEN_DENSITY: f32 = 0.6;

impl MazeGenSpec {
    /// Checks the ranges; the error names the field and the value.
    pub fn check(&self) -> Result<()> {
        let bad = |reason: String| CoreError::Maze {
            name: "maze generator".into(),
            reason,
        };
        for (field, [lo, hi]) in [("width", self.width), ("height", self.height)] {
            if lo < 3 || hi > MAX_MAZE_SIDE || lo > hi {
                return Err(bad(format!(
                    "{field} [{lo}, {hi}]: must be 3 <= low <= high <= {MAX_MAZE_SIDE}"
                )));
            }
        }
        let [lo, hi] = self.density;
        if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi && hi <= MAX_GEN_DENSITY) {
            return Err(bad(format!(
                "density [{lo}, {hi}]: must be 0 <= low <= high <= {MAX_GEN_DENSITY}"
            )));
        }
        if self.max_segment == 0 {
            return Err(bad("max_segment 0: must be at least 1".into()));
        }
        Ok(())
    }
}

/// A seeded stream (splitmix64): the generator draws only from it, so a seed is a maze.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in `lo..=hi`.
    fn range(&mut self, lo: usize, hi: usize) -> usize {
        lo + (self.next() % (hi - lo + 1) as u64) as usize
    }
    /// Uniform in [0, 1).
    fn unit(&mut self) -> f32 {
        (self.next() >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// Whether the free cells of a row-major grid are one 4-connected region (at least one free).
fn connected(walls: &[bool], width: usize, height: usize) -> bool {
    let Some(start) = walls.iter().position(|w| !w) else {
        return false;
    };
    let free = walls.iter().filter(|w| !**w).count();
    let mut seen = vec![false; walls.len()];
    let mut stack = vec![start];
    seen[start] = true;
    let mut reached = 1;
    while let Some(c) = stack.pop() {
        let (x, y) = (c % width, c / width);
        let mut visit = |n: usize| {
            if !walls[n] && !seen[n] {
                seen[n] = true;
                reached += 1;
                stack.push(n);
            }
        };
        if x > 0 {
            visit(c - 1);
        }
        if x + 1 < width {
            visit(c + 1);
        }
        if y > 0 {
            visit(c - width);
        }
        if y + 1 < height {
            visit(c + width);
        }
    }
    reached == free
}

/// A random maze of `spec`, the same for the same seed: a wall border around an interior into
/// which straight wall segments (1 to `max_segment` cells) are placed at random, each kept only
/// if the free cells stay one 4-connected region (so every free cell reaches every other, and a
/// ball can roll between any two), until the drawn wall share is reached or no placement works.
/// Named `gen-<seed>`.
pub fn generate(spec: &MazeGenSpec, seed: u64) -> Result<Maze> {
    spec.check()?;
    let mut rng = SplitMix(seed ^ 0x6D61_7A65_6765_6E31);
    let width = rng.range(spec.width[0], spec.width[1]);
    let height = rng.range(spec.height[0], spec.height[1]);
    let density = spec.density[0] + (spec.density[1] - spec.density[0]) * rng.unit();
    let mut walls = vec![false; width * height];
    for y in 0..height {
        for x in 0..width {
            if x == 0 || y == 0 || x + 1 == width || y + 1 == height {
                walls[y * width + x] = true;
            }
        }
    }
    let interior = (width - 2) * (height - 2);
    let target = (density * interior as f32).round() as usize;
    let mut placed = 0;
    let mut attempts = 0;
    while placed < target && attempts < 50 * interior.max(1) && interior > 1 {
        attempts += 1;
        let horizontal = rng.next() & 1 == 0;
        let len = rng.range(1, spec.max_segment);
        let (x0, y0) = (rng.range(1, width - 2), rng.range(1, height - 2));
        let cells: Vec<usize> = (0..len)
            .map(|k| {
                if horizontal {
                    (x0 + k, y0)
                } else {
                    (x0, y0 + k)
                }
            })
            .filter(|&(x, y)| x + 1 < width && y + 1 < height)
            .map(|(x, y)| y * width + x)
            .filter(|&c| !walls[c])
            .collect();
        if cells.is_empty() || placed + cells.len() > target + spec.max_segment / 2 {
            continue;
        }
        for &c in &cells {
            walls[c] = true;
        }
        if walls.iter().filter(|w| !**w).count() >= 2 && connected(&walls, width, height) {
            placed += cells.len();
        } else {
            for &c in &cells {
                walls[c] = false;
            }
        }
    }
    Ok(Maze {
        name: format!("gen-{seed}"),
        width,
        height,
        walls,
    })
}

impl Maze {
    /// Whether the free cells are one 4-connected region (every free cell reaches every other).
    pub fn is_connected(&self) -> bool {
        connected(&self.walls, self.width, self.height)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coordinates_follow_the_reference() {
        let m = Maze::builtin("four_rooms").unwrap();
        assert_eq!(m.cell_center(Cell::new(1, 1)), [-4.0, 4.0]);
        assert_eq!(m.cell_center(Cell::new(9, 9)), [4.0, -4.0]);
        assert_eq!(m.world_to_cell([-4.0, 4.0]), Some(Cell::new(1, 1)));
        assert_eq!(m.world_to_cell([4.2, -3.8]), Some(Cell::new(9, 9)));
        assert_eq!(m.world_to_cell([6.0, 0.0]), None);
        for door in [(5, 2), (5, 8), (2, 5), (8, 5)] {
            assert!(!m.is_wall(Cell::new(door.0, door.1)), "doorway {door:?}");
        }
        assert!(m.is_wall(Cell::new(5, 1)));
        assert_eq!(m.free_cells().len(), 81 - 13);
    }

    #[test]
    fn wall_boxes_cover_exactly_the_walls() {
        for (name, _) in BUILTIN_MAZES {
            let m = Maze::builtin(name).unwrap();
            let boxes = m.wall_boxes();
            let area: f32 = boxes.iter().map(|b| 4.0 * b.half[0] * b.half[1]).sum();
            let walls = (0..m.height())
                .flat_map(|y| (0..m.width()).map(move |x| Cell::new(x, y)))
                .filter(|c| m.is_wall(*c))
                .count();
            assert_eq!(area, walls as f32, "{name}");
            for y in 0..m.height() {
                for x in 0..m.width() {
                    let c = m.cell_center(Cell::new(x, y));
                    let inside = boxes.iter().any(|b| b.signed_distance(c) < 0.0);
                    assert_eq!(inside, m.is_wall(Cell::new(x, y)), "{name} cell ({x},{y})");
                }
            }
            assert!(
                boxes.len() < walls / 2,
                "{name}: {} boxes for {walls} walls",
                boxes.len()
            );
        }
    }

    #[test]
    fn bad_maps_are_refused_with_their_place() {
        let e = Maze::parse("m", "###\n#.\n###").unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("rectangular"), "{e}");
        let e = Maze::parse("m", "###\n###").unwrap_err().to_string();
        assert!(e.contains("no free cell"), "{e}");
        let e = Maze::parse("m", "###\n#x#\n###").unwrap_err().to_string();
        assert!(e.contains("line 2, column 2") && e.contains("'x'"), "{e}");
        assert!(Maze::parse("m", "\n\n").is_err());
        let e = Maze::load("no_such_maze").unwrap_err().to_string();
        assert!(
            e.contains("\"no_such_maze\"")
                && e.contains("four_rooms, obstacles, empty, medium, large, open"),
            "{e}"
        );
        let wide = format!("{}\n", "#".repeat(MAX_MAZE_SIDE + 1));
        let e = Maze::parse("m", &format!("###\n#.#\n{wide}"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("line 3, column 33") && e.contains("limit of 32"),
            "{e}"
        );
        let tall = "#.#\n".repeat(MAX_MAZE_SIDE + 1);
        let e = Maze::parse("m", &tall).unwrap_err().to_string();
        assert!(e.contains("line 33") && e.contains("rows"), "{e}");
    }

    #[test]
    fn map_files_are_named_in_errors_and_identified_by_content() {
        let dir = std::env::temp_dir().join(format!("gdgr-maze-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let write = |name: &str, text: &str| {
            let p = dir.join(name);
            std::fs::write(&p, text).unwrap();
            p
        };
        let a = write("a.txt", "#####\n#...#\n#####\n");
        let b = write("b.txt", "#####\n#...#\n#####\n");
        let edited = write("c.txt", "#####\n#..##\n#####\n");
        let (ma, mb) = (Maze::from_file(&a).unwrap(), Maze::from_file(&b).unwrap());
        assert_eq!(ma.name(), "a");
        assert_eq!(
            ma.fingerprint(),
            mb.fingerprint(),
            "same cells under another name"
        );
        assert_ne!(
            ma.fingerprint(),
            Maze::from_file(&edited).unwrap().fingerprint()
        );
        // the domain's identity: the dynamics hash of the cells and the settings
        let env = crate::EnvConfig::default();
        assert_eq!(
            crate::dynamics_hash(&ma, &env),
            crate::dynamics_hash(&mb, &env)
        );
        assert_ne!(
            crate::dynamics_hash(&ma, &env),
            crate::dynamics_hash(&Maze::from_file(&edited).unwrap(), &env)
        );
        let bad = write("bad.txt", "#####\n#.x.#\n#####\n");
        let e = Maze::from_file(&bad).unwrap_err().to_string();
        assert!(
            e.contains(&format!("file {}", bad.display())) && e.contains("line 2, column 3"),
            "{e}"
        );
        let ragged = write("ragged.txt", "#####\n#..#\n#####\n");
        let e = Maze::from_file(&ragged).unwrap_err().to_string();
        assert!(
            e.contains("ragged.txt: line 2, column 5") && e.contains("rectangular"),
            "{e}"
        );
        let walls = write("walls.txt", "###\n###\n");
        let e = Maze::from_file(&walls).unwrap_err().to_string();
        assert!(e.contains("walls.txt") && e.contains("no free cell"), "{e}");
        // relative to the naming file's folder first
        let m = Maze::load_relative("a.txt", Some(&dir)).unwrap();
        assert_eq!(m.fingerprint(), ma.fingerprint());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn builtins_and_aliases() {
        for n in builtin_names() {
            let m = Maze::builtin(n).unwrap();
            assert!(!m.free_cells().is_empty(), "{n}");
        }
        assert_eq!(
            Maze::builtin("open").unwrap(),
            Maze::builtin("empty").unwrap()
        );
        let large = Maze::builtin("large").unwrap();
        assert_eq!((large.width(), large.height()), (12, 9));
        let e = Maze::builtin("warehouse").unwrap_err().to_string();
        assert!(
            e.contains("\"warehouse\"") && e.contains("four_rooms"),
            "{e}"
        );
    }

    #[test]
    fn points_are_checked() {
        let m = Maze::builtin("four_rooms").unwrap();
        assert!(m.check_free("goal", [-4.0, 4.0], 0.0).is_ok());
        let e = m
            .check_free("goal", [0.0, 4.0], 0.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("inside a wall"), "{e}");
        let e = m
            .check_free("goal", [9.0, 0.0], 0.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("outside"), "{e}");
        assert!(m.check_free("start", [f32::NAN, 0.0], 0.0).is_err());
        assert!(m.check_free("start", [-4.45, 4.0], 0.1).is_err());
    }

    #[test]
    fn ascii_round_trips() {
        let m = Maze::builtin("obstacles").unwrap();
        let back = Maze::parse("obstacles", &m.to_ascii()).unwrap();
        assert_eq!(m, back);
        assert_eq!(m.fingerprint(), back.fingerprint());
        assert_ne!(
            m.fingerprint(),
            Maze::builtin("empty").unwrap().fingerprint()
        );
    }
}

#[cfg(test)]
mod generator_tests {
    use super::*;

    #[test]
    fn generated_mazes_are_connected_within_limits_and_deterministic() {
        let spec = MazeGenSpec::default();
        let mut shares = Vec::new();
        for seed in 0..200 {
            let m = generate(&spec, seed).unwrap();
            assert!(
                (8..=12).contains(&m.width()),
                "seed {seed}: width {}",
                m.width()
            );
            assert!(
                (8..=12).contains(&m.height()),
                "seed {seed}: height {}",
                m.height()
            );
            assert!(m.is_connected(), "seed {seed}:\n{}", m.to_ascii());
            // the border is wall all round
            for x in 0..m.width() {
                assert!(m.is_wall(Cell::new(x, 0)) && m.is_wall(Cell::new(x, m.height() - 1)));
            }
            for y in 0..m.height() {
                assert!(m.is_wall(Cell::new(0, y)) && m.is_wall(Cell::new(m.width() - 1, y)));
            }
            // the same seed is the same maze; it parses back as itself
            assert_eq!(generate(&spec, seed).unwrap(), m);
            assert_eq!(Maze::parse(m.name(), &m.to_ascii()).unwrap(), m);
            let interior = (m.width() - 2) * (m.height() - 2);
            let walls = interior - m.free_cells().len();
            shares.push(walls as f32 / interior as f32);
        }
        // walls really are placed: the mean share is near the middle of [0.15, 0.35]
        let mean = shares.iter().sum::<f32>() / shares.len() as f32;
        assert!((0.15..=0.36).contains(&mean), "mean wall share {mean}");
        assert_ne!(generate(&spec, 1).unwrap(), generate(&spec, 2).unwrap());
    }

    #[test]
    fn generator_settings_are_checked() {
        let bad = |f: fn(&mut MazeGenSpec)| {
            let mut s = MazeGenSpec::default();
            f(&mut s);
            generate(&s, 1).unwrap_err().to_string()
        };
        assert!(bad(|s| s.width = [2, 8]).contains("width"));
        assert!(bad(|s| s.height = [8, 33]).contains("height"));
        assert!(bad(|s| s.density = [0.5, 0.7]).contains("density"));
        assert!(bad(|s| s.max_segment = 0).contains("max_segment"));
        // the largest maze is allowed and connected
        let big = MazeGenSpec {
            width: [32, 32],
            height: [32, 32],
            density: [0.6, 0.6],
            max_segment: 8,
        };
        let m = generate(&big, 7).unwrap();
        assert_eq!((m.width(), m.height()), (32, 32));
        assert!(m.is_connected());
    }
}
