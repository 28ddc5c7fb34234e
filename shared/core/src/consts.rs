//! The one place for the domain's constants (Gymnasium-Robotics PointMaze, MuJoCo `point.xml`).
//!
//! Each value cites the fact it reproduces; see `docs/SIMULATOR.md`.

/// Ball radius, metres.
pub const BALL_RADIUS: f32 = 0.1;
/// Ball mass, kg: a sphere of radius 0.1 m at density 1000 kg/m^3 (4/3 * pi * 0.1^3 * 1000).
pub const BALL_MASS: f32 = 4.188_790_2;
/// Joint damping on each slide joint, N s/m. MuJoCo's Euler integrator applies it implicitly.
pub const JOINT_DAMPING: f32 = 1.0;
/// Motor gear: force = ACTION_GEAR * action, newtons.
pub const ACTION_GEAR: f32 = 100.0;
/// Bound of each action component; actions are clipped to [-ACTION_LIMIT, ACTION_LIMIT].
pub const ACTION_LIMIT: f32 = 1.0;
/// Simulation timestep, seconds (frame_skip 1: one env step is one physics step).
pub const DT: f32 = 0.01;
/// Each velocity component is clipped to [-VELOCITY_LIMIT, VELOCITY_LIMIT] m/s before every step.
pub const VELOCITY_LIMIT: f32 = 5.0;
/// Side of a maze cell, metres (`maze_size_scaling` = 1).
pub const CELL_SIZE: f32 = 1.0;
/// Half extent of a wall box, metres.
pub const WALL_HALF_EXTENT: f32 = 0.5 * CELL_SIZE;
/// Success radius of Gymnasium-Robotics PointMaze, metres (the paper's appendix says 0.5).
pub const DEFAULT_SUCCESS_THRESHOLD: f32 = 0.45;
/// Reset noise: start and goal are cell centres plus U(-RESET_NOISE, RESET_NOISE) per axis.
pub const RESET_NOISE: f32 = 0.25;
/// The start is resampled until it is more than this far from the goal, metres.
pub const MIN_START_GOAL_DISTANCE: f32 = 0.5;
/// Episode limit used by the paper (the peer library registers 900).
pub const DEFAULT_MAX_EPISODE_STEPS: u32 = 1000;
/// Sparse reward inside the success radius.
pub const REWARD_SUCCESS: f32 = 0.0;
/// Sparse reward outside the success radius.
pub const REWARD_STEP: f32 = -1.0;
/// Observation width: [x, y, vx, vy].
pub const OBS_DIM: usize = 4;
/// Goal width: [gx, gy].
pub const GOAL_DIM: usize = 2;
/// Action width: [ax, ay].
pub const ACT_DIM: usize = 2;
/// Fewest candidate goals of a recognition task: with one there is nothing to recognize (its
/// posterior is 1 whatever the agent does). The one rule for `gdgr recognize`, `gdgr feed`, task
/// sequence files and a live task's start ([`crate::goal::check_task_goals`]); adaptation
/// (`gdgr adapt`) is per goal and takes one.
pub const MIN_TASK_GOALS: usize = 2;
/// Most candidate goals of one task (the wire's capacity, `gdgr_msg::MAX_GOALS`).
pub const MAX_TASK_GOALS: usize = 32;
/// Two goals closer than this (metres) are the same goal: a task that lists one twice splits its
/// posterior between the copies, so it is refused ([`crate::goal::first_duplicate`]).
pub const SAME_GOAL_DISTANCE: f32 = 1e-3;
/// Rows of an observation file whose velocity has a component beyond this (m/s) are not a
/// Point Maze ball: the simulator clips each component to [`VELOCITY_LIMIT`] before every step
/// and one step adds at most ACTION_GEAR / BALL_MASS * DT = 0.24 m/s, so twice the clip is out of
/// reach of any trace it can make. Such rows are skipped with a warning and counted.
pub const MAX_PLAUSIBLE_VELOCITY: f32 = 2.0 * VELOCITY_LIMIT;
/// The observed agent a recognition is about when none is named (`gdgr recognize --agent`, a
/// live task's agent field).
pub const DEFAULT_AGENT: &str = "default";
/// Longest observed-agent name, bytes (letters, digits, `-`, `_`, `.`).
pub const MAX_AGENT_NAME: usize = 64;

/// Whether `name` is a valid observed-agent name: 1 to [`MAX_AGENT_NAME`] bytes of ASCII
/// letters, digits, `-`, `_` and `.`.
pub fn is_agent_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= MAX_AGENT_NAME
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

/// Widest and tallest map, cells (a map file beyond it is refused naming the line): the sizes a
/// task may carry, and what keeps a mistaken file (a log, a picture) from becoming a domain.
pub const MAX_MAZE_SIDE: usize = 32;
