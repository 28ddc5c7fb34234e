//! `gdgr bench sim`: environment steps per second, one world and N worlds per core, random
//! actions, beside the MuJoCo PointMaze peer in the same run. Medians; nothing is asserted.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use gdgr_core::stats::median;
use gdgr_core::{EnvConfig, Maze};
use gdgr_sim::{BatchEnv, PointMazeEnv};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use gdgr_service::exit::input;

#[derive(Args, Debug)]
pub struct SimBench {
    #[arg(long, default_value = "four_rooms")]
    pub map: String,
    /// Worlds stepped together per core.
    #[arg(long, default_value_t = 64)]
    pub worlds: usize,
    /// Threads (cores) for the batched figure.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Steps per world in one repetition.
    #[arg(long, default_value_t = 20_000)]
    pub steps: usize,
    /// Repetitions; the median is reported.
    #[arg(long, default_value_t = 5)]
    pub reps: usize,
    /// The MuJoCo timing script, run with python3 in the same invocation for the ratio. Default:
    /// the peer's `../shared/peer/env_speed.py` if present, else ours,
    /// `shared/sim/bench/mujoco_env_speed.py` (needs `pip install mujoco gymnasium-robotics`).
    #[arg(long)]
    pub peer_script: Option<PathBuf>,
}

/// MuJoCo timing scripts, in order of preference.
const PEER_SCRIPTS: [&str; 2] = [
    "../shared/peer/env_speed.py",
    "shared/sim/bench/mujoco_env_speed.py",
];

fn random_actions(n: usize, seed: u64) -> Vec<[f32; 2]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| [rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0)])
        .collect()
}

fn one_world(maze: &Maze, steps: usize, actions: &[[f32; 2]]) -> anyhow::Result<f64> {
    let mut env = PointMazeEnv::new(maze, EnvConfig::default(), 1)?;
    env.reset();
    let t = Instant::now();
    for i in 0..steps {
        let r = env.step(actions[i % actions.len()])?;
        if r.terminated || r.truncated {
            env.reset();
        }
    }
    Ok(steps as f64 / t.elapsed().as_secs_f64())
}

fn batch(
    maze: &Maze,
    worlds: usize,
    steps: usize,
    actions: &[[f32; 2]],
    seed: u64,
) -> anyhow::Result<f64> {
    let mut env = BatchEnv::new(maze, EnvConfig::default(), worlds, seed)?;
    env.reset_all();
    let mut buf = vec![[0.0f32; 2]; worlds];
    let t = Instant::now();
    for s in 0..steps {
        for (w, a) in buf.iter_mut().enumerate() {
            *a = actions[(s * worlds + w) % actions.len()];
        }
        env.step(&buf)?;
    }
    Ok((steps * worlds) as f64 / t.elapsed().as_secs_f64())
}

pub fn run(b: &SimBench) -> anyhow::Result<()> {
    if b.worlds == 0 || b.threads == 0 || b.steps == 0 || b.reps == 0 {
        return Err(input(
            "--worlds, --threads, --steps and --reps must be at least 1",
        ));
    }
    let maze = Maze::load(&b.map).map_err(input)?;
    let actions = random_actions(1 << 16, 7);
    let single = median(
        &(0..b.reps)
            .map(|_| one_world(&maze, b.steps, &actions))
            .collect::<anyhow::Result<Vec<f64>>>()?,
    );
    let per_batch_steps = (b.steps / b.worlds).max(100);
    let batched_1 = median(
        &(0..b.reps)
            .map(|_| batch(&maze, b.worlds, per_batch_steps, &actions, 3))
            .collect::<anyhow::Result<Vec<f64>>>()?,
    );
    let mut threaded = Vec::new();
    for _ in 0..b.reps {
        let t = Instant::now();
        let total: anyhow::Result<Vec<f64>> = std::thread::scope(|s| {
            let hs: Vec<_> = (0..b.threads)
                .map(|i| {
                    let (maze, actions) = (&maze, &actions);
                    s.spawn(move || batch(maze, b.worlds, per_batch_steps, actions, 10 + i as u64))
                })
                .collect();
            hs.into_iter()
                .map(|h| h.join().expect("bench thread panicked"))
                .collect()
        });
        total?;
        threaded.push((b.threads * b.worlds * per_batch_steps) as f64 / t.elapsed().as_secs_f64());
    }
    let threaded = median(&threaded);
    println!(
        "gdgr bench sim: map {}, random actions, median of {} runs",
        maze.name(),
        b.reps
    );
    println!("  one world, one core          {:>12.0} steps/s", single);
    println!(
        "  {:>3} worlds, one core         {:>12.0} steps/s",
        b.worlds, batched_1
    );
    println!(
        "  {:>3} worlds x {} threads       {:>12.0} steps/s ({:.0} per core)",
        b.worlds,
        b.threads,
        threaded,
        threaded / b.threads as f64
    );
    let script = b.peer_script.clone().unwrap_or_else(|| {
        PEER_SCRIPTS
            .iter()
            .map(PathBuf::from)
            .find(|p| p.is_file())
            .unwrap_or_else(|| PathBuf::from(PEER_SCRIPTS[0]))
    });
    match peer_steps_per_sec(&script) {
        Ok(peer) => {
            println!(
                "  MuJoCo PointMaze, one core   {:>12.0} steps/s ({})",
                peer,
                script.display()
            );
            println!("  ratio, one world             {:>12.1}x", single / peer);
            println!("  ratio, batched per core      {:>12.1}x", batched_1 / peer);
        }
        Err(why) => println!("  MuJoCo peer: not measured in this run ({why})"),
    }
    Ok(())
}

/// Runs the peer's timing script and reads the last number printed before "steps/s".
fn peer_steps_per_sec(script: &std::path::Path) -> Result<f64, String> {
    if !script.is_file() {
        return Err(format!("{} not found", script.display()));
    }
    let out = std::process::Command::new("python3")
        .arg(script)
        .output()
        .map_err(|e| format!("running python3 {}: {e}", script.display()))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(format!(
            "{} failed: {}",
            script.display(),
            err.lines().last().unwrap_or("")
        ));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    text.lines()
        .filter(|l| l.contains("steps/s"))
        .filter_map(|l| {
            let head = &l[..l.find("steps/s")?];
            head.split(|c: char| {
                !(c.is_ascii_digit() || c == '.' || c == 'e' || c == '-' || c == '_')
            })
            .rfind(|t| !t.is_empty())?
            .replace('_', "")
            .parse::<f64>()
            .ok()
        })
        .next_back()
        .ok_or_else(|| {
            format!(
                "no \"N steps/s\" line in the output of {}",
                script.display()
            )
        })
}
