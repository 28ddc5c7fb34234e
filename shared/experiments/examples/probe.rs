//! Diagnostic sweep of the `loglik` scorer: recognizer settings for the GC policy on expert
//! traces toward random goal sets (3-8 goals, random starts), full observation and 0.5
//! prefix/subset. Prints accuracy. Run from the repository root:
//! `cargo run --release -p gdgr-experiments --example probe [EXPERT_NOISE]` (default 0.1).
use gdgr_core::{Goal, Maze};
use gdgr_learn::{Policy, PolicyGoalModel};
use gdgr_recognize::trace::{prefix, sorted_random_subset};
use gdgr_recognize::{RecognizerConfig, ValueEvidence, expert_trace, recognize_in_maze};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};

fn main() -> anyhow::Result<()> {
    let (policy, meta) = Policy::load("policies/four_rooms")?;
    let maze = Maze::load("four_rooms")?;
    let model = PolicyGoalModel::new(policy, &meta, maze.clone());
    let noise: f32 = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(0.1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let d = RecognizerConfig::default;
    let cfgs = [
        ("clamp0.5", d()),
        ("clamp2", RecognizerConfig { clamp: 2.0, ..d() }),
        ("clamp8", RecognizerConfig { clamp: 8.0, ..d() }),
        (
            "noclamp",
            RecognizerConfig {
                robust: false,
                ..d()
            },
        ),
        (
            "clamp2 vb3",
            RecognizerConfig {
                clamp: 2.0,
                value_beta: 3.0,
                ..d()
            },
        ),
        (
            "clamp2 vb0.3",
            RecognizerConfig {
                clamp: 2.0,
                value_beta: 0.3,
                ..d()
            },
        ),
        (
            "clamp2 beta0.3",
            RecognizerConfig {
                clamp: 2.0,
                beta: 0.3,
                ..d()
            },
        ),
        (
            "clamp2 unexpl",
            RecognizerConfig {
                clamp: 2.0,
                value_evidence: ValueEvidence::Unexplained,
                ..d()
            },
        ),
    ];
    let mut correct = vec![[0usize; 3]; cfgs.len()];
    let n = 60;
    let free = maze.free_cells();
    for _ in 0..n {
        let k = rng.random_range(3..=8);
        let mut cells = free.clone();
        cells.shuffle(&mut rng);
        let goals: Vec<Goal> = cells[1..=k]
            .iter()
            .map(|c| Goal(maze.cell_center(*c)))
            .collect();
        let truth = rng.random_range(0..k);
        let tr = expert_trace(
            &maze,
            maze.cell_center(cells[0]),
            goals[truth].0,
            noise,
            rng.random(),
            1000,
        )?;
        let all = tr.observations();
        let views = [
            all.clone(),
            prefix(&all, 0.5)?,
            sorted_random_subset(&all, 0.5, &mut rng)?,
        ];
        for (k, (_, cfg)) in cfgs.iter().enumerate() {
            for (v, obs) in views.iter().enumerate() {
                let r = recognize_in_maze(&maze, &model, &goals, obs, cfg, Some(truth))?;
                correct[k][v] += (r.correct == Some(true)) as usize;
            }
        }
    }
    for (k, (name, _)) in cfgs.iter().enumerate() {
        println!(
            "{name:<16} full {:.3} prefix0.5 {:.3} subset0.5 {:.3}",
            correct[k][0] as f64 / n as f64,
            correct[k][1] as f64 / n as f64,
            correct[k][2] as f64 / n as f64
        );
    }
    Ok(())
}
