//! `gdgr bench adapt`: time to ready a task of 10 goals (all fresh zero-shot evaluations, all
//! cache hits) and one fine-tune of a weak checkpoint's poorly handled goal (budget and time).
//! Medians over repetitions in temporary stores; nothing is asserted.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use gdgr_adapt::{AdaptConfig, Adapter, TaskOptions};
use gdgr_core::stats::median;
use gdgr_core::{DecisionKind, Goal};
use gdgr_service::exit::input;
use gdgr_store::Store;

#[derive(Args, Debug)]
pub struct AdaptBench {
    /// Repetitions; medians are reported.
    #[arg(long, default_value_t = 5)]
    pub reps: usize,
    /// GC policy folder.
    #[arg(long, default_value = gdgr_learn::SHIPPED_POLICY_DIR)]
    pub policy: PathBuf,
    /// Early checkpoint with a goal it handles poorly, for the fine-tune figure.
    #[arg(long, default_value = "runs/four_rooms_fast/export_u45000")]
    pub weak_policy: PathBuf,
    /// The weak policy's poorly handled goal, "x,y".
    #[arg(long, default_value = "1,-1")]
    pub weak_goal: String,
}

pub fn run(b: &AdaptBench) -> anyhow::Result<()> {
    let reps = b.reps.max(1);
    let cfg = AdaptConfig::default();
    let tmp =
        |n: &str| std::env::temp_dir().join(format!("gdgr-bench-adapt-{n}-{}", std::process::id()));
    let (mut fresh, mut hits) = (Vec::new(), Vec::new());
    for r in 0..reps {
        let d = tmp(&format!("z{r}"));
        let _ = std::fs::remove_dir_all(&d);
        let store = Store::open(&d)?;
        let mut a = Adapter::domain_adaptation(&store, &b.policy, cfg.clone())?;
        // 10 distinct goals: free cells spread over the map
        let cells = a.maze.free_cells();
        let goals: Vec<Goal> = (0..10)
            .map(|i| {
                Goal(
                    a.maze
                        .cell_center(cells[(i * cells.len() / 10 + r) % cells.len()]),
                )
            })
            .collect();
        let t = Instant::now();
        let res = a.goals_adaptation(&store, &goals, TaskOptions::default(), &mut |_, _| {})?;
        fresh.push(t.elapsed().as_secs_f64());
        let zs = res
            .goals
            .iter()
            .filter(|g| g.kind == DecisionKind::ZeroShot)
            .count();
        let t = Instant::now();
        let res2 = a.goals_adaptation(&store, &goals, TaskOptions::default(), &mut |_, _| {})?;
        hits.push(t.elapsed().as_secs_f64());
        let ch = res2
            .goals
            .iter()
            .filter(|g| g.kind == DecisionKind::CacheHit)
            .count();
        eprintln!(
            "rep {r}: zero-shot {zs}/10 in {:.1} ms, cache hits {ch}/10 in {:.2} ms",
            fresh[r] * 1e3,
            hits[r] * 1e3
        );
        drop(store);
        let _ = std::fs::remove_dir_all(&d);
    }
    println!(
        "10 goals, all fresh evaluations (K={} each, one batched run): median {:.1} ms over {reps} (target <= 200 ms)",
        cfg.eval_episodes,
        median(&fresh) * 1e3
    );
    println!(
        "10 goals, all cache hits: median {:.3} ms over {reps}",
        median(&hits) * 1e3
    );
    // one fine-tune
    let goal = gdgr_core::parse_points(&b.weak_goal).map_err(input)?;
    let d = tmp("ft");
    let _ = std::fs::remove_dir_all(&d);
    let store = Store::open(&d)?;
    let mut a = Adapter::domain_adaptation(&store, &b.weak_policy, cfg.clone())?;
    let t = Instant::now();
    let res = a.goals_adaptation(&store, &goal, TaskOptions::default(), &mut |_, _| {})?;
    let g = &res.goals[0];
    println!(
        "one goal {} of {}: {} in {:.2} s (budget {} updates), success {:.2} -> {:.2}",
        g.goal,
        b.weak_policy.display(),
        g.kind,
        t.elapsed().as_secs_f64(),
        g.fine_tune_updates,
        g.success_before.unwrap_or(g.success_rate),
        g.success_rate
    );
    drop(store);
    let _ = std::fs::remove_dir_all(&d);
    Ok(())
}
