//! The expert controller reaches any free goal from any free start.

use gdgr_core::{EnvConfig, GoalMode, Maze, StartMode};
use gdgr_sim::PointMazeEnv;
use gdgr_sim::expert::{Expert, ExpertParams};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Runs the expert from `start` to `goal`; returns the steps to success, or None.
fn run(maze: &Maze, start: [f32; 2], goal: [f32; 2], noise: f32, seed: u64) -> Option<u32> {
    let cfg = EnvConfig {
        goal: GoalMode::Fixed(goal),
        start: StartMode::Fixed(start),
        ..EnvConfig::default()
    };
    let mut env = PointMazeEnv::new(maze, cfg, seed).unwrap();
    let mut obs = env.reset();
    let mut expert = Expert::new(
        maze,
        goal,
        ExpertParams {
            noise_std: noise,
            ..Default::default()
        },
        seed,
    )
    .unwrap();
    for step in 1..=1000 {
        let r = env.step(expert.act(obs.observation)).unwrap();
        if r.success {
            return Some(step);
        }
        obs = r.obs;
    }
    None
}

fn random_pairs(maze: &Maze, n: usize, seed: u64) -> Vec<([f32; 2], [f32; 2])> {
    let free = maze.free_cells();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let s = free[rng.random_range(0..free.len())];
            let mut g = free[rng.random_range(0..free.len())];
            while g == s {
                g = free[rng.random_range(0..free.len())];
            }
            (maze.cell_center(s), maze.cell_center(g))
        })
        .collect()
}

#[test]
fn reaches_200_random_pairs_in_four_rooms_without_noise() {
    let maze = Maze::builtin("four_rooms").unwrap();
    let mut steps = Vec::new();
    let mut failures = Vec::new();
    for (i, (s, g)) in random_pairs(&maze, 200, 2026).into_iter().enumerate() {
        match run(&maze, s, g, 0.0, i as u64) {
            Some(n) => steps.push(n),
            None => failures.push((s, g)),
        }
    }
    steps.sort_unstable();
    println!(
        "expert, 200 pairs: {} reached, median {} steps, max {} steps",
        steps.len(),
        steps[steps.len() / 2],
        steps.last().unwrap()
    );
    assert!(
        failures.is_empty(),
        "not reached within 1000 steps: {failures:?}"
    );
}

#[test]
fn reaches_goals_in_every_builtin_map_with_noise() {
    for name in ["obstacles", "empty", "four_rooms"] {
        let maze = Maze::builtin(name).unwrap();
        let pairs = random_pairs(&maze, 40, 7);
        let reached = pairs
            .iter()
            .enumerate()
            .filter(|(i, (s, g))| run(&maze, *s, *g, 0.3, *i as u64).is_some())
            .count();
        println!("{name}: noise 0.3, {reached}/40 reached");
        assert!(
            reached >= 38,
            "{name}: only {reached}/40 reached with noise 0.3"
        );
    }
}

#[test]
fn noise_is_seeded_and_refused_when_invalid() {
    let maze = Maze::builtin("four_rooms").unwrap();
    let g = maze.cell_center(gdgr_core::Cell::new(9, 9));
    let p = ExpertParams {
        noise_std: 0.3,
        ..Default::default()
    };
    let mut a = Expert::new(&maze, g, p, 5).unwrap();
    let mut b = Expert::new(&maze, g, p, 5).unwrap();
    let obs = [-4.0, 4.0, 0.0, 0.0];
    for _ in 0..10 {
        assert_eq!(a.act(obs), b.act(obs));
    }
    let bad = ExpertParams {
        noise_std: f32::NAN,
        ..Default::default()
    };
    assert!(Expert::new(&maze, g, bad, 0).is_err());
    assert!(
        Expert::new(&maze, [0.0, 4.0], ExpertParams::default(), 0)
            .unwrap_err()
            .to_string()
            .contains("wall")
    );
}
