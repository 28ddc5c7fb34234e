//! Env steps per second on one core: `cargo run --release -p gdgr-sim --example speed [steps]`.
//!
//! Actions are a cheap deterministic pseudo-random sequence held for 20 steps, so balls roam and
//! hit walls. Rates are per second of this thread's CPU time (from /proc/thread-self/schedstat, so
//! other processes on a busy machine distort them less), and per wall-clock second.

use std::hint::black_box;
use std::time::Instant;

use gdgr_core::{EnvConfig, Maze};
use gdgr_sim::{BatchEnv, Physics, PointMazeEnv};

fn action(k: u64) -> [f32; 2] {
    let h = k.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let a = ((h >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0;
    let b = (((h >> 16) & 0xFF_FFFF) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0;
    [a, b]
}

/// This thread's CPU time in seconds, if the kernel reports it.
fn cpu_time() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    Some(s.split_whitespace().next()?.parse::<f64>().ok()? * 1e-9)
}

struct Clock(Instant, Option<f64>);

impl Clock {
    fn start() -> Self {
        Clock(Instant::now(), cpu_time())
    }

    fn report(&self, what: &str, steps: u64) {
        let wall = self.0.elapsed().as_secs_f64();
        let cpu = match (self.1, cpu_time()) {
            (Some(a), Some(b)) => b - a,
            _ => wall,
        };
        println!(
            "{what:<26} {:>7.0}k env steps/s per core ({:.3} us/step); wall clock {:.0}k/s",
            steps as f64 / cpu / 1e3,
            cpu * 1e6 / steps as f64,
            steps as f64 / wall / 1e3
        );
    }
}

fn main() {
    let maze = Maze::builtin("four_rooms").unwrap();
    let cfg = EnvConfig::default();
    let total: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(2_000_000);

    let mut p = Physics::new(&maze);
    p.set_state([-4.0, 4.0], [0.0, 0.0]).unwrap();
    let t = Clock::start();
    for k in 0..total {
        black_box(p.step(action(k / 20)).unwrap());
    }
    t.report("Physics::step (1 ball)", total);

    let mut env = PointMazeEnv::new(&maze, cfg.clone(), 1).unwrap();
    let t = Clock::start();
    for k in 0..total {
        let r = env.step(action(k / 20)).unwrap();
        if r.terminated || r.truncated {
            env.reset();
        }
        black_box(r);
    }
    t.report("PointMazeEnv::step", total);

    for n in [1usize, 8, 64, 256] {
        let mut batch = BatchEnv::new(&maze, cfg.clone(), n, 7).unwrap();
        let mut actions = vec![[0.0f32; 2]; n];
        let rounds = (total / n as u64).max(1);
        let t = Clock::start();
        for k in 0..rounds {
            for (i, a) in actions.iter_mut().enumerate() {
                *a = action(k / 20 + 1000 * i as u64);
            }
            black_box(batch.step(&actions).unwrap());
        }
        t.report(&format!("BatchEnv::step, N = {n}"), rounds * n as u64);
    }
}
