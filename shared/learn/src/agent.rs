//! Observed agents: the traces a recognizer is asked to explain.
//!
//! Two kinds, as the recognizer's evaluation and the main job use them: the expert controller
//! with Gaussian action noise (`gdgr_recognize::trace::expert_trace`), and the goal-conditioned
//! policy sampling stochastically from its tanh-squashed Gaussian ([`policy_trace`]).

use gdgr_core::Maze;
use gdgr_recognize::RecognizeError;
use gdgr_recognize::trace::{Trace, expert_trace, run_trace};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::error::{LearnError, Result};
use crate::policy::Policy;

/// Which agent to run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AgentSpec {
    /// The expert controller; `noise` is its action-noise standard deviation.
    Expert { noise: f32 },
    /// The goal-conditioned policy, sampling a ~ tanh(N(mean, std)) at every step.
    GcPolicy,
}

/// Runs `spec` from `start` toward `goal` (world metres) until success or `max_steps`.
/// `policy` is required for [`AgentSpec::GcPolicy`].
pub fn observed_trace(
    spec: AgentSpec,
    policy: Option<&Policy>,
    maze: &Maze,
    start: [f32; 2],
    goal: [f32; 2],
    seed: u64,
    max_steps: u32,
) -> Result<Trace> {
    match spec {
        AgentSpec::Expert { noise } => expert_trace(maze, start, goal, noise, seed, max_steps)
            .map_err(|e| LearnError::Config(format!("expert agent: {e}"))),
        AgentSpec::GcPolicy => {
            let policy = policy.ok_or_else(|| {
                LearnError::Config("a GC-policy agent needs a policy; none was loaded".into())
            })?;
            policy_trace(policy, maze, start, goal, seed, max_steps)
        }
    }
}

/// The GC policy conditioned on `goal`, sampling stochastically (seeded), acting in `maze` (a
/// local-input policy reads its walls and paths).
pub fn policy_trace(
    policy: &Policy,
    maze: &Maze,
    start: [f32; 2],
    goal: [f32; 2],
    seed: u64,
    max_steps: u32,
) -> Result<Trace> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
    let policy = &policy.for_maze(maze);
    run_trace(maze, start, goal, seed, max_steps, |s| {
        policy.forward(&[s], &[goal])[0].sample(&mut rng)
    })
    .map_err(|e| match e {
        RecognizeError::Config { what, reason } => LearnError::Config(format!("{what} {reason}")),
        e => LearnError::Sim(e.to_string()),
    })
}
