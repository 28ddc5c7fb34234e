//! [`ExpertModel`]: the true generative model of expert traces, as a [`GoalModel`].
//!
//! The expert (`gdgr_sim::expert`) acts `a = clip(mean_action(obs) + N(0, noise_std^2), -1, 1)`.
//! So for each candidate goal this model builds that goal's expert once and scores an action by
//! the clipped Gaussian around the expert's mean ([`crate::math::clipped_gaussian_log_lik`]):
//! the exact likelihood, the recognition ceiling. Its value is a time-to-go: minus the geodesic
//! distance (exact shortest path for the ball, [`crate::geodesic`]) divided by a speed, in steps.

use gdgr_core::consts::{BALL_RADIUS, DT, VELOCITY_LIMIT};
use gdgr_core::{Goal, Maze};
use gdgr_sim::expert::{Expert, ExpertParams};
use serde::{Deserialize, Serialize};

use crate::error::{RecognizeError, Result};
use crate::geodesic::{Geodesic, GoalField};
use crate::math::{DEFAULT_CLIP_BOUND_TOL, clipped_gaussian_log_lik2};
use crate::model::{GoalModel, ModelError, check_len};

/// Value of a goal that cannot be reached from the state (steps); finite so differences stay 0.
pub const UNREACHABLE_STEPS: f32 = 1.0e6;

/// Settings of the expert model (what it assumes about the observed expert).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExpertModelConfig {
    /// The expert's action noise standard deviation assumed by the likelihood.
    pub noise_std: f32,
    /// The likelihood's standard deviation is `max(noise_std, sigma_floor)`: a deterministic
    /// expert (noise 0) would otherwise give a point mass.
    pub sigma_floor: f32,
    /// A component within this of +-1 counts as clipped (scored by the tail mass).
    pub bound_tol: f32,
    /// Speed dividing the geodesic distance in the value, m/s (the velocity clip by default).
    pub speed: f32,
    /// Clearance of the geodesic: the ball's radius by default, metres.
    pub clearance: f32,
}

impl Default for ExpertModelConfig {
    fn default() -> Self {
        Self {
            noise_std: 0.1,
            sigma_floor: 0.05,
            bound_tol: DEFAULT_CLIP_BOUND_TOL as f32,
            speed: VELOCITY_LIMIT,
            clearance: BALL_RADIUS,
        }
    }
}

/// One expert per candidate goal, plus the maze's geodesic distances.
#[derive(Debug, Clone)]
pub struct ExpertModel {
    goals: Vec<[f32; 2]>,
    experts: Vec<Expert>,
    fields: Vec<GoalField>,
    geo: Geodesic,
    maze: Maze,
    sigma: f32,
    cfg: ExpertModelConfig,
    /// Expert gains (noise excluded: the model only uses the mean action).
    params: ExpertParams,
}

impl ExpertModel {
    /// Builds the experts for `goals` with default gains and the noise given in `cfg`.
    pub fn new(maze: &Maze, goals: &[Goal], cfg: ExpertModelConfig) -> Result<Self> {
        Self::with_params(maze, goals, cfg, ExpertParams::default())
    }

    /// Same with explicit expert gains (`params.noise_std` is ignored: `cfg.noise_std` is used).
    pub fn with_params(
        maze: &Maze,
        goals: &[Goal],
        cfg: ExpertModelConfig,
        params: ExpertParams,
    ) -> Result<Self> {
        let bad = |what: &'static str, v: f32| RecognizeError::Config {
            what,
            reason: format!("must be a finite number > 0 (>= 0 for noise_std), got {v}"),
        };
        if !(cfg.noise_std.is_finite() && cfg.noise_std >= 0.0) {
            return Err(bad("expert model noise_std", cfg.noise_std));
        }
        for (what, v) in [
            ("expert model sigma_floor", cfg.sigma_floor),
            ("expert model speed", cfg.speed),
            ("expert model bound_tol", cfg.bound_tol),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(what, v));
            }
        }
        if !(cfg.clearance.is_finite() && cfg.clearance >= 0.0 && cfg.clearance < 0.5) {
            return Err(RecognizeError::Config {
                what: "expert model clearance",
                reason: format!("must be in [0, 0.5) metres, got {}", cfg.clearance),
            });
        }
        let params = ExpertParams {
            noise_std: 0.0,
            ..params
        };
        let geo = Geodesic::new(maze, cfg.clearance);
        let mut experts = Vec::with_capacity(goals.len());
        let mut fields = Vec::with_capacity(goals.len());
        for (i, g) in goals.iter().enumerate() {
            let e = Expert::new(maze, g.0, params, 0).map_err(|e| RecognizeError::BadGoal {
                index: i,
                reason: e.to_string(),
            })?;
            experts.push(e);
            fields.push(geo.goal_field(g.0));
        }
        Ok(Self {
            goals: goals.iter().map(|g| g.0).collect(),
            experts,
            fields,
            geo,
            maze: maze.clone(),
            sigma: cfg.noise_std.max(cfg.sigma_floor),
            cfg,
            params,
        })
    }

    pub fn config(&self) -> &ExpertModelConfig {
        &self.cfg
    }

    /// The expert gains the model assumes.
    pub fn params(&self) -> &ExpertParams {
        &self.params
    }

    /// The likelihood's standard deviation, `max(noise_std, sigma_floor)`.
    pub fn sigma(&self) -> f32 {
        self.sigma
    }

    /// Geodesic distance from `p` to each built goal (metres).
    pub fn geodesic_distances(&self, p: [f32; 2], out: &mut [f32]) {
        self.geo.distances(p, &self.fields, out);
    }

    /// Index of each requested goal among the built ones (exact match).
    fn index_of(&self, goal: [f32; 2]) -> Result<usize, ModelError> {
        self.goals
            .iter()
            .position(|g| {
                g[0].to_bits() == goal[0].to_bits() && g[1].to_bits() == goal[1].to_bits()
            })
            .ok_or(ModelError::UnknownGoal { goal })
    }

    /// Runs `f(i_request, i_built)` for every requested goal; the identity when `goals` is the
    /// built list (the usual case, no search).
    fn for_each_goal(
        &self,
        goals: &[[f32; 2]],
        mut f: impl FnMut(usize, usize),
    ) -> Result<(), ModelError> {
        if goals == self.goals.as_slice() {
            (0..goals.len()).for_each(|i| f(i, i));
            return Ok(());
        }
        let idx: Vec<usize> = goals
            .iter()
            .map(|g| self.index_of(*g))
            .collect::<Result<_, _>>()?;
        idx.into_iter().enumerate().for_each(|(i, k)| f(i, k));
        Ok(())
    }
}

impl GoalModel for ExpertModel {
    fn action_log_likelihood(
        &self,
        obs: [f32; 4],
        action: [f32; 2],
        goals: &[[f32; 2]],
        out: &mut [f32],
    ) -> Result<(), ModelError> {
        check_len("action_log_likelihood", goals.len(), out.len())?;
        let tol = self.cfg.bound_tol as f64;
        self.for_each_goal(goals, |i, k| {
            let m = self.experts[k].mean_action(obs);
            out[i] = clipped_gaussian_log_lik2(m, self.sigma, action, tol) as f32;
        })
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
            "action_log_likelihood_scaled",
            goals.len() * scales.len(),
            out.len(),
        )?;
        let tol = self.cfg.bound_tol as f64;
        let ns = scales.len();
        self.for_each_goal(goals, |i, k| {
            let m = self.experts[k].mean_action(obs);
            for (j, s) in scales.iter().enumerate() {
                out[i * ns + j] = clipped_gaussian_log_lik2(m, self.sigma * s, action, tol) as f32;
            }
        })
    }

    fn value(&self, obs: [f32; 4], goals: &[[f32; 2]], out: &mut [f32]) -> Result<(), ModelError> {
        check_len("value", goals.len(), out.len())?;
        let step_len = self.cfg.speed * DT;
        let to_steps = |d: f32| {
            if d.is_finite() {
                -d / step_len
            } else {
                -UNREACHABLE_STEPS
            }
        };
        if goals == self.goals.as_slice() {
            self.geo.distances([obs[0], obs[1]], &self.fields, out);
            out.iter_mut().for_each(|v| *v = to_steps(*v));
            return Ok(());
        }
        let fields: Vec<GoalField> = goals
            .iter()
            .map(|g| self.index_of(*g).map(|k| self.fields[k].clone()))
            .collect::<Result<_, _>>()?;
        self.geo.distances([obs[0], obs[1]], &fields, out);
        out.iter_mut().for_each(|v| *v = to_steps(*v));
        Ok(())
    }

    fn mean_action(
        &self,
        obs: [f32; 4],
        goals: &[[f32; 2]],
        out: &mut [[f32; 2]],
    ) -> Result<(), ModelError> {
        check_len("mean_action", goals.len(), out.len())?;
        self.for_each_goal(goals, |i, k| out[i] = self.experts[k].mean_action(obs))
    }

    fn action_spread(
        &self,
        _obs: [f32; 4],
        goals: &[[f32; 2]],
        out: &mut [[f32; 2]],
    ) -> Result<(), ModelError> {
        check_len("action_spread", goals.len(), out.len())?;
        self.for_each_goal(goals, |i, _| out[i] = [self.sigma; 2])
    }

    fn name(&self) -> &str {
        "expert"
    }

    fn maze(&self) -> Option<&Maze> {
        Some(&self.maze)
    }
}
