//! Migration of a synthetic v0 store (no format bytes; goal evals without eval_seconds).

mod common;

use common::*;
use gdgr_core::Goal;
use gdgr_store::migrate::v0;
use gdgr_store::*;

fn v0_store(dir: &std::path::Path, garbage: bool) -> (DomainRecord, Vec<u8>, Vec<v0::GoalEvalV0>) {
    let domain = four_rooms();
    let weights = vec![3u8; 2048];
    let gc = GcPolicyMeta {
        domain: domain.id,
        version: 1,
        created_at_ms: 1_700_000_000_000,
        training_json: r#"{"updates":2000000}"#.into(),
        eval: Some(eval(0.93)),
        weights_len: weights.len() as u64,
        weights_digest: weights_digest(&weights),
    };
    let evals: Vec<v0::GoalEvalV0> = (0..5)
        .map(|i| v0::GoalEvalV0 {
            domain: domain.id,
            gc_version: 1,
            goal: Goal([i as f32, -(i as f32)]),
            eval: eval(0.1 * i as f32),
            created_at_ms: 1_700_000_000_000 + i,
        })
        .collect();
    v0::write_fixture(dir, &domain, &[(gc, weights.clone())], &evals).unwrap();
    if garbage {
        let db = gdgr_store::open_raw(dir).unwrap();
        db.open_tree("goal_evals")
            .unwrap()
            .insert(
                keys::goal_key(domain.id, 1, [9000, 9000]),
                b"\xff".as_slice(),
            )
            .unwrap();
        db.flush().unwrap();
    }
    (domain, weights, evals)
}

#[test]
fn a_v0_store_migrates_to_v1() {
    let dir = TempDir::new("migrate");
    let (domain, weights, evals) = v0_store(dir.path(), false);
    let err = Store::open(dir.path()).unwrap_err();
    assert!(
        matches!(
            err,
            StoreError::SchemaMismatch {
                found: 0,
                expected: 1,
                ..
            }
        ),
        "{err}"
    );
    assert_eq!(Store::check(dir.path()).unwrap().schema_version, Some(0));

    let report = Store::migrate(dir.path()).unwrap();
    assert_eq!((report.from, report.to, report.steps.len()), (0, 1, 1));
    assert_eq!(report.steps[0].records_rewritten, 1 + 1 + 5);
    println!("{report}");

    let s = Store::open(dir.path()).unwrap();
    assert_eq!(s.domain(domain.id).unwrap().unwrap(), domain);
    let gc = s.latest_gc(domain.id).unwrap().unwrap();
    assert_eq!(gc.eval, Some(eval(0.93)));
    assert_eq!(s.gc_weights(domain.id, 1).unwrap().unwrap(), weights);
    for e in &evals {
        let got = s
            .find_goal_eval(domain.id, 1, e.goal, 0.0)
            .unwrap()
            .unwrap()
            .record;
        assert_eq!(
            (
                got.eval,
                got.created_at_ms,
                got.eval_seconds,
                got.source_task
            ),
            (e.eval, e.created_at_ms, 0.0, None)
        );
    }
    // the migrated store is a full v1 store: counters work
    assert_eq!(
        s.put_gc_policy(domain.id, &[1], &serde_json::json!({}), None)
            .unwrap(),
        2
    );
    assert_eq!(
        s.update_information_state(None, task(domain.id, 1, &[Goal([1.0, 1.0])]), &[], &[], &[])
            .unwrap(),
        TaskId(1)
    );
    let r = s.verify().unwrap();
    assert!(r.is_ok(), "{r}");
    drop(s);

    let again = Store::migrate(dir.path()).unwrap();
    assert!(again.steps.is_empty());
    assert!(again.to_string().contains("nothing to migrate"));
}

#[test]
fn a_migration_that_meets_garbage_changes_nothing() {
    let dir = TempDir::new("migrate-bad");
    v0_store(dir.path(), true);
    let err = Store::migrate(dir.path()).unwrap_err();
    assert!(
        matches!(err, StoreError::Migrate { from: 0, to: 1, .. }),
        "{err}"
    );
    let msg = err.to_string();
    assert!(
        msg.contains("goal_evals[") && msg.contains("left at v0"),
        "{msg}"
    );
    // still v0, records untouched
    assert!(matches!(
        Store::open(dir.path()),
        Err(StoreError::SchemaMismatch { found: 0, .. })
    ));
    let db = gdgr_store::open_raw(dir.path()).unwrap();
    let evals = db.open_tree("goal_evals").unwrap();
    assert_eq!(evals.len(), 6);
    let first = evals.iter().next().unwrap().unwrap().1;
    assert!(
        postcard::from_bytes::<v0::GoalEvalV0>(&first).is_ok(),
        "v0 bytes kept"
    );
}
