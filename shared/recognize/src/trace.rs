//! Observed traces: generating them with the expert, and sampling partial observability.

use gdgr_core::{EnvConfig, GoalMode, Maze, StartMode};
use gdgr_sim::PointMazeEnv;
use gdgr_sim::expert::{Expert, ExpertParams};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{RecognizeError, Result};
use crate::recognizer::Observation;

/// One episode: `states[t]` is the state before `actions[t]`; `states` has one more entry (the
/// state after the last action).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    pub start: [f32; 2],
    pub goal: [f32; 2],
    pub states: Vec<[f32; 4]>,
    pub actions: Vec<[f32; 2]>,
    /// The goal was reached (within the success radius).
    pub success: bool,
}

impl Trace {
    /// Number of actions (steps).
    pub fn len(&self) -> usize {
        self.actions.len()
    }
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Every step as an observation with its action, steps `0..len`, then the final state
    /// (step `len`, no action).
    pub fn observations(&self) -> Vec<Observation> {
        self.states
            .iter()
            .enumerate()
            .map(|(t, s)| Observation::new(t as u64, *s, self.actions.get(t).copied()))
            .collect()
    }

    /// The same without actions (state-only observability).
    pub fn states_only(&self) -> Vec<Observation> {
        self.observations()
            .into_iter()
            .map(Observation::without_action)
            .collect()
    }
}

/// Runs the expert for `goal` from `start` (exact points, world metres) in `PointMazeEnv` until it
/// reaches the goal or `max_steps` steps. `noise` is the expert's action noise std; `seed` drives it.
pub fn expert_trace(
    maze: &Maze,
    start: [f32; 2],
    goal: [f32; 2],
    noise: f32,
    seed: u64,
    max_steps: u32,
) -> Result<Trace> {
    expert_trace_with(
        maze,
        start,
        goal,
        ExpertParams {
            noise_std: noise,
            ..Default::default()
        },
        seed,
        max_steps,
    )
}

/// [`expert_trace`] with explicit expert gains (an observed agent unlike the model's expert).
pub fn expert_trace_with(
    maze: &Maze,
    start: [f32; 2],
    goal: [f32; 2],
    params: ExpertParams,
    seed: u64,
    max_steps: u32,
) -> Result<Trace> {
    let mut expert = Expert::new(maze, goal, params, seed)?;
    run_trace(maze, start, goal, seed, max_steps, |s| expert.act(s))
}

/// One episode of the agent `act` (state -> action) from `start` toward `goal` (exact points,
/// world metres) in `PointMazeEnv` seeded with `seed`, until the goal is reached or the episode
/// is truncated at `max_steps` steps. The loop every observed agent shares.
pub fn run_trace(
    maze: &Maze,
    start: [f32; 2],
    goal: [f32; 2],
    seed: u64,
    max_steps: u32,
    mut act: impl FnMut([f32; 4]) -> [f32; 2],
) -> Result<Trace> {
    if max_steps == 0 {
        return Err(RecognizeError::Config {
            what: "max_steps",
            reason: "must be at least 1".into(),
        });
    }
    let cfg = EnvConfig {
        max_episode_steps: max_steps,
        goal: GoalMode::Fixed(goal),
        start: StartMode::Fixed(start),
        ..EnvConfig::default()
    };
    let mut env = PointMazeEnv::new(maze, cfg, seed)?;
    let obs = env.reset_to(start, goal)?;
    let mut states = vec![obs.observation];
    let mut actions = Vec::new();
    let mut success = false;
    for _ in 0..max_steps {
        let s = *states.last().expect("non-empty");
        let a = act(s);
        let r = env.step(a)?;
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

fn check_fraction(fraction: f64) -> Result<()> {
    if fraction.is_finite() && fraction > 0.0 && fraction <= 1.0 {
        Ok(())
    } else {
        Err(RecognizeError::Config {
            what: "observability",
            reason: format!("must be in (0, 1], got {fraction}"),
        })
    }
}

/// How many of `n` observations a fraction keeps: `round(fraction * n)`, at least 1.
pub fn kept(n: usize, fraction: f64) -> usize {
    ((fraction * n as f64).round() as usize).clamp(1.min(n), n)
}

/// The first `round(fraction * n)` observations (consecutive observability), steps kept.
pub fn prefix(obs: &[Observation], fraction: f64) -> Result<Vec<Observation>> {
    check_fraction(fraction)?;
    Ok(obs[..kept(obs.len(), fraction)].to_vec())
}

/// A uniform random subset of `round(fraction * n)` observations in their original order
/// (non-consecutive observability), steps kept.
pub fn sorted_random_subset(
    obs: &[Observation],
    fraction: f64,
    rng: &mut impl Rng,
) -> Result<Vec<Observation>> {
    check_fraction(fraction)?;
    let k = kept(obs.len(), fraction);
    let mut idx = rand::seq::index::sample(rng, obs.len(), k).into_vec();
    idx.sort_unstable();
    Ok(idx.into_iter().map(|i| obs[i]).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn obs(n: usize) -> Vec<Observation> {
        (0..n)
            .map(|t| Observation::new(t as u64, [t as f32, 0.0, 0.0, 0.0], Some([0.0, 0.0])))
            .collect()
    }

    #[test]
    fn prefix_and_subset_keep_true_steps() {
        let o = obs(10);
        assert_eq!(prefix(&o, 0.3).unwrap().len(), 3);
        assert_eq!(prefix(&o, 1.0).unwrap(), o);
        assert_eq!(prefix(&o, 0.01).unwrap().len(), 1);
        assert!(
            prefix(&o, 0.0).is_err() && prefix(&o, 1.5).is_err() && prefix(&o, f64::NAN).is_err()
        );
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let s = sorted_random_subset(&o, 0.5, &mut rng).unwrap();
        assert_eq!(s.len(), 5);
        assert!(s.windows(2).all(|w| w[0].step < w[1].step));
        for x in &s {
            assert_eq!(x.state[0] as u64, x.step.unwrap());
        }
        assert_eq!(sorted_random_subset(&o, 1.0, &mut rng).unwrap(), o);
    }
}
