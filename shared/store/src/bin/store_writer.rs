//! Test helper for gdgr-store's process tests (not a user tool).
//!
//! `store_writer write DIR COUNT WEIGHT_BYTES EXP_MAX`: writes COUNT tasks with
//! `update_information_state`, each with 3 goal evaluations, 1 goal policy of WEIGHT_BYTES weights
//! and 4 experiences (the store keeps at most EXP_MAX experiences), and prints `ack ID` after each
//! call returned (i.e. after the flush). The crash test kills it with SIGKILL.
//!
//! `store_writer hold DIR`: opens the store, prints `ready`, holds it until stdin closes.

use std::io::{BufRead, Write};
use std::process::ExitCode;

use gdgr_core::{EnvConfig, Goal, Maze};
use gdgr_store::*;

/// Number of goal evals / goal policies / experiences each written task carries.
pub const EVALS_PER_TASK: usize = 3;
pub const POLICIES_PER_TASK: usize = 1;
pub const EXPERIENCES_PER_TASK: usize = 4;

/// A goal unique to (task, k): 2 mm apart, so every record has its own key.
fn goal(task: u64, k: u64) -> Goal {
    let n = task * 4 + k;
    Goal([
        -5.0 + (n % 5000) as f32 * 0.002,
        -5.0 + (n / 5000 % 5000) as f32 * 0.002,
    ])
}

fn write(dir: &str, count: u64, weight_bytes: usize, exp_max: u64) -> Result<()> {
    let opts = StoreOptions {
        experience_limits: ExperienceLimits {
            max_count: exp_max,
            max_bytes: 1 << 30,
        },
        ..Default::default()
    };
    let store = Store::open_with(dir, opts)?;
    let domain = DomainRecord::new(
        &Maze::builtin("four_rooms").expect("builtin maze"),
        &EnvConfig::default(),
    );
    if store.domain(domain.id)?.is_none() {
        store.put_domain(&domain)?;
    }
    let d = domain.id;
    let gc_weights: Vec<u8> = (0..4096u32).map(|i| (i * 7) as u8).collect();
    let eval = PolicyEval {
        success_rate: 0.9,
        mean_steps: 120.0,
        episodes: 100,
    };
    let (gc, _) = store.import_gc_policy_if_absent(
        d,
        &gc_weights,
        &serde_json::json!({"source": "store_writer"}),
        Some(eval),
    )?;
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "ready");
    let _ = out.flush();
    for _ in 0..count {
        let id = store.next_task_id()?.0;
        let goals: Vec<Goal> = (0..EVALS_PER_TASK as u64).map(|k| goal(id, k)).collect();
        let mut task = TaskRecord::new(d, Some(gc), goals.clone());
        task.label = format!("writer-{id}");
        task.decisions = goals
            .iter()
            .map(|g| GoalDecision {
                goal: *g,
                kind: DecisionKind::ZeroShot,
                refusal: None,
                success_rate: 0.8,
                episodes: 10,
                mean_steps: 100.0,
                elapsed_s: 0.01,
                note: String::new(),
            })
            .collect();
        task.recognized = Some((id % 3) as u32);
        task.true_goal = Some(0);
        task.posterior = (0..8)
            .map(|s| PosteriorSample {
                step: s * 10,
                probs: vec![0.2, 0.3, 0.5],
            })
            .collect();
        task.timings = TaskTimings {
            ready_s: 0.5,
            inference_s: 0.01,
        };
        let evals: Vec<GoalEval> = goals
            .iter()
            .map(|g| {
                GoalEval::new(
                    d,
                    gc,
                    *g,
                    PolicyEval {
                        success_rate: 0.8,
                        mean_steps: 100.0,
                        episodes: 10,
                    },
                    0.2,
                )
            })
            .collect();
        let policies = vec![GoalPolicy {
            meta: GoalPolicyMeta {
                domain: d,
                parent_gc_version: gc,
                goal: goal(id, 3),
                budget_updates: 2000,
                success_before: 0.3,
                success_after: 0.9,
                eval_episodes: 10,
                mean_steps_after: 90.0,
                train_seconds: 3.0,
                created_at_ms: now_ms(),
                weights_len: 0,
                weights_digest: 0,
                source_task: None,
            },
            weights: (0..weight_bytes).map(|i| (i as u64 ^ id) as u8).collect(),
        }];
        let experiences: Vec<Experience> = (0..EXPERIENCES_PER_TASK)
            .map(|k| Experience {
                domain: d,
                goal: goals[k % goals.len()],
                start: [1.0, 1.0],
                steps: 50,
                success: k % 2 == 0,
                source: ExperienceSource::Adaptation,
                states: vec![0.5; 16],
                source_task: None,
            })
            .collect();
        let got = store.update_information_state(None, task, &evals, &policies, &experiences)?;
        assert_eq!(got.0, id, "single writer: the task gets next_task_id");
        if writeln!(out, "ack {}", got.0)
            .and_then(|_| out.flush())
            .is_err()
        {
            break; // the reader went away
        }
    }
    Ok(())
}

fn hold(dir: &str) -> Result<()> {
    let _store = Store::open(dir)?;
    println!("ready");
    let _ = std::io::stdout().flush();
    for line in std::io::stdin().lock().lines() {
        if line.is_err() {
            break;
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    let arg = |i: usize| args.get(i).map(String::as_str);
    let r = match (arg(1), arg(2)) {
        (Some("write"), Some(dir)) => {
            let n = |i: usize, d: u64| arg(i).and_then(|s| s.parse().ok()).unwrap_or(d);
            write(dir, n(3, u64::MAX), n(4, 1024) as usize, n(5, 1000))
        }
        (Some("hold"), Some(dir)) => hold(dir),
        _ => {
            eprintln!(
                "usage: store_writer write DIR [COUNT WEIGHT_BYTES EXP_MAX] | store_writer hold DIR"
            );
            return ExitCode::from(64);
        }
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("store_writer: {e}");
            ExitCode::from(2)
        }
    }
}
