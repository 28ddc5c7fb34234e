//! The goal-conditioned model the recognizer scores candidate goals with.
//!
//! Every method is batched over the candidate goals: one call scores one observation against all
//! of them (one forward pass of a learned policy). Implementations: [`crate::ExpertModel`] (the
//! true generative model of expert traces) here; the learned SAC policy in the learner crate.

/// Why a model could not answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// The model does not provide this quantity (e.g. an action spread for a deterministic model).
    #[error("the model does not provide {0}")]
    Unsupported(&'static str),
    /// A goal the model was not built for.
    #[error("the model has no policy for goal ({}, {})", goal[0], goal[1])]
    UnknownGoal { goal: [f32; 2] },
    /// `out` is not one entry per goal.
    #[error("{what}: {got} output slots for {goals} goals")]
    OutputLength {
        what: &'static str,
        goals: usize,
        got: usize,
    },
    /// Anything else (a failed forward pass, ...).
    #[error("{0}")]
    Other(String),
}

/// A goal-conditioned policy (and value) queried for many candidate goals at once.
///
/// Contract, for `n = goals.len()`; `out` has exactly `n` entries and `out[i]` is for `goals[i]`:
/// - [`GoalModel::action_log_likelihood`]: `ln p(action | obs, goal)`, a density over the open
///   action box with atoms at the bounds +-1 (see [`crate::math`]): the same reference measure
///   for every goal, so the values are comparable across goals. Must be finite (use the tail mass
///   of a clipped action, not `-inf`).
/// - [`GoalModel::value`]: `V(obs, goal)` in env steps, negative: minus the expected number of
///   steps still needed to reach `goal` from `obs` (higher = closer). A discounted value `V_gamma`
///   (about `-(1 - gamma^k) / (1 - gamma)` with -1/0 rewards) converts with
///   [`discounted_value_to_steps`]. The recognizer uses differences of it as state-only evidence.
/// - [`GoalModel::mean_action`]: the policy's mean (deterministic) action in [-1, 1]^2.
/// - [`GoalModel::action_spread`] (optional): the per-component standard deviation of the action
///   around the mean, for the z-score distance.
pub trait GoalModel {
    fn action_log_likelihood(
        &self,
        obs: [f32; 4],
        action: [f32; 2],
        goals: &[[f32; 2]],
        out: &mut [f32],
    ) -> Result<(), ModelError>;

    fn value(&self, obs: [f32; 4], goals: &[[f32; 2]], out: &mut [f32]) -> Result<(), ModelError>;

    fn mean_action(
        &self,
        obs: [f32; 4],
        goals: &[[f32; 2]],
        out: &mut [[f32; 2]],
    ) -> Result<(), ModelError>;

    fn action_spread(
        &self,
        _obs: [f32; 4],
        _goals: &[[f32; 2]],
        _out: &mut [[f32; 2]],
    ) -> Result<(), ModelError> {
        Err(ModelError::Unsupported(
            "an action spread (needed by the gr_libs z-score)",
        ))
    }

    /// `ln p_k(action | obs, goal)` for copies of the model whose action spread is multiplied by
    /// each of `scales` (1 = the model itself; 2 = twice the standard deviation): `out[i *
    /// scales.len() + k]` for goal `i` and scale `k`. The marginal scorer integrates the observed
    /// agent's temperature over these ([`crate::marginal`]). Optional: a model without a spread
    /// answers [`ModelError::Unsupported`] and is scored at scale 1.
    fn action_log_likelihood_scaled(
        &self,
        _obs: [f32; 4],
        _action: [f32; 2],
        _goals: &[[f32; 2]],
        _scales: &[f32],
        _out: &mut [f32],
    ) -> Result<(), ModelError> {
        Err(ModelError::Unsupported("a scalable action spread"))
    }

    /// A short name for logs and reports.
    fn name(&self) -> &str {
        "model"
    }

    /// The maze the model was made for, if it knows it: lets the recognizer infer actions from
    /// consecutive states away from walls ([`crate::dynamics`]).
    fn maze(&self) -> Option<&gdgr_core::Maze> {
        None
    }
}

/// A model that knows only the maze: no actions, no values. With [`crate::Scorer::Marginal`] it
/// gives heading and end-of-trace evidence alone (a maze without a trained policy).
#[derive(Debug, Clone)]
pub struct MazeOnly(pub gdgr_core::Maze);

impl GoalModel for MazeOnly {
    fn action_log_likelihood(
        &self,
        _obs: [f32; 4],
        _action: [f32; 2],
        _goals: &[[f32; 2]],
        _out: &mut [f32],
    ) -> Result<(), ModelError> {
        Err(ModelError::Unsupported(
            "action likelihoods (a maze-only model)",
        ))
    }

    fn value(
        &self,
        _obs: [f32; 4],
        _goals: &[[f32; 2]],
        _out: &mut [f32],
    ) -> Result<(), ModelError> {
        Err(ModelError::Unsupported("values (a maze-only model)"))
    }

    fn mean_action(
        &self,
        _obs: [f32; 4],
        _goals: &[[f32; 2]],
        _out: &mut [[f32; 2]],
    ) -> Result<(), ModelError> {
        Err(ModelError::Unsupported("mean actions (a maze-only model)"))
    }

    fn name(&self) -> &str {
        "maze-only"
    }

    fn maze(&self) -> Option<&gdgr_core::Maze> {
        Some(&self.0)
    }
}

/// Converts a discounted value `V = -(1 - gamma^k) / (1 - gamma)` (reward -1 per step until the
/// goal) into `-k`, the steps-to-go units of [`GoalModel::value`]. Values at or below the
/// asymptote `-1 / (1 - gamma)` map to `-max_steps`.
pub fn discounted_value_to_steps(v: f32, gamma: f32, max_steps: f32) -> f32 {
    let x = 1.0 + (1.0 - gamma as f64) * v.min(0.0) as f64; // = gamma^k
    if x <= 0.0 {
        return -max_steps;
    }
    let k = x.ln() / (gamma as f64).ln();
    -(k as f32).clamp(0.0, max_steps)
}

/// Checks that `out` has one slot per goal.
pub fn check_len(what: &'static str, goals: usize, got: usize) -> Result<(), ModelError> {
    if goals == got {
        Ok(())
    } else {
        Err(ModelError::OutputLength { what, goals, got })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discounted_values_convert_to_steps() {
        let g = 0.99f32;
        for k in [0u32, 1, 10, 100, 300] {
            let v = -(1.0 - g.powi(k as i32)) / (1.0 - g);
            let s = discounted_value_to_steps(v, g, 1000.0);
            assert!(
                (s + k as f32).abs() < 0.05 * (k as f32).max(1.0),
                "k {k}: {s}"
            );
        }
        assert_eq!(discounted_value_to_steps(-150.0, g, 1000.0), -1000.0);
    }
}
