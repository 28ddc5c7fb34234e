//! Update-throughput benchmark: SAC updates per second on synthetic replay data (no env).

use std::time::Instant;

use gdgr_core::{EnvConfig, Maze};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::LearnerConfig;
use crate::error::Result;
use crate::her::{Batch, HerBuffer, Transition};
use crate::nets::InputScaling;
use crate::sac::Sac;

/// Updates per second of `cfg`'s networks and batch (HER sampling included): the median rate of
/// five chunks of `n / 5` updates after a short warm-up. Uses four_rooms' input scaling and synthetic transitions.
pub fn bench_config(cfg: &LearnerConfig, n: u64) -> Result<f64> {
    crate::tune_allocator();
    let maze = Maze::builtin("four_rooms")?;
    let env = EnvConfig::default();
    let scaling = InputScaling::for_maze(&maze, cfg.relative_goal_input);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut sac = Sac::new(cfg, scaling, &mut rng);
    let mut buf = HerBuffer::new(100_000, 1);
    for _ in 0..100 {
        for _ in 0..200 {
            let mut r = |s: f32| rng.random_range(-s..s);
            buf.push(0, Transition {
                obs: [r(4.0), r(4.0), r(5.0), r(5.0)],
                action: [r(1.0), r(1.0)],
                next_obs: [r(4.0), r(4.0), r(5.0), r(5.0)],
                desired_goal: [r(4.0), r(4.0)],
            });
        }
        buf.end_episode(0);
    }
    let mut batch = Batch::new(cfg.batch_size, scaling.input_dim());
    let p = cfg.relabel_probability();
    let mut step = |sac: &mut Sac, rng: &mut ChaCha8Rng| {
        buf.sample(rng, p, cfg.n_step, cfg.gamma, &env, &scaling, &mut batch);
        sac.update(&batch, rng, false);
    };
    for _ in 0..20 {
        step(&mut sac, &mut rng);
    }
    // Median of 5 chunks: robust to other processes sharing the cores for a moment.
    let chunk = n.div_ceil(5).max(1);
    let mut rates = Vec::new();
    for _ in 0..5 {
        let t0 = Instant::now();
        for _ in 0..chunk {
            step(&mut sac, &mut rng);
        }
        rates.push(chunk as f64 / t0.elapsed().as_secs_f64());
    }
    rates.sort_by(f64::total_cmp);
    let n = 5 * chunk;
    if std::env::var("GDGR_BENCH_PHASES").is_ok() {
        let ms: Vec<String> = sac.phase_secs.iter().map(|s| format!("{:.2}", 1e3 * s / (n + 20) as f64)).collect();
        eprintln!("ms/update by phase (target, critic, actor, alpha, polyak): {}", ms.join(" "));
    }
    Ok(rates[2])
}

/// [`bench_config`] of a named preset (`paper`, `fast`).
pub fn bench_updates(preset: &str, n: u64) -> Result<f64> {
    bench_config(&LearnerConfig::preset(preset)?, n)
}
