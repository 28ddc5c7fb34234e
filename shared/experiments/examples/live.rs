//! Development profile of the live recognizer's mean cost per observation, as `gdgr bench load`
//! drives it (a task per feed, 10 random goals, expert traces toward random goals at the
//! simulator's step, no observer model): `cargo run --release -p gdgr-experiments --example live`
//! prints the mean and p50/p99 of `LiveTask::observe` over `LIVE_OBS` observations (default
//! 20,000) spread over `LIVE_TASKS` tasks (default 10). Under `valgrind --tool=callgrind` its
//! instruction count is the figure to compare (repeatable whatever else the machine does).

use gdgr_core::stats::Summary;
use gdgr_live::{LiveTask, Models};
use gdgr_msg::{FeedObservation as Wire, RecognitionTask};
use gdgr_recognize::expert_trace;
use rand::seq::{IndexedRandom, SliceRandom};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;
use std::time::Instant;

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() -> anyhow::Result<()> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let (n_obs, n_tasks) = (env("LIVE_OBS", 20_000), env("LIVE_TASKS", 10));
    let state = std::env::temp_dir().join(format!("gdgr-live-profile-{}", std::process::id()));
    std::fs::create_dir_all(&state)?;
    let models = Models::open(&state, &root.join("policies/four_rooms"))?;
    let maze = models.maze().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let free = maze.free_cells();
    let mut tasks = Vec::new();
    let mut feeds = Vec::new();
    for id in 1..=n_tasks as u64 {
        let mut c = free.clone();
        c.shuffle(&mut rng);
        let g: Vec<[f32; 2]> = c.iter().take(10).map(|c| maze.cell_center(*c)).collect();
        let task = RecognitionTask::new(id, models.domain_hash(), &g, &[0; 10], None, 0, 0)?;
        tasks.push(LiveTask::new(&task, &models)?);
        let mut out = Vec::new();
        let mut step = 0u64;
        while out.len() < n_obs / n_tasks {
            let start = maze.cell_center(*free.choose(&mut rng).unwrap());
            let goal = g[rng.random_range(0..g.len())];
            if start == goal {
                continue;
            }
            let t = expert_trace(&maze, start, goal, 0.1, rng.random(), 1000)?;
            for o in t.observations() {
                out.push(Wire::new(id, step, o.state, o.action, 0)?);
                step += 1;
            }
        }
        out.truncate(n_obs / n_tasks);
        feeds.push(out);
    }
    let mut lat = Vec::with_capacity(n_obs);
    let t0 = Instant::now();
    for k in 0..n_obs / n_tasks {
        for (t, f) in tasks.iter_mut().zip(&feeds) {
            let s = Instant::now();
            std::hint::black_box(t.observe(&f[k])?);
            lat.push(s.elapsed().as_secs_f64() * 1e6);
        }
    }
    let total = t0.elapsed().as_secs_f64() * 1e6;
    let s = Summary::of(&lat);
    println!(
        "LiveTask::observe, {n_tasks} tasks of 10 goals, {} observations: mean {:.2} us (wall {:.2}), p50 {:.1} p99 {:.1} max {:.0}",
        lat.len(),
        lat.iter().sum::<f64>() / lat.len() as f64,
        total / lat.len() as f64,
        s.p50,
        s.p99,
        s.max
    );
    let _ = std::fs::remove_dir_all(&state);
    Ok(())
}
