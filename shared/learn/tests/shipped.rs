//! The shipped four-rooms policy: its success rate, and recognition with it as the model.

use gdgr_core::{EnvConfig, Goal, GoalMode, Maze};
use gdgr_learn::{Policy, PolicyGoalModel, evaluate};
use gdgr_recognize::{RecognizerConfig, expert_trace, gr_libs_tasks, prefix, recognize_in_maze};

const SHIPPED: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../policies/four_rooms");

fn shipped() -> (Policy, gdgr_learn::PolicyMeta, Maze) {
    let (policy, meta) = Policy::load(SHIPPED).expect("the shipped policy loads");
    let maze = Maze::builtin("four_rooms").unwrap();
    let env = EnvConfig {
        goal: GoalMode::Random,
        ..meta.env.clone()
    };
    meta.check_matches(&maze, &env)
        .expect("the shipped policy is for four_rooms under these dynamics");
    (policy, meta, maze)
}

#[test]
fn shipped_policy_reaches_90_percent_of_200_random_pairs() {
    let (policy, meta, maze) = shipped();
    let env = EnvConfig {
        goal: GoalMode::Random,
        ..meta.env.clone()
    };
    assert_eq!(env.max_episode_steps, 1000);
    for seed in [12345, 999] {
        let r = evaluate(&policy, &maze, &env, 200, seed).unwrap();
        println!(
            "shipped policy, 200 random pairs, seed {seed}: success {:.3}",
            r.success_rate
        );
        assert_eq!(r.episodes, 200);
        assert!(
            r.success_rate >= 0.9,
            "seed {seed}: success {} < 0.9",
            r.success_rate
        );
    }
}

/// Expert traces (noise 0.1) of the gr_libs tasks L1..L5, recognized with the GC policy
/// conditioned on each candidate: the observed agent is not our policy (model mismatch).
#[test]
fn recognition_with_the_policy_on_expert_traces_of_the_gr_libs_tasks() {
    let (policy, meta, maze) = shipped();
    let model = PolicyGoalModel::new(policy, &meta, maze.clone());
    let cfg = RecognizerConfig::default();
    let (mut full, mut half, mut n) = (0, 0, 0);
    for task in gr_libs_tasks("four_rooms").unwrap() {
        let goals: Vec<Goal> = task
            .goals
            .iter()
            .map(|c| Goal(maze.cell_center(*c)))
            .collect();
        let start = maze.cell_center(task.start);
        for (truth, g) in goals.iter().enumerate() {
            for seed in 0..2u64 {
                let trace =
                    expert_trace(&maze, start, g.0, 0.1, seed * 31 + truth as u64, 1000).unwrap();
                let obs = trace.observations();
                let r = recognize_in_maze(&maze, &model, &goals, &obs, &cfg, Some(truth)).unwrap();
                full += usize::from(r.argmax == truth);
                let p = prefix(&obs, 0.5).unwrap();
                let r = recognize_in_maze(&maze, &model, &goals, &p, &cfg, Some(truth)).unwrap();
                half += usize::from(r.argmax == truth);
                n += 1;
            }
        }
    }
    let (full, half) = (full as f64 / n as f64, half as f64 / n as f64);
    println!(
        "policy model on expert traces, L1..L5 ({n} traces): full {full:.3}, prefix 0.5 {half:.3}"
    );
    assert!(full >= 0.9, "full-trace accuracy {full} < 0.9");
}
