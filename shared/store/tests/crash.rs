//! Crash consistency with real processes: a writer process (src/bin/store_writer.rs) writes tasks
//! with update_information_state and prints each acknowledged id; the test kills it with SIGKILL
//! at random points, reopens the store and checks that every acknowledged task is there and
//! complete, and that no task is half written.

mod common;

use std::collections::BTreeSet;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::TempDir;
use gdgr_store::*;
use rand::{Rng, SeedableRng};

const EVALS: usize = 3;
const POLICIES: usize = 1;
const EXPERIENCES: u32 = 4;
const EXP_MAX: u64 = 50;

/// Runs the writer, SIGKILLs it `delay` after its start (`after_ready`: after it printed `ready`,
/// i.e. once the store is open), returns the ids it acknowledged.
fn run_and_kill(
    dir: &std::path::Path,
    delay: Duration,
    after_ready: bool,
    weight_bytes: usize,
) -> Vec<u64> {
    let mut child = Command::new(env!("CARGO_BIN_EXE_store_writer"))
        .args([
            "write",
            &dir.display().to_string(),
            &u64::MAX.to_string(),
            &weight_bytes.to_string(),
            &EXP_MAX.to_string(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn store_writer");
    let stdout = child.stdout.take().unwrap();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let reader = std::thread::spawn(move || {
        let mut acks = Vec::new();
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            if line == "ready" {
                let _ = ready_tx.send(());
            } else if let Some(id) = line.strip_prefix("ack ") {
                acks.push(id.parse::<u64>().unwrap());
            }
        }
        acks
    });
    if after_ready {
        ready_rx
            .recv_timeout(Duration::from_secs(60))
            .expect("the writer opens the store");
    }
    std::thread::sleep(delay);
    child.kill().expect("SIGKILL the writer"); // SIGKILL on Unix
    let status = child.wait().unwrap();
    assert!(
        !status.success(),
        "the writer must have been killed, not finished: {status:?}"
    );
    reader.join().unwrap()
}

/// The whole-store invariants after a crash.
fn verify(dir: &std::path::Path, acked: &BTreeSet<u64>, max_unacked: usize) -> usize {
    let s = Store::open_with(
        dir,
        StoreOptions {
            experience_limits: ExperienceLimits {
                max_count: EXP_MAX,
                max_bytes: 1 << 30,
            },
            ..Default::default()
        },
    )
    .expect("the store always opens after a crash");
    let report = s.verify().unwrap();
    assert!(report.is_ok(), "check after a crash:\n{report}");
    let next = s.next_task_id().unwrap().0;
    let tasks = s.tasks(0..u64::MAX).unwrap();
    // ids are contiguous from 1 and end just before next_task_id
    assert_eq!(
        tasks.iter().map(|(i, _)| i.0).collect::<Vec<_>>(),
        (1..next).collect::<Vec<_>>()
    );
    let present: BTreeSet<u64> = tasks.iter().map(|(i, _)| i.0).collect();
    for id in acked {
        assert!(
            present.contains(id),
            "acknowledged task {id} is missing (next id {next})"
        );
    }
    // at most the task in flight at each kill may be there without an ack
    let unacked = present.difference(acked).count();
    assert!(
        unacked <= max_unacked,
        "{unacked} tasks without an ack after {max_unacked} kills"
    );
    let head = s.experience_stats().unwrap().head;
    // A kill during start-up can come before the writer registered its domain or its GC
    // version: then nothing else may be there either.
    let domain = s.domains().unwrap().first().map(|d| d.id);
    let gc = domain.and_then(|d| s.latest_gc(d).unwrap().map(|g| g.version));
    let (Some(d), Some(gc)) = (domain, gc) else {
        assert!(
            tasks.is_empty(),
            "{} tasks without a domain or GC version",
            tasks.len()
        );
        assert!(
            s.experiences(0, usize::MAX).unwrap().is_empty(),
            "experiences without a domain or GC version"
        );
        return 0;
    };
    for (id, t) in &tasks {
        assert_eq!(t.label, format!("writer-{id}"));
        assert_eq!(t.products.goal_evals.len(), EVALS, "task {id}");
        assert_eq!(t.products.goal_policies.len(), POLICIES, "task {id}");
        assert_eq!(t.products.experiences, EXPERIENCES, "task {id}");
        for r in &t.products.goal_evals {
            let g = gdgr_core::Goal([r.goal_mm[0] as f32 / 1000.0, r.goal_mm[1] as f32 / 1000.0]);
            let e = s
                .find_goal_eval(d, r.gc_version, g, 0.0005)
                .unwrap()
                .unwrap_or_else(|| panic!("task {id}: eval missing"));
            assert_eq!(e.record.source_task, Some(*id));
        }
        for r in &t.products.goal_policies {
            let g = gdgr_core::Goal([r.goal_mm[0] as f32 / 1000.0, r.goal_mm[1] as f32 / 1000.0]);
            let p = s
                .find_goal_policy(d, r.gc_version, g, 0.0005)
                .unwrap()
                .unwrap_or_else(|| panic!("task {id}: policy missing"));
            assert_eq!(p.record.source_task, Some(*id));
            let w = s.goal_policy_weights(&p.record).unwrap().unwrap();
            assert_eq!(w.len() as u64, p.record.weights_len);
        }
        let first = t.products.first_experience;
        let kept = s.experiences(first, EXPERIENCES as usize).unwrap();
        for seq in first..first + u64::from(EXPERIENCES) {
            if seq >= head {
                let x = kept
                    .iter()
                    .find(|(q, _)| *q == seq)
                    .unwrap_or_else(|| panic!("task {id}: experience #{seq} missing"));
                assert_eq!(x.1.source_task, Some(*id));
            }
        }
    }
    // no companion record without its task
    for e in s.goal_evals(d, gc).unwrap() {
        let t = e.source_task.expect("every eval comes from a task here");
        assert!(
            present.contains(&t.0),
            "goal eval of task {t} without the task"
        );
    }
    for p in s.goal_policies(d, gc).unwrap() {
        assert!(
            present.contains(&p.source_task.unwrap().0),
            "goal policy without its task"
        );
    }
    for (_, x) in s.experiences(0, usize::MAX).unwrap() {
        assert!(
            present.contains(&x.source_task.unwrap().0),
            "experience without its task"
        );
    }
    tasks.len()
}

#[test]
fn sigkill_never_loses_an_acknowledged_task_nor_leaves_half_a_task() {
    let dir = TempDir::new("crash");
    let seed = std::env::var("GDGR_CRASH_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos() as u64
        });
    println!("crash test seed {seed} (GDGR_CRASH_SEED to replay)");
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let rounds = 12;
    let mut acked = BTreeSet::new();
    let started = Instant::now();
    for round in 0..rounds {
        // some rounds kill during start-up (creating / opening the store), most while writing
        let during_startup = round < 2 || rng.random_bool(0.15);
        let delay = if during_startup {
            rng.random_range(0..60)
        } else {
            rng.random_range(1..400)
        };
        // some rounds write ~0.5 MB goal policies (sled blobs), others small ones
        let weight_bytes = if round % 3 == 2 {
            500_000
        } else {
            rng.random_range(16..4096)
        };
        let ids = run_and_kill(
            dir.path(),
            Duration::from_millis(delay),
            !during_startup,
            weight_bytes,
        );
        for w in ids.windows(2) {
            assert!(w[1] == w[0] + 1, "acks are consecutive: {ids:?}");
        }
        if let (Some(first), Some(last)) = (ids.first(), acked.last()) {
            assert!(*first > *last, "ids keep growing across crashes");
        }
        acked.extend(ids.iter().copied());
        let n = verify(dir.path(), &acked, round + 1);
        println!(
            "round {round}: killed {delay} ms after {} ({weight_bytes} B weights): {} acked, {n} tasks in the store",
            if during_startup { "spawn" } else { "ready" },
            ids.len()
        );
    }
    assert!(
        acked.len() > 50,
        "the writer acknowledged only {} tasks in {rounds} rounds",
        acked.len()
    );
    println!(
        "{} acknowledged tasks over {rounds} kills in {:.1?}",
        acked.len(),
        started.elapsed()
    );
}
