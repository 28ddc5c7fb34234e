//! Record formats of task records and adapted tasks: format 2 keeps a decision's refusal reason
//! as a typed field; format 1 (written before it) kept it as a `"[Reason] "` prefix of the note
//! and is still read, with the reason recovered and the prefix stripped. The format-1 bytes here
//! are built field by field as the old code wrote them (postcard of a tuple is postcard of the
//! struct with those fields), not with the store's own format-1 reader types.

mod common;

use common::*;
use gdgr_core::Goal;
use gdgr_store::store::{ADAPTED_TASKS, TASKS};
use gdgr_store::*;

/// A format-1 decision: goal, kind, success rate, episodes, mean steps, seconds, note.
type DecisionV1 = (Goal, DecisionKind, f32, u32, f32, f32, String);

/// A task record's bytes in `format`, with `decisions` in whatever layout that format has.
fn task_bytes<D: serde::Serialize>(format: u8, t: &TaskRecord, decisions: &[D]) -> Vec<u8> {
    let body = (
        t.domain,
        t.gc_version,
        &t.goals,
        decisions,
        t.recognized,
        t.true_goal,
        t.observed_steps,
        &t.posterior,
        t.timings,
        t.created_at_ms,
        &t.label,
        &t.products,
    );
    let mut out = vec![format];
    out.extend(postcard::to_stdvec(&body).unwrap());
    out
}

/// The decisions of `t` as the old adapter stored them: the reason in front of the note.
fn decisions_v1(t: &TaskRecord) -> Vec<DecisionV1> {
    t.decisions
        .iter()
        .map(|d| {
            let note = match d.refusal {
                Some(RefusalReason::InWall) => format!("[InWall] {}", d.note),
                Some(RefusalReason::OutOfBounds) => format!("[OutOfBounds] {}", d.note),
                Some(r) => panic!("no format-1 fixture for {r}"),
                None => d.note.clone(),
            };
            (
                d.goal,
                d.kind,
                d.success_rate,
                d.episodes,
                d.mean_steps,
                d.elapsed_s,
                note,
            )
        })
        .collect()
}

/// A store holding task 1 (`common::task`: goal 3 refused in a wall, goal 4 cache hit), and the
/// record as written.
fn store_with_task(dir: &std::path::Path) -> TaskRecord {
    let (s, d, v) = store_with_gc(dir);
    let goals: Vec<Goal> = (0..5).map(|i| Goal([i as f32, 1.0])).collect();
    let mut t = task(d, v, &goals);
    t.decisions[3].note =
        "goal (3.000, 1.000) is inside a wall (cell (4,7)) of map four_rooms".into();
    let id = s.update_information_state(None, t, &[], &[], &[]).unwrap();
    assert_eq!(id, TaskId(1));
    s.task(id).unwrap().unwrap()
}

fn put_raw(dir: &std::path::Path, tree: &str, key: &[u8], bytes: Vec<u8>) {
    let db = open_raw(dir).unwrap();
    db.open_tree(tree).unwrap().insert(key, bytes).unwrap();
    db.flush().unwrap();
}

#[test]
fn a_format_1_task_reads_with_its_typed_reason() {
    let dir = TempDir::new("format1-task");
    let t = store_with_task(dir.path());
    assert_eq!(t.decisions[3].refusal, Some(RefusalReason::InWall));
    put_raw(
        dir.path(),
        TASKS,
        &keys::task_key(TaskId(1)),
        task_bytes(1, &t, &decisions_v1(&t)),
    );

    let s = Store::open(dir.path()).unwrap();
    let got = s.task(TaskId(1)).unwrap().unwrap();
    assert_eq!(got, t, "the format-1 record reads as the format-2 one");
    assert_eq!(got.decisions[3].refusal, Some(RefusalReason::InWall));
    assert!(
        got.decisions[3].note.starts_with("goal (3.000"),
        "prefix stripped"
    );
    assert_eq!(s.last_tasks(5).unwrap(), vec![(TaskId(1), t.clone())]);
    let inspect = s.inspect().unwrap().to_string();
    assert!(inspect.contains("g3 in_wall"), "{inspect}");
    drop(s);

    let report = Store::check(dir.path()).unwrap();
    assert!(report.is_ok(), "{report}");
    assert_eq!(report.refusals, vec![(RefusalReason::InWall, 1)]);
    assert_eq!(
        report.older_formats,
        vec![FormatCount {
            tree: TASKS.into(),
            format: 1,
            current: 2,
            records: 1
        }]
    );
    let text = report.to_string();
    assert!(text.contains("refused decisions: 1 (in_wall 1)"), "{text}");
    assert!(text.contains("tasks: 1 records in format 1"), "{text}");
}

#[test]
fn a_format_1_refusal_without_a_known_tag_is_internal() {
    let dir = TempDir::new("format1-untagged");
    let t = store_with_task(dir.path());
    let mut old = decisions_v1(&t);
    old[3].6 = "fine-tuning failed: learner error".into();
    put_raw(
        dir.path(),
        TASKS,
        &keys::task_key(TaskId(1)),
        task_bytes(1, &t, &old),
    );
    let s = Store::open(dir.path()).unwrap();
    let d = &s.task(TaskId(1)).unwrap().unwrap().decisions[3];
    // what the adapter replied for such a record before
    assert_eq!(d.refusal, Some(RefusalReason::Internal));
    assert_eq!(d.note, "fine-tuning failed: learner error");
}

#[test]
fn a_format_1_adapted_task_reads_with_its_typed_reasons() {
    let dir = TempDir::new("format1-adapted");
    let (s, d, v) = store_with_gc(dir.path());
    let goals = vec![Goal([1.0, 1.0]), Goal([9.0, 0.0])];
    let mut rec = TaskRecord::new(d, Some(v), goals.clone());
    rec.decisions = goals
        .iter()
        .map(|&g| GoalDecision {
            goal: g,
            kind: DecisionKind::Refused,
            refusal: Some(RefusalReason::OutOfBounds),
            success_rate: 0.0,
            episodes: 0,
            mean_steps: 0.0,
            elapsed_s: 0.0,
            note: format!("goal {g} is outside the map"),
        })
        .collect();
    rec.decisions[0].refusal = Some(RefusalReason::InWall);
    rec.decisions[0].note = "goal (1.000, 1.000) is inside a wall".into();
    let a = AdaptedTask {
        wire_id: 42,
        task: rec.clone(),
        goal_evals: vec![],
        policy_ids: vec![0, 0],
        experiences: vec![],
        state: AdaptedState::Pending,
        adapted_at_ms: 1_700_000_000_000,
    };
    s.put_adapted(&a).unwrap();
    drop(s);
    // the adapted task as the old adapter wrote it: wire id, task (format-1 layout), goal
    // evaluations, policy ids, experiences, state, time
    let task = task_bytes(1, &rec, &decisions_v1(&rec));
    let mut old = vec![1u8];
    old.extend(postcard::to_stdvec(&42u64).unwrap());
    old.extend(&task[1..]);
    old.extend(
        postcard::to_stdvec(&(
            &a.goal_evals,
            &a.policy_ids,
            &a.experiences,
            &a.state,
            a.adapted_at_ms,
        ))
        .unwrap(),
    );
    put_raw(dir.path(), ADAPTED_TASKS, &keys::u64_key(42), old);

    let s = Store::open(dir.path()).unwrap();
    let got = s.adapted(42).unwrap().unwrap();
    assert_eq!(got, a);
    assert_eq!(s.pending_adapted().unwrap(), vec![a.clone()]);
    // completing it writes the current format
    s.update_information_state(Some(42), got.task.clone(), &[], &[], &[])
        .unwrap();
    let done = s.adapted(42).unwrap().unwrap();
    assert!(matches!(done.state, AdaptedState::Done { .. }));
    assert_eq!(done.task.decisions, a.task.decisions);
    drop(s);
    let report = Store::check(dir.path()).unwrap();
    assert!(report.is_ok(), "{report}");
    assert!(report.older_formats.is_empty(), "{report}");
    assert_eq!(
        report.refusals,
        vec![(RefusalReason::OutOfBounds, 1), (RefusalReason::InWall, 1)]
    );
}

#[test]
fn format_2_round_trips_the_typed_reason() {
    let dir = TempDir::new("format2");
    let t = store_with_task(dir.path());
    // every reason survives the store, reopened
    let (s, d, v) = (
        Store::open(dir.path()).unwrap(),
        t.domain,
        t.gc_version.unwrap(),
    );
    let goals: Vec<Goal> = (0..RefusalReason::ALL.len())
        .map(|i| Goal([i as f32, -1.0]))
        .collect();
    let mut all = TaskRecord::new(d, Some(v), goals.clone());
    all.decisions = RefusalReason::ALL
        .iter()
        .zip(&goals)
        .map(|(&r, &g)| GoalDecision {
            goal: g,
            kind: DecisionKind::Refused,
            refusal: Some(r),
            success_rate: 0.0,
            episodes: 0,
            mean_steps: 0.0,
            elapsed_s: 0.1,
            note: format!("refused: {r}"),
        })
        .collect();
    let id = s
        .update_information_state(None, all.clone(), &[], &[], &[])
        .unwrap();
    drop(s);
    let db = open_raw(dir.path()).unwrap();
    let raw = db
        .open_tree(TASKS)
        .unwrap()
        .get(keys::task_key(id))
        .unwrap()
        .unwrap();
    assert_eq!(raw[0], 2, "written in format 2");
    drop(db);
    let s = Store::open(dir.path()).unwrap();
    let got = s.task(id).unwrap().unwrap();
    assert_eq!(got.decisions, all.decisions);
    assert_eq!(s.task(TaskId(1)).unwrap().unwrap(), t);
}

#[test]
fn an_unknown_reason_code_is_an_error_naming_the_record() {
    let dir = TempDir::new("format2-bad-code");
    let t = store_with_task(dir.path());
    // format 2 with refusal code 12 (no such reason) on goal 3
    let bad: Vec<_> = t
        .decisions
        .iter()
        .map(|d| {
            (
                d.goal,
                d.kind,
                d.refusal.map(|_| 12u8),
                d.success_rate,
                d.episodes,
                d.mean_steps,
                d.elapsed_s,
                &d.note,
            )
        })
        .collect();
    let k = keys::task_key(TaskId(1));
    put_raw(dir.path(), TASKS, &k, task_bytes(2, &t, &bad));
    let s = Store::open(dir.path()).unwrap();
    match s.task(TaskId(1)) {
        Err(StoreError::Corrupt {
            tree, key, what, ..
        }) => {
            assert_eq!(tree, TASKS);
            assert_eq!(key, keys::hex(&k));
            assert!(what.starts_with("task"), "{what}");
        }
        other => panic!("expected a corrupt-record error, got {other:?}"),
    }
    let e = s.task(TaskId(1)).unwrap_err().to_string();
    assert!(e.contains("tasks") && e.contains("unknown code"), "{e}");
    drop(s);
    let report = Store::check(dir.path()).unwrap();
    assert!(!report.is_ok());
    assert_eq!(report.undecodable.len(), 1, "{report}");
    assert_eq!(report.undecodable[0].tree, TASKS);

    // an unknown record format is an error too (format 3 is not written by anyone yet)
    put_raw(dir.path(), TASKS, &k, task_bytes(3, &t, &decisions_v1(&t)));
    let s = Store::open(dir.path()).unwrap();
    let e = s.task(TaskId(1)).unwrap_err().to_string();
    assert!(e.contains("record format 3 is unknown"), "{e}");
}

#[test]
fn a_reason_that_disagrees_with_its_kind_is_refused_and_reported() {
    let dir = TempDir::new("format2-mismatch");
    let t = store_with_task(dir.path());
    let s = Store::open(dir.path()).unwrap();
    let mut bad = t.clone();
    bad.decisions[3].refusal = None;
    let e = s
        .update_information_state(None, bad.clone(), &[], &[], &[])
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("decision 3: a refused decision without a refusal reason"),
        "{e}"
    );
    bad.decisions[3].refusal = Some(RefusalReason::InWall);
    bad.decisions[0].refusal = Some(RefusalReason::Internal);
    let e = s
        .update_information_state(None, bad, &[], &[], &[])
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("decision 0: a cache_hit decision with refusal reason internal"),
        "{e}"
    );
    drop(s);
    // one written behind the store's back is reported by check
    let mut raw = t.clone();
    raw.decisions[3].refusal = None;
    let k = keys::task_key(TaskId(1));
    let old: Vec<_> = raw
        .decisions
        .iter()
        .map(|d| {
            (
                d.goal,
                d.kind,
                d.refusal,
                d.success_rate,
                d.episodes,
                d.mean_steps,
                d.elapsed_s,
                &d.note,
            )
        })
        .collect();
    put_raw(dir.path(), TASKS, &k, task_bytes(2, &raw, &old));
    let report = Store::check(dir.path()).unwrap();
    assert!(!report.is_ok());
    assert!(
        report.undecodable[0]
            .error
            .contains("decision 3: a refused decision without a refusal reason"),
        "{report}"
    );
}
