//! DomainAdaptationPhase on one map with the shipped settings (config/adapt.toml), in process:
//! a temporary store with the shipped four_rooms policy imported, then
//! `gdgr_adapt::domain_adaptation` on the map; prints the decision, every measurement and the
//! wall time, then the same call again (a cache hit).
//!
//! `nice -n 19 cargo run --release -p gdgr-adapt --example adapt_domain -- MAP [CONFIG]`
//! (MAP: a built-in name or a map file; CONFIG: an adapt.toml, default config/adapt.toml).

use gdgr_adapt::{AdaptConfig, Adapter, domain_adaptation};
use gdgr_core::Maze;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let map = args
        .next()
        .unwrap_or_else(|| "config/mazes/two_corridors.txt".into());
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let cfg_path = args
        .next()
        .map_or(root.join("config/adapt.toml"), std::path::PathBuf::from);
    let cfg = AdaptConfig::load(Some(&cfg_path))?;
    let maze = Maze::load(&map)?;
    let tmp = tempfile::tempdir()?;
    let store = gdgr_store::Store::open(tmp.path().join("store"))?;
    let a = Adapter::domain_adaptation(&store, &root.join("policies/four_rooms"), cfg.clone())?;
    let t0 = std::time::Instant::now();
    let mut last = 0;
    let o = domain_adaptation(&store, &maze, &a.env, &cfg, &mut |p| {
        if p.updates >= last + 5000 {
            last = p.updates;
            eprintln!(
                "  {} updates, {:.0} s",
                p.updates,
                t0.elapsed().as_secs_f64()
            );
        }
    })?;
    let d = o.decision.as_ref().expect("a new domain is decided");
    println!(
        "map {} ({}x{}): decision {}, best zero-shot {:.3} ({} episodes), served success {:.3} ({} episodes), {} updates trained in {:.1} s, decided in {:.1} s",
        maze.name(),
        maze.width(),
        maze.height(),
        d.kind,
        d.candidates
            .iter()
            .map(|c| c.eval.success_rate)
            .fold(0.0, f32::max),
        d.candidates.first().map_or(0, |c| c.eval.episodes),
        d.served.success_rate,
        d.served.episodes,
        d.train_updates,
        d.train_seconds,
        d.decided_in_s
    );
    let t1 = std::time::Instant::now();
    let again = domain_adaptation(&store, &maze, &a.env, &cfg, &mut |_| {})?;
    println!(
        "again: cache hit {} in {:.3} ms, {} evaluation episodes",
        again.cache_hit,
        t1.elapsed().as_secs_f64() * 1e3,
        again.eval_episodes
    );
    Ok(())
}
