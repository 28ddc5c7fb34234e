//! The policy input: what the networks see of (observation, goal), in one place.
//!
//! Two encoders, chosen by the learner setting `input` ([`InputKind`]):
//!
//! * **global** ([`InputScaling`], the shipped policies'): position, velocity, goal (and the goal
//!   offset) scaled by the map's half size. It knows one floor plan: its positions mean
//!   something only in the maze it was trained in.
//! * **local** ([`LocalEncoder`]): features that mean the same in every maze, computed from the
//!   maze plus (observation, goal): the velocity, the goal offset (clipped), the ball's offset in
//!   its cell, an occupancy patch of the `(2r+1)^2` cells around the ball, and a planner feature:
//!   the offsets of the next `local_waypoints` cells on a shortest grid path from the ball's cell
//!   to the goal's cell (8-connected, no corner cutting, precomputed for every pair of cells of
//!   the maze when the encoder is built) and that path's length. A purely local view cannot find
//!   its way around a long wall; the waypoints can.
//!
//! An [`Encoder`] is always bound to a maze (a local one holds the maze's tables), and every
//! path that turns (observation, goal) into network input goes through [`Encoder::write`]: HER
//! batches, the trainer's and the rollout worker's exploration, the batched [`crate::Policy`]
//! inference and the recognizer's host forward pass. A policy is rebuilt with the encoder of its
//! configuration ([`Encoder::for_config`]) for the maze it acts in ([`crate::Policy::for_maze`]);
//! the encoder's kind and parameters are part of the configuration recorded in `policy.json` and
//! of the actor layout id ([`Encoder::layout_descriptor`]).

use std::collections::BinaryHeap;
use std::sync::Arc;

use gdgr_core::Maze;
use gdgr_core::consts::{CELL_SIZE, GOAL_DIM, OBS_DIM, VELOCITY_LIMIT};
use serde::{Deserialize, Serialize};

use crate::config::LearnerConfig;
pub use crate::nets::InputScaling;

/// Which policy input a learner configuration uses (`input` in `config/learner.toml`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputKind {
    /// Position, velocity and goal scaled by the map's half size: one maze only.
    #[default]
    Global,
    /// Maze-agnostic features: velocity, goal offset, wall patch, path waypoints.
    Local,
}

impl InputKind {
    pub fn name(self) -> &'static str {
        match self {
            Self::Global => "global",
            Self::Local => "local",
        }
    }
}

/// Version of the local feature set: bumped whenever [`LocalEncoder::write`] changes, so a policy
/// trained on another feature set has another layout id and is refused, never misread.
pub const LOCAL_FEATURES_VERSION: u32 = 1;

/// The goal offset is divided by this, metres, then clipped to +-[`GOAL_OFFSET_CLIP`].
pub const GOAL_OFFSET_SCALE: f32 = 4.0;
/// Clip of the scaled goal offset (a far goal reads as "far that way"; the waypoints guide).
pub const GOAL_OFFSET_CLIP: f32 = 2.0;
/// Path lengths (cells) are read as `ln(1 + d) / ln(1 + PATH_LENGTH_SCALE)`.
pub const PATH_LENGTH_SCALE: f32 = 32.0;
/// The path-length feature of a goal the ball cannot reach.
const UNREACHABLE_FEATURE: f32 = 1.5;
/// Waypoint offsets are clipped to this many cells (they are at most about two cells away).
const WAYPOINT_CLIP: f32 = 4.0;

/// The parameters of the local input (recorded in the configuration).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct LocalSpec {
    /// Radius of the occupancy patch, cells: the patch is `(2r+1)^2` cells centred on the ball's.
    pub patch_radius: usize,
    /// Cells of the shortest path ahead whose offsets are inputs (0: no planner feature).
    pub waypoints: usize,
}

impl LocalSpec {
    /// Width of the local input.
    pub fn input_dim(&self) -> usize {
        let side = 2 * self.patch_radius + 1;
        // velocity, goal offset, in-cell offset, waypoints, path length, patch
        2 + GOAL_DIM + 2 + 2 * self.waypoints + 1 + side * side
    }
}

/// Grid step costs of the shortest paths: orthogonal and diagonal, in tenths of a cell.
const STEP_COST: [u32; 2] = [10, 14];
/// No path.
const NO_PATH: u16 = u16::MAX;

/// The local input for one maze, with the maze's all-pairs shortest-path tables.
pub struct LocalEncoder {
    spec: LocalSpec,
    maze: Maze,
    width: usize,
    height: usize,
    /// Row-major, `walls[y * width + x]`.
    walls: Vec<bool>,
    /// For every cell, the free cell it stands for (itself when free, else the nearest free one).
    snap: Vec<u16>,
    /// `next[goal * n + cell]`: the cell after `cell` on a shortest path to `goal`
    /// (`goal` itself at the goal, [`NO_PATH`] when unreachable).
    next: Vec<u16>,
    /// `dist[goal * n + cell]`: that path's length in tenths of a cell ([`NO_PATH`] unreachable).
    dist: Vec<u16>,
}

impl std::fmt::Debug for LocalEncoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LocalEncoder")
            .field("spec", &self.spec)
            .field("maze", &self.maze.name())
            .field("width", &self.width)
            .field("height", &self.height)
            .finish()
    }
}

/// The 8 neighbour steps (dx, dy): orthogonal first, then diagonal.
const NEIGHBOURS: [(i64, i64); 8] = [
    (0, -1),
    (0, 1),
    (-1, 0),
    (1, 0),
    (-1, -1),
    (1, -1),
    (-1, 1),
    (1, 1),
];

impl LocalEncoder {
    /// Builds the encoder and the maze's path tables (about 0.1 s for a 32 x 32 maze).
    pub fn new(spec: LocalSpec, maze: &Maze) -> Self {
        let (width, height) = (maze.width(), maze.height());
        let n = width * height;
        let walls: Vec<bool> = (0..n)
            .map(|i| maze.is_wall(gdgr_core::Cell::new(i % width, i / width)))
            .collect();
        let mut e = Self {
            spec,
            maze: maze.clone(),
            width,
            height,
            snap: vec![0; n],
            next: vec![NO_PATH; n * n],
            dist: vec![NO_PATH; n * n],
            walls,
        };
        e.build_snap();
        for g in 0..n {
            if !e.walls[g] {
                e.paths_to(g);
            }
        }
        e
    }

    /// The maze this encoder reads.
    pub fn maze(&self) -> &Maze {
        &self.maze
    }

    pub fn spec(&self) -> LocalSpec {
        self.spec
    }

    fn free(&self, x: i64, y: i64) -> bool {
        x >= 0
            && y >= 0
            && (x as usize) < self.width
            && (y as usize) < self.height
            && !self.walls[y as usize * self.width + x as usize]
    }

    /// The neighbours reachable in one step from cell `c` (a diagonal only when both cells it
    /// passes beside are free: no corner cutting), with the step's cost.
    fn steps(&self, c: usize) -> impl Iterator<Item = (usize, u32)> + '_ {
        let (x, y) = ((c % self.width) as i64, (c / self.width) as i64);
        NEIGHBOURS.iter().filter_map(move |&(dx, dy)| {
            let (nx, ny) = (x + dx, y + dy);
            let diagonal = dx != 0 && dy != 0;
            let ok =
                self.free(nx, ny) && (!diagonal || (self.free(x + dx, y) && self.free(x, y + dy)));
            ok.then(|| {
                (
                    ny as usize * self.width + nx as usize,
                    STEP_COST[diagonal as usize],
                )
            })
        })
    }

    /// For every wall cell, the nearest free cell (breadth first over the grid, 4-connected).
    fn build_snap(&mut self) {
        let n = self.width * self.height;
        let mut seen: Vec<bool> = self.walls.iter().map(|w| !w).collect();
        let mut queue: std::collections::VecDeque<usize> = (0..n).filter(|&c| seen[c]).collect();
        for &c in &queue {
            self.snap[c] = c as u16;
        }
        while let Some(c) = queue.pop_front() {
            let (x, y) = ((c % self.width) as i64, (c / self.width) as i64);
            for (dx, dy) in &NEIGHBOURS[..4] {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx as usize >= self.width || ny as usize >= self.height {
                    continue;
                }
                let nc = ny as usize * self.width + nx as usize;
                if !seen[nc] {
                    seen[nc] = true;
                    self.snap[nc] = self.snap[c];
                    queue.push_back(nc);
                }
            }
        }
    }

    /// Dijkstra from free cell `g` (the graph is symmetric: distances to `g`), then every
    /// cell's next step towards `g` (the first neighbour, in [`NEIGHBOURS`] order, on a shortest
    /// path).
    fn paths_to(&mut self, g: usize) {
        let n = self.width * self.height;
        let mut dist = vec![u32::MAX; n];
        let mut heap = BinaryHeap::new();
        dist[g] = 0;
        heap.push(std::cmp::Reverse((0u32, g)));
        while let Some(std::cmp::Reverse((d, c))) = heap.pop() {
            if d > dist[c] {
                continue;
            }
            for (nc, cost) in self.steps(c) {
                let nd = d + cost;
                if nd < dist[nc] {
                    dist[nc] = nd;
                    heap.push(std::cmp::Reverse((nd, nc)));
                }
            }
        }
        let row = g * n;
        for c in 0..n {
            if self.walls[c] || dist[c] == u32::MAX {
                continue;
            }
            self.dist[row + c] = dist[c].min(u32::from(NO_PATH) - 1) as u16;
            self.next[row + c] = if c == g {
                g as u16
            } else {
                self.steps(c)
                    .find(|&(nc, cost)| dist[nc] != u32::MAX && dist[nc] + cost == dist[c])
                    .map_or(NO_PATH, |(nc, _)| nc as u16)
            };
        }
    }

    /// The cell (column, row) of a world point, clamped into the map.
    fn raw_cell(&self, p: [f32; 2]) -> (i64, i64) {
        let fx = (p[0] + self.width as f32 * CELL_SIZE / 2.0) / CELL_SIZE;
        let fy = (self.height as f32 * CELL_SIZE / 2.0 - p[1]) / CELL_SIZE;
        let clamp = |v: f32, hi: usize| {
            if v.is_finite() {
                (v.floor() as i64).clamp(0, hi as i64 - 1)
            } else {
                0
            }
        };
        (clamp(fx, self.width), clamp(fy, self.height))
    }

    /// The free cell a world point stands for.
    fn free_cell(&self, p: [f32; 2]) -> usize {
        let (x, y) = self.raw_cell(p);
        self.snap[y as usize * self.width + x as usize] as usize
    }

    fn center(&self, c: usize) -> [f32; 2] {
        self.maze
            .cell_center_of((c % self.width) as i64, (c / self.width) as i64)
    }

    /// The next `k` cells on the shortest path from the cell of `p` to the cell of `goal`, and
    /// the path's length in cells (`None`: unreachable). A waypoint in the goal's cell is the
    /// goal itself.
    pub fn waypoints(&self, p: [f32; 2], goal: [f32; 2], k: usize) -> (Vec<[f32; 2]>, Option<f32>) {
        let n = self.width * self.height;
        let (s, g) = (self.free_cell(p), self.free_cell(goal));
        let d = self.dist[g * n + s];
        let length = (d != NO_PATH).then(|| f32::from(d) / 10.0);
        let mut out = Vec::with_capacity(k);
        let mut cur = s;
        for _ in 0..k {
            if cur == g || length.is_none() {
                out.push(goal);
                continue;
            }
            let nx = self.next[g * n + cur];
            if nx == NO_PATH {
                out.push(goal);
                continue;
            }
            cur = nx as usize;
            out.push(if cur == g { goal } else { self.center(cur) });
        }
        (out, length)
    }

    /// Writes the local features of (observation, goal) into `out` (length
    /// [`LocalSpec::input_dim`]).
    pub fn write(&self, obs: &[f32; OBS_DIM], goal: &[f32; GOAL_DIM], out: &mut [f32]) {
        let p = [obs[0], obs[1]];
        let v = 1.0 / VELOCITY_LIMIT;
        let c = 1.0 / CELL_SIZE;
        out[0] = obs[2] * v;
        out[1] = obs[3] * v;
        let clip = |x: f32, m: f32| x.clamp(-m, m);
        out[2] = clip((goal[0] - p[0]) / GOAL_OFFSET_SCALE, GOAL_OFFSET_CLIP);
        out[3] = clip((goal[1] - p[1]) / GOAL_OFFSET_SCALE, GOAL_OFFSET_CLIP);
        let (cx, cy) = self.raw_cell(p);
        let centre = self.maze.cell_center_of(cx, cy);
        out[4] = clip((p[0] - centre[0]) * c, 1.0);
        out[5] = clip((p[1] - centre[1]) * c, 1.0);
        let mut i = 6;
        let n = self.width * self.height;
        let (s, g) = (self.free_cell(p), self.free_cell(*goal));
        let d = self.dist[g * n + s];
        let mut cur = s;
        for _ in 0..self.spec.waypoints {
            let wp = if cur == g || d == NO_PATH {
                *goal
            } else {
                match self.next[g * n + cur] {
                    NO_PATH => *goal,
                    nx => {
                        cur = nx as usize;
                        if cur == g { *goal } else { self.center(cur) }
                    }
                }
            };
            out[i] = clip((wp[0] - p[0]) * c, WAYPOINT_CLIP);
            out[i + 1] = clip((wp[1] - p[1]) * c, WAYPOINT_CLIP);
            i += 2;
        }
        out[i] = if d == NO_PATH {
            UNREACHABLE_FEATURE
        } else {
            (1.0 + f32::from(d) / 10.0).ln() / (1.0 + PATH_LENGTH_SCALE).ln()
        };
        i += 1;
        let r = self.spec.patch_radius as i64;
        for dy in -r..=r {
            for dx in -r..=r {
                out[i] = if self.free(cx + dx, cy + dy) {
                    0.0
                } else {
                    1.0
                };
                i += 1;
            }
        }
        debug_assert_eq!(i, self.spec.input_dim());
    }
}

/// The policy input of one policy in one maze.
#[derive(Debug, Clone)]
pub enum Encoder {
    /// Today's scaled positions (the shipped policies).
    Global(InputScaling),
    /// Maze-agnostic features, bound to a maze.
    Local(Arc<LocalEncoder>),
}

impl From<InputScaling> for Encoder {
    fn from(s: InputScaling) -> Self {
        Self::Global(s)
    }
}

impl Encoder {
    /// The encoder of a learner configuration in `maze`: global scaled by the maze's half size
    /// (with `relative_goal_input`), or local with the configuration's patch and waypoints.
    pub fn for_config(cfg: &LearnerConfig, maze: &Maze) -> Self {
        match cfg.input {
            InputKind::Global => {
                Self::Global(InputScaling::for_maze(maze, cfg.relative_goal_input))
            }
            InputKind::Local => Self::Local(Arc::new(LocalEncoder::new(cfg.local_spec(), maze))),
        }
    }

    /// The same encoder for another maze: a global one is unchanged (its network reads positions
    /// as it learned to), a local one reads `maze`'s walls and paths (rebuilt unless it already
    /// reads that grid).
    pub fn for_maze(&self, maze: &Maze) -> Self {
        match self {
            Self::Global(s) => Self::Global(*s),
            Self::Local(l) if l.maze.to_ascii() == maze.to_ascii() => Self::Local(l.clone()),
            Self::Local(l) => Self::Local(Arc::new(LocalEncoder::new(l.spec, maze))),
        }
    }

    pub fn kind(&self) -> InputKind {
        match self {
            Self::Global(_) => InputKind::Global,
            Self::Local(_) => InputKind::Local,
        }
    }

    /// The global scaling, if this is the global encoder.
    pub fn scaling(&self) -> Option<&InputScaling> {
        match self {
            Self::Global(s) => Some(s),
            Self::Local(_) => None,
        }
    }

    /// Width of the network input.
    pub fn input_dim(&self) -> usize {
        match self {
            Self::Global(s) => s.input_dim(),
            Self::Local(l) => l.spec.input_dim(),
        }
    }

    /// Writes the features of (observation, goal) into `out` (length [`Encoder::input_dim`]).
    #[inline]
    pub fn write(&self, obs: &[f32; OBS_DIM], goal: &[f32; GOAL_DIM], out: &mut [f32]) {
        match self {
            Self::Global(s) => s.write(obs, goal, out),
            Self::Local(l) => l.write(obs, goal, out),
        }
    }

    /// What the actor layout id hashes of the input: the global scaling's exact values (as
    /// before the local input existed, so the ids of global actors are unchanged), or the local
    /// feature set's version and parameters (never the maze: a local actor acts in any maze).
    pub fn layout_descriptor(&self) -> String {
        match self {
            Self::Global(s) => format!(
                "pos_scale={:08x} vel_scale={:08x} relative_goal={}",
                s.position_scale.to_bits(),
                s.velocity_scale.to_bits(),
                s.relative_goal
            ),
            Self::Local(l) => format!(
                "input=local.v{LOCAL_FEATURES_VERSION} patch_radius={} waypoints={}",
                l.spec.patch_radius, l.spec.waypoints
            ),
        }
    }
}
