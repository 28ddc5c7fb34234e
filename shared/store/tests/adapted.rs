//! Adapted tasks: pending after adapt, done after the outcome, duplicates and unknown ids refused
//! without writing anything.

use gdgr_core::{EnvConfig, Goal, Maze};
use gdgr_store::*;

fn decision(g: Goal) -> GoalDecision {
    GoalDecision {
        goal: g,
        kind: DecisionKind::ZeroShot,
        refusal: None,
        success_rate: 1.0,
        episodes: 20,
        mean_steps: 100.0,
        elapsed_s: 0.01,
        note: String::new(),
    }
}

#[test]
fn pending_then_done_once() {
    // The store creates its directory inside a fresh one that the guard removes on drop.
    let tmp = tempfile::Builder::new()
        .prefix("gdgr-store-adapted-")
        .tempdir()
        .unwrap();
    let dir = tmp.path().join("store");
    let s = Store::open(&dir).unwrap();
    let d = DomainRecord::new(&Maze::builtin("four_rooms").unwrap(), &EnvConfig::default());
    s.put_domain(&d).unwrap();
    let v = s
        .put_gc_policy(d.id, b"weights", &serde_json::json!({}), None)
        .unwrap();
    let goals = vec![Goal([1.0, 1.0]), Goal([-2.0, -2.0])];
    let mut rec = TaskRecord::new(d.id, Some(v), goals.clone());
    rec.decisions = goals.iter().map(|&g| decision(g)).collect();
    let a = AdaptedTask {
        wire_id: 77,
        task: rec.clone(),
        goal_evals: vec![],
        policy_ids: vec![0, 0],
        experiences: vec![],
        state: AdaptedState::Pending,
        adapted_at_ms: now_ms(),
    };
    // a mismatched policy-id list is refused
    let bad = AdaptedTask {
        policy_ids: vec![0],
        ..a.clone()
    };
    assert!(matches!(
        s.put_adapted(&bad),
        Err(StoreError::Invalid { .. })
    ));
    s.put_adapted(&a).unwrap();
    assert_eq!(s.pending_adapted().unwrap().len(), 1);
    assert!(matches!(
        s.update_information_state(Some(78), rec.clone(), &[], &[], &[]),
        Err(StoreError::UnknownTask { wire_id: 78 })
    ));
    assert_eq!(s.next_task_id().unwrap(), TaskId(1), "nothing written");
    let id = s
        .update_information_state(Some(77), rec.clone(), &[], &[], &[])
        .unwrap();
    assert_eq!(
        s.adapted(77).unwrap().unwrap().state,
        AdaptedState::Done { task: id }
    );
    assert!(s.pending_adapted().unwrap().is_empty());
    assert!(matches!(
        s.update_information_state(Some(77), rec.clone(), &[], &[], &[]),
        Err(StoreError::DuplicateTask { wire_id: 77, task }) if task == id
    ));
    assert!(matches!(
        s.put_adapted(&a),
        Err(StoreError::DuplicateTask { .. })
    ));
    assert_eq!(s.tasks(0..100).unwrap().len(), 1);
    drop(s);
    let r = Store::check(&dir).unwrap();
    assert!(r.is_ok(), "{r}");
    assert_eq!(r.records(gdgr_store::store::ADAPTED_TASKS), 1);
    assert_eq!(
        export_dir(&dir, 5),
        dir.join("exports").join("5"),
        "the documented layout"
    );
}
