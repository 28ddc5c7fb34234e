//! `gdgr bench train`: SAC+HER gradient updates per second at the paper's sizes, ours against
//! stable-baselines3 in the same run (alternating repetitions), with FLOP efficiency.

use std::path::PathBuf;
use std::process::Command;

use anyhow::Context;
use clap::Args;
use gdgr_core::stats::median;
use gdgr_learn::{LearnerConfig, bench_detailed};

use gdgr_service::exit::input;

/// The peer's timing script, relative to the repository root.
const PEER_SCRIPT: &str = "shared/learn/bench/sb3_sac_her_speed.py";
/// Floating-point work of one update at the paper's sizes (forward and backward of the actor and
/// both critics and the target pass, batch 256, 256x256 hidden layers).
const MFLOP_PER_UPDATE: f64 = 560.0;
/// FP32 peak of one core of the reference machine (AVX-512, two FMA units).
const CORE_PEAK_GFLOPS: f64 = 166.0;

#[derive(Args, Debug)]
pub struct TrainBench {
    /// Hyperparameter preset whose sizes are timed.
    #[arg(long, default_value = "paper")]
    pub preset: String,
    /// Updates per repetition (ours; the peer times 5 chunks of 200).
    #[arg(long, default_value_t = 500)]
    pub updates: u64,
    /// Repetitions of each side, alternating; medians are reported.
    #[arg(long, default_value_t = 3)]
    pub reps: usize,
    /// Python with stable-baselines3 installed (see the script's header for the set-up); the
    /// peer is skipped when it is absent. Default: $GDGR_SB3_PYTHON, else
    /// /tmp/sb3venv/env/bin/python if present.
    #[arg(long, value_name = "PYTHON")]
    pub peer_python: Option<PathBuf>,
    /// Torch threads of the peer (match ours: our backend uses RAYON_NUM_THREADS, default all
    /// cores).
    #[arg(long, default_value_t = 1)]
    pub peer_threads: u32,
}

fn peer_python(a: &TrainBench) -> Option<PathBuf> {
    a.peer_python
        .clone()
        .or_else(|| std::env::var_os("GDGR_SB3_PYTHON").map(PathBuf::from))
        .or_else(|| {
            let p = PathBuf::from("/tmp/sb3venv/env/bin/python");
            p.is_file().then_some(p)
        })
}

fn run_peer(python: &PathBuf, threads: u32) -> anyhow::Result<(f64, f64)> {
    let out = Command::new(python)
        .arg(PEER_SCRIPT)
        .args(["--json", "--threads", &threads.to_string()])
        .output()
        .with_context(|| format!("running {} {PEER_SCRIPT}", python.display()))?;
    anyhow::ensure!(
        out.status.success(),
        "{PEER_SCRIPT} failed ({}): {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
            .lines()
            .last()
            .unwrap_or("")
    );
    let v: serde_json::Value = serde_json::from_slice(
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .last()
            .unwrap_or("")
            .as_bytes(),
    )
    .context("reading the peer's JSON line")?;
    let get = |k: &str| {
        v[k].as_f64()
            .with_context(|| format!("the peer's JSON has no number {k:?}"))
    };
    Ok((get("updates_per_sec")?, get("updates_per_cpu_sec")?))
}

pub fn run(a: &TrainBench) -> anyhow::Result<()> {
    if a.reps == 0 || a.updates < 50 {
        return Err(input("--reps must be at least 1 and --updates at least 50"));
    }
    let cfg = LearnerConfig::preset(&a.preset).map_err(input)?;
    let peer = peer_python(a).filter(|_| std::path::Path::new(PEER_SCRIPT).is_file());
    if peer.is_none() {
        eprintln!(
            "peer skipped: no Python with stable-baselines3 (give --peer-python or GDGR_SB3_PYTHON; set-up in {PEER_SCRIPT})"
        );
    }
    let (mut ours, mut ours_cpu, mut theirs, mut theirs_cpu) = (vec![], vec![], vec![], vec![]);
    let mut threads = 0;
    for rep in 0..a.reps {
        let r = bench_detailed(&cfg, a.updates)?;
        threads = r.threads;
        eprintln!(
            "rep {}: ours {:.1} updates/s ({:.1} per CPU-second)",
            rep + 1,
            r.updates_per_sec,
            r.updates_per_cpu_sec
        );
        ours.push(r.updates_per_sec);
        ours_cpu.push(r.updates_per_cpu_sec);
        if let Some(py) = &peer {
            let (w, c) = run_peer(py, a.peer_threads)?;
            eprintln!(
                "rep {}: sb3  {w:.1} updates/s ({c:.1} per CPU-second)",
                rep + 1
            );
            theirs.push(w);
            theirs_cpu.push(c);
        }
    }
    let (o, oc) = (median(&ours), median(&ours_cpu));
    let gflops = |u: f64| u * MFLOP_PER_UPDATE / 1e3;
    println!(
        "gdgr-learn ({} preset, {threads} backend threads): {o:.1} updates/s wall, {oc:.1} per CPU-second; {:.0} GFLOP/s per CPU-second = {:.0}% of one core's {CORE_PEAK_GFLOPS} GFLOP/s peak",
        a.preset,
        gflops(oc),
        100.0 * gflops(oc) / CORE_PEAK_GFLOPS
    );
    if !theirs.is_empty() {
        let (t, tc) = (median(&theirs), median(&theirs_cpu));
        println!(
            "stable-baselines3 SAC+HER ({} torch threads): {t:.1} updates/s wall, {tc:.1} per CPU-second; {:.0} GFLOP/s per CPU-second = {:.0}% of peak",
            a.peer_threads,
            gflops(tc),
            100.0 * gflops(tc) / CORE_PEAK_GFLOPS
        );
        println!(
            "ratio (ours / sb3, medians of {} alternating repetitions): {:.2}x wall, {:.2}x per CPU-second",
            a.reps,
            o / t,
            oc / tc
        );
    }
    Ok(())
}
