//! The corruption matrix: bit flips at many offsets of `db` and of every blob, truncations of
//! both, deleted blobs, garbage `conf`, deleted `db`. In every case `check` leaves the directory
//! byte for byte as it was, and either the check or the open reports damage, or the store is
//! provably intact: every record and policy reads back equal to what was written. Never "OK" with
//! a record missing.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use common::*;
use gdgr_core::Goal;
use gdgr_store::*;

/// Everything the store holds, read through its API.
#[derive(Debug, PartialEq)]
struct Dump {
    domains: Vec<DomainRecord>,
    gcs: Vec<(GcPolicyMeta, Vec<u8>)>,
    evals: Vec<GoalEval>,
    policies: Vec<(GoalPolicyMeta, Vec<u8>)>,
    tasks: Vec<(TaskId, TaskRecord)>,
    next_task: TaskId,
    experiences: Vec<(u64, Experience)>,
    adapted: Vec<Option<AdaptedTask>>,
    observers: Vec<ObserverRecord>,
}

fn dump(s: &Store) -> Result<Dump> {
    let mut gcs = Vec::new();
    let mut evals = Vec::new();
    let mut policies = Vec::new();
    let domains = s.domains()?;
    for d in &domains {
        for m in s.gc_policies(d.id)? {
            let w = s.gc_weights(d.id, m.version)?.unwrap_or_default();
            evals.extend(s.goal_evals(d.id, m.version)?);
            for p in s.goal_policies(d.id, m.version)? {
                let w = s.goal_policy_weights(&p)?.unwrap_or_default();
                policies.push((p, w));
            }
            gcs.push((m, w));
        }
    }
    Ok(Dump {
        domains,
        gcs,
        evals,
        policies,
        tasks: s.tasks(0..u64::MAX)?,
        next_task: s.next_task_id()?,
        experiences: s.experiences(0, usize::MAX)?,
        adapted: (1..=3).map(|w| s.adapted(w)).collect::<Result<_>>()?,
        observers: s.observers()?,
    })
}

/// A store with every kind of record: a domain, two GC versions (weights in blobs), goal
/// evaluations, goal policies (one large, in a blob), five tasks (two adapted), experiences.
fn build(dir: &Path) -> Dump {
    let s = Store::open(dir).unwrap();
    let d = s.put_domain(&four_rooms()).unwrap();
    let big = |n: usize, seed: u8| -> Vec<u8> {
        (0..n)
            .map(|i| (i as u8).wrapping_mul(31).wrapping_add(seed))
            .collect()
    };
    let v1 = s
        .put_gc_policy(
            d,
            &big(150_000, 1),
            &serde_json::json!({"u": 1}),
            Some(eval(0.9)),
        )
        .unwrap();
    let v2 = s
        .put_gc_policy(d, &big(240_000, 2), &serde_json::json!({"u": 2}), None)
        .unwrap();
    s.set_gc_eval(d, v2, eval(0.8)).unwrap();
    for (i, g) in [[1.0, 1.0], [-2.0, 3.0], [4.5, -1.25]].iter().enumerate() {
        s.put_goal_eval(&GoalEval::new(
            d,
            v1,
            Goal(*g),
            eval(0.5 + i as f32 / 10.0),
            0.1,
        ))
        .unwrap();
    }
    s.put_goal_policy(&goal_policy(d, v2, Goal([2.0, 2.0]), big(200_000, 3)))
        .unwrap();
    for w in 1..=2u64 {
        let g = Goal([w as f32, -(w as f32)]);
        let mut t = task(d, v2, &[g, Goal([0.5, 0.5])]);
        t.label = format!("adapted {w}");
        s.put_adapted(&AdaptedTask {
            wire_id: w,
            task: t.clone(),
            goal_evals: vec![],
            policy_ids: vec![0, 0],
            experiences: vec![],
            state: AdaptedState::Pending,
            adapted_at_ms: 5,
        })
        .unwrap();
    }
    for i in 0..5u64 {
        let g = Goal([i as f32 * 0.5, 1.5]);
        let goals = [g, Goal([3.0, 3.0])];
        let evals = [GoalEval::new(d, v2, g, eval(0.7), 0.2)];
        let pols = if i == 3 {
            vec![goal_policy(d, v2, Goal([-1.0, -1.0]), big(2_000, 4))]
        } else {
            vec![]
        };
        let exps: Vec<Experience> = (0..3).map(|k| experience(d, g, 10 + k)).collect();
        let wire = (i < 2).then_some(i + 1);
        s.update_information_state(wire, task(d, v2, &goals), &evals, &pols, &exps)
            .unwrap();
    }
    s.set_gc_eval(d, v1, eval(0.91)).unwrap();
    let dumped = dump(&s).unwrap();
    assert_eq!(dumped.tasks.len(), 5);
    assert!(s.verify().unwrap().is_ok());
    dumped
}

/// Every file under `dir` with its bytes' digest and size (the directory's state).
fn fingerprint(dir: &Path) -> BTreeMap<PathBuf, (u64, u64)> {
    let mut out = BTreeMap::new();
    fn walk(base: &Path, p: &Path, out: &mut BTreeMap<PathBuf, (u64, u64)>) {
        for e in std::fs::read_dir(p).unwrap() {
            let e = e.unwrap().path();
            if e.is_dir() {
                out.insert(e.strip_prefix(base).unwrap().to_path_buf(), (0, 0));
                walk(base, &e, out);
            } else {
                let b = std::fs::read(&e).unwrap();
                out.insert(
                    e.strip_prefix(base).unwrap().to_path_buf(),
                    (gdgr_core::hash::fnv1a(&b), b.len() as u64),
                );
            }
        }
    }
    walk(dir, dir, &mut out);
    out
}

#[derive(Default, Debug)]
struct Tally {
    cases: usize,
    detected_by_check: usize,
    detected_by_open: usize,
    detected_on_read: usize,
    intact: usize,
}

enum Damage {
    Flip { file: String, offset: u64, bit: u8 },
    Truncate { file: String, len: u64 },
    Delete { file: String },
    Garbage { file: String },
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Damage::Flip { file, offset, bit } => write!(f, "flip bit {bit} at {file}+{offset}"),
            Damage::Truncate { file, len } => write!(f, "truncate {file} to {len}"),
            Damage::Delete { file } => write!(f, "delete {file}"),
            Damage::Garbage { file } => write!(f, "garbage in {file}"),
        }
    }
}

fn apply(dir: &Path, d: &Damage) {
    match d {
        Damage::Flip { file, offset, bit } => {
            let p = dir.join(file);
            let mut b = std::fs::read(&p).unwrap();
            b[*offset as usize] ^= 1 << bit;
            std::fs::write(&p, b).unwrap();
        }
        Damage::Truncate { file, len } => {
            let f = std::fs::OpenOptions::new()
                .write(true)
                .open(dir.join(file))
                .unwrap();
            f.set_len(*len).unwrap();
        }
        Damage::Delete { file } => std::fs::remove_file(dir.join(file)).unwrap(),
        Damage::Garbage { file } => {
            std::fs::write(dir.join(file), b"segment_size: banana\nzzz\x00\x01").unwrap()
        }
    }
}

fn run_case(pristine: &Path, expected: &Dump, work: &Path, n: usize, d: &Damage, t: &mut Tally) {
    let dir = work.join(format!("case{n}"));
    copy_dir(pristine, &dir);
    apply(&dir, d);
    t.cases += 1;

    let before = fingerprint(&dir);
    let check = Store::check(&dir);
    assert_eq!(
        before,
        fingerprint(&dir),
        "{d}: `check` modified the store directory"
    );
    let check_ok = matches!(&check, Ok(r) if r.is_ok());
    if let (Damage::Flip { file, .. }, Ok(r)) = (d, &check)
        && file.starts_with("blobs/")
    {
        // check says where: the blob whose CRC fails
        assert!(
            r.sled_files.iter().any(|n| n.contains(file.as_str())),
            "{d}: check does not name the blob: {r}"
        );
    }

    match Store::open(&dir) {
        Err(e) => {
            assert!(!check_ok, "{d}: check said OK but the open refused: {e}");
            // the message says what to do
            let msg = e.to_string();
            assert!(
                msg.contains("gdgr store") || msg.contains("--state"),
                "{d}: the error gives no way out: {msg}"
            );
            t.detected_by_open += 1;
            if check.as_ref().map_or(true, |r| !r.is_ok()) {
                t.detected_by_check += 1;
            }
        }
        Ok(s) => match dump(&s) {
            Ok(got) => {
                assert!(
                    got == *expected,
                    "{d}: the store opened (check OK: {check_ok}) but does not read back what \
                     was written:\nexpected {expected:#?}\ngot {got:#?}"
                );
                if !check_ok {
                    // check reported damage that the open did not see; only acceptable if the
                    // data is in fact intact (it is, asserted above) and check named something
                    t.detected_by_check += 1;
                }
                t.intact += 1;
            }
            Err(e) => {
                assert!(
                    !check_ok,
                    "{d}: check said OK, the open succeeded, and then a read failed: {e}"
                );
                t.detected_on_read += 1;
            }
        },
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_corruption_is_detected_or_harmless() {
    let root = TempDir::new("matrix");
    let pristine = root.path().to_path_buf();
    let expected = build(&pristine);
    let work = pristine.parent().unwrap().join("cases");

    // the healthy store: check leaves it as it was and says OK
    let before = fingerprint(&pristine);
    let r = Store::check(&pristine).unwrap();
    assert!(r.is_ok() && r.sled_files.is_empty(), "{r}");
    assert_eq!(
        before,
        fingerprint(&pristine),
        "check modified a healthy store"
    );

    let db_len = std::fs::metadata(pristine.join("db")).unwrap().len();
    let mut blobs: Vec<(String, u64)> = std::fs::read_dir(pristine.join("blobs"))
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                format!("blobs/{}", e.file_name().to_string_lossy()),
                e.metadata().unwrap().len(),
            )
        })
        .collect();
    blobs.sort();
    assert!(
        !blobs.is_empty(),
        "the test store should keep its large weights in blob files: {blobs:?}"
    );

    let mut cases = Vec::new();
    // bit flips spread over the whole of db, and densely in its last 2 KiB (the newest records)
    let spread = 64u64;
    for i in 0..spread {
        let offset = (db_len - 1) * i / (spread - 1);
        cases.push(Damage::Flip {
            file: "db".into(),
            offset,
            bit: (i % 8) as u8,
        });
    }
    for i in 0..24u64 {
        let offset = db_len.saturating_sub(2048) + i * 2048 / 24;
        cases.push(Damage::Flip {
            file: "db".into(),
            offset: offset.min(db_len - 1),
            bit: ((i * 3) % 8) as u8,
        });
    }
    for (b, len) in &blobs {
        for offset in [0, 3, 4, 5, 6, len / 3, len / 2, len - 2, len - 1] {
            cases.push(Damage::Flip {
                file: b.clone(),
                offset,
                bit: (offset % 8) as u8,
            });
        }
        for l in [0, 3, 5, len / 2, len - 1] {
            cases.push(Damage::Truncate {
                file: b.clone(),
                len: l,
            });
        }
        cases.push(Damage::Delete { file: b.clone() });
    }
    for l in [
        0,
        1,
        512,
        db_len / 4,
        db_len / 2,
        db_len * 3 / 4,
        db_len - 100,
        db_len - 1,
    ] {
        cases.push(Damage::Truncate {
            file: "db".into(),
            len: l,
        });
    }
    cases.push(Damage::Garbage {
        file: "conf".into(),
    });
    cases.push(Damage::Delete { file: "db".into() });
    cases.push(Damage::Delete {
        file: LEDGER_FILE.into(),
    });

    let mut tally = Tally::default();
    for (n, d) in cases.iter().enumerate() {
        run_case(&pristine, &expected, &work, n, d, &mut tally);
    }
    println!("db {db_len} bytes, blobs {blobs:?}");
    println!("{tally:?}");
    assert_eq!(tally.cases, cases.len());
    assert!(
        tally.detected_by_open > 0,
        "no case was detected: the matrix damages nothing?"
    );
    assert_eq!(
        tally.detected_on_read, 0,
        "damage must be refused at open, not found later on a read"
    );
}
