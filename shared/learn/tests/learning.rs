//! Learning test: on the `empty` map a short run must lift the success rate on random start/goal
//! pairs from near zero to a clear floor. Run: cargo test --release -p gdgr-learn --test learning
//!
//! Floors from measurements (seeds 1-4, 1 thread, fast preset with 64x64 nets): before training
//! the random-init policy succeeded on 1-11% of the episodes; after 3000 updates random goals
//! reached 100% for every seed (3-5 s) and the fixed goal 91-100%. FLOOR 0.7 leaves margin.

use gdgr_core::{EnvConfig, Maze};
use gdgr_learn::{LearnerConfig, Trainer};

const UPDATES: u64 = 3_000;
const FLOOR: f32 = 0.7;
const BEFORE_MAX: f32 = 0.25;

pub fn learning_cfg() -> LearnerConfig {
    LearnerConfig {
        learning_starts: 2_000,
        batch_size: 128,
        actor_hidden: vec![64, 64],
        critic_hidden: vec![64, 64],
        num_envs: 8,
        train_episode_steps: 200,
        eval_every: 0,
        eval_episodes: 100,
        checkpoint_every: 0,
        ..LearnerConfig::fast()
    }
}

#[test]
fn success_rises_on_the_empty_map() {
    let seed: u64 = std::env::var("GDGR_LEARN_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let maze = Maze::builtin("empty").unwrap();
    let mut t = Trainer::new(learning_cfg(), maze, EnvConfig::default(), seed).unwrap();
    let before = t.evaluate().unwrap();
    let t0 = std::time::Instant::now();
    t.run_updates(UPDATES, &mut |_| {}).unwrap();
    let after = t.evaluate().unwrap();
    eprintln!(
        "seed {seed}: success {:.3} -> {:.3} after {UPDATES} updates ({:.1}s), mean steps to goal {:?}",
        before.success_rate,
        after.success_rate,
        t0.elapsed().as_secs_f64(),
        after.mean_steps_to_goal
    );
    assert!(
        before.success_rate <= BEFORE_MAX,
        "untrained policy already succeeds: {before:?}"
    );
    assert!(
        after.success_rate >= FLOOR,
        "success {:.3} below the floor {FLOOR}: {after:?}",
        after.success_rate
    );
}

/// Goal-directed training (the paper's Figure 3 baseline) runs through the same code: one fixed
/// goal, random starts.
#[test]
fn goal_directed_training_on_a_fixed_goal() {
    let seed: u64 = std::env::var("GDGR_LEARN_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let maze = Maze::builtin("empty").unwrap();
    let goal = maze.cell_center(gdgr_core::Cell::new(8, 8));
    let env = EnvConfig {
        goal: gdgr_core::GoalMode::Fixed(goal),
        ..EnvConfig::default()
    };
    let mut t = Trainer::new(learning_cfg(), maze, env, seed).unwrap();
    let before = t.evaluate().unwrap();
    t.run_updates(UPDATES, &mut |_| {}).unwrap();
    let after = t.evaluate().unwrap();
    eprintln!(
        "fixed goal, seed {seed}: success {:.3} -> {:.3}",
        before.success_rate, after.success_rate
    );
    assert!(
        after.success_rate >= FLOOR,
        "fixed-goal success {:.3} below {FLOOR}",
        after.success_rate
    );
    assert!(after.success_rate > before.success_rate);
}
