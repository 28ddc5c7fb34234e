//! UpdateInformationStatePhase for the observed agent in the live system, in one process (no
//! IPC; the same functions the services call on `adapt`, `demo` and at the start of a task):
//! the recognizer's trace of each task reaches the store owner, becomes a demonstration of the
//! goal it ended at, is learned once (a trace handed over again after a lost ack is not learned
//! twice), is exported, and the next task about the same agent is scored with the agent's model.

use std::path::{Path, PathBuf};

use gdgr_adapt::{AdaptConfig, Adapter};
use gdgr_adapter::{handle_adapt, handle_demo};
use gdgr_core::{Goal, Maze};
use gdgr_msg::{AckStatus, GrTask, GrTaskOptions, Observation as Wire, RecognitionTask};
use gdgr_recognize::{expert_trace, gr_libs_tasks};
use gdgr_recognizer::{LiveTask, Models};
use gdgr_store::Store;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gdgr-adapter-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn live_traces_teach_the_store_the_observed_agent_once_each() {
    let state = tmp("learn-agent");
    let store = Store::open(&state).unwrap();
    let policy = root().join("policies/four_rooms");
    let mut adapter = Adapter::open(&store, &policy, AdaptConfig::default()).unwrap();
    let maze = Maze::load("four_rooms").unwrap();
    let tasks = gr_libs_tasks("four_rooms").unwrap();
    let mut demos_seen = Vec::new();
    for (k, task) in tasks.iter().take(4).enumerate() {
        let id = 100 + k as u64;
        let goals: Vec<Goal> = task.goal_points(&maze);
        let g: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
        let gr = GrTask::new(id, adapter.domain.0, &g, GrTaskOptions::default()).unwrap();
        let reply = handle_adapt(&store, &mut adapter, &state, &gr).unwrap();
        let ids: Vec<u64> = reply.decisions().iter().map(|d| d.policy_id).collect();

        // the recognizer's side: a fresh Models per task reads the export as a restart would
        let models = Models::open(&state, &policy).unwrap();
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

        assert_eq!(handle_demo(&store, &maze, &state, &demo), AckStatus::Stored);
        // the ack was lost and the recognizer hands the same trace over again
        assert_eq!(
            handle_demo(&store, &maze, &state, &demo),
            AckStatus::Duplicate
        );
        let rec = store.observer("walker").unwrap().unwrap();
        assert_eq!(rec.demos, k as u64 + 1, "one demonstration per task");
        let stored = store.demonstrations("walker").unwrap();
        assert_eq!(stored.last().unwrap().goal, truth);
        assert_eq!(stored.last().unwrap().states.len(), obs.len());
        assert!(gdgr_store::observer_export_path(&state, "walker").is_file());
    }
    // the first task knew nothing of the agent; later ones are scored with its model
    assert_eq!(demos_seen[0], None, "{demos_seen:?}");
    assert_eq!(demos_seen[3], Some(3), "{demos_seen:?}");
    // another agent's tasks do not see walker's model
    let models = Models::open(&state, &policy).unwrap();
    let g: Vec<[f32; 2]> = tasks[0].goal_points(&maze).iter().map(|g| g.0).collect();
    let rt = RecognitionTask::new(999, models.domain_hash(), &g, &vec![0; g.len()], None, 0, 0)
        .unwrap()
        .with_agent("runner")
        .unwrap();
    assert_eq!(LiveTask::new(&rt, &models).unwrap().observer_demos(), None);
}

#[test]
fn traces_of_unknown_tasks_are_rejected_and_write_nothing() {
    let state = tmp("demo-unknown");
    let store = Store::open(&state).unwrap();
    let maze = Maze::load("four_rooms").unwrap();
    let rows = vec![gdgr_msg::DemoRow::new(Some(0), [1.0, 1.0, 0.0, 0.0], Some([0.1, 0.0])); 5];
    let d = gdgr_msg::DemoRequest::new(42, "walker", &rows, 1.0, None).unwrap();
    assert_eq!(handle_demo(&store, &maze, &state, &d), AckStatus::Rejected);
    assert!(store.observer("walker").unwrap().is_none());
    assert_eq!(store.demonstration_count(), 0);
}
