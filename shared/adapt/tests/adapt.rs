//! GoalsAdaptationPhase in process: refusals, cache hits without rollouts, and a fine-tune that
//! raises the measured success of a goal the GC policy handles poorly.

use std::path::PathBuf;

use gdgr_adapt::{AdaptConfig, Adapter, TaskOptions, evaluate_goals};
use gdgr_core::{Cell, Goal, RefusalReason};
use gdgr_store::{DecisionKind, Store};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A store that creates its directory inside a fresh temporary one; the guard (first, so it
/// drops last) removes everything, also when the test fails.
fn temp_store(name: &str) -> (tempfile::TempDir, PathBuf, Store) {
    let tmp = tempfile::Builder::new()
        .prefix(&format!("gdgr-adapt-{name}-"))
        .tempdir()
        .unwrap();
    let d = tmp.path().join("store");
    let s = Store::open(&d).unwrap();
    (tmp, d, s)
}

#[test]
fn refusals_then_a_repeated_task_hits_the_cache_without_rollouts() {
    let (_tmp, dir, store) = temp_store("cache");
    let cfg = AdaptConfig::default();
    let k = cfg.eval_episodes as u64;
    let mut a =
        Adapter::domain_adaptation(&store, &root().join("policies/four_rooms"), cfg).unwrap();
    let m = a.maze.clone();
    let goals = vec![
        Goal(m.cell_center(Cell::new(4, 4))),
        Goal(m.cell_center(Cell::new(5, 0))), // the outer wall
        Goal([7.5, 0.0]),                     // outside the 11x11 map
        Goal(m.cell_center(Cell::new(7, 3))),
    ];
    let r = a
        .goals_adaptation(&store, &goals, TaskOptions::default(), &mut |_, _| {})
        .unwrap();
    assert_eq!(
        r.goals[1].refusal,
        Some(RefusalReason::InWall),
        "{:?}",
        r.goals[1]
    );
    assert!(
        r.goals[1].note.contains("inside a wall"),
        "{}",
        r.goals[1].note
    );
    assert_eq!(r.goals[2].refusal, Some(RefusalReason::OutOfBounds));
    for i in [1, 2] {
        // the store's record keeps the typed reason, the note only the why
        let d = r.goals[i].decision();
        assert_eq!(
            (d.kind, d.refusal),
            (DecisionKind::Refused, r.goals[i].refusal)
        );
        assert_eq!(d.mismatch(), None);
        assert!(!d.note.starts_with('['), "{}", d.note);
    }
    assert!(r.goals[2].note.contains("outside"), "{}", r.goals[2].note);
    for i in [0, 3] {
        assert_eq!(r.goals[i].kind, DecisionKind::ZeroShot, "{:?}", r.goals[i]);
        assert_eq!(r.goals[i].episodes as u64, k);
        assert!(r.goals[i].success_rate >= 0.9);
    }
    assert_eq!(
        a.stats.eval_rollouts,
        2 * k,
        "one batched run of K per valid goal"
    );
    assert_eq!(store.goal_evals(a.domain, a.gc_version).unwrap().len(), 2);

    let before = a.stats;
    let again = a
        .goals_adaptation(&store, &goals, TaskOptions::default(), &mut |_, _| {})
        .unwrap();
    assert_eq!(
        a.stats.eval_rollouts, before.eval_rollouts,
        "a cache hit runs no rollout"
    );
    assert_eq!(a.stats.cache_hits, before.cache_hits + 2);
    for i in [0, 3] {
        assert_eq!(again.goals[i].kind, DecisionKind::CacheHit);
        assert_eq!(again.goals[i].success_rate, r.goals[i].success_rate);
    }
    assert_eq!(again.goals[1].refusal, Some(RefusalReason::InWall));
    // a new GC-independent reopen of the store keeps the cache (survives the adapter)
    drop(a);
    drop(store);
    let store = Store::open(&dir).unwrap();
    let mut a = Adapter::domain_adaptation(
        &store,
        &root().join("policies/four_rooms"),
        AdaptConfig::default(),
    )
    .unwrap();
    a.goals_adaptation(&store, &goals[..1], TaskOptions::default(), &mut |_, _| {})
        .unwrap();
    assert_eq!(a.stats.eval_rollouts, 0);
}

#[test]
fn a_poorly_handled_goal_is_fine_tuned_and_its_success_rises() {
    // The early checkpoint (93% overall): find the free cell it handles worst.
    let (_tmp, dir, store) = temp_store("finetune");
    let cfg = AdaptConfig {
        eval_episodes: 20,
        fine_tune_updates: 3000,
        ..AdaptConfig::default()
    };
    let policy = root().join("runs/four_rooms_fast/export_u45000");
    let mut a = Adapter::domain_adaptation(&store, &policy, cfg.clone()).unwrap();
    let cells = a.maze.free_cells();
    let goals: Vec<Goal> = cells.iter().map(|&c| Goal(a.maze.cell_center(c))).collect();
    let runs = evaluate_goals(&a.gc, &a.maze, &a.env, &goals, 10, 1000, 99).unwrap();
    let (worst, run) = runs
        .iter()
        .enumerate()
        .min_by(|x, y| x.1.eval.success_rate.total_cmp(&y.1.eval.success_rate))
        .unwrap();
    let goal = goals[worst];
    eprintln!(
        "worst goal {goal} (cell {}): success {:.2} from 10 starts",
        cells[worst], run.eval.success_rate
    );
    assert!(
        run.eval.success_rate < 0.9,
        "every goal is easy for this checkpoint: {:?}",
        run.eval
    );

    let r = a
        .goals_adaptation(&store, &[goal], TaskOptions::default(), &mut |_, _| {})
        .unwrap();
    let g = &r.goals[0];
    eprintln!("{g:?}");
    if g.kind == DecisionKind::ZeroShot {
        // K = 20 fresh starts found it good enough after all: not a poorly handled goal.
        panic!(
            "the goal measured {:.2} with 20 starts; pick another",
            g.success_rate
        );
    }
    assert_eq!(g.kind, DecisionKind::FineTuned, "{g:?}");
    let before = g.success_before.unwrap();
    assert!(
        g.success_rate > before,
        "fine-tuning did not raise success: {before} -> {}",
        g.success_rate
    );
    assert_ne!(g.policy_id, 0);
    assert_eq!(g.fine_tune_updates, cfg.fine_tune_updates);
    // stored, exportable, and the next task reuses it without rollouts
    let m = store.goal_policy_by_id(g.policy_id).unwrap().unwrap();
    assert_eq!(m.success_after, g.success_rate);
    let exp = a.export(&store, &dir, g.policy_id).unwrap();
    let (p, _) = gdgr_learn::Policy::load(&exp).unwrap();
    let rerun = evaluate_goals(&p, &a.maze, &a.env, &[goal], 20, 1000, 5).unwrap();
    assert!(
        rerun[0].eval.success_rate > before,
        "the exported policy: {:?}",
        rerun[0].eval
    );
    let rollouts = a.stats.eval_rollouts;
    let again = a
        .goals_adaptation(&store, &[goal], TaskOptions::default(), &mut |_, _| {})
        .unwrap();
    assert_eq!(again.goals[0].kind, DecisionKind::CacheHit);
    assert_eq!(again.goals[0].policy_id, g.policy_id);
    assert_eq!(a.stats.eval_rollouts, rollouts);
}
