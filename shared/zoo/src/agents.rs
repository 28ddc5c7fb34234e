//! Observed agents that are not our policy, each unlike our PD expert (`gdgr_sim::expert`: 4-connected
//! BFS distances, line-of-sight shortcut, saturating PD) in route choice and controller:
//!
//! - [`WaypointAgent`] ("waypoint"): A* costs over 8-connected cells (a diagonal only between two
//!   free side cells), equal-cost routes broken at random per episode, pure pursuit of a point
//!   [`WaypointParams::lookahead`] ahead on the cell-centre polyline, a speed profile (cruise speed
//!   drawn per episode, slowing near the goal), velocity P control `a = clip(k (v_des - v))`;
//!   The same agent with [`WaypointParams::errand_probability`] [`ERRAND_PROBABILITY`] is the
//!   "errand" style: half its episodes first drive to a random cell at least 2 m from the start
//!   and the goal (a wrong room first, a stop on the way), with the same planner and controller;
//! - [`DetourAgent`] ("detour"): suboptimal: often drives through a random far-off cell first,
//!   hesitates (stops for a while) at random moments, PD on the next 4-connected BFS cell centre
//!   without shortcuts, `a = clip(kp (wp - p) - kd v)`;
//! - [`PolicyAgent`]: another trained goal-conditioned policy, sampling stochastically.
//!
//! Each has `act(obs) -> action` and is run through [`gdgr_recognize::trace::run_trace`]. Action
//! noise is i.i.d. Gaussian per component, added to the controller's action, then clipped to
//! [-1, 1]. Everything is seeded (ChaCha8).

use std::cmp::Reverse;
use std::collections::{BinaryHeap, VecDeque};
use std::path::Path;

use gdgr_core::consts::ACTION_LIMIT;
use gdgr_core::{Cell, Maze};
use gdgr_learn::{Policy, PolicyMeta};
use gdgr_recognize::trace::{Trace, run_trace};
use rand::seq::IndexedRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::error::{Result, ZooError};

/// Episode limit of every zoo trace.
pub const MAX_STEPS: u32 = 1000;

/// Cost of a straight move between cells (A* units).
const STRAIGHT: u32 = 1000;
/// Cost of a diagonal move (sqrt 2).
const DIAGONAL: u32 = 1414;

fn check_noise(noise: f32) -> Result<Option<Normal<f32>>> {
    if !(noise.is_finite() && noise >= 0.0) {
        return Err(ZooError::Invalid {
            what: "noise",
            reason: format!("must be a finite number >= 0, got {noise}"),
        });
    }
    if noise == 0.0 {
        return Ok(None);
    }
    Normal::new(0.0, noise)
        .map(Some)
        .map_err(|e| ZooError::Invalid {
            what: "noise",
            reason: e.to_string(),
        })
}

fn check_positive(what: &'static str, v: f32) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ZooError::Invalid {
            what,
            reason: format!("must be a finite number > 0, got {v}"),
        })
    }
}

fn check_goal(maze: &Maze, goal: [f32; 2]) -> Result<Cell> {
    maze.check_free("goal", goal, 0.0)
        .map_err(|e| ZooError::Invalid {
            what: "goal",
            reason: e.to_string(),
        })?;
    maze.world_to_cell(goal).ok_or_else(|| ZooError::Invalid {
        what: "goal",
        reason: "outside the map".into(),
    })
}

/// `a` plus N(0, noise^2) per component, clipped to the action bounds.
fn noisy(a: [f32; 2], noise: Option<Normal<f32>>, rng: &mut ChaCha8Rng) -> [f32; 2] {
    let mut out = a;
    for v in &mut out {
        if let Some(n) = noise {
            *v += n.sample(rng);
        }
        *v = v.clamp(-ACTION_LIMIT, ACTION_LIMIT);
    }
    out
}

fn clip2(a: [f32; 2]) -> [f32; 2] {
    [
        a[0].clamp(-ACTION_LIMIT, ACTION_LIMIT),
        a[1].clamp(-ACTION_LIMIT, ACTION_LIMIT),
    ]
}

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

fn index(maze: &Maze, c: Cell) -> usize {
    c.y * maze.width() + c.x
}

fn offset(c: Cell, dx: isize, dy: isize) -> Option<Cell> {
    Some(Cell::new(
        c.x.checked_add_signed(dx)?,
        c.y.checked_add_signed(dy)?,
    ))
}

fn free(maze: &Maze, c: Option<Cell>) -> Option<Cell> {
    c.filter(|c| !maze.is_wall(*c))
}

/// The free 4-neighbours of `c`.
fn neighbours4(maze: &Maze, c: Cell) -> Vec<Cell> {
    [(1, 0), (-1, 0), (0, 1), (0, -1)]
        .into_iter()
        .filter_map(|(dx, dy)| free(maze, offset(c, dx, dy)))
        .collect()
}

/// The free 8-neighbours of `c` with their move costs; a diagonal move only when both side cells
/// are free (the ball never cuts a wall corner).
fn neighbours8(maze: &Maze, c: Cell) -> Vec<(Cell, u32)> {
    let mut out = Vec::with_capacity(8);
    for dy in -1isize..=1 {
        for dx in -1isize..=1 {
            if dx == 0 && dy == 0 {
                continue;
            }
            let Some(n) = free(maze, offset(c, dx, dy)) else {
                continue;
            };
            if dx != 0 && dy != 0 {
                let sides = free(maze, offset(c, dx, 0)).is_some()
                    && free(maze, offset(c, 0, dy)).is_some();
                if sides {
                    out.push((n, DIAGONAL));
                }
            } else {
                out.push((n, STRAIGHT));
            }
        }
    }
    out
}

/// 4-connected breadth-first cell distances from `from`, `u32::MAX` where unreachable.
fn bfs(maze: &Maze, from: Cell) -> Vec<u32> {
    let mut d = vec![u32::MAX; maze.width() * maze.height()];
    if maze.is_wall(from) {
        return d;
    }
    d[index(maze, from)] = 0;
    let mut queue = VecDeque::from([from]);
    while let Some(c) = queue.pop_front() {
        let dc = d[index(maze, c)];
        for n in neighbours4(maze, c) {
            let k = index(maze, n);
            if d[k] == u32::MAX {
                d[k] = dc + 1;
                queue.push_back(n);
            }
        }
    }
    d
}

/// A shortest 4-connected path `from ..= to` (the first neighbour, in E W S N order, that is
/// one step closer), `None` if unreachable.
fn bfs_path(maze: &Maze, from: Cell, to: Cell) -> Option<Vec<Cell>> {
    let d = bfs(maze, to);
    if d.get(index(maze, from)).is_none_or(|v| *v == u32::MAX) {
        return None;
    }
    let mut path = vec![from];
    let mut c = from;
    while c != to {
        let dc = d[index(maze, c)];
        c = neighbours4(maze, c)
            .into_iter()
            .find(|n| d[index(maze, *n)].checked_add(1) == Some(dc))?;
        path.push(c);
    }
    Some(path)
}

/// Dijkstra costs to `goal` over 8-connected cells, `u32::MAX` where unreachable.
fn costs_to(maze: &Maze, goal: Cell) -> Vec<u32> {
    let mut d = vec![u32::MAX; maze.width() * maze.height()];
    d[index(maze, goal)] = 0;
    let mut heap = BinaryHeap::from([Reverse((0u32, goal.y, goal.x))]);
    while let Some(Reverse((dc, y, x))) = heap.pop() {
        let c = Cell::new(x, y);
        if dc > d[index(maze, c)] {
            continue;
        }
        for (n, w) in neighbours8(maze, c) {
            let k = index(maze, n);
            if dc + w < d[k] {
                d[k] = dc + w;
                heap.push(Reverse((dc + w, n.y, n.x)));
            }
        }
    }
    d
}

/// The free cell containing `p`, or (pushed into a wall, off the map) the free cell whose centre
/// is nearest.
fn locate(maze: &Maze, p: [f32; 2]) -> Option<Cell> {
    if let Some(c) = maze.world_to_cell(p)
        && !maze.is_wall(c)
    {
        return Some(c);
    }
    maze.free_cells()
        .into_iter()
        .min_by(|a, b| dist(maze.cell_center(*a), p).total_cmp(&dist(maze.cell_center(*b), p)))
}

/// Settings of [`WaypointAgent`]. Defaults reach every goal of the built-in maps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaypointParams {
    /// Standard deviation of the Gaussian action noise.
    pub noise: f32,
    /// The cruise speed is drawn per episode from U(cruise_min, cruise_max), m/s.
    pub cruise_min: f32,
    pub cruise_max: f32,
    /// Pure-pursuit lookahead along the path, metres.
    pub lookahead: f32,
    /// Within this remaining path length of the goal the speed falls linearly, metres.
    pub slow_radius: f32,
    /// ... down to this fraction of the cruise speed.
    pub min_speed_fraction: f32,
    /// Velocity gain k of `a = clip(k (v_des - v))`, action per m/s.
    pub gain: f32,
    /// Farther than this from the path the agent replans from where it is, metres.
    pub replan_distance: f32,
    /// Probability per episode of running an errand first: driving to a random free cell's
    /// centre at least [`WaypointParams::errand_min_distance`] from both the start and the goal
    /// (a wrong room, a stop on the way), then to the goal. 0: never ("waypoint"); the
    /// "errand" style sets [`ERRAND_PROBABILITY`].
    pub errand_probability: f64,
    /// Straight-line distance of the errand cell's centre from the start and from the goal,
    /// metres, at least.
    pub errand_min_distance: f32,
    /// The errand is done within this distance of its cell's centre, metres.
    pub errand_radius: f32,
    /// ... and the whole route through the errand cell is at most this many cells long (8-connected
    /// A* cost, a diagonal counting sqrt 2), so the episode still fits the step limit.
    pub errand_max_cells: u32,
}

/// [`WaypointParams::errand_probability`] of the "errand" style.
pub const ERRAND_PROBABILITY: f64 = 0.5;

impl Default for WaypointParams {
    fn default() -> Self {
        Self {
            noise: 0.0,
            cruise_min: 1.6,
            cruise_max: 2.4,
            lookahead: 0.6,
            slow_radius: 1.0,
            min_speed_fraction: 0.3,
            gain: 1.6,
            replan_distance: 0.6,
            errand_probability: 0.0,
            errand_min_distance: 2.0,
            errand_radius: 0.4,
            errand_max_cells: 14,
        }
    }
}

/// A planner-driven agent: 8-connected A* routes with random tie-breaks, pure pursuit, velocity
/// P control. See the module doc.
#[derive(Debug, Clone)]
pub struct WaypointAgent {
    maze: Maze,
    goal: [f32; 2],
    params: WaypointParams,
    costs: Vec<u32>,
    rng: ChaCha8Rng,
    noise: Option<Normal<f32>>,
    cruise: f32,
    /// The polyline followed: the position it was planned from, cell centres, the goal.
    path: Vec<[f32; 2]>,
    /// Arc length at each vertex of `path`.
    arc: Vec<f32>,
    /// The segment the agent is on.
    seg: usize,
    /// The errand's point while it is not done, and the costs to its cell.
    errand: Option<([f32; 2], Vec<u32>)>,
    started: bool,
}

impl WaypointAgent {
    /// An agent for `goal` (world metres, in a free cell). `seed` drives the cruise speed, the
    /// route's tie-breaks and the action noise.
    pub fn new(maze: &Maze, goal: [f32; 2], params: WaypointParams, seed: u64) -> Result<Self> {
        let goal_cell = check_goal(maze, goal)?;
        let noise = check_noise(params.noise)?;
        for (what, v) in [
            ("cruise_min", params.cruise_min),
            ("lookahead", params.lookahead),
            ("slow_radius", params.slow_radius),
            ("min_speed_fraction", params.min_speed_fraction),
            ("gain", params.gain),
            ("replan_distance", params.replan_distance),
        ] {
            check_positive(what, v)?;
        }
        if !(0.0..=1.0).contains(&params.errand_probability) {
            return Err(ZooError::Invalid {
                what: "errand_probability",
                reason: format!(
                    "must be a probability in [0, 1], got {}",
                    params.errand_probability
                ),
            });
        }
        check_positive("errand_radius", params.errand_radius)?;
        if !(params.errand_min_distance.is_finite() && params.errand_min_distance >= 0.0) {
            return Err(ZooError::Invalid {
                what: "errand_min_distance",
                reason: format!(
                    "must be a finite number >= 0, got {}",
                    params.errand_min_distance
                ),
            });
        }
        if !(params.cruise_max.is_finite() && params.cruise_max >= params.cruise_min) {
            return Err(ZooError::Invalid {
                what: "cruise_max",
                reason: format!(
                    "must be finite and >= cruise_min {}, got {}",
                    params.cruise_min, params.cruise_max
                ),
            });
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7761_7970_6f69_6e74);
        let cruise = if params.cruise_max > params.cruise_min {
            rng.random_range(params.cruise_min..params.cruise_max)
        } else {
            params.cruise_min
        };
        Ok(Self {
            maze: maze.clone(),
            goal,
            params,
            costs: costs_to(maze, goal_cell),
            rng,
            noise,
            cruise,
            path: Vec::new(),
            arc: Vec::new(),
            seg: 0,
            errand: None,
            started: false,
        })
    }

    /// [`WaypointAgent::new`] with default settings and action noise `noise`.
    pub fn with_noise(maze: &Maze, goal: [f32; 2], noise: f32, seed: u64) -> Result<Self> {
        Self::new(
            maze,
            goal,
            WaypointParams {
                noise,
                ..Default::default()
            },
            seed,
        )
    }

    /// The errand's point, while the errand is not done (decided at the first action).
    pub fn errand(&self) -> Option<[f32; 2]> {
        self.errand.as_ref().map(|(p, _)| *p)
    }

    fn choose_errand(&mut self, p: [f32; 2]) {
        if !self.rng.random_bool(self.params.errand_probability) {
            return;
        }
        let Some(start) = locate(&self.maze, p) else {
            return;
        };
        // 8-connected costs are symmetric: from the start to c is from c to the start.
        let from_start = costs_to(&self.maze, start);
        let far = self.params.errand_min_distance;
        let max = u64::from(self.params.errand_max_cells) * u64::from(STRAIGHT);
        let candidates: Vec<Cell> = self
            .maze
            .free_cells()
            .into_iter()
            .filter(|c| {
                let q = self.maze.cell_center(*c);
                let (a, b) = (
                    from_start[index(&self.maze, *c)],
                    self.costs[index(&self.maze, *c)],
                );
                dist(q, p) >= far
                    && dist(q, self.goal) >= far
                    && a != u32::MAX
                    && b != u32::MAX
                    && u64::from(a) + u64::from(b) <= max
            })
            .collect();
        if let Some(c) = candidates.choose(&mut self.rng) {
            self.errand = Some((self.maze.cell_center(*c), costs_to(&self.maze, *c)));
        }
    }

    /// This episode's cruise speed, m/s.
    pub fn cruise_speed(&self) -> f32 {
        self.cruise
    }

    /// The polyline being followed (empty before the first action).
    pub fn route(&self) -> &[[f32; 2]] {
        &self.path
    }

    /// The noisy action for observation `[x, y, vx, vy]`.
    pub fn act(&mut self, obs: [f32; 4]) -> [f32; 2] {
        let a = self.mean_action(obs);
        noisy(a, self.noise, &mut self.rng)
    }

    /// The noise-free action (advances the agent's progress along its route).
    pub fn mean_action(&mut self, obs: [f32; 4]) -> [f32; 2] {
        let p = [obs[0], obs[1]];
        let v = [obs[2], obs[3]];
        if !self.started {
            self.started = true;
            self.choose_errand(p);
        }
        if let Some((e, _)) = &self.errand
            && dist(*e, p) < self.params.errand_radius
        {
            self.errand = None;
            self.path.clear();
        }
        if self.path.is_empty() {
            self.plan(p);
        }
        let (mut s, off) = self.project(p);
        if off > self.params.replan_distance {
            self.plan(p);
            s = self.project(p).0;
        }
        let total = *self.arc.last().unwrap_or(&0.0);
        let target = self.point_at(s + self.params.lookahead);
        // Only the goal slows the agent down, not the errand's point.
        let remaining = if self.errand.is_some() {
            f32::INFINITY
        } else {
            (total - s).max(0.0)
        };
        let frac = (remaining / self.params.slow_radius).clamp(self.params.min_speed_fraction, 1.0);
        let speed = self.cruise * frac;
        let e = [target[0] - p[0], target[1] - p[1]];
        let d = (e[0] * e[0] + e[1] * e[1]).sqrt();
        let vd = if d > 1e-6 {
            [e[0] / d * speed, e[1] / d * speed]
        } else {
            [0.0, 0.0]
        };
        let k = self.params.gain;
        clip2([k * (vd[0] - v[0]), k * (vd[1] - v[1])])
    }

    /// Plans a route from `p` to the errand's point while it is not done, else to the goal: a
    /// random one among the cheapest 8-connected cell paths.
    fn plan(&mut self, p: [f32; 2]) {
        let (end, costs) = match &self.errand {
            Some((e, c)) => (*e, c),
            None => (self.goal, &self.costs),
        };
        let mut path = vec![p];
        if let Some(mut c) = locate(&self.maze, p) {
            let mut cells = Vec::new();
            while costs[index(&self.maze, c)] != 0 && costs[index(&self.maze, c)] != u32::MAX {
                let dc = costs[index(&self.maze, c)];
                let best: Vec<Cell> = neighbours8(&self.maze, c)
                    .into_iter()
                    .filter(|(n, w)| {
                        let dn = costs[index(&self.maze, *n)];
                        dn != u32::MAX && dn + w == dc
                    })
                    .map(|(n, _)| n)
                    .collect();
                let Some(n) = best.choose(&mut self.rng) else {
                    break;
                };
                c = *n;
                cells.push(c);
            }
            // The goal cell's centre is replaced by the goal itself.
            cells.pop();
            path.extend(cells.iter().map(|c| self.maze.cell_center(*c)));
        }
        path.push(end);
        let mut arc = vec![0.0];
        for w in path.windows(2) {
            arc.push(arc.last().copied().unwrap_or(0.0) + dist(w[0], w[1]));
        }
        self.path = path;
        self.arc = arc;
        self.seg = 0;
    }

    /// The nearest point of the next few segments: (arc length there, distance from `p`).
    fn project(&mut self, p: [f32; 2]) -> (f32, f32) {
        let n = self.path.len();
        if n < 2 {
            return (0.0, dist(p, self.goal));
        }
        let mut best = (f32::INFINITY, self.seg, 0.0);
        for i in self.seg..(self.seg + 3).min(n - 1) {
            let (a, b) = (self.path[i], self.path[i + 1]);
            let ab = [b[0] - a[0], b[1] - a[1]];
            let len2 = ab[0] * ab[0] + ab[1] * ab[1];
            let t = if len2 > 0.0 {
                (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let q = [a[0] + ab[0] * t, a[1] + ab[1] * t];
            let d = dist(p, q);
            if d < best.0 {
                best = (d, i, t);
            }
        }
        let (d, i, t) = best;
        self.seg = i;
        (self.arc[i] + t * (self.arc[i + 1] - self.arc[i]), d)
    }

    /// The point at arc length `s` (clamped to the route's end: the errand's point or the goal).
    fn point_at(&self, s: f32) -> [f32; 2] {
        let n = self.path.len();
        for i in self.seg..n.saturating_sub(1) {
            if s <= self.arc[i + 1] {
                let len = self.arc[i + 1] - self.arc[i];
                let t = if len > 0.0 {
                    ((s - self.arc[i]) / len).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                let (a, b) = (self.path[i], self.path[i + 1]);
                return [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t];
            }
        }
        self.path.last().copied().unwrap_or(self.goal)
    }
}

/// Settings of [`DetourAgent`]. Defaults reach every goal of the built-in maps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetourParams {
    /// Standard deviation of the Gaussian action noise.
    pub noise: f32,
    /// Probability per episode of driving through an intermediate cell first.
    pub detour_probability: f64,
    /// The intermediate cell lengthens the shortest route by at least this many cells.
    pub min_extra_cells: u32,
    /// ... but the whole route through it is at most this many cells (so the episode still fits
    /// the step limit); no detour when no cell qualifies.
    pub max_route_cells: u32,
    /// Probability per step of starting to hesitate.
    pub hesitate_probability: f64,
    /// A hesitation lasts U{min..=max} steps.
    pub hesitate_min: u32,
    pub hesitate_max: u32,
    /// Position gain: action per metre to the next waypoint.
    pub kp: f32,
    /// Velocity gain: action per m/s.
    pub kd: f32,
    /// While hesitating, `a = clip(-stop_gain v)`.
    pub stop_gain: f32,
    /// The next waypoint is taken within this distance of the current one, metres.
    pub advance_radius: f32,
}

impl Default for DetourParams {
    fn default() -> Self {
        Self {
            noise: 0.0,
            detour_probability: 0.6,
            min_extra_cells: 4,
            max_route_cells: 24,
            hesitate_probability: 0.01,
            hesitate_min: 10,
            hesitate_max: 40,
            kp: 3.0,
            kd: 0.6,
            stop_gain: 1.0,
            advance_radius: 0.3,
        }
    }
}

/// A suboptimal agent: a detour through a random far-off cell (sometimes), hesitations, PD on
/// 4-connected BFS cell centres. See the module doc.
#[derive(Debug, Clone)]
pub struct DetourAgent {
    maze: Maze,
    goal: [f32; 2],
    goal_cell: Cell,
    params: DetourParams,
    rng: ChaCha8Rng,
    noise: Option<Normal<f32>>,
    /// Cells still to visit: the intermediate cell (if any), then the goal cell. Empty before
    /// the first action.
    targets: Vec<Cell>,
    via: Option<Cell>,
    waypoints: Vec<[f32; 2]>,
    next: usize,
    hesitate_left: u32,
    started: bool,
}

impl DetourAgent {
    /// An agent for `goal` (world metres, in a free cell). `seed` drives the detour, the
    /// hesitations and the action noise.
    pub fn new(maze: &Maze, goal: [f32; 2], params: DetourParams, seed: u64) -> Result<Self> {
        let goal_cell = check_goal(maze, goal)?;
        let noise = check_noise(params.noise)?;
        for (what, p) in [
            ("detour_probability", params.detour_probability),
            ("hesitate_probability", params.hesitate_probability),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(ZooError::Invalid {
                    what,
                    reason: format!("must be a probability in [0, 1], got {p}"),
                });
            }
        }
        if params.hesitate_min > params.hesitate_max {
            return Err(ZooError::Invalid {
                what: "hesitate_min",
                reason: format!(
                    "{} is above hesitate_max {}",
                    params.hesitate_min, params.hesitate_max
                ),
            });
        }
        for (what, v) in [
            ("kp", params.kp),
            ("kd", params.kd),
            ("stop_gain", params.stop_gain),
            ("advance_radius", params.advance_radius),
        ] {
            check_positive(what, v)?;
        }
        Ok(Self {
            maze: maze.clone(),
            goal,
            goal_cell,
            params,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x6465_746f_7572_0001),
            noise,
            targets: Vec::new(),
            via: None,
            waypoints: Vec::new(),
            next: 0,
            hesitate_left: 0,
            started: false,
        })
    }

    /// [`DetourAgent::new`] with default settings and action noise `noise`.
    pub fn with_noise(maze: &Maze, goal: [f32; 2], noise: f32, seed: u64) -> Result<Self> {
        Self::new(
            maze,
            goal,
            DetourParams {
                noise,
                ..Default::default()
            },
            seed,
        )
    }

    /// The intermediate cell of this episode, once decided (at the first action).
    pub fn via(&self) -> Option<Cell> {
        self.via
    }

    /// The noisy action for observation `[x, y, vx, vy]`.
    pub fn act(&mut self, obs: [f32; 4]) -> [f32; 2] {
        let a = self.mean_action(obs);
        noisy(a, self.noise, &mut self.rng)
    }

    /// The noise-free action (advances the agent's plan and its hesitation clock).
    pub fn mean_action(&mut self, obs: [f32; 4]) -> [f32; 2] {
        let p = [obs[0], obs[1]];
        let v = [obs[2], obs[3]];
        if !self.started {
            self.started = true;
            self.choose_detour(p);
        }
        if self.hesitate_left == 0 && self.rng.random_bool(self.params.hesitate_probability) {
            self.hesitate_left = self
                .rng
                .random_range(self.params.hesitate_min..=self.params.hesitate_max);
        }
        // The plan advances even while hesitating, so a stop may end past a waypoint.
        let wp = self.waypoint(p);
        if self.hesitate_left > 0 {
            self.hesitate_left -= 1;
            let g = self.params.stop_gain;
            return clip2([-g * v[0], -g * v[1]]);
        }
        let (kp, kd) = (self.params.kp, self.params.kd);
        clip2([
            kp * (wp[0] - p[0]) - kd * v[0],
            kp * (wp[1] - p[1]) - kd * v[1],
        ])
    }

    fn choose_detour(&mut self, p: [f32; 2]) {
        self.targets = vec![self.goal_cell];
        let Some(start) = locate(&self.maze, p) else {
            return;
        };
        if self.rng.random_bool(self.params.detour_probability) {
            let from_start = bfs(&self.maze, start);
            let to_goal = bfs(&self.maze, self.goal_cell);
            let direct = from_start[index(&self.maze, self.goal_cell)];
            if direct != u32::MAX {
                let candidates: Vec<Cell> = self
                    .maze
                    .free_cells()
                    .into_iter()
                    .filter(|c| *c != start && *c != self.goal_cell)
                    .filter(|c| {
                        let (a, b) = (
                            from_start[index(&self.maze, *c)],
                            to_goal[index(&self.maze, *c)],
                        );
                        a != u32::MAX
                            && b != u32::MAX
                            && a + b >= direct + self.params.min_extra_cells
                            && a + b <= self.params.max_route_cells
                    })
                    .collect();
                if let Some(c) = candidates.choose(&mut self.rng) {
                    self.via = Some(*c);
                    self.targets.insert(0, *c);
                }
            }
        }
        self.plan_from(start);
    }

    /// Waypoints from `cell` to the current target: the path's cell centres (the first cell
    /// dropped), the goal itself in place of the goal cell's centre.
    fn plan_from(&mut self, cell: Cell) {
        let Some(&target) = self.targets.first() else {
            self.waypoints = vec![self.goal];
            self.next = 0;
            return;
        };
        let is_goal = self.targets.len() == 1;
        let mut wps: Vec<[f32; 2]> = match bfs_path(&self.maze, cell, target) {
            Some(path) => path
                .iter()
                .skip(1)
                .map(|c| self.maze.cell_center(*c))
                .collect(),
            None => Vec::new(),
        };
        if is_goal {
            wps.pop();
            wps.push(self.goal);
        } else if wps.is_empty() {
            wps.push(self.maze.cell_center(target));
        }
        self.waypoints = wps;
        self.next = 0;
    }

    /// The waypoint to drive to from `p`, after advancing past reached ones.
    fn waypoint(&mut self, p: [f32; 2]) -> [f32; 2] {
        loop {
            let last = self.next + 1 >= self.waypoints.len();
            let wp = self.waypoints.get(self.next).copied().unwrap_or(self.goal);
            if dist(wp, p) >= self.params.advance_radius {
                // Far from the route (pushed off it): replan from here.
                if let (Some(c), Some(w)) = (locate(&self.maze, p), self.maze.world_to_cell(wp))
                    && c.x.abs_diff(w.x).max(c.y.abs_diff(w.y)) > 1
                {
                    self.plan_from(c);
                    return self.waypoints.get(self.next).copied().unwrap_or(self.goal);
                }
                return wp;
            }
            if !last {
                self.next += 1;
            } else if self.targets.len() > 1 {
                // The intermediate cell is reached: on to the goal.
                let reached = self.targets.remove(0);
                self.plan_from(reached);
            } else {
                return wp;
            }
        }
    }
}

/// Another trained goal-conditioned policy as an observed agent, sampling `a ~ tanh(N(mean, std))`
/// at every step (its own stochasticity: no added noise).
#[derive(Debug, Clone)]
pub struct PolicyAgent {
    policy: Policy,
    meta: PolicyMeta,
    name: String,
}

impl PolicyAgent {
    /// Loads the policy saved in `dir` (`policy.json`, `actor.bpk`, `critic.bpk`); `name` is the
    /// zoo style it is stored under (e.g. `sac-seed7`).
    pub fn load(dir: &Path, name: &str) -> Result<Self> {
        crate::format::check_name("policy style name", name)?;
        let (policy, meta) = Policy::load(dir).map_err(|e| ZooError::Invalid {
            what: "policy",
            reason: format!("{}: {e}", dir.display()),
        })?;
        Ok(Self {
            policy,
            meta,
            name: name.to_string(),
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn meta(&self) -> &PolicyMeta {
        &self.meta
    }

    /// Refuses a maze (or dynamics) the policy was not trained for.
    pub fn check_maze(&self, maze: &Maze) -> Result<()> {
        self.meta
            .check_matches(maze, &self.meta.env)
            .map_err(|e| ZooError::Invalid {
                what: "policy",
                reason: e.to_string(),
            })
    }

    /// One episode (`gdgr_learn::agent::policy_trace`), seeded.
    pub fn trace(
        &self,
        maze: &Maze,
        start: [f32; 2],
        goal: [f32; 2],
        seed: u64,
        max_steps: u32,
    ) -> Result<Trace> {
        gdgr_learn::agent::policy_trace(&self.policy, maze, start, goal, seed, max_steps)
            .map_err(|e| ZooError::Agent(format!("policy {}: {e}", self.name)))
    }
}

fn sim_err(what: &str) -> impl FnOnce(gdgr_recognize::RecognizeError) -> ZooError + '_ {
    move |e| ZooError::Agent(format!("{what}: {e}"))
}

/// One episode of [`WaypointAgent`] (default settings, action noise `noise`).
pub fn waypoint_trace(
    maze: &Maze,
    start: [f32; 2],
    goal: [f32; 2],
    noise: f32,
    seed: u64,
    max_steps: u32,
) -> Result<Trace> {
    let mut agent = WaypointAgent::with_noise(maze, goal, noise, seed)?;
    run_trace(maze, start, goal, seed, max_steps, |s| agent.act(s)).map_err(sim_err("waypoint"))
}

/// One episode of the "errand" style: [`WaypointAgent`] with default settings but
/// [`ERRAND_PROBABILITY`], action noise `noise`.
pub fn errand_trace(
    maze: &Maze,
    start: [f32; 2],
    goal: [f32; 2],
    noise: f32,
    seed: u64,
    max_steps: u32,
) -> Result<Trace> {
    let params = WaypointParams {
        noise,
        errand_probability: ERRAND_PROBABILITY,
        ..Default::default()
    };
    let mut agent = WaypointAgent::new(maze, goal, params, seed)?;
    run_trace(maze, start, goal, seed, max_steps, |s| agent.act(s)).map_err(sim_err("errand"))
}

/// One episode of [`DetourAgent`] (default settings, action noise `noise`).
pub fn detour_trace(
    maze: &Maze,
    start: [f32; 2],
    goal: [f32; 2],
    noise: f32,
    seed: u64,
    max_steps: u32,
) -> Result<Trace> {
    let mut agent = DetourAgent::with_noise(maze, goal, noise, seed)?;
    run_trace(maze, start, goal, seed, max_steps, |s| agent.act(s)).map_err(sim_err("detour"))
}

/// One episode of our PD expert (`gdgr_recognize::trace::expert_trace`).
pub fn expert_trace(
    maze: &Maze,
    start: [f32; 2],
    goal: [f32; 2],
    noise: f32,
    seed: u64,
    max_steps: u32,
) -> Result<Trace> {
    check_noise(noise)?;
    gdgr_recognize::trace::expert_trace(maze, start, goal, noise, seed, max_steps)
        .map_err(sim_err("pd-expert"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diagonals_never_cut_a_wall_corner() {
        let m = Maze::builtin("four_rooms").unwrap();
        // (4,4) is free, (5,4) a wall: the diagonal (4,4) -> (5,5)... both walls; (4,3) -> (5,2)
        // would pass the wall (5,3).
        let n = neighbours8(&m, Cell::new(4, 3));
        assert!(!n.iter().any(|(c, _)| *c == Cell::new(5, 2)));
        assert!(
            n.iter()
                .any(|(c, w)| *c == Cell::new(3, 2) && *w == DIAGONAL)
        );
    }

    #[test]
    fn bfs_path_is_shortest_and_4_connected() {
        let m = Maze::builtin("four_rooms").unwrap();
        let p = bfs_path(&m, Cell::new(1, 1), Cell::new(9, 9)).unwrap();
        assert_eq!(
            p.len() as u32 - 1,
            bfs(&m, Cell::new(1, 1))[index(&m, Cell::new(9, 9))]
        );
        for w in p.windows(2) {
            assert_eq!(w[0].x.abs_diff(w[1].x) + w[0].y.abs_diff(w[1].y), 1);
        }
    }
}
