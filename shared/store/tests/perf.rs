//! Figures, not assertions: `cargo test --release -p gdgr-store --test perf -- --ignored --nocapture`.

mod common;

use std::time::{Duration, Instant};

use common::*;
use gdgr_core::Goal;
use gdgr_store::*;
use rand::{Rng, SeedableRng};

fn stats(name: &str, mut d: Vec<Duration>) {
    d.sort();
    let q = |p: f64| d[((d.len() - 1) as f64 * p) as usize];
    println!(
        "{name:<58} n={:<5} median {:>9.1?}  p90 {:>9.1?}  max {:>9.1?}",
        d.len(),
        q(0.5),
        q(0.9),
        d[d.len() - 1]
    );
}

#[test]
#[ignore = "prints performance figures"]
fn perf_figures() {
    let dir = TempDir::new("perf");
    let (s, d, v) = store_with_gc(dir.path());
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let mut rgoal = || Goal([rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0)]);

    // update_information_state + flush: 3 goals, 3 evals, 4 experiences of 50 steps x 4 floats
    let mut t = Vec::new();
    for _ in 0..200 {
        let goals = [rgoal(), rgoal(), rgoal()];
        let evals: Vec<GoalEval> = goals
            .iter()
            .map(|g| GoalEval::new(d, v, *g, eval(0.8), 0.2))
            .collect();
        let exps: Vec<Experience> = (0..4).map(|i| experience(d, goals[i % 3], 200)).collect();
        let task = task(d, v, &goals);
        let t0 = Instant::now();
        s.update_information_state(None, task, &evals, &[], &exps)
            .unwrap();
        t.push(t0.elapsed());
    }
    stats(
        "update_information_state (3 evals, 4 exps of 800 B) + flush",
        t,
    );

    let mut t = Vec::new();
    for _ in 0..200 {
        let goals = [rgoal()];
        let p = goal_policy(d, v, goals[0], vec![7u8; 2048]);
        let t0 = Instant::now();
        s.update_information_state(None, task(d, v, &goals), &[], &[p], &[])
            .unwrap();
        t.push(t0.elapsed());
    }
    stats("update_information_state (1 goal policy, 2 KiB weights)", t);

    let mut t = Vec::new();
    for _ in 0..50 {
        let goals = [rgoal()];
        let p = goal_policy(d, v, goals[0], vec![7u8; 512 * 1024]);
        let t0 = Instant::now();
        s.update_information_state(None, task(d, v, &goals), &[], &[p], &[])
            .unwrap();
        t.push(t0.elapsed());
    }
    stats(
        "update_information_state (1 goal policy, 512 KiB weights)",
        t,
    );

    let mut t = Vec::new();
    for _ in 0..200 {
        let e = GoalEval::new(d, v, rgoal(), eval(0.5), 0.1);
        let t0 = Instant::now();
        s.put_goal_eval(&e).unwrap();
        t.push(t0.elapsed());
    }
    stats("put_goal_eval + flush", t);

    // find_goal_eval with ~5000 cached goals of one GC version
    let v2 = s
        .put_gc_policy(d, &[1], &serde_json::json!({}), None)
        .unwrap();
    let goals: Vec<Goal> = (0..5000).map(|_| rgoal()).collect();
    for chunk in goals.chunks(500) {
        // bulk load through tasks (500 evals each) to keep the set-up fast
        let task = task(d, v2, &chunk[..1]);
        let evals: Vec<GoalEval> = chunk
            .iter()
            .map(|g| GoalEval::new(d, v2, *g, eval(0.5), 0.1))
            .collect();
        s.update_information_state(None, task, &evals, &[], &[])
            .unwrap();
    }
    for (name, tol) in [
        ("find_goal_eval, 5000 goals, tol 0.05 m", 0.05f32),
        ("find_goal_eval, 5000 goals, tol 0.5 m", 0.5),
    ] {
        let mut t = Vec::new();
        let mut hits = 0;
        for i in 0..2000 {
            let q = if i % 2 == 0 {
                goals[i % goals.len()]
            } else {
                rgoal()
            };
            let t0 = Instant::now();
            let r = s.find_goal_eval(d, v2, q, tol).unwrap();
            t.push(t0.elapsed());
            hits += usize::from(r.is_some());
        }
        stats(&format!("{name} ({hits}/2000 hits)"), t);
    }
    let mut t = Vec::new();
    for _ in 0..2000 {
        let q = rgoal();
        let t0 = Instant::now();
        let _ = s.find_goal_eval(d, v + 10, q, 0.1).unwrap();
        t.push(t0.elapsed());
    }
    stats("find_goal_eval, empty GC version (miss)", t);

    let t0 = Instant::now();
    let r = s.verify().unwrap();
    let check = t0.elapsed();
    assert!(r.is_ok(), "{r}");
    let size: u64 = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok()?.metadata().ok())
        .map(|m| m.len())
        .sum();
    println!(
        "check of {} tasks, {} goal evals: {check:.1?}; files {:.1} MiB",
        r.records("tasks"),
        r.records("goal_evals"),
        size as f64 / 1048576.0
    );
    drop(s);
    let t0 = Instant::now();
    let s = Store::open(dir.path()).unwrap();
    println!("reopen: {:.1?}", t0.elapsed());
    let t0 = Instant::now();
    let text = s.inspect().unwrap().to_string();
    println!(
        "inspect: {:.1?} ({} lines)",
        t0.elapsed(),
        text.lines().count()
    );
    let b = TempDir::new("perf-backup");
    let t0 = Instant::now();
    let r = s.backup_to(b.path()).unwrap();
    println!(
        "backup_to by the owner (copy + check of the copy): {:.1?} ({:.1} MiB)",
        t0.elapsed(),
        r.bytes as f64 / 1048576.0
    );
    drop(s);
    let t0 = Instant::now();
    assert!(Store::check(dir.path()).unwrap().is_ok());
    println!(
        "Store::check (private copy + full decode + ledger): {:.1?}",
        t0.elapsed()
    );
}
