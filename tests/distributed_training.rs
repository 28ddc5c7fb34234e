//! Multi-process training: the learner and simulator services as real OS processes.
//!
//! * `learner_and_simulators_learn_on_the_empty_map`: one learner and two simulators on the
//!   `empty` map with the settings of gdgr-learn's learning test; the success rate on random
//!   start/goal pairs must rise from near zero (the untrained policy, measured in process with
//!   the same seed) to a floor. Measured (2 cores shared with other builds): before 0.03-0.11
//!   (the inline learning test's 1-11%), after 3000 updates 1.00 at 2000 and 3000 updates in
//!   the runs made, about 10-20 s per run; FLOOR 0.7 as in the inline learning test.
//! * `simulator_survives_a_killed_learner`: a learner is killed with SIGKILL; the simulator keeps
//!   running, and when a new learner resumes the run folder it receives the simulator's chunks
//!   and the simulator takes its weights; SIGTERM then stops both cleanly (exit 0, a final
//!   checkpoint).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use gdgr_learn::Trainer;
use gdgr_learn::distributed::training_setup;
use gdgr_tests::*;

const LEARNER: &str = env!("CARGO_BIN_EXE_test-learner");
const SIMULATOR: &str = env!("CARGO_BIN_EXE_test-simulator");
const FLOOR: f32 = 0.7;
const BEFORE_MAX: f32 = 0.25;

/// gdgr-learn's learning-test settings (fast preset, 64x64 nets, 8 worlds, 200-step episodes).
fn sets(extra: &[&str]) -> Vec<String> {
    gdgr_learn::config::LEARNING_TEST_OVERRIDES
        .iter()
        .chain(extra)
        .map(|s| s.to_string())
        .collect()
}

fn config_file() -> PathBuf {
    repo_root().join("config/learner.toml")
}

/// A run folder that does not exist yet (the learner creates it) inside a fresh directory that
/// the returned guard removes on drop; declare the guard before the processes so it drops last.
fn run_dir(prefix: &str) -> Result<(tempfile::TempDir, PathBuf)> {
    let tmp = tempfile::Builder::new()
        .prefix(&format!("gdgr-{prefix}-"))
        .tempdir()?;
    let run = tmp.path().join("run");
    Ok((tmp, run))
}

fn learner_args(prefix: &str, run: &Path, sets: &[String], updates: u64) -> Vec<String> {
    let mut v: Vec<String> = [
        "--prefix",
        prefix,
        "--run",
        &run.display().to_string(),
        "--map",
        "empty",
        "--preset",
        "fast",
        "--learner-config",
        &config_file().display().to_string(),
        "--seed",
        "1",
        "--updates",
        &updates.to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for s in sets {
        v.extend(["--set".to_string(), s.clone()]);
    }
    v
}

fn spawn(program: &str, args: &[String]) -> Result<ChildGuard> {
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    ChildGuard::spawn(program, &args)
}

fn spawn_simulator(prefix: &str, run: &Path, instance: u32) -> Result<ChildGuard> {
    let sim = spawn(
        SIMULATOR,
        &[
            "--prefix".into(),
            prefix.into(),
            "--run".into(),
            run.display().to_string(),
            "--instance".into(),
            instance.to_string(),
            "--max-steps-per-sec".into(),
            "6000".into(),
        ],
    )?;
    sim.expect_line("ready", Duration::from_secs(60))
        .context("simulator did not start")?;
    Ok(sim)
}

/// The success rates of `curve.csv`, in order.
fn curve(run: &Path) -> Result<Vec<(u64, f32)>> {
    let text = std::fs::read_to_string(run.join("curve.csv"))?;
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Ok((f[0].parse()?, f[3].parse()?))
        })
        .collect()
}

/// A numeric field of the learner's progress.json.
fn progress_field(run: &Path, field: &str) -> Option<f64> {
    let text = std::fs::read_to_string(run.join("progress.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v.get(field)?.as_f64()
}

fn wait_until(what: &str, timeout: Duration, mut ok: impl FnMut() -> bool) -> Result<()> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if ok() {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    bail!("{what}: not within {timeout:?}")
}

#[test]
fn learner_and_simulators_learn_on_the_empty_map() -> Result<()> {
    let prefix = unique_prefix("learn");
    let (_tmp, run) = run_dir(&prefix)?;
    let sets = sets(&["eval_every=1000", "checkpoint_every=1000"]);

    // the untrained policy of this seed, measured in process (the learner starts from it)
    let (cfg, maze, env) = training_setup(&config_file(), "fast", &sets, "empty", None)?;
    let before = Trainer::new(cfg, maze, env, 1)?.evaluate()?;
    ensure!(
        before.success_rate <= BEFORE_MAX,
        "untrained policy already succeeds: {before:?}"
    );

    let t0 = Instant::now();
    let learner = spawn(LEARNER, &learner_args(&prefix, &run, &sets, 3000))?;
    learner
        .expect_line("ready", Duration::from_secs(60))
        .context("learner did not start")?;
    let _sims = [
        spawn_simulator(&prefix, &run, 0)?,
        spawn_simulator(&prefix, &run, 1)?,
    ];
    let done = learner
        .expect_line("done", Duration::from_secs(300))
        .context("learner did not finish 3000 updates")?;
    let status = learner.wait_exit(Duration::from_secs(30))?;
    ensure!(status.success(), "learner exited with {status}");
    let counts = parse_counts(&done)?;
    let c = curve(&run)?;
    eprintln!(
        "before {:.3}; curve {c:?}; {done}; {:.1} s",
        before.success_rate,
        t0.elapsed().as_secs_f64()
    );
    ensure!(counts["updates"] == 3000, "{done}");
    ensure!(counts["dropped"] == 0, "transitions dropped: {done}");
    ensure!(c.len() == 3, "three evaluations expected: {c:?}");
    let after = c.last().map(|p| p.1).unwrap_or(0.0);
    ensure!(
        after >= FLOOR,
        "success {after:.3} below the floor {FLOOR} (before {:.3}): {c:?}",
        before.success_rate
    );
    ensure!(
        Trainer::resume(&run)?.updates() == 3000,
        "final checkpoint missing"
    );
    Ok(())
}

#[test]
fn simulator_survives_a_killed_learner() -> Result<()> {
    let prefix = unique_prefix("survive");
    let (_tmp, run) = run_dir(&prefix)?;
    let sets = sets(&[
        "eval_every=0",
        "checkpoint_every=200",
        "weights_every=100",
        "learning_starts=1000",
    ]);
    let learner = spawn(LEARNER, &learner_args(&prefix, &run, &sets, 0))?;
    learner
        .expect_line("ready", Duration::from_secs(60))
        .context("first learner did not start")?;
    let sim = spawn_simulator(&prefix, &run, 3)?;
    wait_until(
        "first weights and a checkpoint",
        Duration::from_secs(120),
        || {
            progress_field(&run, "weights_version").unwrap_or(0.0) >= 200.0
                && gdgr_learn::run_dir::has_checkpoint(&run)
        },
    )?;
    learner.kill()?;
    let killed_at = Instant::now();

    // the simulator lives on without a learner: after the queued lines, new ones keep coming
    std::thread::sleep(Duration::from_secs(3));
    let queued = sim.pending_lines();
    // An idle simulator prints a stats line only when its counts move (or once a minute): the
    // last one printed, else the next.
    let line = match queued.iter().rev().find(|l| l.starts_with("stats")) {
        Some(l) => l.clone(),
        None => sim
            .expect_line("stats", Duration::from_secs(10))
            .context("simulator stopped reporting after the learner was killed")?,
    };
    ensure!(
        gdgr_service::process::alive(sim.id()),
        "the simulator died with its learner"
    );
    let before = parse_counts(&line)?;
    ensure!(
        before["policy_version"] >= 100,
        "{line} (earlier: {:?})",
        queued.last()
    );

    // a new learner resumes the run folder; the simulator feeds it and takes its weights
    let learner2 = spawn(LEARNER, &learner_args(&prefix, &run, &sets, 0))?;
    let ready = learner2
        .expect_line("ready", Duration::from_secs(60))
        .context("second learner did not start")?;
    let resumed = parse_counts(&ready)?["updates"];
    ensure!(resumed >= 200, "second learner did not resume: {ready}");
    wait_until(
        "the second learner receiving chunks",
        Duration::from_secs(60),
        || {
            progress_field(&run, "pid") == Some(learner2.id() as f64)
                && progress_field(&run, "chunks").unwrap_or(0.0) >= 5.0
        },
    )?;
    let mut latest = before.clone();
    wait_until(
        "the simulator acting with the second learner's weights",
        Duration::from_secs(60),
        || {
            for l in sim.pending_lines() {
                if let Ok(c) = parse_counts(&l) {
                    latest = c;
                }
            }
            latest["policy_version"] >= resumed && latest["chunks"] > before["chunks"]
        },
    )?;
    eprintln!(
        "killed learner; simulator before {before:?}, after {latest:?}; resumed at {resumed}; {:.1} s",
        killed_at.elapsed().as_secs_f64()
    );

    send_signal(learner2.id(), libc::SIGTERM)?;
    let done = learner2
        .expect_line("done", Duration::from_secs(60))
        .context("second learner did not stop on SIGTERM")?;
    ensure!(parse_counts(&done)?["stopped"] == 1, "{done}");
    let status = learner2.wait_exit(Duration::from_secs(30))?;
    ensure!(
        status.success(),
        "learner exited with {status} after SIGTERM"
    );
    let final_updates = parse_counts(&done)?["updates"];
    ensure!(
        Trainer::resume(&run)?.updates() == final_updates,
        "no final checkpoint"
    );
    send_signal(sim.id(), libc::SIGTERM)?;
    let status = sim.wait_exit(Duration::from_secs(30))?;
    ensure!(
        status.success(),
        "simulator exited with {status} after SIGTERM"
    );
    Ok(())
}
