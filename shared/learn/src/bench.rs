//! Update-throughput benchmark: SAC updates per second on synthetic replay data (no env).

use std::time::Instant;

use gdgr_core::{EnvConfig, Maze};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::LearnerConfig;
use crate::encoder::Encoder;
use crate::error::Result;
use crate::her::{Batch, EnvTransition, HerBuffer};
use crate::sac::Sac;

/// Benchmark figures of one configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BenchReport {
    /// Median over five chunks of wall-clock updates per second.
    pub updates_per_sec: f64,
    /// Updates per second of process CPU time: on a machine shared with other work and with one
    /// backend thread, this is close to the rate of an idle core.
    pub updates_per_cpu_sec: f64,
    /// Milliseconds per update in each phase: TD target, critic step, actor step, alpha, Polyak.
    pub ms_by_phase: [f64; 5],
    /// Backend threads used.
    pub threads: usize,
}

/// CPU seconds (user + system) used by this process so far.
pub fn process_cpu_secs() -> f64 {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: an all-zero rusage is a valid value of the plain C struct, which getrusage
        // fills for RUSAGE_SELF.
        let mut r: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: `r` is a valid, writable rusage.
        if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut r) } == 0 {
            let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
            return t(r.ru_utime) + t(r.ru_stime);
        }
    }
    f64::NAN
}

/// Times `cfg`'s update (HER sampling included) over `n` updates after a short warm-up, on
/// four_rooms' input scaling and synthetic transitions.
pub fn bench_detailed(cfg: &LearnerConfig, n: u64) -> Result<BenchReport> {
    crate::tune_allocator();
    let maze = Maze::builtin("four_rooms")?;
    let env = EnvConfig::default();
    let scaling = Encoder::for_config(cfg, &maze);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut sac = Sac::new(cfg, scaling.clone(), &mut rng);
    let mut buf = HerBuffer::new(100_000, 1);
    for _ in 0..100 {
        for _ in 0..200 {
            let mut r = |s: f32| rng.random_range(-s..s);
            buf.push(
                0,
                EnvTransition {
                    obs: [r(4.0), r(4.0), r(5.0), r(5.0)],
                    action: [r(1.0), r(1.0)],
                    next_obs: [r(4.0), r(4.0), r(5.0), r(5.0)],
                    desired_goal: [r(4.0), r(4.0)],
                },
            );
        }
        buf.end_episode(0);
    }
    let mut batch = Batch::new(cfg.batch_size, scaling.input_dim());
    let p = cfg.relabel_probability();
    let mut step = |sac: &mut Sac, rng: &mut ChaCha8Rng| {
        buf.sample(
            rng,
            p,
            cfg.n_step,
            cfg.gamma,
            &env,
            std::slice::from_ref(&scaling),
            &mut batch,
        );
        sac.update(&batch, rng, false);
    };
    for _ in 0..20 {
        step(&mut sac, &mut rng);
    }
    sac.phase_secs = [0.0; 5];
    // Median of 5 chunks: robust to other processes sharing the cores for a moment.
    let chunk = n.div_ceil(5).max(1);
    let mut rates = Vec::new();
    let cpu0 = process_cpu_secs();
    for _ in 0..5 {
        let t0 = Instant::now();
        for _ in 0..chunk {
            step(&mut sac, &mut rng);
        }
        rates.push(chunk as f64 / t0.elapsed().as_secs_f64());
    }
    let cpu = process_cpu_secs() - cpu0;
    let total = (5 * chunk) as f64;
    Ok(BenchReport {
        updates_per_sec: gdgr_core::stats::median(&rates),
        updates_per_cpu_sec: total / cpu,
        ms_by_phase: sac.phase_secs.map(|s| 1e3 * s / total),
        threads: crate::backend_threads(),
    })
}

/// Median wall-clock updates per second of `cfg` (see [`bench_detailed`]).
pub fn bench_config(cfg: &LearnerConfig, n: u64) -> Result<f64> {
    Ok(bench_detailed(cfg, n)?.updates_per_sec)
}

/// [`bench_config`] of a named preset (`paper`, `fast`).
pub fn bench_updates(preset: &str, n: u64) -> Result<f64> {
    bench_config(&LearnerConfig::preset(preset)?, n)
}
