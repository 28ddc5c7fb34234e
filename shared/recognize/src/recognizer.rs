//! The online recognizer: one posterior update per observation.
//!
//! For goals `g_1..g_n` with prior `P(g)`, after observations `o_1..o_t`:
//!
//! `log P(g | o_1..o_t) = log P(g) + sum_s e_s(g) + const`, where the evidence of observation `s` is
//!
//! - an observed action `a_s` in state `x_s` ([`Scorer::Loglik`]): `beta * ln p(a_s | x_s, g)`;
//! - two consecutive states `x_p`, `x_s = x_{p+1}` without the action at `p` (states-only feeds):
//!   the action recovered by inverse dynamics ([`crate::dynamics`]), scored as above (away from
//!   walls; the evidence of the transition is exactly that of its action);
//! - the transition from the previous observed state `x_p` (step `p`) to `x_s` (step `s`):
//!   `value_beta * (V(x_s, g) - V(x_p, g))` (divided by `s - p` if `value_per_step`): progress
//!   toward `g` in steps, the Masters-Sardina cost difference. Used for every transition by
//!   default ([`ValueEvidence::Always`]) and always by [`Scorer::Value`]; with
//!   [`ValueEvidence::Unexplained`] only where no observed or inferred action explains the step (a
//!   gap `s - p > 1`, or no action at `p`). With all transitions scored and no clamp it telescopes
//!   to `V(x_t, g) - V(x_1, g)`, whatever the gaps;
//! - robust (default): each term is clamped relative to its best goal,
//!   `max(e_s(g) - max_h e_s(h), -clamp)` (times `s - p` for a value difference spanning `s - p`
//!   steps), so one odd action moves the log-odds between any two goals by at most `clamp` nats.
//!
//! The gr_libs scorers ([`Scorer::GrLibsL1`], [`Scorer::GrLibsZ`]) keep their running mean distance
//! instead and report the indicator of its minimum as "posterior" (gr_libs gives no probabilities).
//!
//! Defaults (`beta` 1, `clamp` 0.5 nats, value evidence always, `value_beta` 1, plain
//! differences, inferred actions on) were chosen by measurement: see the crate's README.

use gdgr_core::Goal;
use serde::{Deserialize, Serialize};

use crate::calibration::Tempering;
use crate::dynamics::infer_action;
use crate::error::{RecognizeError, Result};
use crate::marginal::{MarginalConfig, MarginalState};
use crate::math::{entropy, ranking_desc, softmax_log};
use crate::model::{GoalModel, ModelError};

/// One observed step: the state `[x, y, vx, vy]` at step `step` and, if observed, the action taken
/// in it. `step = None` means "the step after the previous observation" (0 for the first).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    pub step: Option<u64>,
    pub state: [f32; 4],
    pub action: Option<[f32; 2]>,
}

impl Observation {
    pub fn new(step: u64, state: [f32; 4], action: Option<[f32; 2]>) -> Self {
        Self {
            step: Some(step),
            state,
            action,
        }
    }

    /// From slices of any length: refuses a state that is not 4 values or an action that is not 2.
    pub fn from_slices(
        index: usize,
        step: Option<u64>,
        state: &[f32],
        action: Option<&[f32]>,
    ) -> Result<Self> {
        let state: [f32; 4] = state.try_into().map_err(|_| RecognizeError::WrongDims {
            index,
            what: "state",
            expected: 4,
            got: state.len(),
        })?;
        let action = match action {
            None => None,
            Some(a) => Some(
                <[f32; 2]>::try_from(a).map_err(|_| RecognizeError::WrongDims {
                    index,
                    what: "action",
                    expected: 2,
                    got: a.len(),
                })?,
            ),
        };
        Ok(Self {
            step,
            state,
            action,
        })
    }

    /// The same observation without its action (state-only observability).
    pub fn without_action(self) -> Self {
        Self {
            action: None,
            ..self
        }
    }
}

/// How candidate goals are scored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Scorer {
    /// Action log-likelihood under the goal-conditioned policy, plus value evidence for
    /// transitions no observed action explains (see [`ValueEvidence`]). A calibrated posterior.
    #[default]
    #[serde(alias = "log_lik")]
    Loglik,
    /// Value progress only (actions ignored): for state-only feeds, robust to the agent's style.
    Value,
    /// Calibrated for agents that are not ours ([`crate::marginal`]): geodesic heading evidence
    /// with the agent's rationality integrated out, action evidence averaged over models and
    /// temperatures with a "none of them" hypothesis, and soft end-of-trace evidence.
    Marginal,
    /// gr_libs' "Wasserstein": mean over steps and action components of |a - mean action|.
    #[serde(rename = "gr_libs_l1")]
    GrLibsL1,
    /// gr_libs' z-score distance, mean of |a - mean| / std (with the true std, see `grlibs`).
    #[serde(rename = "gr_libs_z")]
    GrLibsZ,
}

impl Scorer {
    pub const ALL: [Scorer; 5] = [
        Scorer::Loglik,
        Scorer::Value,
        Scorer::Marginal,
        Scorer::GrLibsL1,
        Scorer::GrLibsZ,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Scorer::Loglik => "loglik",
            Scorer::Value => "value",
            Scorer::Marginal => "marginal",
            Scorer::GrLibsL1 => "gr_libs_l1",
            Scorer::GrLibsZ => "gr_libs_z",
        }
    }

    /// Whether the scores are distances (lowest wins) rather than log-probabilities.
    pub fn is_distance(self) -> bool {
        matches!(self, Scorer::GrLibsL1 | Scorer::GrLibsZ)
    }
}

impl std::fmt::Display for Scorer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Scorer {
    type Err = RecognizeError;
    fn from_str(s: &str) -> Result<Self> {
        Scorer::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| RecognizeError::Config {
                what: "scorer",
                reason: format!(
                    "unknown scorer {s:?}; choose one of loglik, value, marginal, gr_libs_l1, gr_libs_z"
                ),
            })
    }
}

/// When the [`Scorer::Loglik`] scorer also uses value evidence from state transitions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ValueEvidence {
    /// Never: actions only (a state-only feed then stays at the prior).
    Off,
    /// For transitions no observed action explains: gaps (step jumps by more than 1) and
    /// transitions out of a state whose action was not observed.
    Unexplained,
    /// For every transition, on top of the action evidence (the default: under model mismatch
    /// the state evidence is the more reliable one, and with the true model it costs nothing).
    #[default]
    Always,
}

/// Settings of the recognizer. Defaults were chosen by measurement (see the crate docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecognizerConfig {
    pub scorer: Scorer,
    /// Temperature of the action log-likelihood (1 = the model's own likelihood).
    pub beta: f64,
    /// Weight of value progress, per step of progress (the value is in steps to go).
    pub value_beta: f64,
    pub value_evidence: ValueEvidence,
    /// Divide a transition's value progress by its step count (`false`: the plain difference,
    /// which telescopes and so is gap-invariant).
    pub value_per_step: bool,
    /// Clamp each observation's evidence relative to its best goal.
    pub robust: bool,
    /// The clamp, nats per observation.
    pub clamp: f64,
    /// Prior over the goals (any positive weights, normalised); uniform when `None`.
    pub prior: Option<Vec<f64>>,
    /// Actions may exceed +-1 by this much (rounding); beyond it they are refused.
    pub action_tolerance: f32,
    /// Keep the posterior after every observation in [`Recognizer::history`].
    pub keep_history: bool,
    /// For two consecutive states without the first one's action, recover that action by
    /// inverse dynamics ([`crate::dynamics`]) and score it like an observed one ([`Scorer::Loglik`]
    /// only; needs the maze, from [`Recognizer::for_maze`] or [`GoalModel::maze`]).
    pub infer_actions: bool,
    /// An agent stops at its goal (its episode ends on success), so a goal whose success radius
    /// held an observed state that later observations followed was passed, not pursued: its
    /// evidence drops by this many nats, once ([`Scorer::Loglik`] and [`Scorer::Value`]). 0 turns
    /// it off, for agents that may go on after reaching their goal.
    pub passed_goal_penalty: f64,
    /// The success radius for [`RecognizerConfig::passed_goal_penalty`] and
    /// [`RecognizerConfig::arrival_margin`], metres.
    pub goal_radius: f32,
    /// When the trace ends ([`Recognizer::end_of_trace`]) with the last observed position within
    /// the success radius of a goal, the agent arrived there (its episode ends on success): that
    /// goal leads the final belief by this many nats over the best other one. 0 turns it off
    /// ([`Scorer::Loglik`] and [`Scorer::Value`]).
    pub arrival_margin: f64,
    /// Settings of [`Scorer::Marginal`].
    pub marginal: MarginalConfig,
    /// A calibration map for the observed agent, applied to every reported posterior while
    /// the trace goes on (likelihood scorers only; the ranking is unchanged). The final
    /// posterior after [`Recognizer::end_of_trace`] is not mapped: with the end evidence it is
    /// another regime, and a map learned for it raised the final log-loss on every tuning style
    /// (see MEASUREMENTS.md). `None`: the posterior as computed. The observer store learns one
    /// per agent from its demonstrations ([`crate::observer::ObserverState::tempering`]).
    pub tempering: Option<Tempering>,
}

/// Default action temperature (see the crate docs for the measurement).
pub const DEFAULT_BETA: f64 = 1.0;
/// Default value weight per step of progress.
pub const DEFAULT_VALUE_BETA: f64 = 1.0;
/// Default robust clamp, nats per observation.
pub const DEFAULT_CLAMP: f64 = 0.5;
/// Robust clamp for a learned goal-conditioned policy (the deployed recognizer,
/// [`RecognizerConfig::for_learned_policy`]). Measured with `gdgr eval` (800 traces, 40 levels):
/// mean accuracy 0.801 against 0.774 with [`DEFAULT_CLAMP`]; full-observation expert traces
/// 0.865 against 0.82; GC-policy traces better at every level. Short expert prefixes (0.3-0.5)
/// lose 0.03-0.05. On 60 random goal sets (expert 0.1, full trace): clamp 0.5 0.68, 2 0.73,
/// 8 0.63, unclamped 0.60.
pub const LEARNED_POLICY_CLAMP: f64 = 2.0;
/// Default [`RecognizerConfig::passed_goal_penalty`], nats (see the crate docs for the
/// measurement).
pub const DEFAULT_PASSED_GOAL_PENALTY: f64 = 6.0;
/// [`RecognizerConfig::passed_goal_penalty`] of [`RecognizerConfig::for_observed_agents`], nats.
pub const MARGINAL_PASSED_GOAL_PENALTY: f64 = 3.0;
/// Default [`RecognizerConfig::arrival_margin`], nats (posterior about 0.99 for the goal reached).
pub const DEFAULT_ARRIVAL_MARGIN: f64 = 5.0;

impl Default for RecognizerConfig {
    fn default() -> Self {
        Self {
            scorer: Scorer::Loglik,
            beta: DEFAULT_BETA,
            value_beta: DEFAULT_VALUE_BETA,
            value_evidence: ValueEvidence::Always,
            value_per_step: false,
            robust: true,
            clamp: DEFAULT_CLAMP,
            prior: None,
            action_tolerance: 1e-3,
            keep_history: true,
            infer_actions: true,
            passed_goal_penalty: DEFAULT_PASSED_GOAL_PENALTY,
            goal_radius: gdgr_core::consts::DEFAULT_SUCCESS_THRESHOLD,
            arrival_margin: DEFAULT_ARRIVAL_MARGIN,
            marginal: MarginalConfig::default(),
            tempering: None,
        }
    }
}

impl RecognizerConfig {
    /// The settings for a learned goal-conditioned policy: the defaults with
    /// [`LEARNED_POLICY_CLAMP`]. The live recognizer and `gdgr recognize --model policy` use it.
    pub fn for_learned_policy() -> Self {
        Self {
            clamp: LEARNED_POLICY_CLAMP,
            ..Self::default()
        }
    }

    /// The settings for observed agents that are not ours (the deployed default):
    /// [`Scorer::Marginal`] with the passed-goal penalty [`MARGINAL_PASSED_GOAL_PENALTY`].
    pub fn for_observed_agents() -> Self {
        Self {
            scorer: Scorer::Marginal,
            passed_goal_penalty: MARGINAL_PASSED_GOAL_PENALTY,
            ..Self::default()
        }
    }

    /// Checks every number; `n_goals` for the prior's length.
    pub fn validate(&self, n_goals: usize) -> Result<()> {
        self.marginal
            .validate()
            .map_err(|(what, reason)| RecognizeError::Config { what, reason })?;
        let nonneg = |what: &'static str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(RecognizeError::Config {
                    what,
                    reason: format!("must be a finite number >= 0, got {v}"),
                })
            }
        };
        nonneg("beta", self.beta)?;
        nonneg("value_beta", self.value_beta)?;
        nonneg("passed_goal_penalty", self.passed_goal_penalty)?;
        nonneg("arrival_margin", self.arrival_margin)?;
        if !(self.goal_radius.is_finite() && self.goal_radius >= 0.0) {
            return Err(RecognizeError::Config {
                what: "goal_radius",
                reason: format!("must be finite and >= 0 metres, got {}", self.goal_radius),
            });
        }
        if !(self.clamp.is_finite() && self.clamp > 0.0) {
            return Err(RecognizeError::Config {
                what: "clamp",
                reason: format!("must be a finite number of nats > 0, got {}", self.clamp),
            });
        }
        if !(self.action_tolerance.is_finite() && self.action_tolerance >= 0.0) {
            return Err(RecognizeError::Config {
                what: "action_tolerance",
                reason: format!("must be finite and >= 0, got {}", self.action_tolerance),
            });
        }
        if let Some(t) = &self.tempering {
            t.validate().map_err(|reason| RecognizeError::Config {
                what: "tempering",
                reason,
            })?;
        }
        if let Some(p) = &self.prior {
            if p.len() != n_goals {
                return Err(RecognizeError::Config {
                    what: "prior",
                    reason: format!("has {} weights for {n_goals} goals", p.len()),
                });
            }
            if let Some((i, v)) = p
                .iter()
                .enumerate()
                .find(|(_, v)| !(v.is_finite() && **v > 0.0))
            {
                return Err(RecognizeError::Config {
                    what: "prior",
                    reason: format!("weight {i} is {v}; every weight must be finite and > 0"),
                });
            }
        }
        Ok(())
    }
}

/// The belief after one observation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Belief {
    /// Step index of the observation.
    pub step: u64,
    /// Posterior probabilities, summing to 1.
    pub posterior: Vec<f64>,
    /// Per-goal score, higher is better: log posterior (up to a constant) for loglik/value,
    /// minus the mean distance for the gr_libs scorers. Ranks goals whose probability underflows.
    pub scores: Vec<f64>,
    /// Goal indices from best to worst.
    pub ranking: Vec<usize>,
    /// The best goal (`ranking[0]`; the first on ties).
    pub argmax: usize,
    /// Entropy of the posterior, nats.
    pub entropy: f64,
}

/// The posterior after one observation, as kept in the history.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HistoryEntry {
    pub step: u64,
    pub posterior: Vec<f64>,
    pub argmax: usize,
}

#[derive(Debug, Clone)]
struct Prev {
    step: u64,
    state: [f32; 4],
    /// Its action was observed and scored: it explains the next single step.
    action_scored: bool,
    /// The action observed in it.
    action: Option<[f32; 2]>,
    /// V(state, g) if already computed.
    value: Option<Vec<f32>>,
}

/// An online recognizer for one task (a fixed list of candidate goals).
#[derive(Debug, Clone)]
pub struct Recognizer {
    goals: Vec<[f32; 2]>,
    config: RecognizerConfig,
    maze: Option<gdgr_core::Maze>,
    log_prior: Vec<f64>,
    /// Accumulated evidence, shifted so its maximum is 0.
    log_evidence: Vec<f64>,
    /// gr_libs scorers: summed per-step distance and the number of scored actions.
    dist_sum: Vec<f64>,
    dist_count: u64,
    prev: Option<Prev>,
    /// Goals already found passed ([`RecognizerConfig::passed_goal_penalty`]).
    passed: Vec<bool>,
    /// [`Scorer::Marginal`]: its hypothesis banks (made at the first observation).
    marginal: Option<MarginalState>,
    /// [`Scorer::Marginal`]: the passed-goal penalties so far, per goal (<= 0).
    penalties: Vec<f64>,
    n_observations: usize,
    /// Observations that carried evidence.
    n_informative: usize,
    history: Vec<HistoryEntry>,
    belief: Belief,
}

impl Recognizer {
    /// A recognizer for `goals` (at least one, finite). States are not checked against a map; use
    /// [`Recognizer::for_maze`] for that.
    pub fn new(goals: &[Goal], config: RecognizerConfig) -> Result<Self> {
        if goals.is_empty() {
            return Err(RecognizeError::NoGoals);
        }
        for (i, g) in goals.iter().enumerate() {
            if !(g.0[0].is_finite() && g.0[1].is_finite()) {
                return Err(RecognizeError::BadGoal {
                    index: i,
                    reason: format!("{g} is not finite"),
                });
            }
        }
        for (j, g) in goals.iter().enumerate() {
            if let Some(i) = goals[..j].iter().position(|h| h.0 == g.0) {
                return Err(RecognizeError::BadGoal {
                    index: j,
                    reason: format!("{g} is the same point as goal {i}: each candidate once"),
                });
            }
        }
        config.validate(goals.len())?;
        let n = goals.len();
        let log_prior = match &config.prior {
            None => vec![-(n as f64).ln(); n],
            Some(p) => {
                let s: f64 = p.iter().sum();
                p.iter().map(|v| (v / s).ln()).collect()
            }
        };
        let mut r = Self {
            goals: goals.iter().map(|g| g.0).collect(),
            config,
            maze: None,
            log_prior,
            log_evidence: vec![0.0; n],
            dist_sum: vec![0.0; n],
            dist_count: 0,
            prev: None,
            passed: vec![false; n],
            marginal: None,
            penalties: vec![0.0; n],
            n_observations: 0,
            n_informative: 0,
            history: Vec::new(),
            belief: Belief {
                step: 0,
                posterior: vec![],
                scores: vec![],
                ranking: vec![],
                argmax: 0,
                entropy: 0.0,
            },
        };
        r.belief = r.compute_belief(0, &r.log_evidence.clone(), &r.dist_sum.clone(), 0);
        Ok(r)
    }

    /// A recognizer whose goals must lie in free cells of `maze` and whose observed positions
    /// must lie inside the map.
    pub fn for_maze(
        maze: &gdgr_core::Maze,
        goals: &[Goal],
        config: RecognizerConfig,
    ) -> Result<Self> {
        for (i, g) in goals.iter().enumerate() {
            maze.check_free("goal", g.0, 0.0)
                .map_err(|e| RecognizeError::BadGoal {
                    index: i,
                    reason: e.to_string(),
                })?;
        }
        let mut r = Self::new(goals, config)?;
        r.maze = Some(maze.clone());
        r.marginal = r.fresh_marginal(None);
        Ok(r)
    }

    pub fn goals(&self) -> &[[f32; 2]] {
        &self.goals
    }
    pub fn config(&self) -> &RecognizerConfig {
        &self.config
    }
    /// The belief after the last observation (the prior before any).
    pub fn belief(&self) -> &Belief {
        &self.belief
    }
    pub fn posterior(&self) -> &[f64] {
        &self.belief.posterior
    }
    pub fn argmax(&self) -> usize {
        self.belief.argmax
    }
    pub fn ranking(&self) -> &[usize] {
        &self.belief.ranking
    }
    pub fn entropy(&self) -> f64 {
        self.belief.entropy
    }
    /// The posterior after every observation so far (if `keep_history`).
    pub fn history(&self) -> &[HistoryEntry] {
        &self.history
    }
    /// Observations accepted so far.
    pub fn n_observations(&self) -> usize {
        self.n_observations
    }
    /// Accepted observations that carried evidence (an action, an inferred action or a transition).
    pub fn n_informative(&self) -> usize {
        self.n_informative
    }
    /// [`Scorer::Marginal`]: the posterior over the action models given to
    /// [`Recognizer::recognition_inference`] (by name, "none" last): how well each explained the agent.
    pub fn model_posterior(&self) -> Option<Vec<(String, f64)>> {
        self.marginal
            .as_ref()
            .and_then(|m| m.model_posterior(&self.log_prior))
    }

    /// Step index of the last accepted observation.
    pub fn last_step(&self) -> Option<u64> {
        self.prev.as_ref().map(|p| p.step)
    }

    /// Forgets every observation (back to the prior).
    pub fn reset(&mut self) {
        let n = self.goals.len();
        self.log_evidence = vec![0.0; n];
        self.dist_sum = vec![0.0; n];
        self.dist_count = 0;
        self.prev = None;
        self.passed = vec![false; n];
        self.marginal = self.fresh_marginal(None);
        self.penalties = vec![0.0; n];
        self.n_observations = 0;
        self.n_informative = 0;
        self.history.clear();
        self.belief = self.compute_belief(0, &self.log_evidence.clone(), &self.dist_sum.clone(), 0);
    }

    /// The marginal scorer's state before any observation, if it is the scorer and a maze is
    /// known (the recognizer's or `model`'s). Built at task start by [`Recognizer::for_maze`]:
    /// the goals' and intermediate targets' distance fields are set-up, not per-observation
    /// work.
    fn fresh_marginal(&self, model: Option<&dyn GoalModel>) -> Option<MarginalState> {
        if self.config.scorer != Scorer::Marginal {
            return None;
        }
        let maze = self
            .maze
            .as_ref()
            .or_else(|| model.and_then(|m| m.maze()))?;
        Some(MarginalState::new(
            self.config.marginal.clone(),
            Some(maze),
            &self.goals,
        ))
    }

    /// Checks an observation without changing anything; returns its step index.
    pub fn check(&self, obs: &Observation) -> Result<u64> {
        let index = self.n_observations;
        let step = match (obs.step, &self.prev) {
            (Some(s), _) => s,
            (None, Some(p)) => p.step + 1,
            (None, None) => 0,
        };
        for (what, v) in ["x", "y", "vx", "vy"].into_iter().zip(obs.state) {
            if !v.is_finite() {
                return Err(RecognizeError::NotFinite {
                    index,
                    step,
                    what,
                    value: v,
                });
            }
        }
        if let Some(a) = obs.action {
            let lim = 1.0 + self.config.action_tolerance;
            for (what, v) in ["ax", "ay"].into_iter().zip(a) {
                if !v.is_finite() {
                    return Err(RecognizeError::NotFinite {
                        index,
                        step,
                        what,
                        value: v,
                    });
                }
                if v.abs() > lim {
                    return Err(RecognizeError::ActionRange {
                        index,
                        step,
                        what,
                        value: v,
                    });
                }
            }
        }
        if let Some((min, max)) = self.maze.as_ref().map(|m| m.bounds()) {
            let [x, y, ..] = obs.state;
            if x < min[0] || x > max[0] || y < min[1] || y > max[1] {
                return Err(RecognizeError::OutsideMap {
                    index,
                    step,
                    x,
                    y,
                    min,
                    max,
                });
            }
        }
        if let Some(p) = &self.prev
            && step <= p.step
        {
            return Err(RecognizeError::StepOrder {
                index,
                step,
                previous: p.step,
            });
        }
        Ok(step)
    }

    /// Takes one observation into account with one goal model: [`Recognizer::recognition_inference`]
    /// with `[model]`. On any error nothing changes.
    pub fn observe(&mut self, model: &dyn GoalModel, obs: Observation) -> Result<&Belief> {
        self.recognition_inference(&[model], obs)
    }

    /// RecognitionInferencePhase for one observation (Algorithm 1, line 9; gaps allowed: the next
    /// observation may be any later step), the recognizer's one update. On any error nothing
    /// changes. `models` are the action models: `models[0]` is the primary one (values,
    /// the gr_libs scores, the maze); [`Scorer::Marginal`] averages over all of them (e.g. the GC
    /// policy and a fitted model of the observed agent, [`crate::observer`]). Every call of one
    /// task must pass the same models in the same order.
    pub fn recognition_inference(
        &mut self,
        models: &[&dyn GoalModel],
        obs: Observation,
    ) -> Result<&Belief> {
        let Some(&model) = models.first() else {
            return Err(RecognizeError::Config {
                what: "models",
                reason: "at least one goal model is needed".into(),
            });
        };
        let step = self.check(&obs)?;
        let index = self.n_observations;
        let n = self.goals.len();
        let merr = |source: ModelError| RecognizeError::Model {
            index,
            step,
            source,
        };
        let action = obs
            .action
            .map(|a| [a[0].clamp(-1.0, 1.0), a[1].clamp(-1.0, 1.0)]);

        let mut evidence = self.log_evidence.clone();
        let mut dist_sum = self.dist_sum.clone();
        let mut dist_count = self.dist_count;
        let mut informative = false;
        let mut action_scored = false;
        let mut new_value: Option<Vec<f32>> = None;
        let mut passed = self.passed.clone();
        let mut marginal_state = None;
        let mut penalties = None;

        match self.config.scorer {
            Scorer::Marginal => {
                let mut st = match &self.marginal {
                    Some(st) => st.clone(),
                    // Without a maze at construction ([`Recognizer::new`]): the model's, or
                    // none (heading and end streams off).
                    None => self.fresh_marginal(Some(model)).unwrap_or_else(|| {
                        MarginalState::new(self.config.marginal.clone(), None, &self.goals)
                    }),
                };
                let tol = crate::math::DEFAULT_TANH_BOUND_TOL;
                // The position first: an action due on an observation that scores a chord may
                // be put off to the next one (`MarginalConfig::stagger_actions`).
                informative |= st.observe_position([obs.state[0], obs.state[1]]);
                if let Some(a) = action {
                    informative |= st
                        .observe_action(models, &self.goals, obs.state, a, tol)
                        .map_err(merr)?;
                    action_scored = true;
                }
                if self.config.infer_actions
                    && let Some(p) = &self.prev
                    && step - p.step == 1
                    && !p.action_scored
                    && let Some(maze) = self.maze.as_ref().or_else(|| model.maze())
                    && let Some(a) = infer_action(Some(maze), p.state, obs.state)
                {
                    informative |= st
                        .observe_action(models, &self.goals, p.state, a, tol)
                        .map_err(merr)?;
                }
                let mut pen = self.penalties.clone();
                if self.config.passed_goal_penalty > 0.0
                    && let Some(p) = &self.prev
                {
                    for (i, near) in self.within_reach(p.state).into_iter().enumerate() {
                        if near && !passed[i] {
                            passed[i] = true;
                            pen[i] -= self.config.passed_goal_penalty;
                            informative = true;
                        }
                    }
                }
                // Nothing scored (most observations: the agent has not moved far enough for a
                // chord or an action): the evidence is the last one, not recomputed.
                if informative || self.n_observations == 0 {
                    evidence = st.log_evidence();
                    evidence.iter_mut().zip(&pen).for_each(|(e, p)| *e += p);
                    let top = evidence.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                    if top.is_finite() {
                        evidence.iter_mut().for_each(|e| *e -= top);
                    }
                }
                marginal_state = Some(st);
                penalties = Some(pen);
            }
            Scorer::Loglik | Scorer::Value => {
                let mut buf = vec![0.0f32; n];
                let robust = self.config.robust.then_some(self.config.clamp);
                if self.config.scorer == Scorer::Loglik
                    && let Some(a) = action
                {
                    model
                        .action_log_likelihood(obs.state, a, &self.goals, &mut buf)
                        .map_err(merr)?;
                    check_scores("action log-likelihood", &buf, true).map_err(merr)?;
                    let term: Vec<f64> = buf.iter().map(|l| self.config.beta * *l as f64).collect();
                    add_relative(&mut evidence, &term, robust);
                    informative = true;
                    action_scored = true;
                }
                // Two consecutive states without the first one's action: recover it.
                let mut inferred = false;
                if self.config.scorer == Scorer::Loglik
                    && self.config.infer_actions
                    && let Some(p) = &self.prev
                    && step - p.step == 1
                    && !p.action_scored
                    && let Some(maze) = self.maze.as_ref().or_else(|| model.maze())
                    && let Some(a) = infer_action(Some(maze), p.state, obs.state)
                {
                    model
                        .action_log_likelihood(p.state, a, &self.goals, &mut buf)
                        .map_err(merr)?;
                    check_scores("action log-likelihood (inferred action)", &buf, true)
                        .map_err(merr)?;
                    let term: Vec<f64> = buf.iter().map(|l| self.config.beta * *l as f64).collect();
                    add_relative(&mut evidence, &term, robust);
                    informative = true;
                    inferred = true;
                }
                if let Some(p) = &self.prev {
                    let k = step - p.step;
                    let use_value = self.config.value_beta > 0.0
                        && match self.config.scorer {
                            Scorer::Value => true,
                            _ => match self.config.value_evidence {
                                ValueEvidence::Off => false,
                                ValueEvidence::Unexplained => {
                                    !(k == 1 && (p.action_scored || inferred))
                                }
                                ValueEvidence::Always => true,
                            },
                        };
                    if use_value {
                        let v_prev = match &p.value {
                            Some(v) => v.clone(),
                            None => {
                                let mut v = vec![0.0f32; n];
                                model.value(p.state, &self.goals, &mut v).map_err(merr)?;
                                v
                            }
                        };
                        model
                            .value(obs.state, &self.goals, &mut buf)
                            .map_err(merr)?;
                        check_scores("value", &buf, false).map_err(merr)?;
                        check_scores("value", &v_prev, false).map_err(merr)?;
                        // Per-step normalised progress is one step's evidence; the plain difference
                        // spans k steps, and so may move the log-odds by up to k clamps.
                        let (w, span) = if self.config.value_per_step {
                            (self.config.value_beta / k as f64, 1.0)
                        } else {
                            (self.config.value_beta, k as f64)
                        };
                        let term: Vec<f64> = (0..n)
                            .map(|i| w * (buf[i] as f64 - v_prev[i] as f64))
                            .collect();
                        add_relative(&mut evidence, &term, robust.map(|c| c * span));
                        informative = true;
                        new_value = Some(buf.clone());
                    }
                }
                // The agent was within reach of these goals and went on.
                if self.config.passed_goal_penalty > 0.0
                    && let Some(p) = &self.prev
                {
                    for (i, near) in self.within_reach(p.state).into_iter().enumerate() {
                        if near && !passed[i] {
                            passed[i] = true;
                            evidence[i] -= self.config.passed_goal_penalty;
                            informative = true;
                        }
                    }
                }
                let top = evidence.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                if top.is_finite() {
                    evidence.iter_mut().for_each(|e| *e -= top);
                }
            }
            Scorer::GrLibsL1 | Scorer::GrLibsZ => {
                if let Some(a) = action {
                    let mut mean = vec![[0.0f32; 2]; n];
                    model
                        .mean_action(obs.state, &self.goals, &mut mean)
                        .map_err(merr)?;
                    let spread = if self.config.scorer == Scorer::GrLibsZ {
                        let mut s = vec![[0.0f32; 2]; n];
                        model
                            .action_spread(obs.state, &self.goals, &mut s)
                            .map_err(merr)?;
                        Some(s)
                    } else {
                        None
                    };
                    for i in 0..n {
                        let d = match &spread {
                            None => crate::grlibs::l1_distance(a, mean[i]),
                            Some(s) => crate::grlibs::z_distance(a, mean[i], s[i]),
                        };
                        if !d.is_finite() {
                            return Err(merr(ModelError::Other(format!(
                                "non-finite distance {d} for goal {i}"
                            ))));
                        }
                        dist_sum[i] += d;
                    }
                    dist_count += 1;
                    informative = true;
                    action_scored = true;
                }
            }
        }

        // Commit.
        if let Some(st) = marginal_state {
            self.marginal = Some(st);
        }
        if let Some(p) = penalties {
            self.penalties = p;
        }
        self.prev = Some(Prev {
            step,
            state: obs.state,
            action_scored,
            action,
            value: new_value,
        });
        self.log_evidence = evidence;
        self.passed = passed;
        self.dist_sum = dist_sum;
        self.dist_count = dist_count;
        self.n_observations += 1;
        self.n_informative += informative as usize;
        self.belief = self.compute_belief(
            step,
            &self.log_evidence.clone(),
            &self.dist_sum.clone(),
            self.dist_count,
        );
        if self.config.keep_history {
            self.history.push(HistoryEntry {
                step,
                posterior: self.belief.posterior.clone(),
                argmax: self.belief.argmax,
            });
        }
        Ok(&self.belief)
    }

    /// The trace has ended (the episode is over; the live feed's END_OF_TRACE): a goal within
    /// reach of the last observed position is where the agent arrived, and leads the belief by
    /// [`RecognizerConfig::arrival_margin`] ([`Recognizer::history`]'s last entry is updated).
    /// Evidence is not changed: a later observation continues from it as if the trace went on.
    pub fn end_of_trace(&mut self) -> &Belief {
        if let Some(p) = &self.prev {
            let shown = if self.config.scorer == Scorer::Marginal {
                let mut e = self.log_evidence.clone();
                if let Some(end) = self
                    .marginal
                    .as_ref()
                    .and_then(|m| m.end_evidence(p.state, p.action))
                {
                    e.iter_mut().zip(end).for_each(|(e, x)| *e += x);
                }
                e
            } else {
                self.with_arrival(p.state)
            };
            // The final posterior as computed: no calibration map (see
            // `RecognizerConfig::tempering`).
            self.belief = self.belief_with(
                p.step,
                &shown,
                &self.dist_sum.clone(),
                self.dist_count,
                None,
            );
            if let Some(h) = self.history.last_mut() {
                h.posterior = self.belief.posterior.clone();
                h.argmax = self.belief.argmax;
            }
        }
        &self.belief
    }

    /// Takes every observation in order; stops at the first error (earlier ones stay taken).
    pub fn observe_all(&mut self, model: &dyn GoalModel, obs: &[Observation]) -> Result<&Belief> {
        for o in obs {
            self.observe(model, *o)?;
        }
        Ok(&self.belief)
    }

    /// Per goal: the position in `state` is within [`RecognizerConfig::goal_radius`] of it.
    fn within_reach(&self, state: [f32; 4]) -> Vec<bool> {
        let r2 = self.config.goal_radius * self.config.goal_radius;
        self.goals
            .iter()
            .map(|g| {
                let (dx, dy) = (state[0] - g[0], state[1] - g[1]);
                dx * dx + dy * dy <= r2
            })
            .collect()
    }

    /// The accumulated evidence with [`RecognizerConfig::arrival_margin`] for the goals within
    /// reach of the position in `state`.
    fn with_arrival(&self, state: [f32; 4]) -> Vec<f64> {
        let mut shown = self.log_evidence.clone();
        if self.config.arrival_margin <= 0.0 || self.config.scorer.is_distance() {
            return shown;
        }
        let here = self.within_reach(state);
        if !here.iter().any(|&h| h) {
            return shown;
        }
        // Goals are compared by log prior + evidence: lift those reached above every other one.
        let score = |i: usize| self.log_prior[i] + self.log_evidence[i];
        let best_other = (0..shown.len())
            .filter(|&i| !here[i])
            .map(score)
            .fold(f64::NEG_INFINITY, f64::max);
        for i in (0..shown.len()).filter(|&i| here[i]) {
            if best_other.is_finite() {
                let lift = best_other + self.config.arrival_margin - score(i);
                shown[i] += lift.max(0.0);
            }
        }
        shown
    }

    fn compute_belief(
        &self,
        step: u64,
        evidence: &[f64],
        dist_sum: &[f64],
        dist_count: u64,
    ) -> Belief {
        self.belief_with(
            step,
            evidence,
            dist_sum,
            dist_count,
            self.config.tempering.as_ref(),
        )
    }

    /// [`Recognizer::compute_belief`] with the calibration map `tempering` (or none).
    fn belief_with(
        &self,
        step: u64,
        evidence: &[f64],
        dist_sum: &[f64],
        dist_count: u64,
        tempering: Option<&Tempering>,
    ) -> Belief {
        let n = self.goals.len();
        let mut posterior = vec![0.0; n];
        let scores: Vec<f64> = if self.config.scorer.is_distance() {
            if dist_count == 0 {
                vec![0.0; n]
            } else {
                dist_sum.iter().map(|d| -d / dist_count as f64).collect()
            }
        } else {
            self.log_prior
                .iter()
                .zip(evidence)
                .map(|(p, e)| p + e)
                .collect()
        };
        if self.config.scorer.is_distance() {
            // The indicator of the best distance, ties shared.
            let best = scores.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let ties = scores.iter().filter(|&&s| s == best).count() as f64;
            for (p, s) in posterior.iter_mut().zip(&scores) {
                *p = if *s == best { 1.0 / ties } else { 0.0 };
            }
        } else if let Some(t) = tempering {
            t.apply(&scores, &mut posterior);
        } else {
            softmax_log(&scores, &mut posterior);
        }
        let ranking = ranking_desc(&scores);
        let argmax = ranking[0];
        let entropy = entropy(&posterior);
        Belief {
            step,
            posterior,
            scores,
            ranking,
            argmax,
            entropy,
        }
    }
}

/// Adds `term - max(term)` to `evidence`, each entry floored at `-clamp` when robust. A step in
/// which every goal is impossible (all `-inf`) carries no information and is skipped.
fn add_relative(evidence: &mut [f64], term: &[f64], clamp: Option<f64>) {
    let best = term.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !best.is_finite() {
        return;
    }
    for (e, t) in evidence.iter_mut().zip(term) {
        let rel = t - best;
        *e += match clamp {
            Some(c) => rel.max(-c),
            None => rel,
        };
    }
}

/// NaN and +inf are model failures; -inf (an impossible goal) only where `allow_neg_inf`.
fn check_scores(what: &str, v: &[f32], allow_neg_inf: bool) -> Result<(), ModelError> {
    match v.iter().position(|x| {
        x.is_nan() || *x == f32::INFINITY || (!allow_neg_inf && *x == f32::NEG_INFINITY)
    }) {
        None => Ok(()),
        Some(i) => Err(ModelError::Other(format!(
            "{what} for goal {i} is {}",
            v[i]
        ))),
    }
}
