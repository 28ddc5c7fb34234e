//! Development profile of the deployed recognizer's per-observation cost, by part: `cargo run
//! --release -p gdgr-experiments --example lat` times `Recognizer::observe_with` (10 goals, the
//! shipped GC policy, 30 pd-expert traces) with each evidence stream switched off in turn. The
//! benchmark of record is `gdgr bench recognize`.

use gdgr_learn::{Policy, PolicyGoalModel};
use gdgr_recognize::{GoalModel, Recognizer, RecognizerConfig};
use std::path::PathBuf;
fn main() -> anyhow::Result<()> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let maze = gdgr_core::Maze::builtin("four_rooms")?;
    let (policy, meta) = Policy::load(root.join("policies/four_rooms"))?;
    let gc = PolicyGoalModel::new(policy, &meta, maze.clone());
    let set = gdgr_zoo::read_set(&root.join("tests/data/zoo"), "four_rooms", "pd-expert")?;
    let goals: Vec<gdgr_core::Goal> = [
        [-4., 4.],
        [4., 4.],
        [-4., -4.],
        [4., -4.],
        [0., 3.],
        [3., 0.],
        [-3., 0.],
        [0., -3.],
        [2., 2.],
        [-2., -2.],
    ]
    .iter()
    .map(|g| gdgr_core::Goal([g[0], g[1]]))
    .collect();
    let models: Vec<&dyn GoalModel> = vec![&gc];
    let variants: Vec<(&str, Box<dyn Fn(&mut RecognizerConfig)>)> = vec![
        ("default", Box::new(|_c| {})),
        ("no subgoal", Box::new(|c| c.marginal.subgoal_prior = 0.0)),
        ("no actions", Box::new(|c| c.marginal.actions = false)),
        (
            "any route only",
            Box::new(|c| c.marginal.routes = vec![gdgr_recognize::marginal::Route::AnyAngle]),
        ),
        (
            "1 scale",
            Box::new(|c| c.marginal.action_scales = vec![1.0]),
        ),
    ];
    {
        let g2: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
        let mut out = vec![0.0f32; 40];
        let mut ts = Vec::new();
        for i in 0..3000 {
            let s = std::time::Instant::now();
            gc.action_log_likelihood_scaled(
                [0.1 * (i % 7) as f32, 1.0, 0.5, -0.5],
                [0.3, -0.2],
                &g2,
                &[1.0, 2.0, 4.0, 8.0],
                &mut out,
            )?;
            ts.push(s.elapsed().as_secs_f64() * 1e6);
        }
        ts.sort_by(|a, b| a.total_cmp(b));
        println!(
            "policy forward + 4 scales, 10 goals: p50 {:.1} p99 {:.1}",
            ts[1500], ts[2970]
        );
        let mut ts = Vec::new();
        for i in 0..3000 {
            let obs = [0.1 * (i % 7) as f32, 1.0, 0.5, -0.5];
            let s = std::time::Instant::now();
            std::hint::black_box(gc.policy().forward(&[obs], &g2));
            ts.push(s.elapsed().as_secs_f64() * 1e6);
        }
        ts.sort_by(|a, b| a.total_cmp(b));
        println!(
            "actor forward alone, 10 goals: p50 {:.1} p99 {:.1}",
            ts[1500], ts[2970]
        );
    }
    for (name, f) in variants {
        let mut cfg = RecognizerConfig::for_observed_agents();
        f(&mut cfg);
        let mut ts = Vec::new();
        for t in set.traces.iter().take(30) {
            let mut r = Recognizer::for_maze(&maze, &goals, cfg.clone())?;
            for o in t.observations(true, true) {
                let s = std::time::Instant::now();
                r.observe_with(&models, o)?;
                ts.push(s.elapsed().as_secs_f64() * 1e6);
            }
        }
        ts.sort_by(|a, b| a.total_cmp(b));
        let q = |p: f64| ts[((ts.len() as f64 * p) as usize).min(ts.len() - 1)];
        println!(
            "{name:16} n {} p50 {:.1} p90 {:.1} p99 {:.1} max {:.1}",
            ts.len(),
            q(0.5),
            q(0.9),
            q(0.99),
            ts[ts.len() - 1]
        );
    }
    Ok(())
}
