//! Helpers shared by the store's integration tests.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use gdgr_core::{EnvConfig, Goal, Maze};
use gdgr_store::*;

/// A path that does not exist yet (the store creates it) inside a fresh directory under the
/// system temp dir; the whole directory is removed on drop, also when the test fails.
pub struct TempDir {
    path: PathBuf,
    _guard: tempfile::TempDir,
}

impl TempDir {
    pub fn new(tag: &str) -> Self {
        let guard = tempfile::Builder::new()
            .prefix(&format!("gdgr-store-{tag}-"))
            .tempdir()
            .unwrap();
        TempDir {
            path: guard.path().join("store"),
            _guard: guard,
        }
    }
    pub fn path(&self) -> &Path {
        &self.path
    }
}

pub fn four_rooms() -> DomainRecord {
    DomainRecord::new(&Maze::builtin("four_rooms").unwrap(), &EnvConfig::default())
}

pub fn eval(s: f32) -> PolicyEval {
    PolicyEval {
        success_rate: s,
        mean_steps: 150.0,
        episodes: 20,
    }
}

/// A store with the four-rooms domain and one GC policy (v1).
pub fn store_with_gc(dir: &Path) -> (Store, DomainId, u32) {
    let s = Store::open(dir).unwrap();
    let d = s.put_domain(&four_rooms()).unwrap();
    let v = s
        .put_gc_policy(
            d,
            &[1, 2, 3, 4],
            &serde_json::json!({"updates": 1000}),
            Some(eval(0.95)),
        )
        .unwrap();
    (s, d, v)
}

pub fn goal_policy(d: DomainId, gc: u32, g: Goal, weights: Vec<u8>) -> GoalPolicy {
    GoalPolicy {
        meta: GoalPolicyMeta {
            domain: d,
            parent_gc_version: gc,
            goal: g,
            budget_updates: 5000,
            success_before: 0.2,
            success_after: 0.9,
            eval_episodes: 20,
            mean_steps_after: 80.0,
            train_seconds: 12.5,
            created_at_ms: now_ms(),
            weights_len: 0,
            weights_digest: 0,
            source_task: None,
        },
        weights,
    }
}

pub fn experience(d: DomainId, g: Goal, states: usize) -> Experience {
    Experience {
        domain: d,
        goal: g,
        start: [1.0, -1.0],
        steps: 42,
        success: true,
        source: ExperienceSource::FineTuning,
        states: (0..states).map(|i| i as f32).collect(),
        source_task: None,
    }
}

pub fn task(d: DomainId, gc: u32, goals: &[Goal]) -> TaskRecord {
    let mut t = TaskRecord::new(d, Some(gc), goals.to_vec());
    t.decisions = goals
        .iter()
        .enumerate()
        .map(|(i, g)| GoalDecision {
            goal: *g,
            kind: [
                DecisionKind::CacheHit,
                DecisionKind::ZeroShot,
                DecisionKind::FineTuned,
                DecisionKind::Refused,
            ][i % 4],
            refusal: (i % 4 == 3).then_some(RefusalReason::InWall),
            success_rate: 0.75,
            episodes: 12,
            mean_steps: 99.5,
            elapsed_s: 0.25,
            note: format!("goal {i}"),
        })
        .collect();
    t.recognized = Some(0);
    t.true_goal = Some(0);
    t.observed_steps = 40;
    let n = goals.len();
    t.posterior = (0..5)
        .map(|s| PosteriorSample {
            step: s * 8,
            probs: vec![1.0 / n as f32; n],
        })
        .collect();
    t.timings = TaskTimings {
        ready_s: 1.5,
        inference_s: 0.02,
    };
    t.label = "test".into();
    t
}

/// Copies a directory tree (a store, to damage or compare a copy).
pub fn copy_dir(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).unwrap();
    for e in std::fs::read_dir(src).unwrap() {
        let e = e.unwrap().path();
        let to = dst.join(e.file_name().unwrap());
        if e.is_dir() {
            copy_dir(&e, &to);
        } else {
            std::fs::copy(&e, &to).unwrap();
        }
    }
}

/// A `store_writer hold` process that owns the store at `dir` until its stdin closes (drop
/// `child.stdin`), started and ready.
pub fn hold_in_another_process(dir: &Path) -> Child {
    let mut child = Command::new(env!("CARGO_BIN_EXE_store_writer"))
        .arg("hold")
        .arg(dir)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert_eq!(line.trim(), "ready");
    child
}
