//! A goal-conditioned model of one observed agent, fitted to its demonstrations (behaviour
//! cloning in closed form).
//!
//! The agent's action is modelled in the frame of the shortest path to the goal: `u` is the
//! unit direction of the first leg of the geodesic from the ball to the goal
//! ([`Geodesic::distances_and_directions`]), `w` its left normal. With the features
//! `f = [1, s, v.u, v.w, s v.u]` (`s = min(d, SLOW_RADIUS) / SLOW_RADIUS`, `d` the geodesic
//! distance, `v` the velocity), the action's components along `u` and `w` are linear in `f`
//! plus isotropic Gaussian noise, clipped to [-1, 1]:
//!
//! `a = clip(R(u) W f + N(0, sigma^2 I), -1, 1)`.
//!
//! The model is rotation-invariant (what the agent learned heading east it applies heading
//! north) and fits any steering style that pushes along its route with its own gain, damping and
//! slowing-down: PD controllers, pure pursuit, tired humans. It is fitted by ridge regression from
//! sufficient statistics ([`ObserverStats`], 46 numbers whatever the number of demonstrations),
//! so an update costs one pass over the new trace and a 5x5 solve: well under a millisecond.
//! Actions the demonstration did not log are recovered by inverse dynamics
//! ([`crate::dynamics`]); steps near walls are skipped there.

use gdgr_core::{Goal, Maze};
use serde::{Deserialize, Serialize};

use crate::dynamics::infer_action;
use crate::geodesic::{Geodesic, GoalField};
use crate::math::{DEFAULT_CLIP_BOUND_TOL, clipped_gaussian_log_lik2};
use crate::model::{GoalModel, ModelError, check_len};
use crate::recognizer::Observation;

/// Number of features.
pub const FEATURES: usize = 5;
/// Within this geodesic distance of its goal an agent may slow down (metres).
pub const SLOW_RADIUS: f32 = 1.5;
/// Ridge penalty of the fit.
pub const RIDGE: f64 = 1e-2;
/// Smallest noise the model assumes (a deterministic agent is still not modelled exactly).
pub const SIGMA_FLOOR: f64 = 0.05;
/// Fewest scored steps before a model is used.
pub const MIN_STEPS: u64 = 50;
/// Layout version of [`ObserverState::to_stats`]: [`ObserverStats::to_vec`], then the heading
/// chords, the detour statistics (demonstrations weighed, summed detour responsibility), the
/// gate statistics (per learned part, the observer model then the heading prior: demonstrations
/// weighed, summed gain), the calibration statistics' head (demonstrations weighed, the number
/// of maps), the arrival statistics (traces learned from, those that ended within reach of a
/// candidate), then the heading log-likelihoods, then the calibration statistics (per
/// (temperature, floor) hypothesis of a calibration map ([`crate::calibration::CALIBRATION_MAPS`]), the summed log-loss). Formats 2 (without
/// the detour, gate, calibration and arrival statistics) and 3 (without the calibration and
/// arrival statistics) are still read.
pub const STATS_FORMAT: u32 = 4;
/// The layout before the calibration statistics.
const STATS_FORMAT_V3: u32 = 3;
/// The layout before the detour statistics.
const STATS_FORMAT_V2: u32 = 2;
/// Numbers in [`ObserverStats::to_vec`].
pub const REGRESSION_STATS: usize = FEATURES * FEATURES + 2 * FEATURES + 2;

/// Sufficient statistics of the regression: `X^T X`, `X^T Y`, `sum |y|^2`, the count.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObserverStats {
    pub xtx: [[f64; FEATURES]; FEATURES],
    /// Per output component (along the path, across it).
    pub xty: [[f64; FEATURES]; 2],
    pub yty: f64,
    pub n: u64,
}

impl Default for ObserverStats {
    fn default() -> Self {
        Self {
            xtx: [[0.0; FEATURES]; FEATURES],
            xty: [[0.0; FEATURES]; 2],
            yty: 0.0,
            n: 0,
        }
    }
}

impl ObserverStats {
    /// Flattened for the store: `xtx` row-major, `xty`, `yty`, `n`.
    pub fn to_vec(&self) -> Vec<f64> {
        let mut v: Vec<f64> = self.xtx.iter().flatten().copied().collect();
        v.extend(self.xty.iter().flatten());
        v.push(self.yty);
        v.push(self.n as f64);
        v
    }

    /// From [`ObserverStats::to_vec`]'s layout.
    pub fn from_slice(v: &[f64]) -> Result<Self, String> {
        let want = REGRESSION_STATS;
        if v.len() != want {
            return Err(format!(
                "observer statistics hold {} numbers, expected {want}",
                v.len()
            ));
        }
        if v.iter().any(|x| !x.is_finite()) || v[want - 1] < 0.0 {
            return Err("observer statistics hold a non-finite or negative count".into());
        }
        let mut s = Self::default();
        for i in 0..FEATURES {
            for j in 0..FEATURES {
                s.xtx[i][j] = v[i * FEATURES + j];
            }
        }
        let o = FEATURES * FEATURES;
        for k in 0..2 {
            for j in 0..FEATURES {
                s.xty[k][j] = v[o + k * FEATURES + j];
            }
        }
        s.yty = v[want - 2];
        s.n = v[want - 1] as u64;
        Ok(s)
    }

    fn add(&mut self, f: &[f64; FEATURES], y: [f64; 2]) {
        for i in 0..FEATURES {
            for j in 0..FEATURES {
                self.xtx[i][j] += f[i] * f[j];
            }
            self.xty[0][i] += f[i] * y[0];
            self.xty[1][i] += f[i] * y[1];
        }
        self.yty += y[0] * y[0] + y[1] * y[1];
        self.n += 1;
    }

    /// Adds every statistic of `other`.
    pub fn merge(&mut self, other: &ObserverStats) {
        for i in 0..FEATURES {
            for j in 0..FEATURES {
                self.xtx[i][j] += other.xtx[i][j];
            }
            for k in 0..2 {
                self.xty[k][i] += other.xty[k][i];
            }
        }
        self.yty += other.yty;
        self.n += other.n;
    }

    /// The ridge fit: weights per output component and the pooled noise std; `None` with fewer
    /// than [`MIN_STEPS`] steps.
    pub fn fit(&self) -> Option<ObserverFit> {
        if self.n < MIN_STEPS {
            return None;
        }
        let mut a = self.xtx;
        for (i, row) in a.iter_mut().enumerate() {
            row[i] += RIDGE;
        }
        let l = cholesky(&a)?;
        let mut w = [[0.0; FEATURES]; 2];
        let mut sse = self.yty;
        for (wk, xty) in w.iter_mut().zip(&self.xty) {
            *wk = cholesky_solve(&l, xty);
            // sse_k = y'y - 2 w'X'y + w'X'X w
            let xtxw: Vec<f64> = (0..FEATURES)
                .map(|i| (0..FEATURES).map(|j| self.xtx[i][j] * wk[j]).sum())
                .collect();
            let wxy: f64 = (0..FEATURES).map(|i| wk[i] * xty[i]).sum();
            let wxxw: f64 = (0..FEATURES).map(|i| wk[i] * xtxw[i]).sum();
            sse += -2.0 * wxy + wxxw;
        }
        let sigma = (sse.max(0.0) / (2.0 * self.n as f64))
            .sqrt()
            .max(SIGMA_FLOOR);
        Some(ObserverFit { w, sigma })
    }
}

/// Lower Cholesky factor of a symmetric positive-definite matrix.
fn cholesky(a: &[[f64; FEATURES]; FEATURES]) -> Option<[[f64; FEATURES]; FEATURES]> {
    let mut l = [[0.0; FEATURES]; FEATURES];
    for i in 0..FEATURES {
        for j in 0..=i {
            let s: f64 = (0..j).map(|k| l[i][k] * l[j][k]).sum();
            if i == j {
                let d = a[i][i] - s;
                if !(d > 0.0 && d.is_finite()) {
                    return None;
                }
                l[i][j] = d.sqrt();
            } else {
                l[i][j] = (a[i][j] - s) / l[j][j];
            }
        }
    }
    Some(l)
}

fn cholesky_solve(l: &[[f64; FEATURES]; FEATURES], b: &[f64; FEATURES]) -> [f64; FEATURES] {
    let mut y = [0.0; FEATURES];
    for i in 0..FEATURES {
        y[i] = (b[i] - (0..i).map(|k| l[i][k] * y[k]).sum::<f64>()) / l[i][i];
    }
    let mut x = [0.0; FEATURES];
    for i in (0..FEATURES).rev() {
        x[i] = (y[i] - (i + 1..FEATURES).map(|k| l[k][i] * x[k]).sum::<f64>()) / l[i][i];
    }
    x
}

/// A fitted model: `a = clip(R(u) W f + N(0, sigma^2 I))`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObserverFit {
    pub w: [[f64; FEATURES]; 2],
    pub sigma: f64,
}

/// The features and the path frame for one state and goal.
fn features(s: [f32; 4], d: f32, u: [f32; 2]) -> ([f64; FEATURES], [f64; 2], [f64; 2]) {
    let u = [u[0] as f64, u[1] as f64];
    let w = [-u[1], u[0]];
    let v = [s[2] as f64, s[3] as f64];
    let sl = (d.min(SLOW_RADIUS) / SLOW_RADIUS) as f64;
    let vu = v[0] * u[0] + v[1] * u[1];
    let vw = v[0] * w[0] + v[1] * w[1];
    ([1.0, sl, vu, vw, sl * vu], u, w)
}

/// The statistics of one demonstration toward `goal`: every observation with an action (logged,
/// or recovered from the next state), away from the goal itself (where the path direction is
/// undefined).
pub fn demonstration_stats(maze: &Maze, goal: [f32; 2], obs: &[Observation]) -> ObserverStats {
    let geo = Geodesic::new(maze, gdgr_core::consts::BALL_RADIUS);
    let field = [geo.goal_field(goal)];
    let mut stats = ObserverStats::default();
    let mut d = [0.0f32];
    let mut dir = [[0.0f32; 2]];
    let mut prev_step: Option<u64> = None;
    for (i, o) in obs.iter().enumerate() {
        let step = o.step.unwrap_or(prev_step.map_or(0, |p| p + 1));
        prev_step = Some(step);
        let a = match o.action {
            Some(a) => Some(a),
            None => obs.get(i + 1).and_then(|n| {
                let next_step = n.step.unwrap_or(step + 1);
                (next_step == step + 1)
                    .then(|| infer_action(Some(maze), o.state, n.state))
                    .flatten()
            }),
        };
        let Some(a) = a else { continue };
        geo.distances_and_directions([o.state[0], o.state[1]], &field, &mut d, Some(&mut dir));
        if !d[0].is_finite() || (dir[0][0] == 0.0 && dir[0][1] == 0.0) {
            continue;
        }
        let (f, u, w) = features(o.state, d[0], dir[0]);
        let a = [a[0].clamp(-1.0, 1.0) as f64, a[1].clamp(-1.0, 1.0) as f64];
        stats.add(&f, [a[0] * u[0] + a[1] * u[1], a[0] * w[0] + a[1] * w[1]]);
    }
    stats
}

/// Within this distance of a candidate goal, the predicted end of a trace makes it a
/// demonstration of that goal (metres; the success radius is 0.45 and a Gymnasium logger stops
/// one state short of it).
pub const DEMO_REACH: f32 = 0.6;

/// Hindsight labelling: the candidate goal a trace ended at, and the distance, if its predicted
/// final position (the state after the last logged action, [`crate::dynamics::predict_position`])
/// lies within `reach` of exactly one nearest goal. `None` for a trace cut short.
pub fn hindsight_goal(goals: &[Goal], obs: &[Observation], reach: f32) -> Option<(usize, f32)> {
    let last = obs.last()?;
    let p = match last.action {
        Some(a) => crate::dynamics::predict_position(last.state, a),
        None => [last.state[0], last.state[1]],
    };
    goals
        .iter()
        .enumerate()
        .map(|(i, g)| {
            (
                i,
                ((p[0] - g.0[0]).powi(2) + (p[1] - g.0[1]).powi(2)).sqrt(),
            )
        })
        .filter(|(_, d)| d.is_finite() && *d <= reach)
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// The running mean of each action model's posterior weight over an agent's traces, after one
/// more trace (`n_before` traces were averaged in `old`). Names absent from `old` start at the
/// new value; the result keeps `posterior`'s names and order.
pub fn update_model_weights(
    old: &[(String, f64)],
    n_before: u64,
    posterior: &[(String, f64)],
) -> Vec<(String, f64)> {
    posterior
        .iter()
        .map(|(name, p)| {
            let w = match old.iter().find(|(n, _)| n == name) {
                Some((_, o)) => (o * n_before as f64 + p) / (n_before + 1) as f64,
                None => *p,
            };
            (name.clone(), w)
        })
        .collect()
}

/// Prior weights for `names` (in order) from stored running means: each model's mean weight,
/// floored at `floor` so that no model is ever ruled out for good, `default` for a model never
/// weighed before; `None` when nothing is stored.
pub fn prior_weights(
    stored: &[(String, f64)],
    names: &[&str],
    floor: f64,
    default: f64,
) -> Option<Vec<f64>> {
    if stored.is_empty() {
        return None;
    }
    Some(
        names
            .iter()
            .map(|n| {
                stored
                    .iter()
                    .find(|(s, _)| s == n)
                    .map_or(default.max(floor), |(_, w)| w.max(floor))
            })
            .collect(),
    )
}

/// The fitted model of one agent for one task's goals, as a [`GoalModel`].
#[derive(Debug, Clone)]
pub struct ObserverModel {
    fit: ObserverFit,
    maze: Maze,
    geo: Geodesic,
    goals: Vec<[f32; 2]>,
    fields: Vec<GoalField>,
    name: String,
}

impl ObserverModel {
    /// `fit` for `goals` in `maze`; `name` identifies it in reports (e.g. `observer:default`).
    pub fn new(maze: &Maze, goals: &[Goal], fit: ObserverFit, name: impl Into<String>) -> Self {
        let geo = Geodesic::new(maze, gdgr_core::consts::BALL_RADIUS);
        let fields = goals.iter().map(|g| geo.goal_field(g.0)).collect();
        Self {
            fit,
            maze: maze.clone(),
            geo,
            goals: goals.iter().map(|g| g.0).collect(),
            fields,
            name: name.into(),
        }
    }

    pub fn fit(&self) -> &ObserverFit {
        &self.fit
    }

    fn means(&self, obs: [f32; 4], goals: &[[f32; 2]]) -> Result<Vec<[f32; 2]>, ModelError> {
        // The fields of the goals asked about, in their order (any subset of the goals the model
        // was built for), by reference.
        let fields: Vec<&GoalField> = goals
            .iter()
            .map(|g| {
                self.goals
                    .iter()
                    .position(|h| h == g)
                    .map(|k| &self.fields[k])
                    .ok_or(ModelError::UnknownGoal { goal: *g })
            })
            .collect::<Result<_, _>>()?;
        let n = goals.len();
        let mut d = vec![0.0f32; n];
        let mut dir = vec![[0.0f32; 2]; n];
        self.geo
            .distances_and_directions([obs[0], obs[1]], &fields, &mut d, Some(&mut dir));
        Ok((0..n)
            .map(|i| {
                if !d[i].is_finite() || (dir[i][0] == 0.0 && dir[i][1] == 0.0) {
                    // At the goal (or cut off from it): no push is expected.
                    return [0.0, 0.0];
                }
                let (f, u, w) = features(obs, d[i], dir[i]);
                let ap: f64 = (0..FEATURES).map(|j| self.fit.w[0][j] * f[j]).sum();
                let aw: f64 = (0..FEATURES).map(|j| self.fit.w[1][j] * f[j]).sum();
                [
                    (ap * u[0] + aw * w[0]) as f32,
                    (ap * u[1] + aw * w[1]) as f32,
                ]
            })
            .collect())
    }
}

impl GoalModel for ObserverModel {
    fn action_log_likelihood(
        &self,
        obs: [f32; 4],
        action: [f32; 2],
        goals: &[[f32; 2]],
        out: &mut [f32],
    ) -> Result<(), ModelError> {
        check_len("observer action log-likelihood", goals.len(), out.len())?;
        for (o, m) in out.iter_mut().zip(self.means(obs, goals)?) {
            *o = clipped_gaussian_log_lik2(m, self.fit.sigma as f32, action, DEFAULT_CLIP_BOUND_TOL)
                as f32;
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
            "observer scaled action log-likelihood",
            goals.len() * scales.len(),
            out.len(),
        )?;
        let ns = scales.len();
        for (i, m) in self.means(obs, goals)?.into_iter().enumerate() {
            for (k, s) in scales.iter().enumerate() {
                out[i * ns + k] = clipped_gaussian_log_lik2(
                    m,
                    self.fit.sigma as f32 * s,
                    action,
                    DEFAULT_CLIP_BOUND_TOL,
                ) as f32;
            }
        }
        Ok(())
    }

    fn value(&self, obs: [f32; 4], goals: &[[f32; 2]], out: &mut [f32]) -> Result<(), ModelError> {
        // Minus the geodesic distance at the ball's top speed, in steps (as the expert model).
        check_len("observer value", goals.len(), out.len())?;
        let fields: Vec<GoalField> = goals.iter().map(|g| self.geo.goal_field(*g)).collect();
        self.geo.distances([obs[0], obs[1]], &fields, out);
        let step = gdgr_core::consts::VELOCITY_LIMIT * gdgr_core::consts::DT;
        out.iter_mut().for_each(|v| *v = -(*v / step).min(1e4));
        Ok(())
    }

    fn mean_action(
        &self,
        obs: [f32; 4],
        goals: &[[f32; 2]],
        out: &mut [[f32; 2]],
    ) -> Result<(), ModelError> {
        check_len("observer mean action", goals.len(), out.len())?;
        for (o, m) in out.iter_mut().zip(self.means(obs, goals)?) {
            *o = [m[0].clamp(-1.0, 1.0), m[1].clamp(-1.0, 1.0)];
        }
        Ok(())
    }

    fn action_spread(
        &self,
        _obs: [f32; 4],
        goals: &[[f32; 2]],
        out: &mut [[f32; 2]],
    ) -> Result<(), ModelError> {
        check_len("observer action spread", goals.len(), out.len())?;
        out.iter_mut().for_each(|o| *o = [self.fit.sigma as f32; 2]);
        Ok(())
    }

    fn name(&self) -> &str {
        &self.name
    }

    fn maze(&self) -> Option<&Maze> {
        Some(&self.maze)
    }
}

/// The in-memory information state of one observed agent (what the store keeps).
#[derive(Debug, Clone, Default)]
pub struct ObserverState {
    /// The fitted model's sufficient statistics over every demonstration.
    pub stats: ObserverStats,
    /// Demonstrations learned from.
    pub demos: u64,
    /// Traces whose model posterior was averaged into `weights`.
    pub traces: u64,
    /// Per action model name: the running mean of its posterior weight on this agent.
    pub weights: Vec<(String, f64)>,
    /// Per heading hypothesis (route x kappa, [`crate::marginal::MarginalConfig::heading_prior`]
    /// order): the summed heading log-likelihood of the demonstrations under their goal, and
    /// the chords behind it.
    pub heading_ll: Vec<f64>,
    pub heading_chords: f64,
    /// Demonstrations weighed for the detour propensity, and the sum of their posterior
    /// probabilities of having started on a detour ([`detour_responsibility`]).
    pub detour_demos: f64,
    pub detour_sum: f64,
    /// The gate of the observer model: demonstrations weighed, and the summed gain in goal
    /// prediction of including it ([`GateGains`]).
    pub gate_observer: (f64, f64),
    /// The same for the learned heading prior.
    pub gate_heading: (f64, f64),
    /// The calibration map's statistics: demonstrations weighed, and the sum of their
    /// [`GateGains::temper_loss`] (one per hypothesis; empty before the first).
    pub temper_demos: f64,
    pub temper_loss: Vec<f64>,
    /// Traces learned from (each one ended: a demonstration or cut short), and those of them
    /// that ended within reach of a candidate goal: the agent's arrival rate
    /// ([`ObserverState::arrival_prior`]).
    pub ended_traces: f64,
    pub arrivals: f64,
}

/// Numbers [`ObserverState::to_stats`] keeps between the regression and the heading
/// log-likelihoods (format 4).
const STATS_HEAD: usize = 11;
/// The same in format 3.
const STATS_HEAD_V3: usize = 7;

/// A learned part (the observer model, the heading prior) is used until this many
/// demonstrations were weighed for its gate; from then on only while its summed gain is >= 0.
pub const GATE_MIN_DEMOS: f64 = 3.0;
/// The gate scores goal prediction at these fractions of a demonstration (prefixes).
pub const GATE_CHECKPOINTS: [f64; 9] = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9];

/// How much each learned part improved the prediction of a demonstration's goal: the mean over
/// [`GATE_CHECKPOINTS`] of ln P(goal | prefix) with every learned part, minus the same without
/// that part (prequential: the agent's state before it learned this demonstration). `None`: the
/// part did not exist yet.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct GateGains {
    pub observer: Option<f64>,
    pub heading: Option<f64>,
    /// What the calibration map learns from the demonstration, as the agent's state before this
    /// demonstration recognized it with the learned parts its gates let in: per (temperature,
    /// floor) hypothesis of [`crate::calibration::tempered_log_loss`], the mean log-loss of its
    /// goal at the [`GATE_CHECKPOINTS`].
    pub temper_loss: Option<Vec<f64>>,
}

/// How many demonstrations' worth of weight the default detour prior keeps in the learned one
/// ([`ObserverState::subgoal_prior`]): a Beta prior centred on the default.
pub const DETOUR_PRIOR_DEMOS: f64 = 3.0;
/// The learned detour prior stays within these bounds: no agent is taken to never detour, or to
/// always.
pub const DETOUR_PRIOR_BOUNDS: (f64, f64) = (0.02, 0.8);

/// How many chords' worth of evidence the learned heading prior carries: enough to move the
/// agent's rationality off the uniform grid, not so much that one odd trace cannot move it back.
pub const HEADING_PRIOR_CHORDS: f64 = 20.0;

/// How many traces' worth of weight the default arrival prior keeps in the learned one
/// ([`ObserverState::arrival_prior`]).
pub const ARRIVAL_PRIOR_TRACES: f64 = 3.0;
/// The learned arrival prior stays within these bounds: no agent's end is taken as certain
/// evidence either way.
pub const ARRIVAL_PRIOR_BOUNDS: (f64, f64) = (0.05, 0.95);

/// The calibration map is used from this many weighed demonstrations on: one odd trace does
/// not retune every later posterior.
pub const TEMPER_MIN_DEMOS: f64 = 3.0;

/// The name the observer model goes by in model weights.
pub const OBSERVER_MODEL: &str = "observer";

impl ObserverState {
    /// The numbers the store keeps ([`STATS_FORMAT`]).
    pub fn to_stats(&self) -> Vec<f64> {
        let mut v = self.stats.to_vec();
        v.push(self.heading_chords);
        v.push(self.detour_demos);
        v.push(self.detour_sum);
        v.extend([self.gate_observer.0, self.gate_observer.1]);
        v.extend([self.gate_heading.0, self.gate_heading.1]);
        v.extend([self.temper_demos, self.temper_loss.len() as f64]);
        v.extend([self.ended_traces, self.arrivals]);
        v.extend(&self.heading_ll);
        v.extend(&self.temper_loss);
        v
    }

    /// From the store: [`ObserverState::to_stats`]'s numbers, the demonstration count and the
    /// model weights.
    pub fn from_stats(
        format: u32,
        v: &[f64],
        demos: u64,
        weights: Vec<(String, f64)>,
    ) -> Result<Self, String> {
        let head = match format {
            STATS_FORMAT => STATS_HEAD,
            STATS_FORMAT_V3 => STATS_HEAD_V3,
            STATS_FORMAT_V2 => 1,
            _ => {
                return Err(format!(
                    "observer statistics format {format}, this build reads {STATS_FORMAT_V2} to {STATS_FORMAT}"
                ));
            }
        };
        if v.len() < REGRESSION_STATS + head {
            return Err(format!(
                "observer statistics (format {format}) hold {} numbers, expected at least {}",
                v.len(),
                REGRESSION_STATS + head
            ));
        }
        let stats = ObserverStats::from_slice(&v[..REGRESSION_STATS])?;
        let heading_chords = v[REGRESSION_STATS];
        let at = |i: usize| {
            if i < head {
                v[REGRESSION_STATS + i]
            } else {
                0.0
            }
        };
        let (detour_demos, detour_sum) = (at(1), at(2));
        let (gate_observer, gate_heading) = ((at(3), at(4)), (at(5), at(6)));
        if [gate_observer, gate_heading]
            .iter()
            .any(|(n, g)| !(n.is_finite() && *n >= 0.0 && g.is_finite()))
        {
            return Err(
                "observer gate statistics hold a negative count or a non-finite gain".into(),
            );
        }
        let (temper_demos, temper_len) = (at(7), at(8));
        let tail = v.len() - REGRESSION_STATS - head;
        if !(temper_demos.is_finite()
            && temper_demos >= 0.0
            && temper_len.fract() == 0.0
            && (0.0..=tail as f64).contains(&temper_len))
        {
            return Err(format!(
                "observer calibration statistics are out of range: {temper_len} temperatures over {temper_demos} demonstrations, {tail} numbers left"
            ));
        }
        let split = v.len() - temper_len as usize;
        let heading_ll = v[REGRESSION_STATS + head..split].to_vec();
        let temper_loss = v[split..].to_vec();
        if temper_loss.iter().any(|x| !x.is_finite()) {
            return Err("observer calibration statistics hold a non-finite number".into());
        }
        let (ended_traces, arrivals) = (at(9), at(10));
        if !(ended_traces.is_finite()
            && arrivals.is_finite()
            && (0.0..=ended_traces).contains(&arrivals))
        {
            return Err(format!(
                "observer arrival statistics are out of range: {arrivals} arrivals of {ended_traces} traces"
            ));
        }
        if !(heading_chords.is_finite() && heading_chords >= 0.0)
            || heading_ll.iter().any(|x| !x.is_finite())
        {
            return Err("observer heading statistics hold a non-finite number".into());
        }
        if !(detour_demos.is_finite()
            && detour_demos >= 0.0
            && detour_sum.is_finite()
            && (0.0..=detour_demos).contains(&detour_sum))
        {
            return Err(format!(
                "observer detour statistics are out of range: {detour_sum} of {detour_demos} demonstrations"
            ));
        }
        Ok(Self {
            stats,
            demos,
            traces: demos,
            weights,
            heading_ll,
            heading_chords,
            detour_demos,
            detour_sum,
            gate_observer,
            gate_heading,
            temper_demos,
            temper_loss,
            ended_traces,
            arrivals,
        })
    }

    /// Sets what this agent's state teaches into `cfg`: the action models' prior weights (from
    /// [`ObserverState::models`]), the learned heading prior and the learned detour prior.
    pub fn configure(&self, cfg: &mut crate::RecognizerConfig, weights: Option<Vec<f64>>) {
        self.configure_parts(cfg, weights, Self::open(self.gate_heading));
    }

    /// [`ObserverState::configure`] with the heading prior used or not, whatever its gate says.
    fn configure_parts(
        &self,
        cfg: &mut crate::RecognizerConfig,
        weights: Option<Vec<f64>>,
        heading: bool,
    ) {
        cfg.marginal.model_weights = weights;
        cfg.marginal.heading_prior = self.heading_prior(&cfg.marginal).filter(|_| heading);
        if let Some(p) = self.subgoal_prior(cfg.marginal.subgoal_prior) {
            cfg.marginal.subgoal_prior = p;
        }
        cfg.tempering = self.tempering();
        if let Some(p) = self.arrival_prior(cfg.marginal.end_arrival_prior) {
            cfg.marginal.end_arrival_prior = p;
        }
    }

    /// How likely a trace of this agent ends because it arrived at its goal (the marginal
    /// scorer's `end_arrival_prior`): the posterior mean of a Beta prior centred on `default`
    /// with [`ARRIVAL_PRIOR_TRACES`] traces' weight, given how many of the traces learned from
    /// ended within reach of a candidate; within [`ARRIVAL_PRIOR_BOUNDS`]. `None` before any.
    pub fn arrival_prior(&self, default: f64) -> Option<f64> {
        (self.ended_traces > 0.0).then(|| {
            let a = ARRIVAL_PRIOR_TRACES;
            ((self.arrivals + a * default) / (self.ended_traces + a))
                .clamp(ARRIVAL_PRIOR_BOUNDS.0, ARRIVAL_PRIOR_BOUNDS.1)
        })
    }

    /// The agent's calibration map learned from its demonstrations
    /// ([`crate::calibration::Tempering::learned`]); `None` before [`TEMPER_MIN_DEMOS`] were
    /// weighed (or when the temperature grid of the statistics is not this build's).
    pub fn tempering(&self) -> Option<crate::calibration::Tempering> {
        if self.temper_demos < TEMPER_MIN_DEMOS {
            return None;
        }
        crate::calibration::Tempering::learned(&self.temper_loss)
    }

    /// Whether a gate `(demonstrations, summed gain)` lets its part in: before
    /// [`GATE_MIN_DEMOS`] always, then while the summed gain is >= 0.
    fn open((n, gain): (f64, f64)) -> bool {
        n < GATE_MIN_DEMOS || gain >= 0.0
    }

    /// Whether the observer model's gate lets it in ([`ObserverState::models`]).
    pub fn observer_open(&self) -> bool {
        Self::open(self.gate_observer)
    }

    /// Whether the learned heading prior's gate lets it in ([`ObserverState::configure`]).
    pub fn heading_open(&self) -> bool {
        Self::open(self.gate_heading)
    }

    /// The agent's detour propensity learned from its demonstrations: the posterior mean of a
    /// Beta prior centred on `default` with [`DETOUR_PRIOR_DEMOS`] demonstrations' weight, given
    /// each demonstration's probability of having started on a detour; within
    /// [`DETOUR_PRIOR_BOUNDS`]. `None` before any demonstration was weighed, or when the detour
    /// hypothesis is off (`default` 0).
    pub fn subgoal_prior(&self, default: f64) -> Option<f64> {
        (self.detour_demos > 0.0 && default > 0.0).then(|| {
            let a = DETOUR_PRIOR_DEMOS;
            ((self.detour_sum + a * default) / (self.detour_demos + a))
                .clamp(DETOUR_PRIOR_BOUNDS.0, DETOUR_PRIOR_BOUNDS.1)
        })
    }

    /// The action models for a task: `primary` (the GC policy or a maze-only model) and, once
    /// fitted and while its gate lets it in ([`GateGains`]), the observer model; with their prior
    /// weights.
    pub fn models<'m>(
        &self,
        maze: &Maze,
        goals: &[Goal],
        primary: &'m dyn GoalModel,
        observer: &'m mut Option<ObserverModel>,
    ) -> (Vec<&'m dyn GoalModel>, Option<Vec<f64>>) {
        self.models_with(maze, goals, primary, observer, self.observer_open())
    }

    fn models_with<'m>(
        &self,
        maze: &Maze,
        goals: &[Goal],
        primary: &'m dyn GoalModel,
        observer: &'m mut Option<ObserverModel>,
        use_observer: bool,
    ) -> (Vec<&'m dyn GoalModel>, Option<Vec<f64>>) {
        *observer = self.observer_model(maze, goals).filter(|_| use_observer);
        self.models_of(primary, observer.as_ref())
    }

    /// The fitted observer model for a task's goals, `None` before it is fitted. Built for the
    /// intermediate targets too, after the goals: the marginal scorer asks how the agent would
    /// steer toward them (its detour hypothesis).
    fn observer_model(&self, maze: &Maze, goals: &[Goal]) -> Option<ObserverModel> {
        self.stats.fit().map(|fit| {
            let all: Vec<Goal> = goals
                .iter()
                .copied()
                .chain(
                    crate::marginal::intermediate_targets(maze)
                        .into_iter()
                        .map(Goal),
                )
                .collect();
            ObserverModel::new(maze, &all, fit, OBSERVER_MODEL)
        })
    }

    /// `primary` and `observer` as the action models, with their prior weights.
    fn models_of<'m>(
        &self,
        primary: &'m dyn GoalModel,
        observer: Option<&'m ObserverModel>,
    ) -> (Vec<&'m dyn GoalModel>, Option<Vec<f64>>) {
        let mut models: Vec<&dyn GoalModel> = vec![primary];
        if let Some(o) = observer {
            models.push(o);
        }
        let names: Vec<&str> = models.iter().map(|m| m.name()).collect();
        let weights = prior_weights(&self.weights, &names, 0.05, 1.0 / names.len() as f64);
        (models, weights)
    }

    /// The heading prior for the marginal scorer learned from the demonstrations: the mean
    /// log-likelihood per chord of each hypothesis, times [`HEADING_PRIOR_CHORDS`]; `None`
    /// before any demonstration or when the hypothesis grid of `cfg` differs.
    pub fn heading_prior(&self, cfg: &crate::marginal::MarginalConfig) -> Option<Vec<f64>> {
        let nh = cfg.routes.len() * cfg.heading_kappas.len();
        (self.heading_chords > 0.0 && self.heading_ll.len() == nh).then(|| {
            self.heading_ll
                .iter()
                .map(|l| l / self.heading_chords * HEADING_PRIOR_CHORDS)
                .collect()
        })
    }

    /// The gains of this state's learned parts on one recognized trace ([`GateGains`]), computed
    /// before the trace is learned: `None` for a trace that is not a demonstration (cut short).
    /// Replays the trace with `primary` and `base`: with the learned parts the gates let in (the
    /// calibration statistics), and for each gate with every learned part, without the observer
    /// model and without the heading prior.
    pub fn gate_gains(
        &self,
        maze: &Maze,
        goals: &[Goal],
        obs: &[Observation],
        primary: &dyn GoalModel,
        base: &crate::RecognizerConfig,
    ) -> crate::Result<Option<GateGains>> {
        let Some((truth, _)) = hindsight_goal(goals, obs, DEMO_REACH) else {
            return Ok(None);
        };
        // Built once for every replay below.
        let built = self.observer_model(maze, goals);
        let fitted = built.is_some();
        let has_heading = self.heading_prior(&base.marginal).is_some();
        let marks: Vec<usize> = GATE_CHECKPOINTS
            .iter()
            .map(|f| crate::trace::kept(obs.len(), *f))
            .collect();
        // One replay: the mean over the checkpoints of ln P(goal | prefix), the posterior as
        // computed (no calibration map); with `temper`, also the calibration statistics.
        let score = |use_observer: bool,
                     heading: bool,
                     temper: bool|
         -> crate::Result<(f64, Option<Vec<f64>>)> {
            let (models, weights) =
                self.models_of(primary, built.as_ref().filter(|_| use_observer));
            let mut cfg = base.clone();
            self.configure_parts(&mut cfg, weights, heading);
            cfg.keep_history = false;
            let mut r = crate::Recognizer::for_maze(maze, goals, cfg)?;
            let mut total = 0.0;
            let mut temper_loss = [0.0; crate::calibration::CALIBRATION_MAPS];
            for (i, o) in obs.iter().enumerate() {
                r.recognition_inference(&models, *o)?;
                let hits = marks.iter().filter(|&&k| k == i + 1).count();
                if hits > 0 {
                    let scores = &r.belief().scores;
                    let ln_p = scores[truth] - crate::math::log_sum_exp(scores);
                    total += hits as f64 * ln_p.max(1e-300f64.ln());
                    if temper {
                        let w = hits as f64 / marks.len() as f64;
                        let t = crate::calibration::tempered_log_loss(scores, truth);
                        temper_loss.iter_mut().zip(t).for_each(|(a, b)| *a += w * b);
                    }
                }
            }
            Ok((
                total / marks.len() as f64,
                temper.then(|| temper_loss.to_vec()),
            ))
        };
        let (open_observer, open_heading) = (self.observer_open(), self.heading_open());
        let (deployed, temper_loss) = score(open_observer, open_heading, true)?;
        let all = if (open_observer || !fitted) && (open_heading || !has_heading) {
            deployed
        } else {
            score(true, true, false)?.0
        };
        Ok(Some(GateGains {
            observer: if fitted {
                Some(all - score(false, true, false)?.0)
            } else {
                None
            },
            heading: if has_heading {
                Some(all - score(true, false, false)?.0)
            } else {
                None
            },
            temper_loss,
        }))
    }

    /// Adds one trace's [`GateGains`] to the gates.
    pub fn record_gains(&mut self, g: &GateGains) {
        for (gate, gain) in [
            (&mut self.gate_observer, g.observer),
            (&mut self.gate_heading, g.heading),
        ] {
            if let Some(v) = gain.filter(|v| v.is_finite()) {
                gate.0 += 1.0;
                gate.1 += v;
            }
        }
        if let Some(t) = g
            .temper_loss
            .as_ref()
            .filter(|t| t.iter().all(|x| x.is_finite()))
        {
            if self.temper_loss.len() != t.len() {
                self.temper_loss = vec![0.0; t.len()];
                self.temper_demos = 0.0;
            }
            self.temper_loss
                .iter_mut()
                .zip(t)
                .for_each(|(a, b)| *a += b);
            self.temper_demos += 1.0;
        }
    }

    /// UpdateInformationStatePhase for one recognized trace: a trace that ended within reach
    /// of a candidate goal ([`hindsight_goal`]) is a demonstration of it: the statistics take it
    /// in (the action regression, the heading per hypothesis, the probability that it started
    /// on a detour) and the model weights average in how well each model explained it
    /// (`model_posterior`). A trace cut short teaches only that it was (the arrival rate,
    /// [`ObserverState::arrival_prior`]). Returns the demonstrated goal and its end distance.
    pub fn learn(
        &mut self,
        maze: &Maze,
        goals: &[Goal],
        obs: &[Observation],
        model_posterior: Option<&[(String, f64)]>,
    ) -> Option<(usize, f32)> {
        if obs.is_empty() {
            return None;
        }
        self.ended_traces += 1.0;
        let (goal, d) = hindsight_goal(goals, obs, DEMO_REACH)?;
        self.arrivals += 1.0;
        if let Some(p) = model_posterior {
            self.weights = update_model_weights(&self.weights, self.traces, p);
            self.traces += 1;
        }
        // The agent's heading under the goal it went to, per (route, kappa).
        let cfg = crate::marginal::MarginalConfig::default();
        let mut st = crate::marginal::MarginalState::new(cfg, Some(maze), &[goals[goal].0]);
        for o in obs {
            st.observe_position([o.state[0], o.state[1]]);
        }
        self.stats
            .merge(&demonstration_stats(maze, goals[goal].0, obs));
        let ll = st.heading_loglik(0);
        if self.heading_ll.len() != ll.len() {
            self.heading_ll = vec![0.0; ll.len()];
            self.heading_chords = 0.0;
        }
        self.heading_ll
            .iter_mut()
            .zip(&ll)
            .for_each(|(a, b)| *a += b);
        self.heading_chords += st.chords() as f64;
        // How likely it is that the agent went somewhere else first: its detour propensity.
        if let Some(r) = responsibility(&st, maze, goals[goal].0, obs) {
            self.detour_demos += 1.0;
            self.detour_sum += r;
        }
        self.demos += 1;
        Some((goal, d))
    }
}

/// The posterior probability that an agent whose positions are `obs` started on a detour before
/// heading for `goal` (the goal it went to), under the heading model with the default settings:
/// `1 - (1 - rho) p(O | no detour) / p(O)`. `None` when the trace holds no chord (nothing to
/// weigh) or the default has no detour hypothesis.
pub fn detour_responsibility(maze: &Maze, goal: [f32; 2], obs: &[Observation]) -> Option<f64> {
    let cfg = crate::marginal::MarginalConfig::default();
    let mut st = crate::marginal::MarginalState::new(cfg, Some(maze), &[goal]);
    for o in obs {
        st.observe_position([o.state[0], o.state[1]]);
    }
    responsibility(&st, maze, goal, obs)
}

/// [`detour_responsibility`] given `with`, the one-goal heading state already run over `obs`.
fn responsibility(
    with: &crate::marginal::MarginalState,
    maze: &Maze,
    goal: [f32; 2],
    obs: &[Observation],
) -> Option<f64> {
    let rho = with.config().subgoal_prior;
    if rho <= 0.0 || with.chords() == 0 {
        return None;
    }
    let direct_only = crate::marginal::MarginalConfig {
        subgoal_prior: 0.0,
        ..with.config().clone()
    };
    let mut without = crate::marginal::MarginalState::new(direct_only, Some(maze), &[goal]);
    for o in obs {
        without.observe_position([o.state[0], o.state[1]]);
    }
    let (l_mix, l_direct) = (with.log_evidence()[0], without.log_evidence()[0]);
    let r = 1.0 - (1.0 - rho) * (l_direct - l_mix).exp();
    r.is_finite().then(|| r.clamp(0.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fit_recovers_a_linear_agent_and_the_stats_round_trip() {
        // Synthetic agent: a_u = 0.8 - 0.5 v_u, a_w = -0.4 v_w, noise 0.1.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut s = ObserverStats::default();
        for _ in 0..2000 {
            let vu: f64 = rng.random_range(-1.0..3.0);
            let vw: f64 = rng.random_range(-1.0..1.0);
            let sl: f64 = rng.random_range(0.0..1.0);
            let f = [1.0, sl, vu, vw, sl * vu];
            let n: [f64; 2] = [rng.random_range(-0.17..0.17), rng.random_range(-0.17..0.17)];
            s.add(&f, [0.8 - 0.5 * vu + n[0], -0.4 * vw + n[1]]);
        }
        let fit = s.fit().unwrap();
        assert!(
            (fit.w[0][0] - 0.8).abs() < 0.05 && (fit.w[0][2] + 0.5).abs() < 0.05,
            "{fit:?}"
        );
        assert!((fit.w[1][3] + 0.4).abs() < 0.05, "{fit:?}");
        // uniform(-0.17, 0.17) has std 0.098
        assert!((fit.sigma - 0.098).abs() < 0.01, "{fit:?}");
        let back = ObserverStats::from_slice(&s.to_vec()).unwrap();
        assert_eq!(back, s);
        assert!(ObserverStats::from_slice(&s.to_vec()[1..]).is_err());
        let st = ObserverState {
            stats: s.clone(),
            heading_ll: vec![-3.0, -1.0],
            heading_chords: 4.0,
            detour_demos: 2.0,
            detour_sum: 1.5,
            temper_demos: 3.0,
            temper_loss: (0..crate::calibration::CALIBRATION_MAPS)
                .map(|k| k as f64 / 10.0)
                .collect(),
            ..Default::default()
        };
        let v = st.to_stats();
        let back = ObserverState::from_stats(STATS_FORMAT, &v, 0, vec![]).unwrap();
        assert_eq!(
            (back.stats.clone(), &back.heading_ll, back.heading_chords),
            (s.clone(), &vec![-3.0, -1.0], 4.0)
        );
        assert_eq!(
            (back.temper_demos, &back.temper_loss),
            (3.0, &st.temper_loss)
        );
        assert!(back.tempering().is_some());
        let counted = ObserverState {
            ended_traces: 5.0,
            arrivals: 4.0,
            ..st.clone()
        };
        let back = ObserverState::from_stats(STATS_FORMAT, &counted.to_stats(), 0, vec![]).unwrap();
        assert_eq!((back.ended_traces, back.arrivals), (5.0, 4.0));
        let mut bad = counted.to_stats();
        bad[REGRESSION_STATS + 10] = 6.0; // more arrivals than traces
        assert!(ObserverState::from_stats(STATS_FORMAT, &bad, 0, vec![]).is_err());
        // A store written before the calibration statistics (format 3) is read without them.
        let mut v3 = s.to_vec();
        v3.extend([4.0, 2.0, 1.5, 0.0, 0.0, 0.0, 0.0, -3.0, -1.0]);
        let back = ObserverState::from_stats(STATS_FORMAT_V3, &v3, 0, vec![]).unwrap();
        assert_eq!(
            (&back.heading_ll, back.detour_sum, back.temper_demos),
            (&vec![-3.0, -1.0], 1.5, 0.0)
        );
        assert!(back.temper_loss.is_empty() && back.tempering().is_none());
        assert_eq!(back.arrival_prior(0.5), None);
        // Calibration statistics that claim more numbers than there are, or hold a NaN, are
        // refused.
        let mut bad = v.clone();
        bad[REGRESSION_STATS + 8] = 1e6;
        assert!(ObserverState::from_stats(STATS_FORMAT, &bad, 0, vec![]).is_err());
        let mut bad = v.clone();
        *bad.last_mut().unwrap() = f64::NAN;
        assert!(ObserverState::from_stats(STATS_FORMAT, &bad, 0, vec![]).is_err());
        // A store written before the detour statistics is still read, with none.
        let mut old = s.to_vec();
        old.extend([4.0, -3.0, -1.0]);
        let back = ObserverState::from_stats(2, &old, 0, vec![]).unwrap();
        assert_eq!(
            (back.heading_ll, back.heading_chords, back.detour_demos),
            (vec![-3.0, -1.0], 4.0, 0.0)
        );
        // Detour statistics out of range (more detours than demonstrations) are refused.
        let mut bad = v.clone();
        bad[REGRESSION_STATS + 2] = 5.0;
        assert!(ObserverState::from_stats(STATS_FORMAT, &bad, 0, vec![]).is_err());
        assert!(ObserverState::from_stats(STATS_FORMAT + 1, &v, 0, vec![]).is_err());
        assert!(ObserverState::from_stats(STATS_FORMAT, &v[..10], 0, vec![]).is_err());
        assert!(ObserverStats::default().fit().is_none());
    }

    /// Every trace learned from counts towards the agent's arrival rate; only one that ended
    /// within reach of a candidate is an arrival (and a demonstration).
    #[test]
    fn the_arrival_rate_counts_every_trace_and_arrivals_alone() {
        let maze = Maze::builtin("four_rooms").unwrap();
        let cell = |x, y| maze.cell_center(gdgr_core::Cell::new(x, y));
        let goals = [Goal(cell(1, 4)), Goal(cell(7, 7))];
        let trace = crate::trace::expert_trace(&maze, cell(1, 1), goals[0].0, 0.1, 3, 1000)
            .unwrap()
            .observations();
        let mut st = ObserverState::default();
        assert_eq!(st.arrival_prior(0.5), None);
        for _ in 0..2 {
            assert!(st.learn(&maze, &goals, &trace, None).is_some());
        }
        let cut = &trace[..trace.len() / 3];
        assert!(st.learn(&maze, &goals, cut, None).is_none());
        assert!(st.learn(&maze, &goals, &[], None).is_none());
        assert_eq!((st.ended_traces, st.arrivals, st.demos), (3.0, 2.0, 2));
        // (2 + 3 * 0.5) / (3 + 3)
        assert!((st.arrival_prior(0.5).unwrap() - 3.5 / 6.0).abs() < 1e-12);
        let mut cfg = crate::RecognizerConfig::for_observed_agents();
        st.configure(&mut cfg, None);
        assert_eq!(
            cfg.marginal.end_arrival_prior,
            st.arrival_prior(0.5).unwrap()
        );
        // Many arrivals: bounded below certainty.
        st.ended_traces = 1000.0;
        st.arrivals = 1000.0;
        assert_eq!(st.arrival_prior(0.5), Some(ARRIVAL_PRIOR_BOUNDS.1));
    }
}
