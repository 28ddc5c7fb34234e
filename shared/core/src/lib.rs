//! Domain types shared by every gdgr crate.
//!
//! This crate knows the Point Maze domain as data: maps, the cell/world coordinate frames, goals and
//! the environment settings. It never simulates, learns, stores or talks to another process.
//! Every constant of the domain lives in [`consts`], once.

#![forbid(unsafe_code)]

pub mod codes;
pub mod consts;
pub mod decision;
pub mod env;
pub mod error;
pub mod goal;
pub mod hash;
pub mod maze;
pub mod settle;
pub mod stats;
pub mod toml_file;
pub mod trajectory;

pub use codes::UnknownCode;
pub use decision::{DecisionKind, NO_REFUSAL_CODE, RefusalReason};
pub use env::{EnvConfig, GoalMode, StartMode, dynamics_hash};
pub use error::{CoreError, Result};
pub use goal::{
    Goal, check_distinct, check_task_goals, first_duplicate, parse_cells, parse_goal_cells,
    parse_goals, parse_points,
};
pub use maze::{Cell, Maze, MazeGenSpec, WallBox};
pub use settle::Settling;
