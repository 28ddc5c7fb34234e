//! The observer-model learning curve for development:
//! `cargo run --release -p gdgr-experiments --example learn -- <map> <style> [n_learn n_test]`.

use std::path::PathBuf;

use gdgr_experiments::zoo_eval::{LearnSpec, learning_curve};
use gdgr_learn::{Policy, PolicyGoalModel};
use gdgr_recognize::RecognizerConfig;

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let (policy, meta) = Policy::load(root.join("policies/four_rooms"))?;
    let maze = gdgr_core::Maze::builtin("four_rooms")?;
    let gc = PolicyGoalModel::new(policy, &meta, maze);
    let n_learn = a.get(2).map_or(Ok(30), |s| s.parse())?;
    let n_test = a.get(3).map_or(Ok(30), |s| s.parse())?;
    let use_policy = a[0] == "four_rooms";
    let t = std::time::Instant::now();
    let c = learning_curve(&LearnSpec {
        dir: std::env::var("ZOO_DIR")
            .map(PathBuf::from)
            .unwrap_or(root.join("tests/data/zoo")),
        map: a[0].clone(),
        style: a[1].clone(),
        n_learn,
        n_test,
        checkpoints: vec![0, 5, 10, 20, 30],
        levels: vec![0.3, 0.5, 0.7, 1.0],
        config: RecognizerConfig::for_observed_agents(),
        policy: use_policy.then_some(&gc as &dyn gdgr_recognize::GoalModel),
        seed: 1,
    })?;
    for p in c {
        println!(
            "{:>3} traces {:>3} demos w {:?} obs {} acc {:.3} ll {:.3} ece {:.3} T {:?} gates {} {} detour prior {:?}",
            p.learned_traces,
            p.demonstrations,
            p.observer_weight,
            p.level,
            p.accuracy,
            p.log_loss,
            p.ece,
            p.temperature,
            p.observer_open,
            p.heading_open,
            p.detour_prior
        );
    }
    eprintln!("{:.1} s", t.elapsed().as_secs_f64());
    Ok(())
}
