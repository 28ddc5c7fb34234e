//! Helpers for the multi-process tests: unique instance prefixes, a child-process guard that
//! reads the child's stdout with timeouts, and fixtures of every message type.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, anyhow, bail};
use gdgr_msg::{
    AdaptationDecision, AdaptationReply, DecisionKind, FeedObservation, GrTask, GrTaskOptions,
    Heartbeat, OutcomeAck, OutcomeTimings, Posterior, ProcessKind, ProcessState, RefusalReason,
    TaskOutcome, Transition, TransitionChunk,
};
use gdgr_service::process::ChildProcess;

/// A prefix no other test, test run or deployment on this machine uses: pid, time, counter, tag.
pub fn unique_prefix(tag: &str) -> String {
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    format!("t{}-{:x}-{n}-{tag}", std::process::id(), nanos)
}

/// A child process that is stopped when dropped (SIGTERM, then SIGKILL after
/// [`GUARD_STOP_GRACE`]: a failing test never leaves it behind), with its stdout lines delivered
/// through a channel.
pub struct ChildGuard {
    child: ChildProcess,
    lines: Receiver<String>,
    name: String,
}

impl ChildGuard {
    /// Spawns `program args...` with stdout piped (stderr inherited, so its errors show up).
    pub fn spawn(program: impl AsRef<Path>, args: &[&str]) -> Result<Self> {
        Self::spawn_cmd(Command::new(program.as_ref()).args(args), program.as_ref())
    }

    /// [`ChildGuard::spawn`] in the working directory `dir`.
    pub fn spawn_in(dir: &Path, program: impl AsRef<Path>, args: &[&str]) -> Result<Self> {
        Self::spawn_cmd(
            Command::new(program.as_ref()).args(args).current_dir(dir),
            program.as_ref(),
        )
    }

    /// [`ChildGuard::spawn`] of a prepared command (its environment, working directory, args);
    /// `program` names it in errors.
    pub fn spawn_cmd(cmd: &mut Command, program: &Path) -> Result<Self> {
        let mut child = ChildProcess::spawn(
            program.display().to_string(),
            cmd.stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::inherit()),
        )?
        .with_stop_grace(GUARD_STOP_GRACE);
        let stdout = child.child_mut().stdout.take().context("child stdout")?;
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
            // dropping tx: the receiver sees the child's stdout closed
        });
        Ok(Self {
            child,
            lines: rx,
            name: program
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
        })
    }

    pub fn id(&self) -> u32 {
        self.child.pid()
    }

    /// How the child exited, if it has (reaps it; `None` while it runs).
    pub fn exited(&mut self) -> Result<Option<ExitStatus>> {
        Ok(self.child.child_mut().try_wait()?)
    }

    /// The next stdout line, waiting at most `timeout`.
    pub fn next_line(&self, timeout: Duration) -> Result<String> {
        match self.lines.recv_timeout(timeout) {
            Ok(line) => Ok(line),
            Err(RecvTimeoutError::Timeout) => {
                bail!("{}: no output line within {timeout:?}", self.name)
            }
            Err(RecvTimeoutError::Disconnected) => {
                bail!("{}: stdout closed (process exited?)", self.name)
            }
        }
    }

    /// Skips lines until one starts with `prefix`; returns it.
    pub fn expect_line(&self, prefix: &str, timeout: Duration) -> Result<String> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let line = self
                .next_line(left)
                .with_context(|| format!("waiting for a line starting with {prefix:?}"))?;
            if line.starts_with(prefix) {
                return Ok(line);
            }
        }
    }

    /// Any line already printed and not yet read (does not wait).
    pub fn pending_lines(&self) -> Vec<String> {
        self.lines.try_iter().collect()
    }

    /// Waits for the child to close its stdout (it exits), then reaps it.
    pub fn wait_exit(mut self, timeout: Duration) -> Result<ExitStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(_) => continue,
                Err(RecvTimeoutError::Disconnected) => break,
                Err(RecvTimeoutError::Timeout) => {
                    bail!("{} did not exit within {timeout:?}", self.name)
                }
            }
        }
        // stdout is closed: the process is exiting; reap it.
        Ok(self.child.child_mut().wait()?)
    }
}

impl ChildGuard {
    /// SIGKILL (a crash: no clean-up of its own), then reap it.
    pub fn kill(mut self) -> Result<ExitStatus> {
        let name = self.child.name().to_string();
        let c = self.child.child_mut();
        c.kill().with_context(|| format!("SIGKILL {name}"))?;
        Ok(c.wait()?)
    }
}

/// How long a dropped [`ChildGuard`]'s process may take to exit after SIGTERM.
pub const GUARD_STOP_GRACE: Duration = Duration::from_secs(2);

/// Parses `word key=value key=value ...` into the map of key to value.
pub fn parse_counts(line: &str) -> Result<BTreeMap<String, u64>> {
    let mut map = BTreeMap::new();
    for field in line.split_whitespace().skip(1) {
        let (k, v) = field
            .split_once('=')
            .ok_or_else(|| anyhow!("bad field {field:?} in {line:?}"))?;
        map.insert(
            k.to_owned(),
            v.parse()
                .with_context(|| format!("bad count in {line:?}"))?,
        );
    }
    Ok(map)
}

// ------------------------------------------------------------------------------------------------
// fixtures: deterministic, valid messages of every type, all fields non-trivial

pub fn observation(task_id: u64, step: u64) -> FeedObservation {
    let s = step as f32;
    FeedObservation::new(
        task_id,
        step,
        [1.0 + 0.01 * s, 2.0 - 0.02 * s, 0.3, -0.4],
        Some([0.5, -0.25]),
        0,
    )
    .unwrap()
}

pub fn transition(episode: u64, step: u32) -> Transition {
    let s = step as f32;
    Transition::new(
        episode,
        step,
        [s * 0.1, 1.5, 0.2, -0.3],
        [3.5, 4.5],
        [0.7, -0.8],
        -1.0,
        [s * 0.1 + 0.01, 1.49, 0.21, -0.31],
        step % 97 == 96,
        step % 101 == 100,
    )
    .unwrap()
}

pub fn chunk(worker_id: u32, policy_version: u64, seq: u64, len: usize) -> TransitionChunk {
    let ts: Vec<Transition> = (0..len as u32)
        .map(|i| transition(seq * 1000 + (i / 50) as u64, i))
        .collect();
    TransitionChunk::new(worker_id, policy_version, seq, &ts).unwrap()
}

/// `n` weights, varied and deterministic from `seed` (no RNG dependency needed).
pub fn weights(n: usize, seed: u32) -> Vec<f32> {
    let mut x = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            (x as f32 / u32::MAX as f32) * 2.0 - 1.0
        })
        .collect()
}

pub fn gr_task(task_id: u64, n_goals: usize) -> GrTask {
    let goals: Vec<[f32; 2]> = (0..n_goals)
        .map(|i| [0.5 + i as f32, 1.5 + 0.5 * i as f32])
        .collect();
    let options = GrTaskOptions {
        success_threshold: 0.8,
        eval_episodes: 20,
        fine_tune_steps: 50_000,
        flags: GrTaskOptions::NO_CACHE,
    };
    GrTask::new(task_id, 0xdead_beef_cafe_f00d, &goals, options).unwrap()
}

pub fn adaptation_reply(task: &GrTask) -> AdaptationReply {
    let decisions: Vec<AdaptationDecision> = (0..task.n_goals)
        .map(|i| {
            let (kind, refusal, rate) = match i % 4 {
                0 => (DecisionKind::CacheHit, None, 0.95),
                1 => (DecisionKind::ZeroShot, None, 0.85),
                2 => (DecisionKind::FineTuned, None, 0.8),
                _ => (
                    DecisionKind::Refused,
                    Some(RefusalReason::BudgetExhausted),
                    0.3,
                ),
            };
            AdaptationDecision::new(
                i,
                kind,
                refusal,
                rate,
                20,
                120.0 + i as f32,
                1_000 * (i as u64 + 1),
            )
            .unwrap()
        })
        .collect();
    AdaptationReply::new(task.task_id, &decisions).unwrap()
}

pub fn posterior(task_id: u64, step: u64, n_goals: usize) -> Posterior {
    let raw: Vec<f32> = (0..n_goals).map(|i| 1.0 + i as f32).collect();
    let sum: f32 = raw.iter().sum();
    let probs: Vec<f32> = raw.iter().map(|r| r / sum).collect();
    Posterior::new(task_id, step, &probs).unwrap()
}

pub fn heartbeat(seq: u64, state: ProcessState) -> Heartbeat {
    Heartbeat::new(
        ProcessKind::Test,
        3,
        std::process::id(),
        seq,
        1_700_000_000_000_000 + seq,
        state,
    )
    .unwrap()
}

/// The heartbeat that tells `ipc-echo` to forward it and exit.
pub fn stop_heartbeat(seq: u64) -> Heartbeat {
    Heartbeat::new(
        ProcessKind::Supervisor,
        0,
        std::process::id(),
        seq,
        1_700_000_000_000_000 + seq,
        ProcessState::Stopping,
    )
    .unwrap()
}

pub fn is_stop(h: &Heartbeat) -> bool {
    h.kind == ProcessKind::Supervisor.code() && h.state == ProcessState::Stopping.code()
}

pub fn task_outcome(task_id: u64) -> TaskOutcome {
    let timings = OutcomeTimings {
        adaptation_micros: 1_234_567,
        recognition_micros: 89_012,
        wall_micros: 2_000_000,
    };
    let counts = gdgr_msg::OutcomeCounts {
        n_observations: 250,
        settled_after: 120,
        n_rejected: 2,
    };
    let posterior = [0.1, 0.09, 0.1, 0.61, 0.1];
    TaskOutcome::new(task_id, &posterior, Some(2), counts, timings).unwrap()
}

pub fn outcome_ack(outcome: &TaskOutcome) -> OutcomeAck {
    OutcomeAck::new(outcome.task_id, gdgr_msg::AckStatus::Stored)
}

/// The repository root.
pub fn repo_root() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ is inside the repository")
        .to_path_buf()
}

/// Where cargo put the release binaries: target/release/deps/<test> -> target/release.
pub fn release_dir() -> std::path::PathBuf {
    let exe = std::env::current_exe().expect("test executable");
    exe.parent()
        .and_then(Path::parent)
        .expect("the test executable lies in target/release/deps")
        .to_path_buf()
}

/// A release binary of the workspace, built next to this test executable.
/// `cargo test --release --workspace` builds them all; with `-p gdgr-tests` alone, build them
/// first (`cargo build --release --workspace`).
pub fn release_bin(name: &str) -> Result<std::path::PathBuf> {
    let p = release_dir().join(name);
    if !p.is_file() {
        bail!(
            "{} is missing: build the workspace first (cargo build --release --workspace)",
            p.display()
        );
    }
    Ok(p)
}

/// Writes to `path` the trace of one expert demo episode in four_rooms (`gdgr sim demo
/// --goal-cell 7x3 --noise 0.1 --trace`): the observed agent the feed tests replay.
pub fn demo_trace(path: &Path) -> Result<()> {
    let made = Command::new(release_bin("gdgr")?)
        .current_dir(repo_root())
        .args([
            "sim",
            "demo",
            "--goal-cell",
            "7x3",
            "--noise",
            "0.1",
            "--trace",
        ])
        .arg(path)
        .output()?;
    if !made.status.success() {
        bail!("gdgr sim demo: {}", String::from_utf8_lossy(&made.stderr));
    }
    Ok(())
}

/// Whether a finished command succeeded, and its stdout then stderr as text.
pub fn success_and_text(out: &std::process::Output) -> (bool, String) {
    (
        out.status.success(),
        format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
    )
}

/// Sends `sig` to `pid` (a process this test started, directly or through a supervisor).
pub fn send_signal(pid: u32, sig: i32) -> Result<()> {
    gdgr_service::process::send_signal(pid, sig).with_context(|| format!("kill({pid}, {sig})"))
}

/// The pids of the live children of `parent` whose command name (`/proc/<pid>/comm`, at most 15
/// characters) is `comm`: a supervisor's child of one kind, to kill it as a crash would.
pub fn child_pids(parent: u32, comm: &str) -> Vec<u32> {
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    let mut pids = Vec::new();
    for e in dir.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // `pid (comm) state ppid ...`: comm may hold spaces, so split after its last ')'
        let Some((head, rest)) = stat.rsplit_once(')') else {
            continue;
        };
        let name = head.split_once('(').map(|(_, n)| n).unwrap_or_default();
        let mut f = rest.split_whitespace();
        let state = f.next().unwrap_or_default();
        let ppid = f.next().and_then(|p| p.parse::<u32>().ok());
        if ppid == Some(parent) && name == comm && state != "Z" {
            pids.push(pid);
        }
    }
    pids
}
