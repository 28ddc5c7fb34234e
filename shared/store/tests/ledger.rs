//! The ledger, backups, restore and repair: what sled's recovery drops is named at open and by
//! check; older stores get their counters; backups restore a store and say what they lack.

mod common;

use std::path::Path;

use common::*;
use gdgr_core::Goal;
use gdgr_store::*;

fn add_tasks(s: &Store, d: DomainId, v: u32, from: u64, n: u64) {
    for i in from..from + n {
        let g = Goal([i as f32 * 0.25, 1.0]);
        s.update_information_state(
            None,
            task(d, v, &[g]),
            &[GoalEval::new(d, v, g, eval(0.6), 0.1)],
            &[],
            &[experience(d, g, 4)],
        )
        .unwrap();
    }
}

/// Replaces the sled files of `dir` with those of `older` (an earlier copy of the same store),
/// keeping `dir`'s ledger file: what sled's recovery does when it truncates the log.
fn roll_back_sled_files(dir: &Path, older: &Path) {
    for f in ["db", "conf"] {
        std::fs::copy(older.join(f), dir.join(f)).unwrap();
    }
    let _ = std::fs::remove_dir_all(dir.join("blobs"));
    if older.join("blobs").exists() {
        copy_dir(&older.join("blobs"), &dir.join("blobs"));
    }
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("snap.")
        {
            std::fs::remove_file(p).unwrap();
        }
    }
    for e in std::fs::read_dir(older).unwrap() {
        let p = e.unwrap().path();
        if p.file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("snap.")
        {
            std::fs::copy(&p, dir.join(p.file_name().unwrap())).unwrap();
        }
    }
}

#[test]
fn a_lost_tail_is_refused_at_open_and_named_by_check() {
    let dir = TempDir::new("tail");
    let older = TempDir::new("tail-older");
    let (d, v) = {
        let (s, d, v) = store_with_gc(dir.path());
        add_tasks(&s, d, v, 1, 3);
        (d, v)
    };
    copy_dir(dir.path(), older.path());
    {
        let s = Store::open(dir.path()).unwrap();
        add_tasks(&s, d, v, 4, 4);
        assert_eq!(s.next_task_id().unwrap(), TaskId(8));
    }
    roll_back_sled_files(dir.path(), older.path());

    let r = Store::check(dir.path()).unwrap();
    assert!(!r.is_ok(), "{r}");
    let text = r.to_string();
    assert!(text.contains("tasks 4..7 are lost"), "{text}");
    assert!(text.contains("gdgr store repair"), "{text}");
    println!("{text}");

    let err = Store::open(dir.path()).unwrap_err();
    assert!(matches!(err, StoreError::Damaged { .. }), "{err}");
    let msg = err.to_string();
    assert!(msg.contains("tasks 4..7 are lost"), "{msg}");
    assert!(msg.contains("goal_evals: 4 of 7 records are lost"), "{msg}");
    assert!(msg.contains("gdgr store repair --state"), "{msg}");
    println!("{msg}");
    // refused again: the open wrote nothing that hides the loss
    assert!(matches!(
        Store::open(dir.path()),
        Err(StoreError::Damaged { .. })
    ));
}

#[test]
fn a_lost_gc_policy_is_named() {
    let dir = TempDir::new("gc-lost");
    let older = TempDir::new("gc-lost-older");
    let d = {
        let s = Store::open(dir.path()).unwrap();
        s.put_domain(&four_rooms()).unwrap()
    };
    copy_dir(dir.path(), older.path());
    {
        let s = Store::open(dir.path()).unwrap();
        s.put_gc_policy(d, &[7; 100_000], &serde_json::json!({}), None)
            .unwrap();
    }
    roll_back_sled_files(dir.path(), older.path());
    let msg = Store::open(dir.path()).unwrap_err().to_string();
    assert!(
        msg.contains(&format!(
            "GC policy v1 of domain {d} (and its weights) is lost"
        )),
        "{msg}"
    );
}

#[test]
fn a_tree_that_lost_records_is_named_even_without_the_ledger_file() {
    let dir = TempDir::new("count");
    let (d, v) = {
        let (s, d, v) = store_with_gc(dir.path());
        add_tasks(&s, d, v, 1, 2);
        (d, v)
    };
    // a record gone behind the store's back (its counter says it exists)
    {
        let db = open_raw(dir.path()).unwrap();
        let t = db.open_tree("goal_evals").unwrap();
        let k = t.iter().keys().next().unwrap().unwrap();
        t.remove(k).unwrap();
        db.flush().unwrap();
    }
    std::fs::remove_file(dir.path().join(LEDGER_FILE)).unwrap();
    let msg = Store::open(dir.path()).unwrap_err().to_string();
    assert!(
        msg.contains("goal_evals: the ledger in meta counts 2 records, sled recovered 1"),
        "{msg}"
    );
    let _ = (d, v);
}

#[test]
fn a_store_without_counters_is_counted_once_and_then_checked() {
    let dir = TempDir::new("old");
    let (d, v) = {
        let (s, d, v) = store_with_gc(dir.path());
        add_tasks(&s, d, v, 1, 3);
        (d, v)
    };
    // what an older gdgr wrote: no ledger keys in meta, no ledger file
    {
        let db = open_raw(dir.path()).unwrap();
        let meta = db.open_tree("meta").unwrap();
        let keys: Vec<_> = meta
            .iter()
            .keys()
            .map(|k| k.unwrap())
            .filter(|k| k.starts_with(b"count/") || k.as_ref() == b"ledger_seq")
            .collect();
        assert!(keys.len() > 5);
        for k in keys {
            meta.remove(k).unwrap();
        }
        db.flush().unwrap();
    }
    std::fs::remove_file(dir.path().join(LEDGER_FILE)).unwrap();
    let r = Store::check(dir.path()).unwrap();
    assert!(r.is_ok(), "{r}");
    assert!(r.to_string().contains("no ledger counters yet"), "{r}");

    {
        let s = Store::open(dir.path()).unwrap();
        assert_eq!(s.tasks(0..100).unwrap().len(), 3);
        let l = s.ledger().unwrap();
        assert_eq!(l.counts["tasks"], 3);
        assert_eq!(l.counts["goal_evals"], 3);
        assert_eq!(l.counts["gc_policies"], 1);
        assert!(dir.path().join(LEDGER_FILE).exists());
        add_tasks(&s, d, v, 4, 1);
        assert_eq!(s.ledger().unwrap().counts["tasks"], 4);
    }
    let r = Store::check(dir.path()).unwrap();
    assert!(r.is_ok() && r.ledger_notes.is_empty(), "{r}");
}

#[test]
fn the_ledger_counts_every_writer() {
    let dir = TempDir::new("writers");
    let s = Store::open_with(
        dir.path(),
        StoreOptions {
            experience_limits: ExperienceLimits {
                max_count: 5,
                max_bytes: 1 << 30,
            },
            ..Default::default()
        },
    )
    .unwrap();
    let d = s.put_domain(&four_rooms()).unwrap();
    s.put_domain(&four_rooms()).unwrap(); // a replacement counts once
    let v = s
        .put_gc_policy(d, &[1, 2, 3], &serde_json::json!({}), None)
        .unwrap();
    s.set_gc_eval(d, v, eval(0.5)).unwrap();
    s.put_goal_eval(&GoalEval::new(d, v, Goal([1.0, 1.0]), eval(0.5), 0.1))
        .unwrap();
    s.put_goal_eval(&GoalEval::new(d, v, Goal([1.0, 1.0]), eval(0.6), 0.1))
        .unwrap();
    s.put_goal_policy(&goal_policy(d, v, Goal([2.0, 2.0]), vec![5; 10]))
        .unwrap();
    s.append_experiences(
        &(0..8)
            .map(|i| experience(d, Goal([0.0, 0.0]), i))
            .collect::<Vec<_>>(),
    )
    .unwrap();
    add_tasks(&s, d, v, 1, 2);
    let l = s.ledger().unwrap();
    for (t, n) in [
        ("domains", 1),
        ("gc_policies", 1),
        ("gc_weights", 1),
        ("goal_evals", 3),
        ("goal_policies", 1),
        ("goal_policy_weights", 1),
        ("tasks", 2),
        ("experiences", 5),
    ] {
        assert_eq!(l.counts[t], n, "{t}: {l:?}");
    }
    let r = s.verify().unwrap();
    assert!(r.is_ok(), "{r}");
}

#[test]
fn backup_restore_and_repair() {
    let dir = TempDir::new("backup");
    let bdir = TempDir::new("backup-to");
    let (d, v) = {
        let (s, d, v) = store_with_gc(dir.path());
        add_tasks(&s, d, v, 1, 2);
        (d, v)
    };
    // nobody owns the store: an exact copy, checked
    let b = backup_dir(dir.path(), bdir.path()).unwrap();
    assert!(b.how.contains("owner stopped"), "{b}");
    assert_eq!(b.ledger.as_ref().unwrap().next_task_id, 3);
    assert!(
        backup_dir(dir.path(), bdir.path()).is_err(),
        "a non-empty target is refused"
    );

    // the owner's rotation: every 2 tasks, keep 2
    {
        let s = Store::open(dir.path()).unwrap();
        for i in 3..=7u64 {
            add_tasks(&s, d, v, i, 1);
            s.rotate_backups(TaskId(i), 2, 2).unwrap();
        }
        let names: Vec<String> = list_backups(dir.path())
            .unwrap()
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["task-0000000006", "task-0000000004"]);
        assert!(s.rotate_backups(TaskId(7), 0, 2).unwrap().is_none());
    }
    // the store loses its tail (tasks 7..), sled files rolled back to backup task-4's
    let b4 = backups_dir(dir.path()).join("task-0000000004");
    roll_back_sled_files(dir.path(), &b4);
    assert!(matches!(
        Store::open(dir.path()),
        Err(StoreError::Damaged { .. })
    ));
    // repair restores the newest good backup (task-6) and says what it lacks
    let (r, skipped) = repair(dir.path()).unwrap();
    assert!(skipped.is_empty(), "{skipped:?}");
    assert!(r.from.ends_with("task-0000000006"), "{r}");
    let text = r.to_string();
    assert!(
        text.contains("tasks 7 are lost") || text.contains("tasks 7..7"),
        "{text}"
    );
    assert!(r.moved_aside.as_ref().unwrap().join("db").exists());
    println!("{text}");
    let s = Store::open(dir.path()).unwrap();
    assert_eq!(s.next_task_id().unwrap(), TaskId(7));
    assert!(s.verify().unwrap().is_ok());
    drop(s);

    // restore of the hand-made backup
    let r = restore(bdir.path(), dir.path()).unwrap();
    assert!(r.to_string().contains("tasks 3..6 are lost"), "{r}");
    let s = Store::open(dir.path()).unwrap();
    assert_eq!(s.tasks(0..100).unwrap().len(), 2);
}

#[test]
fn a_backup_while_another_process_owns_the_store_is_taken_live() {
    let dir = TempDir::new("live");
    let bdir = TempDir::new("live-to");
    {
        let (s, d, v) = store_with_gc(dir.path());
        add_tasks(&s, d, v, 1, 3);
    }
    let mut child = hold_in_another_process(dir.path());
    assert!(matches!(
        Store::check(dir.path()),
        Err(StoreError::Locked { .. })
    ));
    let b = backup_dir(dir.path(), bdir.path()).unwrap();
    assert!(b.how.contains("live"), "{b}");
    assert_eq!(b.ledger.as_ref().unwrap().next_task_id, 4);
    // restore refuses while the owner runs
    let other = TempDir::new("live-restore");
    assert!(matches!(
        restore(bdir.path(), dir.path()),
        Err(StoreError::Locked { .. })
    ));
    drop(child.stdin.take());
    assert!(child.wait().unwrap().success());
    let r = restore(bdir.path(), other.path()).unwrap();
    assert!(r.lacks.is_empty(), "{r}");
    let s = Store::open(other.path()).unwrap();
    assert_eq!(s.tasks(0..100).unwrap().len(), 3);
}
