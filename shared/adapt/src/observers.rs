//! UpdateInformationStatePhase for observed agents: the store's demonstrations and fitted model
//! of each agent, read into a [`ObserverState`] for RecognitionInferencePhase and updated from
//! every recognised trace (see `gdgr_store::observers` for the schema and
//! `gdgr_recognize::observer` for the model).
//!
//! The store owner calls these (the adapter in a deployment, `gdgr recognize --state` offline).

use gdgr_core::{Goal, Maze};
use gdgr_recognize::Observation;
use gdgr_recognize::observer::{ObserverState, STATS_FORMAT};
use gdgr_store::{Demonstration, ObserverRecord, Store, StoreError, now_ms};

/// The agent name used when none is given.
pub const DEFAULT_AGENT: &str = "default";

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
}

/// The observer state of `agent` in `store` (empty if it was never seen).
pub fn load_observer(store: &Store, agent: &str) -> Result<ObserverState, StoreError> {
    let Some(r) = store.observer(agent)? else {
        gdgr_store::check_agent_name(agent)?;
        return Ok(ObserverState::default());
    };
    ObserverState::from_stats(r.stats_format, &r.stats, r.demos, r.model_weights).map_err(
        |reason| StoreError::Invalid {
            what: "observer",
            reason: format!("agent {agent:?}: {reason}"),
        },
    )
}

/// Learns from one recognised trace of `agent`: if it ended within reach of a candidate goal
/// it is a demonstration of it; the demonstration and the updated model are written in one
/// flushed transaction (a crash loses no acknowledged trace). `model_posterior` is the
/// recognizer's posterior over its action models on this trace. A trace cut short teaches
/// nothing and writes nothing.
pub fn learn_trace(
    store: &Store,
    agent: &str,
    maze: &Maze,
    goals: &[Goal],
    obs: &[Observation],
    model_posterior: Option<&[(String, f64)]>,
) -> Result<LearnOutcome, StoreError> {
    let t0 = std::time::Instant::now();
    let mut state = load_observer(store, agent)?;
    let Some((goal, end_distance)) = state.learn(maze, goals, obs, model_posterior) else {
        return Ok(LearnOutcome {
            agent: agent.to_string(),
            demonstrated_goal: None,
            end_distance: None,
            demonstrations: state.demos,
            seq: None,
            fitted: state.stats.fit().is_some(),
            seconds: t0.elapsed().as_secs_f64(),
        });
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
    let record = ObserverRecord {
        agent: agent.to_string(),
        demos: state.demos,
        steps: 0,
        stats_format: STATS_FORMAT,
        stats: state.to_stats(),
        model_weights: state.weights.clone(),
        updated_ms: now_ms(),
    };
    let record = ObserverRecord {
        steps: store.observer(agent)?.map_or(0, |r| r.steps) + obs.len() as u64,
        ..record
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
    })
}
