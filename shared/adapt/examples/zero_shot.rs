//! The shipped four_rooms GC policy measured zero-shot on every built-in map and
//! config/mazes/two_corridors.txt, as DomainAdaptationPhase measures a candidate
//! (`gdgr_adapt::evaluate_domain`: free-cell goals from random starts, one batched run).
//!
//! `nice -n 19 cargo run --release -p gdgr-adapt --example zero_shot -- [GOALS] [STARTS]`
//! (defaults 50 goals x 4 starts = 200 episodes per map, 1000-step limit).

use gdgr_adapt::{AdaptConfig, evaluate_domain};
use gdgr_core::{EnvConfig, Maze};

fn main() -> anyhow::Result<()> {
    let args: Vec<u32> = std::env::args()
        .skip(1)
        .map(|a| a.parse())
        .collect::<Result<_, _>>()?;
    let cfg = AdaptConfig {
        domain_eval_goals: args.first().copied().unwrap_or(50),
        domain_eval_starts: args.get(1).copied().unwrap_or(4),
        ..AdaptConfig::default()
    };
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let (policy, _) = gdgr_learn::Policy::load(root.join("policies/four_rooms"))?;
    let env = EnvConfig::default();
    println!("| map | size | success | mean steps | episodes |\n|---|---|---|---|---|");
    let mut mazes: Vec<Maze> = gdgr_core::maze::BUILTIN_MAZES
        .iter()
        .map(|(n, _)| Maze::builtin(n))
        .collect::<Result<_, _>>()?;
    mazes.push(Maze::from_file(
        &root.join("config/mazes/two_corridors.txt"),
    )?);
    for m in &mazes {
        let e = evaluate_domain(&policy, m, &env, &cfg, 2026)?;
        println!(
            "| {} | {}x{} | {:.3} | {:.1} | {} |",
            m.name(),
            m.width(),
            m.height(),
            e.success_rate,
            e.mean_steps,
            e.episodes
        );
    }
    Ok(())
}
