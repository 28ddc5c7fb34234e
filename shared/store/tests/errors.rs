//! Clear errors: schema mismatch, damaged records, damaged databases, foreign databases, locks.

mod common;

use common::*;
use gdgr_core::Goal;
use gdgr_store::*;

fn raw_tree(dir: &std::path::Path, tree: &str, f: impl FnOnce(&sled::Tree)) {
    let db = gdgr_store::open_raw(dir).unwrap();
    let t = db.open_tree(tree).unwrap();
    f(&t);
    db.flush().unwrap();
}

#[test]
fn older_and_newer_schema_versions_are_refused_with_advice() {
    let dir = TempDir::new("schema");
    drop(store_with_gc(dir.path()));
    raw_tree(dir.path(), "meta", |t| {
        t.insert("schema_version", &0u32.to_be_bytes()).unwrap();
    });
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
    let msg = err.to_string();
    assert!(
        msg.contains(&format!(
            "gdgr store migrate --state {}",
            dir.path().display()
        )),
        "{msg}"
    );
    let report = Store::check(dir.path()).unwrap();
    assert_eq!(report.schema_version, Some(0));
    assert!(!report.decoded && !report.is_ok());
    assert!(
        report.to_string().contains("gdgr store migrate"),
        "{report}"
    );

    raw_tree(dir.path(), "meta", |t| {
        t.insert("schema_version", &7u32.to_be_bytes()).unwrap();
    });
    let err = Store::open(dir.path()).unwrap_err();
    assert!(
        matches!(err, StoreError::SchemaMismatch { found: 7, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("newer"), "{err}");
    let err = Store::migrate(dir.path()).unwrap_err();
    assert!(
        matches!(err, StoreError::SchemaMismatch { found: 7, .. }),
        "{err}"
    );

    // open changed nothing: putting v1 back gives the original store
    raw_tree(dir.path(), "meta", |t| {
        t.insert("schema_version", &1u32.to_be_bytes()).unwrap();
    });
    let s = Store::open(dir.path()).unwrap();
    assert_eq!(s.domains().unwrap().len(), 1);
}

#[test]
fn a_damaged_record_is_named_and_the_rest_stays_readable() {
    let dir = TempDir::new("corrupt");
    let goal = Goal([1.0, 2.0]);
    let (d, v) = {
        let (s, d, v) = store_with_gc(dir.path());
        s.put_goal_eval(&GoalEval::new(d, v, goal, eval(0.7), 0.1))
            .unwrap();
        s.put_goal_eval(&GoalEval::new(d, v, Goal([-3.0, -3.0]), eval(0.6), 0.1))
            .unwrap();
        s.update_information_state(None, task(d, v, &[goal]), &[], &[], &[])
            .unwrap();
        s.update_information_state(None, task(d, v, &[goal]), &[], &[], &[])
            .unwrap();
        (d, v)
    };
    let bad_eval_key = gdgr_store::keys::goal_key(d, v, [1000, 2000]);
    raw_tree(dir.path(), "goal_evals", |t| {
        t.insert(bad_eval_key, b"\x01garbage!".as_slice()).unwrap();
    });
    raw_tree(dir.path(), "tasks", |t| {
        t.insert(2u64.to_be_bytes(), b"\x09".as_slice()).unwrap();
    });

    let report = Store::check(dir.path()).unwrap();
    assert!(!report.is_ok());
    assert_eq!(report.undecodable.len(), 2, "{report}");
    let hex = gdgr_store::keys::hex(&bad_eval_key);
    let bad = report
        .undecodable
        .iter()
        .find(|b| b.tree == "goal_evals")
        .unwrap();
    assert_eq!(bad.key_hex, hex);
    assert!(bad.key.contains("goal (1.000,2.000)"), "{}", bad.key);
    let bad_task = report
        .undecodable
        .iter()
        .find(|b| b.tree == "tasks")
        .unwrap();
    assert_eq!(bad_task.key_hex, "0000000000000002");
    assert!(bad_task.error.contains("format 9"), "{}", bad_task.error);
    let text = report.to_string();
    assert!(text.contains(&hex) && text.contains("NOT OK"), "{text}");
    println!("{text}");

    // open works; the good records read; the bad ones give an error naming tree and key
    let s = Store::open(dir.path()).unwrap();
    assert!(s.task(TaskId(1)).unwrap().is_some());
    assert!(s.latest_gc(d).unwrap().is_some());
    assert!(
        s.find_goal_eval(d, v, Goal([-3.0, -3.0]), 0.01)
            .unwrap()
            .is_some()
    );
    let err = s.find_goal_eval(d, v, goal, 0.01).unwrap_err();
    assert!(
        matches!(&err, StoreError::Corrupt { tree, key, .. } if tree == "goal_evals" && *key == hex),
        "{err}"
    );
    assert!(err.to_string().contains("gdgr store check"), "{err}");
    let err = s.task(TaskId(2)).unwrap_err();
    assert!(err.to_string().contains("tasks[0000000000000002]"), "{err}");
    // inspect still summarises, with a warning
    let r = s.inspect().unwrap();
    assert_eq!(r.last_tasks.len(), 1);
    assert_eq!(r.warnings.len(), 1, "{:?}", r.warnings);
    // the damaged records are still there (never dropped)
    drop(s);
    raw_tree(dir.path(), "goal_evals", |t| {
        assert_eq!(
            t.get(bad_eval_key).unwrap().unwrap().as_ref(),
            b"\x01garbage!"
        )
    });
}

#[test]
fn damaged_weights_are_detected_by_digest() {
    let dir = TempDir::new("weights");
    let (d, v) = {
        let (_s, d, v) = store_with_gc(dir.path());
        (d, v)
    };
    raw_tree(dir.path(), "gc_weights", |t| {
        t.insert(
            gdgr_store::keys::gc_key(d, v),
            b"\x01\x02\x03\x05".as_slice(),
        )
        .unwrap();
    });
    let s = Store::open(dir.path()).unwrap();
    let err = s.gc_weights(d, v).unwrap_err();
    assert!(
        matches!(&err, StoreError::Corrupt { tree, .. } if tree == "gc_weights"),
        "{err}"
    );
    let r = s.verify().unwrap();
    assert_eq!(r.undecodable.len(), 1, "{r}");
}

#[test]
fn broken_references_are_reported() {
    let dir = TempDir::new("refs");
    let (d, v) = {
        let (s, d, v) = store_with_gc(dir.path());
        let g = Goal([1.0, 1.0]);
        s.update_information_state(
            None,
            task(d, v, &[g]),
            &[GoalEval::new(d, v, g, eval(0.5), 0.0)],
            &[],
            &[],
        )
        .unwrap();
        (d, v)
    };
    raw_tree(dir.path(), "goal_evals", |t| {
        t.remove(gdgr_store::keys::goal_key(d, v, [1000, 1000]))
            .unwrap();
    });
    let r = Store::check(dir.path()).unwrap();
    assert!(r.undecodable.is_empty());
    assert_eq!(r.problems.len(), 1, "{r}");
    assert!(
        r.problems[0].contains("task 1") && r.problems[0].contains("missing"),
        "{r}"
    );
}

#[test]
fn a_database_sled_cannot_read_is_refused_not_reinitialised() {
    // garbage in sled's config file: sled refuses
    let dir = TempDir::new("badconf");
    drop(store_with_gc(dir.path()));
    std::fs::write(dir.path().join("conf"), b"not a sled config").unwrap();
    let err = Store::open(dir.path()).unwrap_err();
    assert!(matches!(err, StoreError::Open { .. }), "{err}");
    assert!(err.to_string().contains("nothing was changed"), "{err}");
    let r = Store::check(dir.path()).unwrap();
    assert!(
        !r.is_ok() && r.lost[0].contains("sled cannot recover"),
        "{r}"
    );

    // garbage in the data file: sled 0.34 opens it as an empty database; the marker tells
    let dir = TempDir::new("baddb");
    drop(store_with_gc(dir.path()));
    let db = dir.path().join("db");
    let len = std::fs::metadata(&db).unwrap().len() as usize;
    std::fs::write(&db, vec![0xAB; len]).unwrap();
    for snap in std::fs::read_dir(dir.path()).unwrap() {
        let p = snap.unwrap().path();
        if p.file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("snap.")
        {
            std::fs::remove_file(p).unwrap();
        }
    }
    let err = Store::open(dir.path()).unwrap_err();
    assert!(matches!(err, StoreError::Damaged { .. }), "{err}");
    assert!(err.to_string().contains("damaged"), "{err}");
    assert!(err.to_string().contains("gdgr store repair"), "{err}");
    let r = Store::check(dir.path()).unwrap();
    assert!(!r.is_ok() && r.lost[0].contains("damaged"), "{r}");
    // still refused on a second try: nothing was written over it
    assert!(Store::open(dir.path()).is_err());
}

#[test]
fn an_empty_database_from_an_interrupted_creation_is_initialised() {
    // a crash after sled created the trees but before the first transaction was durable
    let dir = TempDir::new("interrupted");
    {
        let db = gdgr_store::open_raw(dir.path()).unwrap();
        for t in TREES {
            db.open_tree(t).unwrap();
        }
        db.flush().unwrap();
    }
    let s = Store::open(dir.path()).unwrap();
    assert_eq!(s.next_task_id().unwrap(), TaskId(1));
    assert!(s.verify().unwrap().is_ok());
}

#[test]
fn foreign_databases_and_missing_stores_are_named() {
    let dir = TempDir::new("foreign");
    {
        let db = gdgr_store::open_raw(dir.path()).unwrap();
        db.open_tree("users").unwrap().insert("alice", "x").unwrap();
        db.flush().unwrap();
    }
    let err = Store::open(dir.path()).unwrap_err();
    assert!(matches!(err, StoreError::NotAStore { .. }), "{err}");
    assert!(err.to_string().contains("users"), "{err}");

    let missing = TempDir::new("missing");
    assert!(matches!(
        Store::check(missing.path()),
        Err(StoreError::Missing { .. })
    ));
    assert!(matches!(
        Store::migrate(missing.path()),
        Err(StoreError::Missing { .. })
    ));
    assert!(!missing.path().exists(), "check must not create a store");

    let file = TempDir::new("file");
    std::fs::write(file.path(), b"x").unwrap();
    let err = Store::open(file.path()).unwrap_err();
    assert!(err.to_string().contains("not a directory"), "{err}");
    let _ = std::fs::remove_file(file.path());
}

#[test]
fn a_second_open_in_the_same_process_is_locked() {
    let dir = TempDir::new("lock-same");
    let s = Store::open(dir.path()).unwrap();
    let err = Store::open(dir.path()).unwrap_err();
    assert!(matches!(err, StoreError::Locked { .. }), "{err}");
    assert!(matches!(
        Store::check(dir.path()),
        Err(StoreError::Locked { .. })
    ));
    drop(s);
    Store::open(dir.path()).unwrap();
}

#[test]
fn another_process_holding_the_store_gives_locked() {
    let dir = TempDir::new("lock-proc");
    drop(Store::open(dir.path()).unwrap());
    let mut child = hold_in_another_process(dir.path());

    let err = Store::open(dir.path()).unwrap_err();
    assert!(matches!(err, StoreError::Locked { .. }), "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("in use by another process")
            && msg.contains(&dir.path().display().to_string()),
        "{msg}"
    );
    println!("{msg}");

    drop(child.stdin.take()); // EOF: the holder exits
    assert!(child.wait().unwrap().success());
    Store::open(dir.path()).unwrap();
}
