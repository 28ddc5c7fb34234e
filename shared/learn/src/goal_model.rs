//! The learned policy as the recognizer's [`GoalModel`]: one batched actor (and critic) forward
//! pass over all candidate goals per observation.

use gdgr_core::Maze;
use gdgr_recognize::math::{Scales, TanhActionLik, tanh_gaussian_log_lik};
use gdgr_recognize::model::{GoalModel, ModelError, check_len, discounted_value_to_steps};

use crate::host_actor::HostActor;
use crate::policy::{ActorOut, Policy, PolicyMeta};

/// Actions within this distance of +-1 are scored by the mass of the bound region (a policy that
/// saturates puts finite probability there; the density alone would be infinite or zero).
pub const BOUND_TOLERANCE: f64 = 1e-3;

/// The action-model name of the GC policy (what observer model weights are keyed by).
pub const GC_POLICY_MODEL: &str = "gc-policy";

/// A GC policy conditioned on each candidate goal in turn. Its actor runs on the host
/// ([`HostActor`], a snapshot of the weights taken here).
pub struct PolicyGoalModel {
    policy: Policy,
    host: HostActor,
    maze: Maze,
    gamma: f32,
    max_steps: f32,
}

impl PolicyGoalModel {
    /// `maze` must be the one the policy was trained on (checked by the caller with
    /// [`PolicyMeta::check_matches`]).
    pub fn new(policy: Policy, meta: &PolicyMeta, maze: Maze) -> Self {
        // the policy reads the maze it scores in (a local input: its walls and paths)
        let policy = policy.for_maze(&maze);
        Self {
            host: HostActor::new(&policy.actor),
            policy,
            maze,
            gamma: meta.config.gamma,
            max_steps: meta.env.max_episode_steps as f32,
        }
    }

    pub fn policy(&self) -> &Policy {
        &self.policy
    }

    /// The actor's outputs for `obs` and each goal.
    fn actor(&self, obs: [f32; 4], goals: &[[f32; 2]]) -> Vec<ActorOut> {
        self.policy.forward_host(&self.host, &[obs], goals)
    }
}

impl GoalModel for PolicyGoalModel {
    fn action_log_likelihood(
        &self,
        obs: [f32; 4],
        action: [f32; 2],
        goals: &[[f32; 2]],
        out: &mut [f32],
    ) -> Result<(), ModelError> {
        check_len("action log-likelihood", goals.len(), out.len())?;
        for (o, a) in out.iter_mut().zip(self.actor(obs, goals)) {
            *o = tanh_gaussian_log_lik(a.mean, a.log_std, action, BOUND_TOLERANCE) as f32;
        }
        Ok(())
    }

    fn action_log_likelihood_scaled(
        &self,
        obs: [f32; 4],
        action: [f32; 2],
        goals: &[[f32; 2]],
        scales: &[f32],
        out: &mut [f32],
    ) -> Result<(), ModelError> {
        check_len(
            "scaled action log-likelihood",
            goals.len() * scales.len(),
            out.len(),
        )?;
        let ns = scales.len();
        let lik = TanhActionLik::new(action, BOUND_TOLERANCE);
        let scales = Scales::new(scales);
        for (a, o) in self.actor(obs, goals).into_iter().zip(out.chunks_mut(ns)) {
            lik.log_lik_scaled(a.mean, a.log_std, &scales, o);
        }
        Ok(())
    }

    fn value(&self, obs: [f32; 4], goals: &[[f32; 2]], out: &mut [f32]) -> Result<(), ModelError> {
        check_len("value", goals.len(), out.len())?;
        for (o, v) in out.iter_mut().zip(self.policy.value(&[obs], goals)) {
            *o = discounted_value_to_steps(v, self.gamma, self.max_steps);
        }
        Ok(())
    }

    fn mean_action(
        &self,
        obs: [f32; 4],
        goals: &[[f32; 2]],
        out: &mut [[f32; 2]],
    ) -> Result<(), ModelError> {
        check_len("mean action", goals.len(), out.len())?;
        for (o, a) in out.iter_mut().zip(self.actor(obs, goals)) {
            *o = a.deterministic();
        }
        Ok(())
    }

    fn action_spread(
        &self,
        obs: [f32; 4],
        goals: &[[f32; 2]],
        out: &mut [[f32; 2]],
    ) -> Result<(), ModelError> {
        check_len("action spread", goals.len(), out.len())?;
        for (o, a) in out.iter_mut().zip(self.actor(obs, goals)) {
            *o = [a.log_std[0].exp(), a.log_std[1].exp()];
        }
        Ok(())
    }

    fn name(&self) -> &str {
        GC_POLICY_MODEL
    }

    fn maze(&self) -> Option<&Maze> {
        Some(&self.maze)
    }
}
