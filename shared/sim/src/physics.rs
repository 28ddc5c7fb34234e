//! [`Physics`]: the raw dynamics of one ball, no goal or reward.

use gdgr_core::Maze;
use gdgr_core::consts::BALL_RADIUS;

use crate::engine::{ContactModel, Engine};
use crate::error::{Result, SimError};

/// Raw dynamics, no goal or reward: used by replay and the parity test.
pub struct Physics {
    engine: Engine,
    maze: Maze,
}

impl std::fmt::Debug for Physics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Physics")
            .field("maze", &self.maze.name())
            .field("state", &self.state())
            .finish()
    }
}

impl Physics {
    /// A ball at rest at the first free cell's centre, with MuJoCo's contact model.
    pub fn new(maze: &Maze) -> Self {
        Self::with_model(maze, ContactModel::Mujoco)
    }

    /// Same, with the given contact model ([`ContactModel::Rapier`] is for comparison only).
    pub fn with_model(maze: &Maze, model: ContactModel) -> Self {
        let mut engine = Engine::new(maze, 1, model);
        let start = maze
            .free_cells()
            .first()
            .map_or([0.0, 0.0], |c| maze.cell_center(*c));
        engine.set_state(0, start, [0.0, 0.0]);
        Self {
            engine,
            maze: maze.clone(),
        }
    }

    /// Places the ball. The position must be finite, inside the map and not inside a wall cell (the
    /// ball may overlap a wall, as MuJoCo's does mid-contact); the velocity must be finite. Nothing
    /// changes on error.
    pub fn set_state(&mut self, pos: [f32; 2], vel: [f32; 2]) -> Result<()> {
        check_position(&self.maze, &self.engine, "position", pos)?;
        if !(vel[0].is_finite() && vel[1].is_finite()) {
            return Err(SimError::NonFiniteState {
                what: "velocity",
                value: vel,
            });
        }
        self.engine.set_state(0, pos, vel);
        Ok(())
    }

    /// `[x, y, vx, vy]`.
    pub fn state(&self) -> [f32; 4] {
        self.engine.state(0)
    }

    /// One 0.01 s step with `action` (clipped to [-1, 1]); returns the new state. A non-finite
    /// action is refused and leaves the state untouched.
    pub fn step(&mut self, action: [f32; 2]) -> Result<[f32; 4]> {
        if !(action[0].is_finite() && action[1].is_finite()) {
            return Err(SimError::NonFiniteAction { world: 0, action });
        }
        self.engine.step(std::slice::from_ref(&action));
        Ok(self.engine.state(0))
    }

    /// How deep the ball overlaps a wall: `max(0, BALL_RADIUS - distance to the nearest wall)`.
    pub fn penetration(&self) -> f32 {
        (BALL_RADIUS - self.engine.clearance(0)).max(0.0)
    }

    pub fn maze(&self) -> &Maze {
        &self.maze
    }
}

/// A ball centre must be a finite point of a free cell, its centre outside every wall box.
pub(crate) fn check_position(
    maze: &Maze,
    engine: &Engine,
    what: &'static str,
    p: [f32; 2],
) -> Result<()> {
    maze.check_free(what, p, 0.0)?;
    if engine.clearance_at(p) < 0.0 {
        return Err(gdgr_core::CoreError::BadPoint {
            what,
            x: p[0],
            y: p[1],
            why: "inside a wall",
            maze: maze.name().to_string(),
        }
        .into());
    }
    Ok(())
}
