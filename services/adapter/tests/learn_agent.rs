//! UpdateInformationStatePhase for the observed agent in the live system, in one process (no
//! IPC; the same functions the services call on `adapt`, `demo` and at the start of a task):
//! the recognizer's trace of each task reaches the store owner, becomes a demonstration of the
//! goal it ended at, is learned once (a trace handed over again after a lost ack is not learned
//! twice), is exported, and the next task about the same agent is scored with the agent's model.

use std::path::{Path, PathBuf};

use gdgr_adapt::{AdaptConfig, Adapter};
use gdgr_adapter::{handle_adapt, handle_demo};
use gdgr_core::{Goal, Maze};
use gdgr_live::{LiveTask, Models};
use gdgr_msg::{AckStatus, FeedObservation as Wire, GrTask, GrTaskOptions, RecognitionTask};
use gdgr_recognize::{expert_trace, gr_libs_tasks};
use gdgr_store::Store;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A fresh state directory, removed when the returned guard drops (also when the test fails).
fn tmp(tag: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("gdgr-adapter-{tag}-"))
        .tempdir()
        .unwrap()
}

#[test]
fn live_traces_teach_the_store_the_observed_agent_once_each() {
    let dir = tmp("learn-agent");
    let state = dir.path();
    let store = Store::open(state).unwrap();
    let policy = root().join("policies/four_rooms");
    let mut adapter = gdgr_adapter::Domains::new(
        Adapter::domain_adaptation(&store, &policy, AdaptConfig::default()).unwrap(),
    );
    let maze = Maze::load("four_rooms").unwrap();
    let tasks = gr_libs_tasks("four_rooms").unwrap();
    let mut demos_seen = Vec::new();
    for (k, task) in tasks.iter().take(4).enumerate() {
        let id = 100 + k as u64;
        let goals: Vec<Goal> = task.goal_points(&maze);
        let g: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
        let gr = GrTask::new(id, adapter.primary.0, &g, GrTaskOptions::default()).unwrap();
        let reply = handle_adapt(&store, &mut adapter, state, &gr).unwrap();
        let ids: Vec<u64> = reply.decisions().iter().map(|d| d.policy_id).collect();

        // the recognizer's side: a fresh Models per task reads the export as a restart would
        let models = Models::open(state, &policy).unwrap();
        let rt = RecognitionTask::new(id, models.domain_hash(), &g, &ids, None, 0, 0)
            .unwrap()
            .with_agent("walker")
            .unwrap();
        let mut live = LiveTask::new(&rt, &models).unwrap();
        assert_eq!(live.agent(), "walker");
        demos_seen.push(live.observer_demos());
        let truth = k % goals.len();
        let trace = expert_trace(
            &maze,
            task.start_point(&maze),
            g[truth],
            0.1,
            k as u64,
            1000,
        )
        .unwrap();
        let obs = trace.observations();
        for (i, o) in obs.iter().enumerate() {
            let flags = if i + 1 == obs.len() {
                Wire::END_OF_TRACE
            } else {
                0
            };
            let w = Wire::new(id, o.step.unwrap(), o.state, o.action, flags).unwrap();
            live.observe(&w).unwrap();
        }
        let demo = live.demonstration().unwrap().unwrap();
        assert_eq!(demo.rows().len(), obs.len());
        assert_eq!(demo.agent(), "walker");

        assert_eq!(
            handle_demo(&store, &maze, state, &demo, None),
            AckStatus::Stored
        );
        // the ack was lost and the recognizer hands the same trace over again
        assert_eq!(
            handle_demo(&store, &maze, state, &demo, None),
            AckStatus::Duplicate
        );
        let rec = store.observer("walker").unwrap().unwrap();
        assert_eq!(rec.demos, k as u64 + 1, "one demonstration per task");
        let stored = store.demonstrations("walker").unwrap();
        assert_eq!(stored.last().unwrap().goal, truth);
        assert_eq!(stored.last().unwrap().states.len(), obs.len());
        assert!(gdgr_store::observer_export_path(state, "walker").is_file());
    }
    // the first task knew nothing of the agent; later ones are scored with its model
    assert_eq!(demos_seen[0], None, "{demos_seen:?}");
    assert_eq!(demos_seen[3], Some(3), "{demos_seen:?}");
    // another agent's tasks do not see walker's model
    let models = Models::open(state, &policy).unwrap();
    let g: Vec<[f32; 2]> = tasks[0].goal_points(&maze).iter().map(|g| g.0).collect();
    let rt = RecognitionTask::new(999, models.domain_hash(), &g, &vec![0; g.len()], None, 0, 0)
        .unwrap()
        .with_agent("runner")
        .unwrap();
    assert_eq!(LiveTask::new(&rt, &models).unwrap().observer_demos(), None);
}

/// A noiseless expert trace from `start` to `goal` as demonstration rows.
fn expert_rows(maze: &Maze, start: [f32; 2], goal: [f32; 2]) -> Vec<gdgr_msg::DemoRow> {
    let trace = expert_trace(maze, start, goal, 0.0, 3, 1000).unwrap();
    trace
        .observations()
        .iter()
        .map(|o| gdgr_msg::DemoRow::new(o.step, o.state, o.action))
        .collect()
}

/// `gdgr feed --goal-cells` starts a task at the recognizer, never at the store owner: its trace
/// carries the goals it was scored against and is learned with them, once per content (the wire
/// id is the user's and comes back in the next deployment).
#[test]
fn traces_of_tasks_started_at_the_recognizer_are_learned_with_their_own_goals() {
    let dir = tmp("demo-direct");
    let state = dir.path();
    let store = Store::open(state).unwrap();
    let maze = Maze::load("four_rooms").unwrap();
    let task = &gr_libs_tasks("four_rooms").unwrap()[0];
    let g: Vec<[f32; 2]> = task.goal_points(&maze).iter().map(|g| g.0).collect();
    let demo = |truth: usize| {
        let rows = expert_rows(&maze, task.start_point(&maze), g[truth]);
        gdgr_msg::DemoRequest::new(7, "walker", &g, &rows, 1.0, None).unwrap()
    };
    let first = demo(0);
    assert_eq!(
        handle_demo(&store, &maze, state, &first, None),
        AckStatus::Stored
    );
    assert_eq!(store.observer("walker").unwrap().unwrap().demos, 1);
    assert_eq!(store.demonstrations("walker").unwrap()[0].goal, 0);
    // handed over again after a lost ack: not learned twice
    assert_eq!(
        handle_demo(&store, &maze, state, &first, None),
        AckStatus::Duplicate
    );
    // the same wire id in a later deployment, another trace: learned
    assert_eq!(
        handle_demo(&store, &maze, state, &demo(1), None),
        AckStatus::Stored
    );
    assert_eq!(store.observer("walker").unwrap().unwrap().demos, 2);
    assert!(gdgr_store::observer_export_path(state, "walker").is_file());

    // goals in a wall or twice the same: rejected, nothing written
    let mut bad = demo(0);
    bad.goals[1] = [0.0, 0.0]; // the centre of four_rooms is a wall
    assert_eq!(
        handle_demo(&store, &maze, state, &bad, None),
        AckStatus::Rejected
    );
    let mut twice = demo(0);
    twice.goals[1] = twice.goals[0];
    assert_eq!(
        handle_demo(&store, &maze, state, &twice, None),
        AckStatus::Rejected
    );
    assert_eq!(store.observer("walker").unwrap().unwrap().demos, 2);
    assert_eq!(store.demonstration_count(), 2);

    // its outcome: acknowledged as not kept (no adaptation record to complete), nothing written
    let tasks_before = store.inspect().unwrap().last_tasks.len();
    let o = gdgr_msg::TaskOutcome::new(
        7,
        &[0.9, 0.05, 0.05],
        None,
        Default::default(),
        Default::default(),
    )
    .unwrap();
    assert_eq!(gdgr_adapter::handle_outcome(&store, &o), AckStatus::NotKept);
    assert_eq!(store.inspect().unwrap().last_tasks.len(), tasks_before);
}

/// A trace under the wire id of an adapted task, but with other goals, is not learned.
#[test]
fn traces_whose_goals_differ_from_their_adapted_task_are_rejected_and_write_nothing() {
    let dir = tmp("demo-mismatch");
    let state = dir.path();
    let store = Store::open(state).unwrap();
    let policy = root().join("policies/four_rooms");
    let mut adapter = gdgr_adapter::Domains::new(
        Adapter::domain_adaptation(&store, &policy, AdaptConfig::default()).unwrap(),
    );
    let maze = Maze::load("four_rooms").unwrap();
    let task = &gr_libs_tasks("four_rooms").unwrap()[0];
    let g: Vec<[f32; 2]> = task.goal_points(&maze).iter().map(|g| g.0).collect();
    let gr = GrTask::new(42, adapter.primary.0, &g, GrTaskOptions::default()).unwrap();
    handle_adapt(&store, &mut adapter, state, &gr).unwrap();
    let rows = expert_rows(&maze, task.start_point(&maze), g[0]);
    let other: Vec<[f32; 2]> = g.iter().rev().copied().collect();
    let d = gdgr_msg::DemoRequest::new(42, "walker", &other, &rows, 1.0, None).unwrap();
    assert_eq!(
        handle_demo(&store, &maze, state, &d, None),
        AckStatus::Rejected
    );
    assert!(store.observer("walker").unwrap().is_none());
    assert_eq!(store.demonstration_count(), 0);
    let d = gdgr_msg::DemoRequest::new(42, "walker", &g, &rows, 1.0, None).unwrap();
    assert_eq!(
        handle_demo(&store, &maze, state, &d, None),
        AckStatus::Stored
    );
    assert_eq!(store.demonstration_count(), 1);
}
