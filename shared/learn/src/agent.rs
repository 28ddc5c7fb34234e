//! Observed agents: the traces a recognizer is asked to explain.
//!
//! Two kinds, as the recognizer's evaluation and the main job use them: the expert controller
//! with Gaussian action noise (`gdgr_recognize::trace::expert_trace`), and the goal-conditioned
//! policy sampling stochastically from its tanh-squashed Gaussian ([`policy_trace`]).

use gdgr_core::consts::ACT_DIM;
use gdgr_core::{EnvConfig, GoalMode, Maze, StartMode};
use gdgr_recognize::trace::{Trace, expert_trace};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::error::{LearnError, Result};
use crate::policy::Policy;
use crate::sim::PointMazeEnv;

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

/// The GC policy conditioned on `goal`, sampling stochastically (seeded).
pub fn policy_trace(
    policy: &Policy,
    maze: &Maze,
    start: [f32; 2],
    goal: [f32; 2],
    seed: u64,
    max_steps: u32,
) -> Result<Trace> {
    if max_steps == 0 {
        return Err(LearnError::Config("max_steps must be at least 1".into()));
    }
    let cfg = EnvConfig {
        max_episode_steps: max_steps,
        goal: GoalMode::Fixed(goal),
        start: StartMode::Fixed(start),
        ..EnvConfig::default()
    };
    let sim = |e: crate::sim::SimError| LearnError::Sim(e.to_string());
    let mut env = PointMazeEnv::new(maze, cfg, seed).map_err(sim)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
    let obs = env.reset_to(start, goal).map_err(sim)?;
    let mut states = vec![obs.observation];
    let mut actions = Vec::new();
    let mut success = false;
    for _ in 0..max_steps {
        let s = *states.last().expect("states is never empty");
        let out = policy.forward(&[s], &[goal])[0];
        let mut a = [0.0f32; ACT_DIM];
        for (k, ak) in a.iter_mut().enumerate() {
            let eps: f32 = StandardNormal.sample(&mut rng);
            *ak = (out.mean[k] + out.log_std[k].exp() * eps).tanh();
        }
        let r = env.step(a).map_err(sim)?;
        actions.push(a);
        states.push(r.obs.observation);
        if r.success {
            success = true;
            break;
        }
        if r.truncated {
            break;
        }
    }
    Ok(Trace {
        start,
        goal,
        states,
        actions,
        success,
    })
}
