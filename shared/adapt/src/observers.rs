//! UpdateInformationStatePhase for observed agents: the store's demonstrations and fitted model
//! of each agent, read into a [`ObserverState`] for RecognitionInferencePhase and updated from
//! every recognized trace (see `gdgr_store::observers` for the schema and
//! `gdgr_recognize::observer` for the model).
//!
//! The store owner calls these (the adapter in a deployment, `gdgr recognize --state` offline).

use gdgr_core::{Goal, Maze};
use gdgr_recognize::observer::{GateGains, ObserverState, STATS_FORMAT};
use gdgr_recognize::{GoalModel, Observation, RecognizerConfig};
use gdgr_store::{Demonstration, ObserverRecord, Store, StoreError, now_ms};

/// The agent name used when none is given.
pub use gdgr_core::consts::DEFAULT_AGENT;

/// What learning from one trace did.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LearnOutcome {
    pub agent: String,
    /// The goal the trace demonstrated (it ended within reach of it), if any.
    pub demonstrated_goal: Option<usize>,
    /// Distance from its predicted end to that goal, metres.
    pub end_distance: Option<f32>,
    /// Demonstrations of the agent in the store after this trace.
    pub demonstrations: u64,
    /// The seq of the stored demonstration.
    pub seq: Option<u64>,
    /// Whether the agent now has a fitted model.
    pub fitted: bool,
    /// Wall time of the update (fit and flushed write), seconds.
    pub seconds: f64,
    /// The trace of this wire task had been learned already (handed over again after a
    /// crash): nothing was written.
    pub already_learned: bool,
    /// How much each learned part helped predict this trace's goal (the gates), when weighed.
    pub gains: Option<GateGains>,
}

/// The observer state of `agent` in `store` (empty if it was never seen).
pub fn load_observer(store: &Store, agent: &str) -> Result<ObserverState, StoreError> {
    match store.observer(agent)? {
        Some(r) => observer_state(&r),
        None => {
            gdgr_store::check_agent_name(agent)?;
            Ok(ObserverState::default())
        }
    }
}

/// The observer state a stored (or exported) record describes.
pub fn observer_state(r: &ObserverRecord) -> Result<ObserverState, StoreError> {
    ObserverState::from_stats(r.stats_format, &r.stats, r.demos, r.model_weights.clone()).map_err(
        |reason| StoreError::Invalid {
            what: "observer",
            reason: format!("agent {:?}: {reason}", r.agent),
        },
    )
}

/// Learns from one recognized trace of `agent`: if it ended within reach of a candidate goal
/// it is a demonstration of it; the demonstration and the updated model are written in one
/// flushed transaction (a crash loses no acknowledged trace). `model_posterior` is the
/// recognizer's posterior over its action models on this trace. A trace cut short is no
/// demonstration: it updates only the agent's arrival rate (how often its traces end at a goal;
/// one flushed write of its record). `source_task`, the wire task id of a live trace, makes the call
/// idempotent: a trace of a task already learned is not learned again. With `gate` (the primary
/// action model and the recognizer's settings before the agent's), the agent's learned parts are
/// first weighed on this trace ([`ObserverState::gate_gains`]), so each stays in use only while it
/// predicts the agent's goals better than without it.
#[allow(clippy::too_many_arguments)]
pub fn learn_trace(
    store: &Store,
    agent: &str,
    maze: &Maze,
    goals: &[Goal],
    obs: &[Observation],
    model_posterior: Option<&[(String, f64)]>,
    source_task: Option<u64>,
    gate: Option<(&dyn GoalModel, &RecognizerConfig)>,
) -> Result<LearnOutcome, StoreError> {
    let t0 = std::time::Instant::now();
    let prev = store.observer(agent)?;
    let mut state = match &prev {
        Some(r) => observer_state(r)?,
        None => ObserverState::default(),
    };
    let nothing = |state: &ObserverState, already_learned| LearnOutcome {
        agent: agent.to_string(),
        demonstrated_goal: None,
        end_distance: None,
        demonstrations: state.demos,
        seq: None,
        fitted: state.stats.fit().is_some(),
        seconds: t0.elapsed().as_secs_f64(),
        already_learned,
        gains: None,
    };
    if let (Some(t), Some(r)) = (source_task, &prev)
        && r.learned(t)
    {
        return Ok(nothing(&state, true));
    }
    let gains = match gate {
        Some((primary, base)) => {
            state
                .gate_gains(maze, goals, obs, primary, base)
                .map_err(|e| StoreError::Invalid {
                    what: "trace",
                    reason: format!("agent {agent:?}: weighing its learned parts: {e}"),
                })?
        }
        None => None,
    };
    if let Some(g) = &gains {
        state.record_gains(g);
    }
    let mut recent_tasks = prev
        .as_ref()
        .map_or_else(Vec::new, |r| r.recent_tasks.clone());
    if let Some(t) = source_task {
        recent_tasks.push(t);
        let extra = recent_tasks.len().saturating_sub(gdgr_store::RECENT_TASKS);
        recent_tasks.drain(..extra);
    }
    let learned = state.learn(maze, goals, obs, model_posterior);
    let record = ObserverRecord {
        agent: agent.to_string(),
        demos: state.demos,
        steps: prev.as_ref().map_or(0, |r| r.steps)
            + if learned.is_some() {
                obs.len() as u64
            } else {
                0
            },
        stats_format: STATS_FORMAT,
        stats: state.to_stats(),
        model_weights: state.weights.clone(),
        updated_ms: now_ms(),
        recent_tasks,
    };
    let Some((goal, end_distance)) = learned else {
        // Cut short: no demonstration, but the agent's arrival rate learned it.
        if !obs.is_empty() {
            store.update_observer(&record)?;
        }
        return Ok(nothing(&state, false));
    };
    let seq = state.demos - 1;
    let demo = Demonstration {
        agent: agent.to_string(),
        seq,
        goals: goals.iter().map(|g| g.0).collect(),
        goal,
        end_distance,
        steps: obs.iter().map(|o| o.step).collect(),
        states: obs.iter().map(|o| o.state).collect(),
        actions: obs.iter().map(|o| o.action).collect(),
        recorded_ms: now_ms(),
    };
    let seq = store.add_demonstration(&demo, &record)?;
    Ok(LearnOutcome {
        agent: agent.to_string(),
        demonstrated_goal: Some(goal),
        end_distance: Some(end_distance),
        demonstrations: record.demos,
        seq: Some(seq),
        fitted: state.stats.fit().is_some(),
        seconds: t0.elapsed().as_secs_f64(),
        already_learned: false,
        gains,
    })
}
