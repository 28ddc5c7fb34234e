//! The [`crate::Scorer::Marginal`] evidence: a calibrated likelihood of behaviour for agents that
//! are not ours.
//!
//! The observed agent is unknown: it may be our GC policy, a fitted model of that agent
//! ([`crate::observer`]), or something else. Rather than trusting one model, every stream below
//! keeps a bank of hypotheses about the agent and the posterior over goals marginalises them
//! (Bayesian model averaging, updated online):
//!
//! `P(O | g) = H(O | g) * A(O | g) * E(O | g)`, with
//!
//! - **Heading** `H`: where the agent went, not how it steered (Masters and Sardina's
//!   cost difference, made a proper likelihood). Each time the agent has moved
//!   [`MarginalConfig::heading_step`] metres from the last anchor point `p`, the chord `p -> x` is
//!   one observation. Its efficiency toward goal `g` is `r_g = (d(p, g) - d(x, g)) / |x - p|`
//!   in [-1, 1] (`d` the exact geodesic distance, [`crate::geodesic`]): the cosine between the
//!   chord and the shortest-path direction. The chord direction is von Mises around that
//!   direction with an unknown concentration `kappa` (the agent's rationality), mixed with the
//!   uniform direction with weight [`MarginalConfig::heading_eps`]; `kappa` is integrated over a
//!   grid with a uniform prior, per goal: `H(O | g) = sum_k P(k) prod_chords p_k(chord | g)`.
//!   `kappa = 0` makes every goal equally likely: if no goal explains the path, the posterior
//!   stays near the prior instead of picking one confidently. Anchoring on distance travelled
//!   makes the evidence the same whatever the sampling rate and gaps of the feed.
//! - **Action** `A`: the observed (or inferred) actions under each action model `m` (the GC
//!   policy, a fitted observer model) with its spread widened by each scale `s` (the agent's
//!   temperature), mixed per step with a generic action density ([`MarginalConfig::action_eps`]),
//!   plus one goal-independent hypothesis "none of the models" with prior
//!   [`MarginalConfig::none_prior`]: `A(O | g) = sum_{m,s} P(m, s) prod_t p_{m,s}(a_t | x_t, g) +
//!   P(none) prod_t u(a_t)`. When the models do not explain the agent, `none` dominates and the
//!   action stream stops discriminating; when one does (our own policy), it is the sharpest
//!   evidence there is. With [`MarginalConfig::action_subgoals`] each (model, scale) hypothesis
//!   also allows the detour of the heading stream: the agent first steers the way the model would
//!   to an intermediate target, then to its goal (a hidden Markov chain over "still on the way to
//!   target i" and "on the way to g"), so that another agent's route choice, which a model of
//!   ours would only take toward some other goal, is not counted as evidence for that goal.
//! - **End** `E` (at the end of a trace): the episode of a goal-reaching agent ends on arrival.
//!   The state after the last logged action is predicted from it (Gymnasium loggers omit it), and
//!   its distance to each goal scored under "arrived at g" (uniform within
//!   [`MarginalConfig::end_radius`] with a Gaussian tail of [`MarginalConfig::end_sigma`]) mixed
//!   with "cut short anywhere" (uniform over the free area) with prior
//!   [`MarginalConfig::end_arrival_prior`]: soft in the distance, never a hard threshold.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::geodesic::{Geodesic, GoalField};
use crate::math::{LogMix, RobustVonMises, ln_add_exp, log_sum_exp};
use crate::model::{GoalModel, ModelError};

/// Settings of the [`crate::Scorer::Marginal`] scorer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MarginalConfig {
    /// Concentrations of the heading model integrated over (uniform prior). Must hold 0.
    pub heading_kappas: Vec<f64>,
    /// The route planners the agent may follow, integrated over (uniform prior): the direction
    /// a chord is compared with is that planner's.
    pub routes: Vec<Route>,
    /// Distance travelled between two heading observations, metres.
    pub heading_step: f32,
    /// Clearance of the geodesic the heading is measured against, metres from the wall (the
    /// ball's radius: the tightest path; more: a path through the middle of doorways, as
    /// agents that keep away from walls drive).
    pub heading_clearance: f32,
    /// Prior probability that the agent first heads for somewhere else (an unknown intermediate
    /// target: any free cell centre) before its goal: a detour, a wrong room first, an errand.
    /// 0 turns the hypothesis off.
    pub subgoal_prior: f64,
    /// Per heading observation, the probability that an agent heading for an intermediate
    /// target turns to its goal (mean detour: 1 / this chords).
    pub subgoal_switch: f64,
    /// Apply the intermediate-target hypothesis to the action stream too: each action model is
    /// also asked how it would steer toward every intermediate target, and an agent whose
    /// actions first follow the way to somewhere else (another door, another route) and then to
    /// its goal is explained as such, instead of as evidence for whichever goal that way leads
    /// to. Same prior and switch probability per scored action as the heading stream.
    pub action_subgoals: bool,
    /// Weight of the uniform direction in each heading observation.
    pub heading_eps: f64,
    /// Prior log-weights of the heading hypotheses, one per (route, kappa) in that order
    /// (`routes.len() * heading_kappas.len()`, any scale); `None`: uniform. The observer store sets
    /// them from the agent's demonstrations: its rationality learned across tasks.
    pub heading_prior: Option<Vec<f64>>,
    /// Weight of the heading stream's log-likelihood (1 = as derived; below 1 tempers it for the
    /// correlation between consecutive chords).
    pub heading_weight: f64,
    /// Spread scales of each action model integrated over (uniform prior). Each >= 1 is a
    /// widened (hotter) copy of the model.
    pub action_scales: Vec<f32>,
    /// Weight of the action stream's log-likelihood (1 = as derived; below 1 tempers it: a
    /// power posterior, for a model that is not the agent and whose per-goal differences are
    /// therefore overstated).
    pub action_weight: f64,
    /// Distance travelled between two scored actions, metres (0: every action). The residuals
    /// of a model that is not the agent are correlated from step to step; scoring every step as
    /// independent evidence makes the posterior confidently wrong (measured: see the crate docs).
    pub action_spacing: f32,
    /// An action due on an observation that also scored a chord is scored on the next
    /// observation instead (at most one observation late; [`MarginalConfig::action_spacing`]
    /// then counts from there). With equal spacings the two streams fire on the same
    /// observations; staggered, the costliest observation pays for one stream, not both (the
    /// per-observation latency target). Recognition is unchanged within noise: see
    /// MEASUREMENTS.md.
    pub stagger_actions: bool,
    /// Per-step weight of the generic action density in each action hypothesis.
    pub action_eps: f64,
    /// Prior probability that none of the action models describes the agent.
    pub none_prior: f64,
    /// Score actions at all (off: heading and end evidence only).
    pub actions: bool,
    /// Prior weights of the action models given to the recognizer, in order (normalised; any
    /// positive numbers). `None`: equal. The observer store sets them from how well each model
    /// explained the same agent before.
    pub model_weights: Option<Vec<f64>>,
    /// Radius within which an arrived agent's final position lies uniformly, metres.
    pub end_radius: f32,
    /// Gaussian tail beyond [`MarginalConfig::end_radius`], metres.
    pub end_sigma: f32,
    /// Prior probability that a trace ends because the agent arrived at its goal (rather than
    /// being cut short).
    pub end_arrival_prior: f64,
}

/// A route planner the observed agent may follow.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Route {
    /// Any-angle shortest paths (the geodesic, [`MarginalConfig::heading_clearance`] from
    /// walls): the chord's efficiency is its geodesic progress per metre.
    AnyAngle,
    /// Paths over free cells, 4-connected (a grid planner: moves along the axes, any staircase
    /// of them equally short): the chord's efficiency is its Manhattan-path progress per metre
    /// of Manhattan length.
    Grid4,
}

/// Default concentrations of the heading model.
pub const DEFAULT_HEADING_KAPPAS: [f64; 8] = [0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0];
/// Default distance between heading observations, metres.
pub const DEFAULT_HEADING_STEP: f32 = 0.25;
/// Default clearance of the heading geodesic, metres: measured on the tuning styles (pd-expert,
/// waypoint) with `examples/zoo`: 0.1 (the tightest path) mean accuracy 0.81 / 0.80, mean ECE
/// 0.087 / 0.101; 0.25: 0.85 / 0.83, 0.069 / 0.082; 0.4: 0.86 / 0.82, 0.075 / 0.050.
pub const DEFAULT_HEADING_CLEARANCE: f32 = 0.35;
/// Default [`MarginalConfig::action_spacing`], metres. Measured (`examples/zoo`, `examples/learn`),
/// first with 0 / 0.1 / 0.25: every action (0): GC-policy traces 1.000 mean accuracy, but the
/// fitted observer model on mujoco-pd drove the log-loss from 1.29 to 3.86 (prefix 0.3); 0.25 m:
/// GC-policy 0.985, the observer's log-loss 1.31 -> 1.37; 0.1 m: the observer's log-loss 1.31 ->
/// 1.70 (above the uniform 1.59). Then 0.25 / 0.5 / 0.75 on the tuning sets of 2026-12-16 (mean
/// over every level, state + action, 60 traces each): an earlier checkpoint of our own training
/// run as the observed agent (`runs/four_rooms_fast/export_u45000`, random tasks / gr_libs tasks)
/// log-loss 0.509 / 0.435 / 0.448 and 0.451 / 0.358 / 0.373, accuracy 0.842 / 0.857 / 0.835;
/// the shipped policy itself 0.970 / 0.972 / 0.970 accuracy, log-loss 0.080 / 0.092 / 0.106;
/// pd-expert and waypoint within 0.01 in both. But 0.5 m takes away what the fitted observer
/// model adds (`examples/learn four_rooms pd-expert`, prefix 0.3 / 0.5 / 0.7 accuracy fresh ->
/// after 30 demonstrations: 0.25 m 0.50 / 0.73 / 0.77 -> 0.57 / 0.73 / 0.87; 0.5 m 0.53 / 0.77 /
/// 0.77 -> 0.50 / 0.70 / 0.77; waypoint at 0.25 m 0.50 / 0.60 / 0.77 -> 0.63 / 0.67 / 0.87), so
/// 0.25 m stays. See MEASUREMENTS.md.
pub const DEFAULT_ACTION_SPACING: f32 = 0.25;
/// Default [`MarginalConfig::subgoal_prior`]. Measured (`examples/zoo`, all levels, state +
/// action): tuning styles pd-expert / waypoint mean log-loss 0.335 / 0.397 at 0 and 0.354 / 0.398
/// at 0.2 (ECE 0.054 / 0.062 and 0.059 / 0.063); on the held-out detour agent (both maps) the mean
/// log-loss fell from 2.28 to 0.81 and accuracy rose from 0.67 to 0.71 (mujoco-pd and sac-seed7
/// within 0.02). Chosen after seeing the detour result: see MEASUREMENTS.md.
pub const DEFAULT_SUBGOAL_PRIOR: f64 = 0.2;
/// Default [`MarginalConfig::subgoal_switch`].
pub const DEFAULT_SUBGOAL_SWITCH: f64 = 0.1;
/// Default [`MarginalConfig::action_subgoals`]. Measured on the tuning sets (`examples/zoo
/// --summary`, mean over every level, state + action; off -> on): the earlier checkpoint of our
/// own run as the observed agent, random tasks log-loss 0.509 -> 0.449, accuracy 0.842 -> 0.850,
/// ECE 0.070 -> 0.065; on the gr_libs tasks 0.447 -> 0.276, 0.853 -> 0.880, 0.068 -> 0.050;
/// pd-expert and waypoint within 0.01; the shipped policy's own traces 0.081 -> 0.090, accuracy
/// 0.970 both, ECE 0.023 -> 0.028. Cost: the action models are asked about the 16 targets of
/// four_rooms besides the goals (10 goals: 26 rows of the GC policy's forward pass instead of 10,
/// p50 35 -> 53 us). See MEASUREMENTS.md.
pub const DEFAULT_ACTION_SUBGOALS: bool = true;
/// Default [`MarginalConfig::action_weight`]. Measured on the same tuning sets (spacing 0.25):
/// 0.6 / 0.4 / 0.25 cut the earlier checkpoint's log-loss 0.509 -> 0.429 / 0.418 / 0.430 but
/// made the posterior on our own policy's traces underconfident (ECE 0.023 -> 0.046 / 0.062 /
/// 0.089) at unchanged accuracy: no setting below 1 helps both; kept for ablations.
pub const DEFAULT_ACTION_WEIGHT: f64 = 1.0;
/// Default spread scales of the action models.
pub const DEFAULT_ACTION_SCALES: [f32; 4] = [1.0, 2.0, 4.0, 8.0];

impl Default for MarginalConfig {
    fn default() -> Self {
        Self {
            heading_kappas: DEFAULT_HEADING_KAPPAS.to_vec(),
            routes: vec![Route::AnyAngle, Route::Grid4],
            heading_step: DEFAULT_HEADING_STEP,
            heading_clearance: DEFAULT_HEADING_CLEARANCE,
            subgoal_prior: DEFAULT_SUBGOAL_PRIOR,
            subgoal_switch: DEFAULT_SUBGOAL_SWITCH,
            action_subgoals: DEFAULT_ACTION_SUBGOALS,
            heading_eps: 0.05,
            heading_weight: 1.0,
            heading_prior: None,
            action_scales: DEFAULT_ACTION_SCALES.to_vec(),
            action_weight: DEFAULT_ACTION_WEIGHT,
            action_spacing: DEFAULT_ACTION_SPACING,
            stagger_actions: true,
            action_eps: 0.05,
            none_prior: 0.25,
            actions: true,
            model_weights: None,
            end_radius: 0.6,
            end_sigma: 0.15,
            end_arrival_prior: 0.5,
        }
    }
}

impl MarginalConfig {
    /// Checks every number; `Err((field, reason))`.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let prob = |what: &'static str, v: f64, open: bool| {
            let ok = v.is_finite()
                && if open {
                    v > 0.0 && v < 1.0
                } else {
                    (0.0..=1.0).contains(&v)
                };
            if ok {
                Ok(())
            } else {
                Err((
                    what,
                    format!(
                        "must be a probability{}, got {v}",
                        if open { " in (0, 1)" } else { " in [0, 1]" }
                    ),
                ))
            }
        };
        if self.heading_kappas.is_empty()
            || self
                .heading_kappas
                .iter()
                .any(|k| !(k.is_finite() && *k >= 0.0))
        {
            return Err((
                "marginal.heading_kappas",
                format!(
                    "must be finite numbers >= 0, at least one, got {:?}",
                    self.heading_kappas
                ),
            ));
        }
        if self.routes.is_empty() {
            return Err((
                "marginal.routes",
                "must name at least one route planner".into(),
            ));
        }
        if !(self.heading_step.is_finite() && self.heading_step > 0.0) {
            return Err((
                "marginal.heading_step",
                format!("must be > 0 metres, got {}", self.heading_step),
            ));
        }
        if !(self.heading_clearance.is_finite() && (0.0..0.5).contains(&self.heading_clearance)) {
            return Err((
                "marginal.heading_clearance",
                format!("must be in [0, 0.5) metres, got {}", self.heading_clearance),
            ));
        }
        prob("marginal.heading_eps", self.heading_eps, false)?;
        if !(self.subgoal_prior.is_finite() && (0.0..1.0).contains(&self.subgoal_prior)) {
            return Err((
                "marginal.subgoal_prior",
                format!("must be in [0, 1), got {}", self.subgoal_prior),
            ));
        }
        if !(self.subgoal_switch.is_finite()
            && self.subgoal_switch > 0.0
            && self.subgoal_switch <= 1.0)
        {
            return Err((
                "marginal.subgoal_switch",
                format!("must be in (0, 1], got {}", self.subgoal_switch),
            ));
        }
        if let Some(h) = &self.heading_prior
            && (h.len() != self.routes.len() * self.heading_kappas.len()
                || h.iter().any(|v| !v.is_finite()))
        {
            return Err((
                "marginal.heading_prior",
                format!(
                    "needs {} finite log-weights (routes x kappas), got {}",
                    self.routes.len() * self.heading_kappas.len(),
                    h.len()
                ),
            ));
        }
        if !(self.heading_weight.is_finite() && self.heading_weight >= 0.0) {
            return Err((
                "marginal.heading_weight",
                format!("must be finite and >= 0, got {}", self.heading_weight),
            ));
        }
        if self.action_scales.is_empty()
            || self
                .action_scales
                .iter()
                .any(|s| !(s.is_finite() && *s > 0.0))
        {
            return Err((
                "marginal.action_scales",
                format!(
                    "must be finite numbers > 0, at least one, got {:?}",
                    self.action_scales
                ),
            ));
        }
        prob("marginal.action_eps", self.action_eps, false)?;
        if !(self.action_weight.is_finite() && self.action_weight >= 0.0) {
            return Err((
                "marginal.action_weight",
                format!("must be finite and >= 0, got {}", self.action_weight),
            ));
        }
        if !(self.action_spacing.is_finite() && self.action_spacing >= 0.0) {
            return Err((
                "marginal.action_spacing",
                format!("must be >= 0 metres, got {}", self.action_spacing),
            ));
        }
        prob("marginal.none_prior", self.none_prior, true)?;
        prob("marginal.end_arrival_prior", self.end_arrival_prior, false)?;
        if let Some(w) = &self.model_weights
            && (w.is_empty() || w.iter().any(|v| !(v.is_finite() && *v > 0.0)))
        {
            return Err((
                "marginal.model_weights",
                format!("must be finite numbers > 0, got {w:?}"),
            ));
        }
        if !(self.end_radius.is_finite() && self.end_radius > 0.0) {
            return Err((
                "marginal.end_radius",
                format!("must be > 0 metres, got {}", self.end_radius),
            ));
        }
        if !(self.end_sigma.is_finite() && self.end_sigma > 0.0) {
            return Err((
                "marginal.end_sigma",
                format!("must be > 0 metres, got {}", self.end_sigma),
            ));
        }
        Ok(())
    }
}

/// ln of the generic action density `u(a)`: per component 0.8 spread uniformly over (-1, 1)
/// and 0.1 on each bound (an atom, as in the models' likelihoods: a component within `tol` of
/// +-1 is at the bound).
pub fn generic_action_log_density(a: [f32; 2], tol: f64) -> f64 {
    a.iter()
        .map(|&x| {
            if (x.abs() as f64) >= 1.0 - tol {
                0.1f64.ln()
            } else {
                0.4f64.ln()
            }
        })
        .sum()
}

/// The intermediate targets of the detour hypothesis ([`MarginalConfig::subgoal_prior`]) in
/// `maze`: the centres of the free cells of every other row and column (a quarter of them: a
/// detour needs a direction, not an exact cell; the cost of each chord grows with their number).
/// With [`MarginalConfig::action_subgoals`] the action models are asked about them after the
/// goals, so a model built for a fixed goal list (the observer model) is built for these too.
pub fn intermediate_targets(maze: &gdgr_core::Maze) -> Vec<[f32; 2]> {
    maze.free_cells()
        .iter()
        .filter(|c| c.x % 2 == 1 && c.y % 2 == 1)
        .map(|c| maze.cell_center(*c))
        .collect()
}

/// Asks a model about the first `nq` points (the goals, then the intermediate targets) with `ask`
/// (given how many), or about the `n` goals only once it refuses a point it does not know
/// ([`ModelError::UnknownGoal`]: a model built for a fixed goal list); `targets_ok` remembers that.
/// Returns how many points were answered and the answer.
fn ask_goals_then_targets(
    targets_ok: &mut bool,
    n: usize,
    nq: usize,
    mut ask: impl FnMut(usize) -> Result<(), ModelError>,
) -> (usize, Result<(), ModelError>) {
    let k = if *targets_ok { nq } else { n };
    let r = ask(k);
    if k > n && matches!(r, Err(ModelError::UnknownGoal { .. })) {
        *targets_ok = false;
        return (n, ask(n));
    }
    (k, r)
}

/// One observation of one hypothesis's detour chain (both streams): agents still on their way to
/// an intermediate target may turn to their goal now (`ln_switch_stay` = ln of the switch and of
/// the stay probability), then every goal's `direct` and every target's `sub` log-likelihood
/// takes its emission. Without targets (`sub` empty, `sub_total` `None`) only the emissions.
fn detour_step(
    direct: &mut [f64],
    sub: &mut [f64],
    sub_total: Option<&mut f64>,
    goal_emission: impl Fn(usize) -> f64,
    target_emission: impl Fn(usize) -> f64,
    (ln_sw, ln_stay): (f64, f64),
) {
    match sub_total {
        Some(total) if !sub.is_empty() => {
            let switch_in = ln_sw + *total;
            for (g, d) in direct.iter_mut().enumerate() {
                *d = ln_add_exp(*d, switch_in) + goal_emission(g);
            }
            for (i, v) in sub.iter_mut().enumerate() {
                *v += ln_stay + target_emission(i);
            }
            *total = log_sum_exp(sub);
        }
        _ => {
            for (g, d) in direct.iter_mut().enumerate() {
                *d += goal_emission(g);
            }
        }
    }
}

/// `ln (sum_h exp(log_prior[h] + loglik[h * n + g]) + exp(shared))` for each of the `n` goals:
/// a mixture over hypotheses `h` plus a goal-independent term (`-inf` for none).
fn goal_mixture(log_prior: &[f64], loglik: &[f64], n: usize, shared: f64) -> Vec<f64> {
    let mut tmp = Vec::with_capacity(log_prior.len() + 1);
    (0..n)
        .map(|g| {
            tmp.clear();
            tmp.extend(
                log_prior
                    .iter()
                    .enumerate()
                    .map(|(h, p)| p + loglik[h * n + g]),
            );
            tmp.push(shared);
            log_sum_exp(&tmp)
        })
        .collect()
}

/// The hypotheses of the action stream for `n_models` models.
#[derive(Debug, Clone)]
struct ActionBank {
    /// ln P(m, s), per model then scale.
    log_prior: Vec<f64>,
    /// Accumulated ln p(actions | g, m, s), `[(m * scales + s) * n_goals + g]`.
    loglik: Vec<f64>,
    /// Accumulated ln u(actions) (the "none" hypothesis).
    none: f64,
    scales: usize,
    /// ln alpha of "still heading for intermediate target i" ([`MarginalConfig::action_subgoals`]),
    /// `[h * targets + i]` per hypothesis `h = m * scales + s`; empty when off.
    sub: Vec<f64>,
    /// ln sum_i alpha of the targets, per hypothesis (kept with `sub`).
    sub_total: Vec<f64>,
    /// Per model: whether it answers for the intermediate targets (a model built for a fixed
    /// goal list refuses them with [`ModelError::UnknownGoal`]: its detour hypothesis is then
    /// scored with the generic action density).
    targets_ok: Vec<bool>,
}

impl ActionBank {
    /// ln p(actions | g) under hypothesis `h`, whether the agent is on its way to `g` or still
    /// on a detour (the goal comes later, whichever it is).
    fn loglik(&self, h: usize, g: usize, n: usize) -> f64 {
        let direct = self.loglik[h * n + g];
        if self.sub_total.is_empty() {
            direct
        } else {
            ln_add_exp(direct, self.sub_total[h])
        }
    }
}

/// The online state of the marginal scorer for one task.
#[derive(Debug, Clone)]
pub struct MarginalState {
    /// Read-only after construction, shared by the per-observation copies (as are the fields).
    cfg: Arc<MarginalConfig>,
    n: usize,
    // The maze's fields are read-only after construction and shared by the clones the
    // recognizer makes to commit an observation atomically.
    geo: Option<Arc<Geodesic>>,
    fields: Arc<Vec<GoalField>>,
    free_area: f64,
    /// Grid distance fields per goal, for [`Route::Grid4`].
    grids: Arc<Vec<Grid4Field>>,
    /// The geodesic fields of the goals then of the intermediate targets
    /// ([`MarginalConfig::subgoal_prior`] > 0), for [`Route::AnyAngle`]: one distance query
    /// finds the corners in sight once for all of them.
    route_fields: Arc<Vec<GoalField>>,
    /// The intermediate targets' grid fields.
    target_grids: Arc<Vec<Grid4Field>>,
    /// The intermediate targets' positions.
    targets: Arc<Vec<[f32; 2]>>,
    /// The points the action models are asked about when [`MarginalConfig::action_subgoals`]
    /// is on: the goals, then the intermediate targets not at a goal's position (a goal on a
    /// target's cell centre is asked about once: one forward row fewer).
    action_points: Arc<Vec<[f32; 2]>>,
    /// Per intermediate target, its row in `action_points`.
    target_rows: Arc<Vec<usize>>,
    /// ln alpha of "still heading for target i", `[(r * kappas + k) * m + i]`.
    sub: Vec<f64>,
    /// ln sum_i alpha of the targets, per hypothesis (kept with `sub`).
    sub_total: Vec<f64>,
    /// The robust von Mises log-density of a chord's heading, per concentration (shared by
    /// the per-observation copies).
    vm: Arc<Vec<RobustVonMises>>,
    /// Heading: accumulated ln p(chords | g, route, kappa), `[(r * kappas + k) * n + g]`.
    heading: Vec<f64>,
    /// The anchor of the next chord and its distances to the goals, per route.
    anchor: Option<([f32; 2], Vec<Vec<f32>>)>,
    chords: usize,
    actions: Option<ActionBank>,
    action_names: Arc<[String]>,
    scored_actions: usize,
    /// Where the last action was scored.
    last_action_at: Option<[f32; 2]>,
    /// Observations seen by [`MarginalState::observe_position`] (called once per observation).
    observations: u64,
    /// Whether the current observation scored a chord.
    chord_now: bool,
    /// The observation whose due action was put off ([`MarginalConfig::stagger_actions`]).
    deferred_at: Option<u64>,
}

impl MarginalState {
    /// For `goals` in `maze` (without a maze the heading and end streams are off).
    pub fn new(cfg: MarginalConfig, maze: Option<&gdgr_core::Maze>, goals: &[[f32; 2]]) -> Self {
        let n = goals.len();
        let geo = maze.map(|m| Geodesic::new(m, cfg.heading_clearance));
        let fields: Vec<GoalField> = geo
            .as_ref()
            .map(|g| goals.iter().map(|p| g.goal_field(*p)).collect())
            .unwrap_or_default();
        let free_area = maze
            .map(|m| m.free_cells().len() as f64 * (gdgr_core::consts::CELL_SIZE as f64).powi(2))
            .unwrap_or(1.0);
        let grids: Vec<Grid4Field> = match maze {
            Some(m) if cfg.routes.contains(&Route::Grid4) => {
                goals.iter().map(|g| Grid4Field::new(m, *g)).collect()
            }
            _ => Vec::new(),
        };
        let targets: Vec<[f32; 2]> = match maze {
            Some(m) if cfg.subgoal_prior > 0.0 => intermediate_targets(m),
            _ => Vec::new(),
        };
        let route_fields: Vec<GoalField> = match (&geo, cfg.routes.contains(&Route::AnyAngle)) {
            (Some(g), true) => fields
                .iter()
                .cloned()
                .chain(targets.iter().map(|t| g.goal_field(*t)))
                .collect(),
            _ => Vec::new(),
        };
        let target_grids: Vec<Grid4Field> = match maze {
            Some(m) if cfg.routes.contains(&Route::Grid4) => {
                targets.iter().map(|t| Grid4Field::new(m, *t)).collect()
            }
            _ => Vec::new(),
        };
        let mut action_points = goals.to_vec();
        let target_rows = targets
            .iter()
            .map(|t| match goals.iter().position(|g| g == t) {
                Some(k) => k,
                None => {
                    action_points.push(*t);
                    action_points.len() - 1
                }
            })
            .collect();
        let nhyp = cfg.routes.len() * cfg.heading_kappas.len();
        let mt = targets.len();
        let sub = if mt > 0 {
            vec![(cfg.subgoal_prior / mt as f64).ln(); nhyp * mt]
        } else {
            Vec::new()
        };
        let direct0 = if mt > 0 {
            (1.0 - cfg.subgoal_prior).ln()
        } else {
            0.0
        };
        let sub_total = if mt > 0 {
            vec![cfg.subgoal_prior.ln(); nhyp]
        } else {
            Vec::new()
        };
        let vm = cfg
            .heading_kappas
            .iter()
            .map(|&k| RobustVonMises::new(k, cfg.heading_eps))
            .collect();
        Self {
            heading: vec![direct0; nhyp * n],
            grids: Arc::new(grids),
            route_fields: Arc::new(route_fields),
            target_grids: Arc::new(target_grids),
            targets: Arc::new(targets),
            action_points: Arc::new(action_points),
            target_rows: Arc::new(target_rows),
            sub,
            sub_total,
            vm: Arc::new(vm),
            cfg: Arc::new(cfg),
            n,
            geo: geo.map(Arc::new),
            fields: Arc::new(fields),
            free_area,
            anchor: None,
            chords: 0,
            actions: None,
            action_names: Arc::new([]),
            scored_actions: 0,
            last_action_at: None,
            observations: 0,
            chord_now: false,
            deferred_at: None,
        }
    }

    pub fn config(&self) -> &MarginalConfig {
        &self.cfg
    }

    /// The heading log-likelihood of goal `g` under each (route, kappa) hypothesis, in the order
    /// of [`MarginalConfig::heading_prior`].
    pub fn heading_loglik(&self, g: usize) -> Vec<f64> {
        let nh = self.cfg.routes.len() * self.cfg.heading_kappas.len();
        (0..nh).map(|k| self.heading[k * self.n + g]).collect()
    }

    /// Heading observations (chords) scored so far.
    pub fn chords(&self) -> usize {
        self.chords
    }

    /// Distance from `p` to every goal, then every intermediate target, under each route planner.
    fn distances(&self, p: [f32; 2]) -> Option<Vec<Vec<f32>>> {
        let geo = self.geo.as_ref()?;
        Some(
            self.cfg
                .routes
                .iter()
                .map(|r| match r {
                    Route::AnyAngle => {
                        let mut d = vec![0.0f32; self.route_fields.len()];
                        geo.distances(p, &self.route_fields, &mut d);
                        d
                    }
                    Route::Grid4 => self
                        .grids
                        .iter()
                        .chain(self.target_grids.iter())
                        .map(|f| f.distance(p))
                        .collect(),
                })
                .collect(),
        )
    }

    /// The position of a new observation: scores a chord once the agent has moved far enough
    /// from the anchor. Returns whether evidence was added. Call once per observation, before
    /// [`MarginalState::observe_action`] for the same observation.
    pub fn observe_position(&mut self, p: [f32; 2]) -> bool {
        self.observations += 1;
        self.chord_now = self.chord(p);
        self.chord_now
    }

    fn chord(&mut self, p: [f32; 2]) -> bool {
        if self.geo.is_none() {
            return false;
        }
        let Some((a, da)) = &self.anchor else {
            let d = self.distances(p).expect("geodesic present");
            self.anchor = Some((p, d));
            return false;
        };
        let (dx, dy) = (p[0] - a[0], p[1] - a[1]);
        let len = (dx * dx + dy * dy).sqrt();
        if len < self.cfg.heading_step {
            return false;
        }
        let l1 = dx.abs() + dy.abs();
        let dp = self.distances(p).expect("geodesic present");
        let nk = self.cfg.heading_kappas.len();
        let mt = self.sub.len() / (nk * self.cfg.routes.len()).max(1);
        let (ln_sw, ln_stay) = (
            self.cfg.subgoal_switch.ln(),
            (1.0 - self.cfg.subgoal_switch).max(1e-300).ln(),
        );
        let vm = &self.vm;
        let emit = |a0: f32, b0: f32, norm: f32, k: usize| {
            let r = if a0.is_finite() && b0.is_finite() {
                (a0 - b0) as f64 / norm as f64
            } else {
                0.0
            };
            vm[k].eval(r)
        };
        for (ri, route) in self.cfg.routes.iter().enumerate() {
            let norm = match route {
                Route::AnyAngle => len,
                Route::Grid4 => l1,
            };
            for k in 0..nk {
                let h = ri * nk + k;
                let n = self.n;
                detour_step(
                    &mut self.heading[h * n..(h + 1) * n],
                    &mut self.sub[h * mt..(h + 1) * mt],
                    self.sub_total.get_mut(h),
                    |g| emit(da[ri][g], dp[ri][g], norm, k),
                    |i| emit(da[ri][n + i], dp[ri][n + i], norm, k),
                    (ln_sw, ln_stay),
                );
            }
        }
        self.anchor = Some((p, dp));
        self.chords += 1;
        true
    }

    /// One action `a` in state `s`, scored by every model. Models that cannot widen their spread
    /// ([`GoalModel::action_log_likelihood_scaled`] unsupported) are scored at scale 1 only.
    /// Returns whether it was scored: not when within [`MarginalConfig::action_spacing`] of the
    /// last scored action, nor when put off to the next observation
    /// ([`MarginalConfig::stagger_actions`]).
    pub fn observe_action(
        &mut self,
        models: &[&dyn GoalModel],
        goals: &[[f32; 2]],
        s: [f32; 4],
        a: [f32; 2],
        tol: f64,
    ) -> Result<bool, ModelError> {
        if !self.cfg.actions || models.is_empty() {
            return Ok(false);
        }
        // Before anything changes: on an error the state is as it was.
        let n = self.n;
        if goals.len() != n {
            return Err(ModelError::Other(format!(
                "{} goals given, the task started with {n}",
                goals.len()
            )));
        }
        if let Some(p) = self.last_action_at
            && ((s[0] - p[0]).powi(2) + (s[1] - p[1]).powi(2)).sqrt() < self.cfg.action_spacing
        {
            return Ok(false);
        }
        if self.cfg.stagger_actions
            && self.chord_now
            && self.deferred_at.is_none_or(|d| d + 1 != self.observations)
        {
            self.deferred_at = Some(self.observations);
            return Ok(false);
        }
        let scales = self.cfg.action_scales.clone();
        let ns = scales.len();
        // The intermediate targets follow the goals in the goal list the models are asked about.
        let mt = if self.cfg.action_subgoals {
            self.targets.len()
        } else {
            0
        };
        if self.actions.is_none() {
            let w = match &self.cfg.model_weights {
                Some(w) if w.len() == models.len() => w.clone(),
                _ => vec![1.0; models.len()],
            };
            let wsum: f64 = w.iter().sum();
            let mut log_prior = Vec::with_capacity(models.len() * ns);
            for wm in &w {
                for _ in 0..ns {
                    log_prior.push(
                        ((1.0 - self.cfg.none_prior) * wm / wsum / ns as f64)
                            .max(1e-300)
                            .ln(),
                    );
                }
            }
            let nh = models.len() * ns;
            let (direct0, sub, sub_total) = if mt > 0 {
                (
                    (1.0 - self.cfg.subgoal_prior).ln(),
                    vec![(self.cfg.subgoal_prior / mt as f64).ln(); nh * mt],
                    vec![self.cfg.subgoal_prior.ln(); nh],
                )
            } else {
                (0.0, Vec::new(), Vec::new())
            };
            self.actions = Some(ActionBank {
                log_prior,
                loglik: vec![direct0; nh * n],
                none: 0.0,
                scales: ns,
                sub,
                sub_total,
                targets_ok: vec![mt > 0; models.len()],
            });
            self.action_names = models.iter().map(|m| m.name().to_string()).collect();
        }
        // The goals, then the targets that are not goals (`target_rows` maps them).
        let points = Arc::clone(&self.action_points);
        let queried: &[[f32; 2]] = if mt > 0 { &points } else { goals };
        let nq = queried.len();
        // Compute every term first: on an error nothing changes. `terms[(m * ns + k) * nq + q]`
        // for the goals then the targets.
        let mut terms = vec![0.0f64; models.len() * ns * nq];
        let mut buf = vec![0.0f32; nq * ns];
        let u = generic_action_log_density(a, tol);
        let amix = LogMix::new(self.cfg.action_eps);
        let check = |m: &dyn GoalModel, q: usize, l: f64| {
            if l.is_nan() || l == f64::INFINITY {
                let what = if q < n {
                    format!("goal {q}")
                } else {
                    format!("intermediate target {:?}", queried[q])
                };
                Err(ModelError::Other(format!(
                    "action log-likelihood of model {} for {what} is {l}",
                    m.name()
                )))
            } else {
                Ok(())
            }
        };
        let mut targets_ok = self
            .actions
            .as_ref()
            .map(|b| b.targets_ok.clone())
            .unwrap_or_default();
        if targets_ok.len() != models.len() {
            return Err(ModelError::Other(format!(
                "{} action models given, the task started with {}",
                models.len(),
                targets_ok.len()
            )));
        }
        for (mi, m) in models.iter().enumerate() {
            // Ask about the goals and the targets, or the goals only (the scaled call first).
            let (mut nm, res) = ask_goals_then_targets(&mut targets_ok[mi], n, nq, |k| {
                m.action_log_likelihood_scaled(s, a, &queried[..k], &scales, &mut buf[..k * ns])
            });
            let mut one = Vec::new();
            let res = match res {
                Err(ModelError::Unsupported(_)) => {
                    // Scale 1 for every slot: the hypothesis bank keeps its shape.
                    one = vec![0.0f32; nq];
                    let (k, r) = ask_goals_then_targets(&mut targets_ok[mi], n, nm, |k| {
                        m.action_log_likelihood(s, a, &queried[..k], &mut one[..k])
                    });
                    nm = k;
                    match r {
                        // A model without actions explains every goal alike (as "none").
                        Err(ModelError::Unsupported(_)) => {
                            terms[mi * ns * nq..(mi + 1) * ns * nq].fill(u);
                            continue;
                        }
                        r => r,
                    }
                }
                r => r,
            };
            res?;
            // The targets a model does not answer for are scored as "none of the models".
            for k in 0..ns {
                terms[(mi * ns + k) * nq + nm..(mi * ns + k + 1) * nq].fill(u);
            }
            for q in 0..nm {
                for k in 0..ns {
                    let l = if one.is_empty() {
                        buf[q * ns + k]
                    } else {
                        one[q]
                    } as f64;
                    check(*m, q, l)?;
                    terms[(mi * ns + k) * nq + q] = amix.mix(l, u);
                }
            }
        }
        let bank = self.actions.as_mut().expect("initialised above");
        let (ln_sw, ln_stay) = (
            self.cfg.subgoal_switch.ln(),
            (1.0 - self.cfg.subgoal_switch).max(1e-300).ln(),
        );
        let rows = &self.target_rows;
        for h in 0..models.len() * ns {
            let t = &terms[h * nq..(h + 1) * nq];
            detour_step(
                &mut bank.loglik[h * n..(h + 1) * n],
                &mut bank.sub[h * mt..(h + 1) * mt],
                bank.sub_total.get_mut(h),
                |g| t[g],
                |i| t[rows[i]],
                (ln_sw, ln_stay),
            );
        }
        bank.targets_ok = targets_ok;
        self.last_action_at = Some([s[0], s[1]]);
        bank.none += u;
        self.scored_actions += 1;
        Ok(true)
    }

    /// ln P(O | g) of the heading and action streams, per goal (up to a goal-independent
    /// constant).
    pub fn log_evidence(&self) -> Vec<f64> {
        let n = self.n;
        let nk = self.cfg.heading_kappas.len();
        let nh = nk * self.cfg.routes.len();
        let prior: Vec<f64> = match &self.cfg.heading_prior {
            Some(w) if w.len() == nh => {
                let z = log_sum_exp(w);
                w.iter().map(|v| v - z).collect()
            }
            _ => vec![-(nh as f64).ln(); nh],
        };
        // Per goal, ln sum_h P(h) (p(O | g, h) + p(O | detour, h)): the detour term is the same
        // for every goal, so it is summed once.
        let detour = if self.sub_total.is_empty() {
            f64::NEG_INFINITY
        } else {
            log_sum_exp(
                &prior
                    .iter()
                    .zip(&self.sub_total)
                    .map(|(p, t)| p + t)
                    .collect::<Vec<_>>(),
            )
        };
        let mut out = goal_mixture(&prior, &self.heading, n, detour);
        out.iter_mut().for_each(|o| *o *= self.cfg.heading_weight);
        if let Some(b) = &self.actions {
            // The same for the action stream, with "none of the models" beside the detour.
            let lp: Vec<f64> = b.log_prior.iter().map(|p| p - b.none).collect();
            let mut shared: Vec<f64> = lp.iter().zip(&b.sub_total).map(|(p, t)| p + t).collect();
            shared.push(self.cfg.none_prior.ln());
            let a = goal_mixture(&lp, &b.loglik, n, log_sum_exp(&shared));
            out.iter_mut()
                .zip(a)
                .for_each(|(o, e)| *o += self.cfg.action_weight * e);
        }
        out
    }

    /// The end-of-trace evidence per goal for the agent's last state `s` and last action `a`
    /// (if logged): the predicted next position's distance to each goal, arrived vs cut short.
    pub fn end_evidence(&self, s: [f32; 4], a: Option<[f32; 2]>) -> Option<Vec<f64>> {
        self.geo.as_ref()?;
        let p = match a {
            Some(a) => crate::dynamics::predict_position(s, a),
            None => [s[0], s[1]],
        };
        let r = self.cfg.end_radius as f64;
        let sg = self.cfg.end_sigma as f64;
        let pi = std::f64::consts::PI;
        let z = pi * r * r + 2.0 * pi * (sg * sg + r * sg * (pi / 2.0).sqrt());
        let eta = self.cfg.end_arrival_prior;
        let cut = -(self.free_area.max(1e-9)).ln();
        let goals: Vec<[f32; 2]> = self.fields.iter().map(|f| f.goal()).collect();
        Some(
            goals
                .iter()
                .map(|g| {
                    let d = (((p[0] - g[0]).powi(2) + (p[1] - g[1]).powi(2)) as f64).sqrt();
                    let over = (d - r).max(0.0);
                    let arrived = -z.ln() - over * over / (2.0 * sg * sg);
                    crate::math::log_mix(cut, arrived, eta)
                })
                .collect(),
        )
    }

    /// Posterior over the action hypotheses' models (and "none", last), marginalising goals with
    /// `log_prior_goals`: how well each model has explained the agent so far. `None` before any
    /// action was scored.
    pub fn model_posterior(&self, log_prior_goals: &[f64]) -> Option<Vec<(String, f64)>> {
        let b = self.actions.as_ref()?;
        let n = self.n;
        let nm = self.action_names.len();
        let mut logs = Vec::with_capacity(nm + 1);
        for m in 0..nm {
            let mut t = Vec::with_capacity(b.scales * n);
            for k in 0..b.scales {
                let i = m * b.scales + k;
                for (g, lp) in log_prior_goals.iter().enumerate().take(n) {
                    t.push(lp + b.log_prior[i] + b.loglik(i, g, n) - b.none);
                }
            }
            logs.push(log_sum_exp(&t));
        }
        logs.push(self.cfg.none_prior.ln());
        let z = log_sum_exp(&logs);
        let names = self
            .action_names
            .iter()
            .cloned()
            .chain(std::iter::once("none".to_string()));
        Some(names.zip(logs.iter().map(|l| (l - z).exp())).collect())
    }

    /// Actions scored so far.
    pub fn scored_actions(&self) -> usize {
        self.scored_actions
    }
}

/// Distances along 4-connected paths over free cells to one goal: the breadth-first cell
/// distance field of the goal's cell, made continuous by the Manhattan distance from the point to
/// the centre of its own or a neighbouring free cell.
#[derive(Debug, Clone)]
pub struct Grid4Field {
    goal: [f32; 2],
    goal_cell: Option<gdgr_core::Cell>,
    width: usize,
    height: usize,
    /// Per cell: metres from its centre to the goal along the grid (INFINITY: unreachable).
    dist: Vec<f32>,
    centres: Vec<[f32; 2]>,
    maze: gdgr_core::Maze,
}

impl Grid4Field {
    pub fn new(maze: &gdgr_core::Maze, goal: [f32; 2]) -> Self {
        let (w, h) = (maze.width(), maze.height());
        let mut dist = vec![f32::INFINITY; w * h];
        let centres = (0..w * h)
            .map(|i| maze.cell_center(gdgr_core::Cell::new(i % w, i / w)))
            .collect::<Vec<_>>();
        let goal_cell = maze.world_to_cell(goal).filter(|c| !maze.is_wall(*c));
        if let Some(gc) = goal_cell {
            let c0 = centres[gc.y * w + gc.x];
            dist[gc.y * w + gc.x] = (c0[0] - goal[0]).abs() + (c0[1] - goal[1]).abs();
            let mut q = std::collections::VecDeque::from([gc]);
            while let Some(c) = q.pop_front() {
                let d = dist[c.y * w + c.x];
                for n in neighbours4(maze, c) {
                    let k = n.y * w + n.x;
                    if dist[k] == f32::INFINITY {
                        dist[k] = d + gdgr_core::consts::CELL_SIZE;
                        q.push_back(n);
                    }
                }
            }
        }
        Self {
            goal,
            goal_cell,
            width: w,
            height: h,
            dist,
            centres,
            maze: maze.clone(),
        }
    }

    /// Metres from `p` to the goal along the grid.
    pub fn distance(&self, p: [f32; 2]) -> f32 {
        let Some(c) = self.maze.world_to_cell(p) else {
            return f32::INFINITY;
        };
        if Some(c) == self.goal_cell {
            return (p[0] - self.goal[0]).abs() + (p[1] - self.goal[1]).abs();
        }
        let l1 = |q: [f32; 2]| (p[0] - q[0]).abs() + (p[1] - q[1]).abs();
        let mut best = f32::INFINITY;
        let (x, y) = (c.x as i64, c.y as i64);
        for (nx, ny) in [(x, y), (x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)] {
            if nx < 0 || ny < 0 || nx as usize >= self.width || ny as usize >= self.height {
                continue;
            }
            let k = ny as usize * self.width + nx as usize;
            if self.dist[k].is_finite() {
                best = best.min(l1(self.centres[k]) + self.dist[k]);
            }
        }
        best
    }
}

fn neighbours4(
    maze: &gdgr_core::Maze,
    c: gdgr_core::Cell,
) -> impl Iterator<Item = gdgr_core::Cell> + '_ {
    let (x, y) = (c.x as i64, c.y as i64);
    [(x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)]
        .into_iter()
        .filter(move |&(x, y)| {
            x >= 0 && y >= 0 && (x as usize) < maze.width() && (y as usize) < maze.height()
        })
        .map(|(x, y)| gdgr_core::Cell::new(x as usize, y as usize))
        .filter(move |n| !maze.is_wall(*n))
}
