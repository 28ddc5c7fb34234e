//! The Point Maze simulator: Gymnasium-Robotics PointMaze (MuJoCo `point.xml`) on rapier2d.
//!
//! - [`Physics`]: the raw dynamics of one ball (replay, parity test).
//! - [`PointMazeEnv`]: one seeded, deterministic goal environment.
//! - [`BatchEnv`]: N independent worlds stepped together by one rapier pipeline step.
//! - [`replay`]: trajectory files `seq,t,x,y,vx,vy,ax,ay` and their replay.
//!
//! The ball is a rapier rigid body. Its wall contact is MuJoCo's soft contact (per-cell wall boxes,
//! margin, solref, solimp), reproduced exactly in [`contact`] and applied as a force; see
//! `docs/SIMULATOR.md` for why, and for the parity figures against recorded MuJoCo rollouts.

#![forbid(unsafe_code)]

mod batch;
mod contact;
mod engine;
mod env;
mod error;
pub mod expert;
pub mod params;
mod physics;
pub mod replay;

use serde::{Deserialize, Serialize};

pub use batch::BatchEnv;
pub use engine::ContactModel;
pub use env::PointMazeEnv;
pub use error::{Result, SimError};
pub use physics::Physics;

/// A goal-env observation: `observation = [x, y, vx, vy]`, `achieved_goal = [x, y]`,
/// `desired_goal = [gx, gy]` (world metres, m/s).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Obs {
    pub observation: [f32; 4],
    pub achieved_goal: [f32; 2],
    pub desired_goal: [f32; 2],
}

/// The outcome of one step.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct StepResult {
    /// The observation after the step (before any auto-reset).
    pub obs: Obs,
    /// Sparse reward: 0 within the success radius, -1 otherwise.
    pub reward: f32,
    /// The goal was reached and the settings end episodes on success.
    pub terminated: bool,
    /// The step limit was reached.
    pub truncated: bool,
    /// The ball is within the success radius of the goal.
    pub success: bool,
}
