//! Environment settings: everything that defines one Point Maze task family besides the physics
//! constants in [`crate::consts`].

use serde::{Deserialize, Serialize};

use crate::consts::*;
use crate::error::{CoreError, Result};
use crate::hash::fnv1a;
use crate::maze::Maze;

/// How the goal is chosen at each reset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case", tag = "kind", content = "at")]
pub enum GoalMode {
    /// A fresh goal from all free cells (plus reset noise) at every reset: goal-conditioned training.
    #[default]
    Random,
    /// One fixed goal, in world metres, no noise: goal-directed training and evaluation.
    Fixed([f32; 2]),
}

/// How the start is chosen at each reset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case", tag = "kind", content = "at")]
pub enum StartMode {
    /// A random free cell centre plus reset noise, resampled until far enough from the goal.
    #[default]
    Random,
    /// This cell centre (world metres) plus reset noise.
    Fixed([f32; 2]),
}

/// Settings of one Point Maze environment. Defaults are the paper's / Gymnasium-Robotics'.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvConfig {
    /// Success radius, metres.
    pub success_threshold: f32,
    /// Steps before truncation.
    pub max_episode_steps: u32,
    /// Uniform reset noise per axis on start and goal, metres.
    pub reset_noise: f32,
    /// End the episode when the goal is reached (true), or keep going until the step limit.
    pub terminate_on_success: bool,
    pub goal: GoalMode,
    pub start: StartMode,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            success_threshold: DEFAULT_SUCCESS_THRESHOLD,
            max_episode_steps: DEFAULT_MAX_EPISODE_STEPS,
            reset_noise: RESET_NOISE,
            terminate_on_success: true,
            goal: GoalMode::Random,
            start: StartMode::Random,
        }
    }
}

impl EnvConfig {
    /// Checks the settings against a maze: positive finite threshold, a step limit, fixed points free.
    pub fn validate(&self, maze: &Maze) -> Result<()> {
        if !(self.success_threshold.is_finite() && self.success_threshold > 0.0) {
            return Err(CoreError::Invalid {
                what: "success_threshold",
                reason: format!(
                    "must be a positive number of metres, got {}",
                    self.success_threshold
                ),
            });
        }
        if self.max_episode_steps == 0 {
            return Err(CoreError::Invalid {
                what: "max_episode_steps",
                reason: "must be at least 1".into(),
            });
        }
        if !(self.reset_noise.is_finite() && (0.0..0.5).contains(&self.reset_noise)) {
            return Err(CoreError::Invalid {
                what: "reset_noise",
                reason: format!("must be in [0, 0.5) metres, got {}", self.reset_noise),
            });
        }
        if let GoalMode::Fixed(g) = self.goal {
            maze.check_free("goal", g, 0.0)?;
        }
        if let StartMode::Fixed(s) = self.start {
            maze.check_free("start", s, BALL_RADIUS)?;
        }
        Ok(())
    }

    /// Sparse reward for a position at `distance` from the goal.
    pub fn reward(&self, distance: f32) -> f32 {
        if distance <= self.success_threshold {
            REWARD_SUCCESS
        } else {
            REWARD_STEP
        }
    }
}

/// A fingerprint of the dynamics and reward: the maze grid, every physics constant and the success
/// radius. Policies and cached evaluations are valid only for the hash they were made under.
pub fn dynamics_hash(maze: &Maze, env: &EnvConfig) -> u64 {
    let text = format!(
        "{}|r{BALL_RADIUS}|m{BALL_MASS}|d{JOINT_DAMPING}|g{ACTION_GEAR}|dt{DT}|v{VELOCITY_LIMIT}|s{}|th{}",
        maze.to_ascii(),
        CELL_SIZE,
        env.success_threshold
    );
    fnv1a(text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers() {
        let e = EnvConfig::default();
        assert_eq!(e.max_episode_steps, 1000);
        assert_eq!(e.success_threshold, 0.45);
        assert_eq!(e.reward(0.3), 0.0);
        assert_eq!(e.reward(0.5), -1.0);
        assert!(e.validate(&Maze::builtin("four_rooms").unwrap()).is_ok());
    }

    #[test]
    fn bad_settings_are_named() {
        let m = Maze::builtin("four_rooms").unwrap();
        let e = EnvConfig {
            success_threshold: f32::NAN,
            ..Default::default()
        };
        assert!(
            e.validate(&m)
                .unwrap_err()
                .to_string()
                .contains("success_threshold")
        );
        let e = EnvConfig {
            goal: GoalMode::Fixed([0.0, 4.0]),
            ..Default::default()
        };
        assert!(
            e.validate(&m)
                .unwrap_err()
                .to_string()
                .contains("inside a wall")
        );
        let e = EnvConfig {
            max_episode_steps: 0,
            ..Default::default()
        };
        assert!(e.validate(&m).is_err());
    }

    #[test]
    fn hash_tracks_maze_and_threshold() {
        let m = Maze::builtin("four_rooms").unwrap();
        let e = EnvConfig::default();
        let h = dynamics_hash(&m, &e);
        assert_eq!(h, dynamics_hash(&m, &e.clone()));
        assert_ne!(h, dynamics_hash(&Maze::builtin("empty").unwrap(), &e));
        assert_ne!(
            h,
            dynamics_hash(
                &m,
                &EnvConfig {
                    success_threshold: 0.5,
                    ..e
                }
            )
        );
    }
}
