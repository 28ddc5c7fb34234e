//! `gdgr bench gateway --rollouts`: training with remote simulators beside the same training
//! with local ones, in one run.
//!
//! Local: a `gdgr-learner` and `--rollout-sims` `gdgr-simulator`s on one instance prefix.
//! Remote: the learner on the rollout hub's prefix with a `rollout-hub` gateway, the simulators
//! on the rollout edge's prefix with a `rollout-edge` gateway (transitions edge -> hub, weights
//! hub -> edge, zenoh over loopback), as `tests/gateway_remote_rollouts.rs` deploys them. Both
//! train the same number of updates from the same seed and settings (the learning test's
//! overrides, `fast` preset, map `empty`); the bench reports, per deployment, the learner's
//! updates per second (over the whole run, from its `ready` to its `done`, and its own last
//! window from `progress.json`), the transitions per second that reached it, and what the
//! gateways counted. The target: remote updates/s within 10% of local.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use gdgr_service::exit::input;
use gdgr_service::process::{self, ChildProcess};

/// The target: remote-rollout training within this fraction of local updates/s.
pub const TARGET_REMOTE_RATIO: f64 = 0.9;

/// How the rollout section runs (from the gateway bench's flags).
pub struct RolloutSettings {
    pub updates: u64,
    pub sims: u32,
    pub steps_per_sec: u64,
    pub seed: u64,
}

/// A child whose stdout lines arrive on a channel.
struct Reading {
    child: ChildProcess,
    lines: mpsc::Receiver<String>,
}

impl Reading {
    fn spawn(name: &str, cmd: &mut Command) -> anyhow::Result<Self> {
        let mut child = ChildProcess::spawn(
            name,
            cmd.stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::inherit()),
        )?
        .with_stop_grace(Duration::from_secs(10));
        let out = child.child_mut().stdout.take().context("child stdout")?;
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for l in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
        Ok(Self { child, lines })
    }

    /// The first line starting with `word`, within `timeout`.
    fn expect(&self, word: &str, timeout: Duration) -> anyhow::Result<String> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(l) if l.starts_with(word) => return Ok(l),
                Ok(_) => {}
                Err(mpsc::RecvTimeoutError::Timeout) => bail!(
                    "{}: no {word:?} line within {:.0} s",
                    self.child.name(),
                    timeout.as_secs_f64()
                ),
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    bail!("{}: exited before its {word:?} line", self.child.name())
                }
            }
        }
    }

    /// SIGTERM, wait, and its last line starting with `word` (the gateway's `bye`).
    fn stop_for(mut self, word: &str) -> anyhow::Result<Option<String>> {
        self.child.stop(Duration::from_secs(10))?;
        Ok(self.lines.try_iter().filter(|l| l.starts_with(word)).last())
    }
}

/// `key=value` pairs of a line (`done updates=3000 env_steps=...`).
fn counts(line: &str) -> std::collections::HashMap<String, f64> {
    line.split_whitespace()
        .filter_map(|kv| kv.split_once('='))
        .filter_map(|(k, v)| Some((k.to_string(), v.parse().ok()?)))
        .collect()
}

/// One training run's figures.
struct Trained {
    updates: f64,
    env_steps: f64,
    chunks: f64,
    dropped: f64,
    secs: f64,
    /// The learner's own updates/s over its last window (`progress.json`).
    last_window: f64,
    gateways: Vec<String>,
}

fn learner_command(
    exe: &Path,
    prefix: &str,
    run: &Path,
    s: &RolloutSettings,
) -> anyhow::Result<Command> {
    let mut cmd = Command::new(exe);
    cmd.args(["--log", "warn", "--prefix", prefix, "--run"])
        .arg(run)
        .args(["--map", "empty", "--preset", "fast", "--learner-config"])
        .arg(repo_file("config/learner.toml")?)
        .args(["--seed", &s.seed.to_string()])
        .args(["--updates", &s.updates.to_string()]);
    for o in gdgr_learn::config::LEARNING_TEST_OVERRIDES
        .iter()
        .chain(&["eval_every=100000", "checkpoint_every=100000"])
    {
        cmd.args(["--set", o]);
    }
    Ok(cmd)
}

/// Trains `s.updates` with the learner on `hub` and the simulators on `edge` (the same prefix:
/// local; else through the gateways `gateways` starts once the learner is up).
fn train(
    what: &str,
    hub: &str,
    edge: &str,
    run: &Path,
    s: &RolloutSettings,
    gateways: &dyn Fn() -> anyhow::Result<Vec<Reading>>,
) -> anyhow::Result<Trained> {
    let learner_exe = process::sibling_binary("gdgr-learner").map_err(input)?;
    let sim_exe = process::sibling_binary("gdgr-simulator").map_err(input)?;
    let gws = gateways()?;
    let learner = Reading::spawn(
        "gdgr-learner",
        &mut learner_command(&learner_exe, hub, run, s)?,
    )?;
    learner.expect("ready", Duration::from_secs(120))?;
    let t0 = Instant::now();
    let mut sims = Vec::new();
    for i in 0..s.sims {
        let sim = Reading::spawn(
            "gdgr-simulator",
            Command::new(&sim_exe)
                .args(["--log", "warn", "--prefix", edge, "--run"])
                .arg(run)
                .args(["--instance", &i.to_string()])
                .args(["--max-steps-per-sec", &s.steps_per_sec.to_string()]),
        )?;
        sim.expect("ready", Duration::from_secs(60))?;
        sims.push(sim);
    }
    let bar = indicatif::ProgressBar::new_spinner().with_message(format!(
        "{what}: training {} updates with {} simulators",
        s.updates, s.sims
    ));
    bar.enable_steady_tick(Duration::from_millis(200));
    let done = learner.expect("done", Duration::from_secs(1800));
    bar.finish_and_clear();
    let done = done?;
    let secs = t0.elapsed().as_secs_f64();
    let c = counts(&done);
    let progress: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(run.join("progress.json")).context("reading progress.json")?,
    )
    .context("parsing progress.json")?;
    drop(sims);
    drop(learner);
    let mut gateways = Vec::new();
    for g in gws {
        let name = g.child.name().to_string();
        gateways.push(format!(
            "{name}: {}",
            g.stop_for("bye")?.unwrap_or_else(|| "(no counters)".into())
        ));
    }
    let get = |k: &str| c.get(k).copied().unwrap_or(f64::NAN);
    Ok(Trained {
        updates: get("updates"),
        env_steps: get("env_steps"),
        chunks: get("chunks"),
        dropped: get("dropped"),
        secs,
        last_window: progress["updates_per_sec"].as_f64().unwrap_or(f64::NAN),
        gateways,
    })
}

fn gateway(prefix: &str, role: &str, file: &Path) -> anyhow::Result<Reading> {
    let exe = process::sibling_binary("gdgr-gateway").map_err(input)?;
    let g = Reading::spawn(
        &format!("gdgr-gateway ({role})"),
        Command::new(&exe)
            .args(["--log", "warn", "--prefix", prefix, "--role", role])
            .arg("--gateway-config")
            .arg(file),
    )?;
    g.expect("ready", Duration::from_secs(30))?;
    Ok(g)
}

/// The rollout section: local, then remote, and the table.
pub fn run(state: &Path, port: u16, key_prefix: &str, s: &RolloutSettings) -> anyhow::Result<()> {
    let pid = std::process::id();
    let file = state.join("gateway-rollouts.toml");
    std::fs::write(
        &file,
        format!(
            "key_prefix = \"{key_prefix}\"\n\
             [roles.rollout-hub]\nlisten = [\"tcp/127.0.0.1:{port}\"]\nin = [\"transitions\"]\nout = [\"weights\"]\n\
             [roles.rollout-edge]\nconnect = [\"tcp/127.0.0.1:{port}\"]\nout = [\"transitions\"]\nin = [\"weights\"]\n"
        ),
    )?;
    println!(
        "rollouts: {} updates from seed {}, {} simulators at <= {} env steps/s each, map empty, preset fast with the learning test's overrides, load average {}",
        s.updates,
        s.seed,
        s.sims,
        s.steps_per_sec,
        super::process::load_average()
    );
    let local_prefix = format!("bench-rolocal-{pid}");
    let local = train(
        "local",
        &local_prefix,
        &local_prefix,
        &state.join("run-local"),
        s,
        &|| Ok(Vec::new()),
    )?;
    let (hub, edge) = (format!("bench-rohub-{pid}"), format!("bench-roedge-{pid}"));
    let remote = train("remote", &hub, &edge, &state.join("run-remote"), s, &|| {
        Ok(vec![
            gateway(&hub, "rollout-hub", &file)?,
            gateway(&edge, "rollout-edge", &file)?,
        ])
    })?;
    println!("rollout training (the learner's updates/s; transitions that reached it):");
    println!(
        "  {:<34} {:>8} {:>10} {:>9} {:>12} {:>14} {:>8} {:>8}",
        "", "updates", "updates/s", "last 2 s", "env steps", "transitions/s", "chunks", "dropped"
    );
    for (name, t) in [
        ("local simulators (iceoryx2)", &local),
        ("remote simulators (zenoh, loopback)", &remote),
    ] {
        println!(
            "  {name:<34} {:>8.0} {:>10.1} {:>9.1} {:>12.0} {:>14.0} {:>8.0} {:>8.0}",
            t.updates,
            t.updates / t.secs,
            t.last_window,
            t.env_steps,
            t.env_steps / t.secs,
            t.chunks,
            t.dropped
        );
    }
    for g in &remote.gateways {
        println!("  {g}");
    }
    let ratio = (remote.updates / remote.secs) / (local.updates / local.secs);
    println!(
        "  target: remote updates/s >= {:.0}% of local: {} (remote/local {:.3})",
        TARGET_REMOTE_RATIO * 100.0,
        if ratio >= TARGET_REMOTE_RATIO {
            "met"
        } else {
            "NOT met"
        },
        ratio
    );
    Ok(())
}

/// The repository file `rel` (the working directory's, as every `gdgr` command reads config/).
fn repo_file(rel: &str) -> anyhow::Result<PathBuf> {
    let p = PathBuf::from(rel);
    if !p.exists() {
        return Err(input(format!(
            "{rel} not found (run the bench from the repository's root)"
        )));
    }
    Ok(p)
}
