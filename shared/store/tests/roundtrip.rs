//! Round trips of every record kind, the goal cache, experience bounds and task ids.

mod common;

use common::*;
use gdgr_core::{EnvConfig, Goal, Maze};
use gdgr_store::*;

#[test]
fn domains_round_trip_and_ids_are_checked() {
    let dir = TempDir::new("domains");
    let s = Store::open(dir.path()).unwrap();
    let d = four_rooms();
    let id = s.put_domain(&d).unwrap();
    assert_eq!(id, d.id);
    let got = s.domain(id).unwrap().unwrap();
    assert_eq!(got, d);
    assert_eq!(got.env().unwrap(), EnvConfig::default());
    assert_eq!(got.maze().unwrap(), Maze::builtin("four_rooms").unwrap());
    let e = DomainRecord::new(
        &Maze::builtin("empty").unwrap(),
        &EnvConfig {
            success_threshold: 0.5,
            ..Default::default()
        },
    );
    s.put_domain(&e).unwrap();
    assert_eq!(s.domains().unwrap().len(), 2);
    assert!(s.domain(DomainId(12345)).unwrap().is_none());

    let mut wrong = four_rooms();
    wrong.id = DomainId(42);
    let err = s.put_domain(&wrong).unwrap_err();
    assert!(matches!(err, StoreError::Invalid { .. }), "{err}");
    assert!(err.to_string().contains("dynamics hash"), "{err}");
}

#[test]
fn gc_policies_are_versioned_per_domain() {
    let dir = TempDir::new("gc");
    let s = Store::open(dir.path()).unwrap();
    let d = s.put_domain(&four_rooms()).unwrap();
    let other = s
        .put_domain(&DomainRecord::new(
            &Maze::builtin("empty").unwrap(),
            &EnvConfig::default(),
        ))
        .unwrap();
    assert!(s.latest_gc(d).unwrap().is_none());
    let big: Vec<u8> = (0..512 * 1024).map(|i| (i % 251) as u8).collect();
    let v1 = s
        .put_gc_policy(d, &big, &serde_json::json!({"updates": 2_000_000}), None)
        .unwrap();
    let v2 = s
        .put_gc_policy(
            d,
            &[9; 100],
            &serde_json::json!({"updates": 3}),
            Some(eval(0.5)),
        )
        .unwrap();
    let o1 = s
        .put_gc_policy(other, &[1], &serde_json::json!({}), None)
        .unwrap();
    assert_eq!((v1, v2, o1), (1, 2, 1));
    let latest = s.latest_gc(d).unwrap().unwrap();
    assert_eq!(latest.version, 2);
    assert_eq!(latest.eval, Some(eval(0.5)));
    assert_eq!(latest.training().unwrap()["updates"], 3);
    let all = s.gc_policies(d).unwrap();
    assert_eq!(
        all.iter().map(|m| m.version).collect::<Vec<_>>(),
        vec![1, 2]
    );
    assert_eq!(all[0].weights_len, big.len() as u64);
    assert_eq!(s.gc_weights(d, 1).unwrap().unwrap(), big);
    assert!(s.gc_weights(d, 7).unwrap().is_none());

    s.set_gc_eval(d, 1, eval(0.97)).unwrap();
    assert_eq!(s.gc_policy(d, 1).unwrap().unwrap().eval, Some(eval(0.97)));
    assert!(matches!(
        s.set_gc_eval(d, 9, eval(0.1)),
        Err(StoreError::UnknownGc { version: 9, .. })
    ));
    assert!(matches!(
        s.put_gc_policy(DomainId(7), &[1], &serde_json::json!({}), None),
        Err(StoreError::UnknownDomain { .. })
    ));
    assert!(
        s.put_gc_policy(d, &[1], &serde_json::json!({}), Some(eval(1.5)))
            .is_err()
    );

    // versions keep growing across reopen
    drop(s);
    let s = Store::open(dir.path()).unwrap();
    assert_eq!(
        s.put_gc_policy(d, &[3], &serde_json::json!({}), None)
            .unwrap(),
        3
    );
}

#[test]
fn shipped_gc_policy_is_imported_once() {
    let dir = TempDir::new("import");
    let s = Store::open(dir.path()).unwrap();
    let d = s.put_domain(&four_rooms()).unwrap();
    let shipped = vec![5u8; 10_000];
    let meta = serde_json::json!({"source": "shipped"});
    assert_eq!(
        s.import_gc_policy_if_absent(d, &shipped, &meta, Some(eval(0.9)))
            .unwrap(),
        (1, true)
    );
    assert_eq!(
        s.import_gc_policy_if_absent(d, &shipped, &meta, Some(eval(0.9)))
            .unwrap(),
        (1, false)
    );
    // a locally trained newer version does not cause a re-import, and stays the latest
    assert_eq!(
        s.put_gc_policy(d, &[1, 2], &serde_json::json!({}), None)
            .unwrap(),
        2
    );
    drop(s);
    let s = Store::open(dir.path()).unwrap();
    assert_eq!(
        s.import_gc_policy_if_absent(d, &shipped, &meta, None)
            .unwrap(),
        (1, false)
    );
    assert_eq!(s.latest_gc(d).unwrap().unwrap().version, 2);
    // different shipped weights (a new release) are a new version
    assert_eq!(
        s.import_gc_policy_if_absent(d, &[6u8; 10_000], &meta, None)
            .unwrap(),
        (3, true)
    );
}

#[test]
fn goal_eval_cache_hits_within_tolerance_only() {
    let dir = TempDir::new("cache");
    let (s, d, v1) = store_with_gc(dir.path());
    let v2 = s
        .put_gc_policy(d, &[7], &serde_json::json!({}), None)
        .unwrap();
    let g = Goal([2.0, -3.0]);
    s.put_goal_eval(&GoalEval::new(d, v1, g, eval(0.8), 1.25))
        .unwrap();
    s.put_goal_eval(&GoalEval::new(d, v1, Goal([2.3, -3.0]), eval(0.6), 1.0))
        .unwrap();
    s.put_goal_eval(&GoalEval::new(d, v1, Goal([-4.0, 4.0]), eval(0.4), 1.0))
        .unwrap();

    // exact hit
    let hit = s.find_goal_eval(d, v1, g, 0.0).unwrap().unwrap();
    assert_eq!(hit.record.goal, g);
    assert_eq!(hit.record.eval, eval(0.8));
    assert_eq!(hit.record.eval_seconds, 1.25);
    assert_eq!(hit.distance_m, 0.0);
    // near hit picks the nearest
    let near = s
        .find_goal_eval(d, v1, Goal([2.1, -2.95]), 0.2)
        .unwrap()
        .unwrap();
    assert_eq!(near.record.goal, g);
    assert!(
        (near.distance_m - (0.01f32 + 0.0025).sqrt()).abs() < 1e-4,
        "{}",
        near.distance_m
    );
    let nearer = s
        .find_goal_eval(d, v1, Goal([2.2, -3.0]), 0.5)
        .unwrap()
        .unwrap();
    assert_eq!(nearer.record.goal, Goal([2.3, -3.0]));
    // beyond the tolerance: a miss (also diagonally: the strip scan checks the true distance)
    assert!(
        s.find_goal_eval(d, v1, Goal([2.0, -2.85]), 0.1)
            .unwrap()
            .is_none()
    );
    assert!(
        s.find_goal_eval(d, v1, Goal([2.08, -3.08]), 0.1)
            .unwrap()
            .is_none()
    );
    assert!(
        s.find_goal_eval(d, v1, Goal([2.07, -3.07]), 0.1)
            .unwrap()
            .is_some()
    );
    // another GC version, another domain: a miss
    assert!(s.find_goal_eval(d, v2, g, 1.0).unwrap().is_none());
    assert!(
        s.find_goal_eval(DomainId(d.0 ^ 1), v1, g, 1.0)
            .unwrap()
            .is_none()
    );
    // negative coordinates around zero
    s.put_goal_eval(&GoalEval::new(
        d,
        v2,
        Goal([-0.0004, 0.0003]),
        eval(1.0),
        0.5,
    ))
    .unwrap();
    assert!(
        s.find_goal_eval(d, v2, Goal([0.001, -0.001]), 0.01)
            .unwrap()
            .is_some()
    );
    assert_eq!(s.goal_evals(d, v1).unwrap().len(), 3);
    // a re-measured goal replaces the old evaluation
    s.put_goal_eval(&GoalEval::new(d, v1, g, eval(0.9), 2.0))
        .unwrap();
    assert_eq!(
        s.find_goal_eval(d, v1, g, 0.0)
            .unwrap()
            .unwrap()
            .record
            .eval,
        eval(0.9)
    );
    assert_eq!(s.goal_evals(d, v1).unwrap().len(), 3);

    assert!(matches!(
        s.put_goal_eval(&GoalEval::new(d, 99, g, eval(0.5), 0.0)),
        Err(StoreError::UnknownGc { version: 99, .. })
    ));
    assert!(s.find_goal_eval(d, v1, g, f32::NAN).is_err());
    assert!(s.find_goal_eval(d, v1, Goal([f32::NAN, 0.0]), 0.1).is_err());
}

#[test]
fn goal_eval_lookup_matches_brute_force() {
    use rand::{Rng, SeedableRng};
    let dir = TempDir::new("brute");
    let (s, d, v) = store_with_gc(dir.path());
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let goals: Vec<Goal> = (0..300)
        .map(|_| Goal([rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0)]))
        .collect();
    for g in &goals {
        s.put_goal_eval(&GoalEval::new(d, v, *g, eval(0.5), 0.0))
            .unwrap();
    }
    for _ in 0..300 {
        let q = Goal([rng.random_range(-5.5..5.5), rng.random_range(-5.5..5.5)]);
        let tol = rng.random_range(0.0..0.6f32);
        let dist = |g: &Goal| {
            ((f64::from(g.0[0]) - f64::from(q.0[0])).powi(2)
                + (f64::from(g.0[1]) - f64::from(q.0[1])).powi(2))
            .sqrt()
        };
        let want = goals
            .iter()
            .filter(|g| dist(g) <= f64::from(tol))
            .min_by(|a, b| dist(a).total_cmp(&dist(b)));
        let got = s
            .find_goal_eval(d, v, q, tol)
            .unwrap()
            .map(|f| f.record.goal);
        assert_eq!(got, want.copied(), "query {q} tol {tol}");
    }
}

#[test]
fn goal_policies_round_trip_with_weights() {
    let dir = TempDir::new("policies");
    let (s, d, v) = store_with_gc(dir.path());
    let g = Goal([-1.0, 1.0]);
    let w: Vec<u8> = (0..500_000).map(|i| (i * 13 % 256) as u8).collect();
    s.put_goal_policy(&goal_policy(d, v, g, w.clone())).unwrap();
    let found = s
        .find_goal_policy(d, v, Goal([-1.02, 1.01]), 0.05)
        .unwrap()
        .unwrap();
    assert_eq!(found.record.goal, g);
    assert_eq!(found.record.weights_len, w.len() as u64);
    assert_eq!(found.record.weights_digest, weights_digest(&w));
    assert_eq!(found.record.budget_updates, 5000);
    assert_eq!(s.goal_policy_weights(&found.record).unwrap().unwrap(), w);
    assert!(
        s.find_goal_policy(d, v, Goal([-1.2, 1.0]), 0.05)
            .unwrap()
            .is_none()
    );
    assert!(s.find_goal_policy(d, v + 1, g, 1.0).unwrap().is_none());
    assert_eq!(s.goal_policies(d, v).unwrap().len(), 1);
    assert!(matches!(
        s.put_goal_policy(&goal_policy(d, 5, g, vec![1])),
        Err(StoreError::UnknownGc { .. })
    ));
}

#[test]
fn update_information_state_writes_everything_of_a_task() {
    let dir = TempDir::new("task");
    let (s, d, v) = store_with_gc(dir.path());
    let goals = [Goal([1.0, 1.0]), Goal([-4.0, 4.0]), Goal([2.0, 2.0])];
    let evals = vec![
        GoalEval::new(d, v, goals[0], eval(0.9), 0.3),
        GoalEval::new(d, v, goals[1], eval(0.2), 0.4),
    ];
    let policies = vec![goal_policy(d, v, goals[1], vec![42; 1000])];
    let exps = vec![experience(d, goals[1], 8), experience(d, goals[1], 0)];
    let t = task(d, v, &goals);
    let id = s
        .update_information_state(None, t.clone(), &evals, &policies, &exps)
        .unwrap();
    assert_eq!(id, TaskId(1));

    let got = s.task(id).unwrap().unwrap();
    let mut want = t.clone();
    want.products = TaskProducts {
        goal_evals: vec![
            GoalRef {
                gc_version: v,
                goal_mm: [1000, 1000],
            },
            GoalRef {
                gc_version: v,
                goal_mm: [-4000, 4000],
            },
        ],
        goal_policies: vec![GoalRef {
            gc_version: v,
            goal_mm: [-4000, 4000],
        }],
        first_experience: 0,
        experiences: 2,
    };
    assert_eq!(got, want);
    let e = s
        .find_goal_eval(d, v, goals[0], 0.0)
        .unwrap()
        .unwrap()
        .record;
    assert_eq!(e.source_task, Some(id));
    assert_eq!(e.eval, eval(0.9));
    let p = s
        .find_goal_policy(d, v, goals[1], 0.0)
        .unwrap()
        .unwrap()
        .record;
    assert_eq!(p.source_task, Some(id));
    assert_eq!(s.goal_policy_weights(&p).unwrap().unwrap(), vec![42; 1000]);
    let xs = s.experiences(0, 10).unwrap();
    assert_eq!(xs.len(), 2);
    assert_eq!(xs[0].1.source_task, Some(id));
    assert_eq!(xs[0].1.states.len(), 8);
    let mut want_x = exps[0].clone();
    want_x.source_task = Some(id);
    assert_eq!(xs[0].1, want_x);

    // a task with nothing else
    let id2 = s
        .update_information_state(None, task(d, v, &goals[..1]), &[], &[], &[])
        .unwrap();
    assert_eq!(id2, TaskId(2));
    let last = s.last_tasks(5).unwrap();
    assert_eq!(
        last.iter().map(|(i, _)| i.0).collect::<Vec<_>>(),
        vec![2, 1]
    );
    assert_eq!(s.tasks(1..2).unwrap().len(), 1);
    assert!(s.verify().unwrap().is_ok());
}

#[test]
fn a_refused_update_writes_nothing_and_uses_no_id() {
    let dir = TempDir::new("refused");
    let (s, d, v) = store_with_gc(dir.path());
    let goals = [Goal([1.0, 1.0]), Goal([2.0, 2.0])];
    let evals = vec![GoalEval::new(d, v, goals[0], eval(0.9), 0.3)];
    // decisions do not match the goals
    let mut bad = task(d, v, &goals);
    bad.decisions.pop();
    assert!(matches!(
        s.update_information_state(None, bad, &evals, &[], &[]),
        Err(StoreError::Invalid { .. })
    ));
    // an unknown GC version, detected inside the transaction after earlier checks passed
    let bad_eval = vec![
        GoalEval::new(d, v, goals[0], eval(0.9), 0.3),
        GoalEval::new(d, v + 5, goals[1], eval(0.9), 0.3),
    ];
    let err = s
        .update_information_state(
            None,
            task(d, v, &goals),
            &bad_eval,
            &[],
            &[experience(d, goals[0], 2)],
        )
        .unwrap_err();
    assert!(matches!(err, StoreError::UnknownGc { .. }), "{err}");
    // another domain's record in the task
    let mut other = evals.clone();
    other[0].domain = DomainId(1);
    assert!(matches!(
        s.update_information_state(None, task(d, v, &goals), &other, &[], &[]),
        Err(StoreError::Invalid { .. })
    ));
    let mut t = task(d, v, &goals);
    t.posterior = vec![
        PosteriorSample {
            step: 0,
            probs: vec![1.0; 2]
        };
        MAX_POSTERIOR_SAMPLES + 1
    ];
    assert!(
        s.update_information_state(None, t, &[], &[], &[])
            .unwrap_err()
            .to_string()
            .contains("summarise_posterior")
    );

    assert!(s.find_goal_eval(d, v, goals[0], 0.0).unwrap().is_none());
    assert_eq!(s.experience_stats().unwrap().count, 0);
    assert_eq!(s.next_task_id().unwrap(), TaskId(1));
    assert_eq!(
        s.update_information_state(None, task(d, v, &goals), &evals, &[], &[])
            .unwrap(),
        TaskId(1)
    );
}

#[test]
fn task_ids_are_monotonic_across_reopen() {
    let dir = TempDir::new("ids");
    let goals = [Goal([1.0, 1.0])];
    let mut ids = Vec::new();
    for _round in 0..3 {
        let s = Store::open(dir.path()).unwrap();
        let d = s.put_domain(&four_rooms()).unwrap();
        let (v, _) = s
            .import_gc_policy_if_absent(d, &[1, 2, 3], &serde_json::json!({}), None)
            .unwrap();
        for _ in 0..3 {
            ids.push(
                s.update_information_state(None, task(d, v, &goals), &[], &[], &[])
                    .unwrap()
                    .0,
            );
        }
    }
    assert_eq!(ids, (1..=9).collect::<Vec<_>>());
    let s = Store::open(dir.path()).unwrap();
    assert_eq!(s.next_task_id().unwrap(), TaskId(10));
    assert_eq!(s.last_tasks(100).unwrap().len(), 9);
}

#[test]
fn experiences_are_bounded_oldest_dropped_first() {
    let dir = TempDir::new("exp");
    {
        let (s, d, v) = store_with_gc(dir.path());
        let _ = (s, d, v);
    }
    let opts = StoreOptions {
        experience_limits: ExperienceLimits {
            max_count: 5,
            max_bytes: 1 << 20,
        },
        ..Default::default()
    };
    let s = Store::open_with(dir.path(), opts).unwrap();
    let d = s.domains().unwrap()[0].id;
    let v = s.latest_gc(d).unwrap().unwrap().version;
    let r = s
        .append_experiences(
            &(0..3)
                .map(|i| experience(d, Goal([i as f32, 0.0]), 4))
                .collect::<Vec<_>>(),
        )
        .unwrap();
    assert_eq!(r, 0..3);
    let batch: Vec<Experience> = (3..12)
        .map(|i| experience(d, Goal([i as f32, 0.0]), 4))
        .collect();
    let id = s
        .update_information_state(None, task(d, v, &[Goal([1.0, 1.0])]), &[], &[], &batch)
        .unwrap();
    let st = s.experience_stats().unwrap();
    assert_eq!((st.head, st.next, st.count), (7, 12, 5));
    let kept = s.experiences(0, 100).unwrap();
    assert_eq!(
        kept.iter().map(|(q, _)| *q).collect::<Vec<_>>(),
        vec![7, 8, 9, 10, 11]
    );
    assert_eq!(
        kept.iter()
            .map(|(_, x)| x.goal.0[0] as i32)
            .collect::<Vec<_>>(),
        vec![7, 8, 9, 10, 11]
    );
    assert!(kept.iter().all(|(_, x)| x.source_task == Some(id)));
    let t = s.task(id).unwrap().unwrap();
    assert_eq!(
        (t.products.first_experience, t.products.experiences),
        (3, 9)
    );
    let report = s.verify().unwrap();
    assert!(report.is_ok(), "{report}");
    assert_eq!(
        st.bytes,
        report
            .trees
            .iter()
            .find(|t| t.tree == "experiences")
            .unwrap()
            .bytes
    );
    drop(s);

    // a byte bound: every record is the same size, keep what fits
    let one = {
        let s = Store::open(dir.path()).unwrap();
        s.experience_stats().unwrap().bytes / 5
    };
    let opts = StoreOptions {
        experience_limits: ExperienceLimits {
            max_count: 1000,
            max_bytes: one * 3,
        },
        ..Default::default()
    };
    let s = Store::open_with(dir.path(), opts).unwrap();
    s.append_experiences(&[experience(d, Goal([20.0, 0.0]), 4)])
        .unwrap();
    let st = s.experience_stats().unwrap();
    assert_eq!((st.head, st.next, st.count), (10, 13, 3));
    assert!(st.bytes <= one * 3);
    let report = s.verify().unwrap();
    assert!(report.is_ok(), "{report}");
    assert_eq!(
        st.bytes,
        report
            .trees
            .iter()
            .find(|t| t.tree == "experiences")
            .unwrap()
            .bytes
    );
}

#[test]
fn inspect_summarises_the_store() {
    let dir = TempDir::new("inspect");
    let (s, d, v) = store_with_gc(dir.path());
    let goals = [Goal([1.0, 1.0]), Goal([2.0, 2.0])];
    s.update_information_state(
        None,
        task(d, v, &goals),
        &[GoalEval::new(d, v, goals[0], eval(0.5), 0.1)],
        &[],
        &[experience(d, goals[0], 3)],
    )
    .unwrap();
    let r = s.inspect().unwrap();
    assert_eq!(r.domains.len(), 1);
    assert_eq!(r.domains[0].gc_policies.len(), 1);
    assert_eq!(r.domains[0].goal_evals, 1);
    assert_eq!(r.last_tasks.len(), 1);
    assert!(r.warnings.is_empty());
    let text = r.to_string();
    for needle in [
        "four_rooms",
        "tasks",
        "goal_evals",
        "v1",
        "95.0%",
        "1/1/0/0",
        "experiences: 1 kept",
    ] {
        assert!(text.contains(needle), "{needle:?} missing in\n{text}");
    }
    println!("{text}");
}

#[test]
fn posterior_summary_keeps_first_and_last() {
    let s: Vec<PosteriorSample> = (0..1000)
        .map(|i| PosteriorSample {
            step: i,
            probs: vec![1.0],
        })
        .collect();
    let t = summarise_posterior(&s, 10);
    assert_eq!(t.len(), 10);
    assert_eq!(t[0].step, 0);
    assert_eq!(t[9].step, 999);
    assert_eq!(summarise_posterior(&s[..5], 10).len(), 5);
}
