//! Observed agents' demonstrations and fitted models: one transaction each, bounded, checked,
//! and never half-written.

mod common;

use common::*;
use gdgr_store::*;

fn demo(agent: &str, n: usize) -> Demonstration {
    Demonstration {
        agent: agent.into(),
        seq: 0,
        goals: vec![[1.0, 1.0], [-2.0, 3.0]],
        goal: 1,
        end_distance: 0.4,
        steps: (0..n as u64).map(Some).collect(),
        states: (0..n).map(|i| [i as f32 * 0.01, 0.0, 1.0, 0.0]).collect(),
        actions: (0..n).map(|_| Some([0.5, -0.5])).collect(),
        recorded_ms: 1,
    }
}

fn record(agent: &str, demos: u64) -> ObserverRecord {
    ObserverRecord {
        agent: agent.into(),
        demos,
        steps: demos * 10,
        stats_format: 2,
        stats: vec![demos as f64; 40],
        model_weights: vec![("gc-policy".into(), 0.3), ("observer".into(), 0.7)],
        updated_ms: 2,
        recent_tasks: vec![],
    }
}

#[test]
fn demonstrations_and_models_persist_per_agent() {
    let dir = TempDir::new("observers");
    {
        let s = Store::open(dir.path()).unwrap();
        assert!(s.observer("alice").unwrap().is_none());
        for k in 0..3 {
            assert_eq!(
                s.add_demonstration(&demo("alice", 10), &record("alice", k + 1))
                    .unwrap(),
                k
            );
        }
        s.add_demonstration(&demo("bob", 5), &record("bob", 1))
            .unwrap();
    }
    // Reopened: everything acknowledged is there.
    let s = Store::open(dir.path()).unwrap();
    assert_eq!(s.observer("alice").unwrap().unwrap(), record("alice", 3));
    let d = s.demonstrations("alice").unwrap();
    assert_eq!(d.iter().map(|d| d.seq).collect::<Vec<_>>(), vec![0, 1, 2]);
    assert_eq!(s.demonstrations("bob").unwrap().len(), 1);
    assert_eq!(s.observers().unwrap().len(), 2);
    let report = s.verify().unwrap();
    assert!(report.is_ok(), "{report}");
}

#[test]
fn bad_demonstrations_are_refused_and_write_nothing() {
    let dir = TempDir::new("observers-bad");
    let s = Store::open(dir.path()).unwrap();
    s.add_demonstration(&demo("a", 4), &record("a", 1)).unwrap();
    let mut nan = demo("a", 4);
    nan.states[2][0] = f32::NAN;
    let mut goal = demo("a", 4);
    goal.goal = 7;
    let mut short = demo("a", 4);
    short.actions.pop();
    let cases: Vec<(Demonstration, ObserverRecord, &str)> = vec![
        (nan, record("a", 2), "non-finite"),
        (goal, record("a", 2), "goal 7 is out of range"),
        (short, record("a", 2), "one each per observation"),
        (demo("a", 0), record("a", 2), "no observations"),
        // the record must count exactly one more demonstration
        (demo("a", 4), record("a", 5), "counts 5 demonstrations"),
        (demo("a", 4), record("b", 2), "agent"),
        (
            demo("bad name!", 4),
            record("bad name!", 1),
            "letters, digits",
        ),
    ];
    for (d, r, want) in cases {
        let e = s.add_demonstration(&d, &r).unwrap_err().to_string();
        assert!(e.contains(want), "{want:?} not in {e:?}");
    }
    assert_eq!(s.observer("a").unwrap().unwrap(), record("a", 1));
    assert_eq!(s.demonstrations("a").unwrap().len(), 1);
}

#[test]
fn only_the_most_recent_demonstrations_are_kept() {
    let dir = TempDir::new("observers-bound");
    let s = Store::open(dir.path()).unwrap();
    let n = MAX_DEMOS_PER_AGENT + 3;
    for k in 0..n {
        s.add_demonstration(&demo("c", 2), &record("c", k + 1))
            .unwrap();
    }
    let kept = s.demonstrations("c").unwrap();
    assert_eq!(kept.len() as u64, MAX_DEMOS_PER_AGENT);
    assert_eq!(kept.first().unwrap().seq, 3);
    assert_eq!(kept.last().unwrap().seq, n - 1);
    assert_eq!(s.observer("c").unwrap().unwrap().demos, n);
}

/// A trace that was not a demonstration updates the agent's record alone: it must count the
/// demonstrations the store has, and a refused one writes nothing.
#[test]
fn an_observer_record_is_updated_without_a_demonstration_only_as_counted() {
    let dir = TempDir::new("observers-update");
    let s = Store::open(dir.path()).unwrap();
    // A first trace cut short: the record exists with no demonstration.
    s.update_observer(&record("a", 0)).unwrap();
    assert_eq!(s.observer("a").unwrap().unwrap(), record("a", 0));
    assert!(s.demonstrations("a").unwrap().is_empty());
    s.add_demonstration(&demo("a", 4), &record("a", 1)).unwrap();
    let mut newer = record("a", 1);
    newer.stats[0] = 9.0;
    s.update_observer(&newer).unwrap();
    let mut nan = record("a", 1);
    nan.stats[3] = f64::NAN;
    for (r, want) in [
        (record("a", 2), "counts 2 demonstrations, the store 1"),
        (record("a", 0), "counts 0 demonstrations, the store 1"),
        (nan, "non-finite"),
        (record("bad name!", 0), "letters, digits"),
    ] {
        let e = s.update_observer(&r).unwrap_err().to_string();
        assert!(e.contains(want), "{want:?} not in {e:?}");
    }
    assert_eq!(s.observer("a").unwrap().unwrap(), newer);
    assert_eq!(s.demonstrations("a").unwrap().len(), 1);
    drop(s);
    let s = Store::open(dir.path()).unwrap();
    assert_eq!(s.observer("a").unwrap().unwrap(), newer);
    let report = s.verify().unwrap();
    assert!(report.is_ok(), "{report}");
}
