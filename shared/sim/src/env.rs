//! [`PointMazeEnv`]: one Gymnasium-like goal environment, and the per-world episode logic it shares
//! with [`crate::BatchEnv`] (so a batch world and a lone env with the same seed and stream agree
//! exactly).

use gdgr_core::consts::{BALL_RADIUS, MIN_START_GOAL_DISTANCE};
use gdgr_core::{EnvConfig, GoalMode, Maze, StartMode};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::engine::{ContactModel, Engine};
use crate::error::{Result, SimError};
use crate::{Obs, StepResult};

/// Rejection-sampling attempts for a start far enough from the goal before giving up.
const MAX_RESET_ATTEMPTS: usize = 100_000;
/// After this many failed starts in a row a random goal is drawn again (a fixed start may sit on it).
const RESAMPLE_GOAL_EVERY: usize = 64;

struct Episode {
    rng: ChaCha8Rng,
    goal: [f32; 2],
    steps: u32,
}

/// Worlds that share a maze, settings and one rapier pipeline, each with its own RNG stream.
pub(crate) struct Worlds {
    engine: Engine,
    maze: Maze,
    cfg: EnvConfig,
    /// Free cell centres, the support of random starts and goals.
    centres: Vec<[f32; 2]>,
    eps: Vec<Episode>,
}

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn noise(rng: &mut ChaCha8Rng, n: f32) -> f32 {
    if n > 0.0 {
        rng.random_range(-n..=n)
    } else {
        0.0
    }
}

impl Worlds {
    /// `n` worlds; world `i` draws from ChaCha8 seeded with `seed`, stream `first_stream + i`.
    /// Every world is reset once.
    pub fn new(
        maze: &Maze,
        cfg: EnvConfig,
        n: usize,
        seed: u64,
        first_stream: u64,
    ) -> Result<Self> {
        cfg.validate(maze)?;
        let centres: Vec<[f32; 2]> = maze
            .free_cells()
            .iter()
            .map(|c| maze.cell_center(*c))
            .collect();
        check_feasible(&cfg, &centres)?;
        let eps = (0..n)
            .map(|i| {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                rng.set_stream(first_stream.wrapping_add(i as u64));
                Episode {
                    rng,
                    goal: [0.0; 2],
                    steps: 0,
                }
            })
            .collect();
        let mut w = Self {
            engine: Engine::new(maze, n, ContactModel::Mujoco),
            maze: maze.clone(),
            cfg,
            centres,
            eps,
        };
        for i in 0..n {
            w.reset(i);
        }
        Ok(w)
    }

    pub fn len(&self) -> usize {
        self.eps.len()
    }
    pub fn maze(&self) -> &Maze {
        &self.maze
    }
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }
    pub fn steps(&self, i: usize) -> u32 {
        self.eps[i].steps
    }
    pub fn engine_mut(&mut self) -> &mut Engine {
        &mut self.engine
    }

    fn sample_goal(&mut self, i: usize) -> [f32; 2] {
        let noise_range = self.cfg.reset_noise;
        let ep = &mut self.eps[i];
        match self.cfg.goal {
            GoalMode::Fixed(g) => g,
            GoalMode::Random => {
                let c = self.centres[ep.rng.random_range(0..self.centres.len())];
                [
                    c[0] + noise(&mut ep.rng, noise_range),
                    c[1] + noise(&mut ep.rng, noise_range),
                ]
            }
        }
    }

    fn sample_start(&mut self, i: usize) -> [f32; 2] {
        let noise_range = self.cfg.reset_noise;
        let ep = &mut self.eps[i];
        let c = match self.cfg.start {
            StartMode::Fixed(s) => s,
            StartMode::Random => self.centres[ep.rng.random_range(0..self.centres.len())],
        };
        [
            c[0] + noise(&mut ep.rng, noise_range),
            c[1] + noise(&mut ep.rng, noise_range),
        ]
    }

    fn start_ok(&self, s: [f32; 2], goal: [f32; 2]) -> bool {
        dist(s, goal) > MIN_START_GOAL_DISTANCE && self.engine.clearance_at(s) >= BALL_RADIUS
    }

    /// Draws a start for `goal` (and, if `goal_free`, may redraw the goal): the start is a cell
    /// centre plus noise per `cfg.start`, at least a ball radius from every wall, and more than
    /// MIN_START_GOAL_DISTANCE from the goal.
    fn sample_pair(
        &mut self,
        i: usize,
        mut goal: [f32; 2],
        goal_free: bool,
    ) -> Option<([f32; 2], [f32; 2])> {
        for attempt in 1..=MAX_RESET_ATTEMPTS {
            let s = self.sample_start(i);
            if self.start_ok(s, goal) {
                return Some((s, goal));
            }
            if goal_free
                && matches!(self.cfg.goal, GoalMode::Random)
                && attempt % RESAMPLE_GOAL_EVERY == 0
            {
                goal = self.sample_goal(i);
            }
        }
        None
    }

    fn place(&mut self, i: usize, start: [f32; 2], goal: [f32; 2]) -> Obs {
        self.engine.set_state(i, start, [0.0, 0.0]);
        let ep = &mut self.eps[i];
        ep.goal = goal;
        ep.steps = 0;
        self.obs(i)
    }

    /// A fresh episode per the settings.
    pub fn reset(&mut self, i: usize) -> Obs {
        let goal = self.sample_goal(i);
        let (s, g) = match self.sample_pair(i, goal, true) {
            Some(p) => p,
            // Unreachable after `check_feasible`; keep a valid state rather than panic.
            None => (self.centres[0], goal),
        };
        self.place(i, s, g)
    }

    /// A fresh episode with the given start and/or goal (exact, no noise); the missing one is drawn
    /// per the settings (a drawn start keeps its distance rule). Nothing changes on error.
    pub fn reset_with(
        &mut self,
        i: usize,
        start: Option<[f32; 2]>,
        goal: Option<[f32; 2]>,
    ) -> Result<Obs> {
        if let Some(s) = start {
            self.maze.check_free("start", s, BALL_RADIUS)?;
        }
        if let Some(g) = goal {
            self.maze.check_free("goal", g, 0.0)?;
        }
        let (s, g) = match (start, goal) {
            (Some(s), Some(g)) => (s, g),
            (None, Some(g)) => self.sample_pair(i, g, false).ok_or_else(|| SimError::Invalid {
                what: "start",
                reason: format!(
                    "no start drawn per the settings ({:?}) is more than {MIN_START_GOAL_DISTANCE} m from goal ({}, {})",
                    self.cfg.start, g[0], g[1]
                ),
            })?,
            (Some(s), None) => {
                let mut g = self.sample_goal(i);
                if matches!(self.cfg.goal, GoalMode::Random) {
                    for _ in 0..MAX_RESET_ATTEMPTS {
                        if dist(s, g) > MIN_START_GOAL_DISTANCE {
                            break;
                        }
                        g = self.sample_goal(i);
                    }
                }
                (s, g)
            }
            (None, None) => return Ok(self.reset(i)),
        };
        Ok(self.place(i, s, g))
    }

    pub fn set_goal(&mut self, i: usize, goal: [f32; 2]) -> Result<()> {
        self.maze.check_free("goal", goal, 0.0)?;
        self.eps[i].goal = goal;
        Ok(())
    }

    pub fn obs(&self, i: usize) -> Obs {
        let s = self.engine.state(i);
        Obs {
            observation: s,
            achieved_goal: [s[0], s[1]],
            desired_goal: self.eps[i].goal,
        }
    }

    /// The result of world `i`'s step just taken by the engine.
    pub fn finish_step(&mut self, i: usize) -> StepResult {
        self.eps[i].steps = self.eps[i].steps.saturating_add(1);
        let obs = self.obs(i);
        let d = dist(obs.achieved_goal, obs.desired_goal);
        let success = d <= self.cfg.success_threshold;
        StepResult {
            obs,
            reward: self.cfg.reward(d),
            terminated: success && self.cfg.terminate_on_success,
            truncated: self.eps[i].steps >= self.cfg.max_episode_steps,
            success,
        }
    }
}

/// Refuses settings under which no start can be more than MIN_START_GOAL_DISTANCE from the goal.
fn check_feasible(cfg: &EnvConfig, centres: &[[f32; 2]]) -> Result<()> {
    let n = cfg.reset_noise;
    let far = |a: [f32; 2], b: [f32; 2], noisy_b: bool| {
        let (dx, dy) = ((a[0] - b[0]).abs(), (a[1] - b[1]).abs());
        // Farthest point of b's noise square (and a's when it is noisy too): reachable corner.
        let k = if noisy_b { 2.0 * n } else { n };
        (dx + k).hypot(dy + k) > MIN_START_GOAL_DISTANCE
    };
    let ok = match (cfg.start, cfg.goal) {
        (StartMode::Fixed(s), GoalMode::Fixed(g)) => far(g, s, false),
        (StartMode::Fixed(s), GoalMode::Random) => centres.iter().any(|c| far(s, *c, true)),
        (StartMode::Random, GoalMode::Fixed(g)) => centres.iter().any(|c| far(g, *c, false)),
        (StartMode::Random, GoalMode::Random) => centres
            .iter()
            .any(|a| centres.iter().any(|b| far(*a, *b, true))),
    };
    if ok {
        Ok(())
    } else {
        Err(SimError::Invalid {
            what: "start",
            reason: format!(
                "with start {:?}, goal {:?} and reset noise {n} no start can be more than {MIN_START_GOAL_DISTANCE} m from the goal",
                cfg.start, cfg.goal
            ),
        })
    }
}

/// One Gymnasium-like goal env (seeded, deterministic).
pub struct PointMazeEnv {
    worlds: Worlds,
}

impl std::fmt::Debug for PointMazeEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PointMazeEnv")
            .field("maze", &self.maze().name())
            .field("config", self.config())
            .field("steps", &self.steps())
            .field("obs", &self.obs())
            .finish()
    }
}

impl PointMazeEnv {
    /// Checks `cfg` against the maze, seeds ChaCha8 with `seed` (stream 0) and resets once.
    pub fn new(maze: &Maze, cfg: EnvConfig, seed: u64) -> Result<Self> {
        Self::with_stream(maze, cfg, seed, 0)
    }

    /// Same with RNG stream `stream`: world `i` of `BatchEnv::new(.., seed)` is exactly
    /// `PointMazeEnv::with_stream(.., seed, i)`.
    pub fn with_stream(maze: &Maze, cfg: EnvConfig, seed: u64, stream: u64) -> Result<Self> {
        Ok(Self {
            worlds: Worlds::new(maze, cfg, 1, seed, stream)?,
        })
    }

    /// A new episode: goal per `cfg.goal` (random: a uniform free cell centre plus U(-noise, noise)
    /// per axis), start per `cfg.start` (centre plus noise), redrawn until it is more than
    /// MIN_START_GOAL_DISTANCE from the goal and a ball radius from every wall. The ball is at rest.
    pub fn reset(&mut self) -> Obs {
        self.worlds.reset(0)
    }

    /// A new episode at exactly these points (no noise): the start needs a ball radius of clearance,
    /// the goal must be in a free cell.
    pub fn reset_to(&mut self, start: [f32; 2], goal: [f32; 2]) -> Result<Obs> {
        self.worlds.reset_with(0, Some(start), Some(goal))
    }

    /// Moves the goal (in a free cell) without resetting the episode.
    pub fn set_goal(&mut self, goal: [f32; 2]) -> Result<()> {
        self.worlds.set_goal(0, goal)
    }

    /// One step: reward 0 within the success radius else -1; terminated on success if
    /// `cfg.terminate_on_success`; truncated once `cfg.max_episode_steps` steps were taken.
    /// Stepping on after the end keeps counting. A non-finite action is refused, nothing changes.
    pub fn step(&mut self, action: [f32; 2]) -> Result<StepResult> {
        if !(action[0].is_finite() && action[1].is_finite()) {
            return Err(SimError::NonFiniteAction { world: 0, action });
        }
        self.worlds.engine_mut().step(std::slice::from_ref(&action));
        Ok(self.worlds.finish_step(0))
    }

    pub fn obs(&self) -> Obs {
        self.worlds.obs(0)
    }
    /// Steps taken in this episode.
    pub fn steps(&self) -> u32 {
        self.worlds.steps(0)
    }
    pub fn maze(&self) -> &Maze {
        self.worlds.maze()
    }
    pub fn config(&self) -> &EnvConfig {
        self.worlds.config()
    }
}
