//! A stand-in point-mass simulator with gdgr-sim's API (`Obs`, `StepResult`, `BatchEnv`), used
//! only while gdgr-sim is unfinished. Same constants (mass, gear, damping, dt, velocity clip),
//! implicit damping, hard frictionless wall contact (projection out of the boxes).
#![allow(dead_code)]

use gdgr_core::consts::*;
use gdgr_core::{EnvConfig, GoalMode, Maze, StartMode, WallBox};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obs {
    pub observation: [f32; 4],
    pub achieved_goal: [f32; 2],
    pub desired_goal: [f32; 2],
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepResult {
    pub obs: Obs,
    pub reward: f32,
    pub terminated: bool,
    pub truncated: bool,
    pub success: bool,
}

#[derive(Debug, Clone)]
struct World {
    p: [f32; 2],
    v: [f32; 2],
    goal: [f32; 2],
    t: u32,
}

pub struct BatchEnv {
    maze: Maze,
    cfg: EnvConfig,
    boxes: Vec<WallBox>,
    free: Vec<[f32; 2]>,
    worlds: Vec<World>,
    obs: Vec<Obs>,
    results: Vec<StepResult>,
    rng: ChaCha8Rng,
    auto_reset: bool,
}

impl BatchEnv {
    pub fn new(maze: &Maze, cfg: EnvConfig, n: usize, seed: u64) -> Result<Self, String> {
        cfg.validate(maze).map_err(|e| e.to_string())?;
        let free = maze.free_cells().into_iter().map(|c| maze.cell_center(c)).collect();
        let mut s = Self {
            maze: maze.clone(),
            cfg,
            boxes: maze.wall_boxes(),
            free,
            worlds: Vec::new(),
            obs: Vec::new(),
            results: Vec::new(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            auto_reset: true,
        };
        for _ in 0..n {
            let w = s.sample_world(None, None);
            s.worlds.push(w);
        }
        s.obs = s.worlds.iter().map(obs_of).collect();
        Ok(s)
    }

    fn noise(&mut self) -> [f32; 2] {
        let r = self.cfg.reset_noise;
        if r == 0.0 { [0.0, 0.0] } else { [self.rng.random_range(-r..r), self.rng.random_range(-r..r)] }
    }

    fn sample_world(&mut self, start: Option<[f32; 2]>, goal: Option<[f32; 2]>) -> World {
        let goal = goal.unwrap_or_else(|| match self.cfg.goal {
            GoalMode::Fixed(g) => g,
            GoalMode::Random => {
                let c = self.free[self.rng.random_range(0..self.free.len())];
                let n = self.noise();
                [c[0] + n[0], c[1] + n[1]]
            }
        });
        let p = start.unwrap_or_else(|| loop {
            let c = match self.cfg.start {
                StartMode::Fixed(s) => s,
                StartMode::Random => self.free[self.rng.random_range(0..self.free.len())],
            };
            let n = self.noise();
            let p = [c[0] + n[0], c[1] + n[1]];
            if ((p[0] - goal[0]).powi(2) + (p[1] - goal[1]).powi(2)).sqrt() > MIN_START_GOAL_DISTANCE {
                break p;
            }
        });
        World { p, v: [0.0, 0.0], goal, t: 0 }
    }

    pub fn reset_all(&mut self) -> &[Obs] {
        for i in 0..self.worlds.len() {
            self.worlds[i] = self.sample_world(None, None);
        }
        self.obs = self.worlds.iter().map(obs_of).collect();
        &self.obs
    }

    pub fn reset_world(&mut self, i: usize, start: Option<[f32; 2]>, goal: Option<[f32; 2]>) -> Result<Obs, String> {
        self.worlds[i] = self.sample_world(start, goal);
        self.obs[i] = obs_of(&self.worlds[i]);
        Ok(self.obs[i])
    }

    pub fn set_auto_reset(&mut self, on: bool) {
        self.auto_reset = on;
    }

    pub fn observations(&self) -> &[Obs] {
        &self.obs
    }

    pub fn len(&self) -> usize {
        self.worlds.len()
    }

    pub fn step(&mut self, actions: &[[f32; 2]]) -> Result<&[StepResult], String> {
        assert_eq!(actions.len(), self.worlds.len());
        self.results.clear();
        for i in 0..self.worlds.len() {
            let w = &mut self.worlds[i];
            let a = actions[i];
            for k in 0..2 {
                let f = ACTION_GEAR * a[k].clamp(-ACTION_LIMIT, ACTION_LIMIT);
                let v = w.v[k].clamp(-VELOCITY_LIMIT, VELOCITY_LIMIT);
                w.v[k] = (v + DT * f / BALL_MASS) / (1.0 + DT * JOINT_DAMPING / BALL_MASS);
                w.p[k] += DT * w.v[k];
            }
            for b in &self.boxes {
                // closest point of the box to the ball centre
                let cx = w.p[0].clamp(b.center[0] - b.half[0], b.center[0] + b.half[0]);
                let cy = w.p[1].clamp(b.center[1] - b.half[1], b.center[1] + b.half[1]);
                let dx = w.p[0] - cx;
                let dy = w.p[1] - cy;
                let d = (dx * dx + dy * dy).sqrt();
                if d < BALL_RADIUS && d > 1e-9 {
                    let nx = dx / d;
                    let ny = dy / d;
                    w.p[0] = cx + nx * BALL_RADIUS;
                    w.p[1] = cy + ny * BALL_RADIUS;
                    let vn = w.v[0] * nx + w.v[1] * ny;
                    if vn < 0.0 {
                        w.v[0] -= vn * nx;
                        w.v[1] -= vn * ny;
                    }
                }
            }
            w.t += 1;
            let dist = ((w.p[0] - w.goal[0]).powi(2) + (w.p[1] - w.goal[1]).powi(2)).sqrt();
            let success = dist <= self.cfg.success_threshold;
            let terminated = success && self.cfg.terminate_on_success;
            let truncated = !terminated && w.t >= self.cfg.max_episode_steps;
            let obs = obs_of(w);
            self.results.push(StepResult { obs, reward: self.cfg.reward(dist), terminated, truncated, success });
            self.obs[i] = obs;
            if (terminated || truncated) && self.auto_reset {
                self.worlds[i] = self.sample_world(None, None);
                self.obs[i] = obs_of(&self.worlds[i]);
            }
        }
        Ok(&self.results)
    }
}

fn obs_of(w: &World) -> Obs {
    Obs { observation: [w.p[0], w.p[1], w.v[0], w.v[1]], achieved_goal: w.p, desired_goal: w.goal }
}
