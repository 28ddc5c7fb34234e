//! The expert controller: an observed agent that is not our policy.
//!
//! It plans a shortest path over free cells (4-connected breadth-first distances to the goal cell),
//! shortcuts it by line of sight (the farthest path point the ball can reach in a straight line
//! with clearance), and tracks that point with a saturating PD law. Optional Gaussian action noise
//! makes it a stochastic agent whose action likelihood is known exactly (the recognition ceiling).

use std::collections::VecDeque;

use gdgr_core::consts::{ACTION_LIMIT, BALL_RADIUS};
use gdgr_core::{Cell, Maze, WallBox};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::SimError;

/// Gains and limits of the expert. Defaults reach every free goal of the built-in maps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExpertParams {
    /// Position gain, 1/s: desired speed per metre of distance to the tracked point.
    pub kp: f32,
    /// Velocity gain: action per m/s of velocity error.
    pub kd: f32,
    /// Cruise speed while a corner is ahead, m/s.
    pub cruise_speed: f32,
    /// Free space kept between the ball's surface and a wall on a shortcut, metres.
    pub clearance: f32,
    /// Standard deviation of the Gaussian noise added to each action component (0 = none).
    pub noise_std: f32,
}

impl Default for ExpertParams {
    fn default() -> Self {
        Self {
            kp: 4.0,
            kd: 1.0,
            cruise_speed: 3.0,
            clearance: 0.08,
            noise_std: 0.0,
        }
    }
}

/// A goal-reaching controller for one goal in one maze.
#[derive(Debug, Clone)]
pub struct Expert {
    params: ExpertParams,
    goal: [f32; 2],
    /// Breadth-first cell distance to the goal cell, `u32::MAX` where unreachable.
    dist: Vec<u32>,
    width: usize,
    maze: Maze,
    boxes: Vec<WallBox>,
    rng: ChaCha8Rng,
    noise: Option<Normal<f32>>,
}

impl Expert {
    /// Plans for `goal` (world metres, in a free cell). `seed` drives the action noise only.
    pub fn new(
        maze: &Maze,
        goal: [f32; 2],
        params: ExpertParams,
        seed: u64,
    ) -> Result<Self, SimError> {
        maze.check_free("goal", goal, 0.0)?;
        if !(params.noise_std.is_finite() && params.noise_std >= 0.0) {
            return Err(SimError::Invalid {
                what: "expert noise_std",
                reason: format!("must be a finite number >= 0, got {}", params.noise_std),
            });
        }
        let goal_cell = maze.world_to_cell(goal).expect("checked free");
        let width = maze.width();
        let mut dist = vec![u32::MAX; width * maze.height()];
        let mut queue = VecDeque::from([goal_cell]);
        dist[goal_cell.y * width + goal_cell.x] = 0;
        while let Some(c) = queue.pop_front() {
            let d = dist[c.y * width + c.x];
            for n in neighbours(maze, c) {
                let k = n.y * width + n.x;
                if dist[k] == u32::MAX {
                    dist[k] = d + 1;
                    queue.push_back(n);
                }
            }
        }
        let noise = (params.noise_std > 0.0)
            .then(|| Normal::new(0.0, params.noise_std).expect("finite std"));
        Ok(Self {
            params,
            goal,
            dist,
            width,
            maze: maze.clone(),
            boxes: maze.wall_boxes(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            noise,
        })
    }

    pub fn goal(&self) -> [f32; 2] {
        self.goal
    }

    pub fn params(&self) -> &ExpertParams {
        &self.params
    }

    /// The noisy action for observation `[x, y, vx, vy]`, clipped to the action bounds.
    pub fn act(&mut self, obs: [f32; 4]) -> [f32; 2] {
        let mut a = self.mean_action(obs);
        if let Some(n) = self.noise {
            for v in &mut a {
                *v = (*v + n.sample(&mut self.rng)).clamp(-ACTION_LIMIT, ACTION_LIMIT);
            }
        }
        a
    }

    /// The noise-free action: saturating PD toward the tracked point. The noisy action is this plus
    /// N(0, noise_std^2) per component, clipped to [-1, 1].
    pub fn mean_action(&self, obs: [f32; 4]) -> [f32; 2] {
        let p = [obs[0], obs[1]];
        let v = [obs[2], obs[3]];
        let (target, is_goal) = self.tracked_point(p);
        let e = [target[0] - p[0], target[1] - p[1]];
        let d = (e[0] * e[0] + e[1] * e[1]).sqrt();
        // Desired velocity: toward the target, kp * distance, capped at the cruise speed while a
        // corner is ahead (after a shortcut the next point becomes visible before we arrive).
        let cap = if is_goal {
            f32::INFINITY
        } else {
            self.params.cruise_speed
        };
        let speed = (self.params.kp * d).min(cap);
        let vd = if d > 1e-6 {
            [e[0] / d * speed, e[1] / d * speed]
        } else {
            [0.0, 0.0]
        };
        [
            (self.params.kd * (vd[0] - v[0])).clamp(-ACTION_LIMIT, ACTION_LIMIT),
            (self.params.kd * (vd[1] - v[1])).clamp(-ACTION_LIMIT, ACTION_LIMIT),
        ]
    }

    /// The point being tracked from position `p`, and whether it is the goal itself: the goal if
    /// it is in line of sight, else the farthest cell centre along the shortest path that is.
    pub fn tracked_point(&self, p: [f32; 2]) -> ([f32; 2], bool) {
        let r = BALL_RADIUS + self.params.clearance;
        if self.visible(p, self.goal, r) {
            return (self.goal, true);
        }
        let path = self.path_from(p);
        // path[0] is the cell containing p; the last is the goal cell.
        let mut best = path
            .first()
            .map(|c| self.maze.cell_center(*c))
            .unwrap_or(self.goal);
        for c in path.iter().skip(1) {
            let q = self.maze.cell_center(*c);
            if self.visible(p, q, r) {
                best = q;
            } else {
                break;
            }
        }
        (best, false)
    }

    /// Cells from the one containing `p` down the distance field to the goal cell.
    fn path_from(&self, p: [f32; 2]) -> Vec<Cell> {
        let Some(mut c) = self.nearest_reachable_cell(p) else {
            return Vec::new();
        };
        let mut path = vec![c];
        while self.d(c) > 0 {
            let Some(n) = neighbours(&self.maze, c).min_by_key(|n| self.d(*n)) else {
                break;
            };
            if self.d(n) >= self.d(c) {
                break;
            }
            path.push(n);
            c = n;
        }
        path
    }

    fn d(&self, c: Cell) -> u32 {
        self.dist[c.y * self.width + c.x]
    }

    fn nearest_reachable_cell(&self, p: [f32; 2]) -> Option<Cell> {
        if let Some(c) = self.maze.world_to_cell(p)
            && !self.maze.is_wall(c)
            && self.d(c) != u32::MAX
        {
            return Some(c);
        }
        // Pushed into a wall cell (or off the map): take the closest reachable free cell.
        self.maze
            .free_cells()
            .into_iter()
            .filter(|c| self.d(*c) != u32::MAX)
            .min_by(|a, b| {
                let da = dist2(self.maze.cell_center(*a), p);
                let db = dist2(self.maze.cell_center(*b), p);
                da.total_cmp(&db)
            })
    }

    /// Whether a disc of radius `r` moves from `a` to `b` without touching a wall.
    fn visible(&self, a: [f32; 2], b: [f32; 2], r: f32) -> bool {
        let len = dist2(a, b).sqrt();
        let n = (len / 0.05).ceil().max(1.0) as usize;
        (0..=n).all(|i| {
            let t = i as f32 / n as f32;
            let q = [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t];
            self.boxes.iter().all(|w| w.signed_distance(q) >= r)
        })
    }
}

fn dist2(a: [f32; 2], b: [f32; 2]) -> f32 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

fn neighbours(maze: &Maze, c: Cell) -> impl Iterator<Item = Cell> + '_ {
    let (x, y) = (c.x as isize, c.y as isize);
    [(x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)]
        .into_iter()
        .filter(|&(x, y)| x >= 0 && y >= 0)
        .map(|(x, y)| Cell::new(x as usize, y as usize))
        .filter(move |n| !maze.is_wall(*n))
}
