//! [`BatchEnv`]: N independent worlds stepped together by one rapier pipeline step.

use gdgr_core::{EnvConfig, Maze};

use crate::env::Worlds;
use crate::error::{Result, SimError};
use crate::{Obs, StepResult};

/// N independent worlds stepped together, no allocation per step.
///
/// World `i` draws its resets from ChaCha8 seeded with `seed`, stream `i`, so it behaves exactly
/// like `PointMazeEnv::with_stream(maze, cfg, seed, i)` whatever N is.
pub struct BatchEnv {
    worlds: Worlds,
    results: Vec<StepResult>,
    obs: Vec<Obs>,
    auto_reset: bool,
}

impl std::fmt::Debug for BatchEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BatchEnv")
            .field("maze", &self.maze().name())
            .field("worlds", &self.len())
            .field("config", self.config())
            .field("auto_reset", &self.auto_reset)
            .finish()
    }
}

impl BatchEnv {
    /// `n >= 1` worlds, each reset once. Auto-reset is on.
    pub fn new(maze: &Maze, cfg: EnvConfig, n: usize, seed: u64) -> Result<Self> {
        if n == 0 {
            return Err(SimError::Invalid {
                what: "n",
                reason: "a batch needs at least one world".into(),
            });
        }
        let worlds = Worlds::new(maze, cfg, n, seed, 0)?;
        let obs: Vec<Obs> = (0..n).map(|i| worlds.obs(i)).collect();
        let results = obs
            .iter()
            .map(|o| StepResult {
                obs: *o,
                reward: 0.0,
                terminated: false,
                truncated: false,
                success: false,
            })
            .collect();
        Ok(Self {
            worlds,
            results,
            obs,
            auto_reset: true,
        })
    }

    pub fn len(&self) -> usize {
        self.worlds.len()
    }

    /// Never true: a batch has at least one world.
    pub fn is_empty(&self) -> bool {
        self.worlds.len() == 0
    }

    /// Resets every world (per the settings) and returns the observations.
    pub fn reset_all(&mut self) -> &[Obs] {
        for i in 0..self.len() {
            self.obs[i] = self.worlds.reset(i);
        }
        &self.obs
    }

    /// Resets world `i`: `start`/`goal` given are used exactly (checked free), missing ones drawn
    /// per the settings.
    pub fn reset_world(
        &mut self,
        i: usize,
        start: Option<[f32; 2]>,
        goal: Option<[f32; 2]>,
    ) -> Result<Obs> {
        self.check_index(i)?;
        let o = self.worlds.reset_with(i, start, goal)?;
        self.obs[i] = o;
        Ok(o)
    }

    /// Moves world `i`'s goal without resetting it.
    pub fn set_goal(&mut self, i: usize, goal: [f32; 2]) -> Result<()> {
        self.check_index(i)?;
        self.worlds.set_goal(i, goal)?;
        self.obs[i].desired_goal = goal;
        Ok(())
    }

    /// Steps every world with its action. Results hold the post-step observations; with auto-reset
    /// on, a world whose episode ended is then reset ([`Self::observations`] shows the new start).
    /// Wrong length or a non-finite action: error, nothing stepped.
    pub fn step(&mut self, actions: &[[f32; 2]]) -> Result<&[StepResult]> {
        if actions.len() != self.len() {
            return Err(SimError::WrongLength {
                what: "actions",
                expected: self.len(),
                got: actions.len(),
            });
        }
        if let Some((world, a)) = actions
            .iter()
            .enumerate()
            .find(|(_, a)| !(a[0].is_finite() && a[1].is_finite()))
        {
            return Err(SimError::NonFiniteAction { world, action: *a });
        }
        self.worlds.engine_mut().step(actions);
        for i in 0..self.len() {
            let r = self.worlds.finish_step(i);
            self.results[i] = r;
            self.obs[i] = if self.auto_reset && (r.terminated || r.truncated) {
                self.worlds.reset(i)
            } else {
                r.obs
            };
        }
        Ok(&self.results)
    }

    /// Current observations (after any auto-reset).
    pub fn observations(&self) -> &[Obs] {
        &self.obs
    }

    /// The results of the last step.
    pub fn results(&self) -> &[StepResult] {
        &self.results
    }

    pub fn set_auto_reset(&mut self, on: bool) {
        self.auto_reset = on;
    }

    pub fn auto_reset(&self) -> bool {
        self.auto_reset
    }

    /// Steps taken in world `i`'s current episode.
    pub fn steps(&self, i: usize) -> Result<u32> {
        self.check_index(i)?;
        Ok(self.worlds.steps(i))
    }

    pub fn maze(&self) -> &Maze {
        self.worlds.maze()
    }

    pub fn config(&self) -> &EnvConfig {
        self.worlds.config()
    }

    fn check_index(&self, i: usize) -> Result<()> {
        if i < self.len() {
            Ok(())
        } else {
            Err(SimError::WorldIndex {
                index: i,
                len: self.len(),
            })
        }
    }
}
