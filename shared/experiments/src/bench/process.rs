//! What the live benches share: a `gdgr-recognizer` process started on a private prefix (one or
//! several workers), the store owner played for it (every outcome and trace acknowledged, the
//! bench keeps no store), and a process's CPU time and memory read from `/proc`.

use std::io::{BufRead, BufReader, Lines};
use std::path::{Path, PathBuf};
use std::process::{ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use gdgr_msg::{
    AckStatus, DemoRequest, Endpoints, OutcomeAck, Server, TaskOutcome, create_node,
    set_iceoryx_log_level,
};
use gdgr_service::exit::input;
use gdgr_service::process::{self, ChildProcess};

/// The recognizer binary: `given` if it is a file, else `gdgr-recognizer` beside this binary.
pub fn recognizer_binary(given: Option<&Path>) -> anyhow::Result<PathBuf> {
    match given {
        Some(p) if p.is_file() => Ok(p.to_path_buf()),
        Some(p) => Err(input(format!("--recognizer {}: no such file", p.display()))),
        None => Ok(process::sibling_binary("gdgr-recognizer").map_err(input)?),
    }
}

/// One `gdgr-recognizer` worker started by a bench; SIGTERM (then SIGKILL) when dropped.
pub struct Recognizer {
    child: ChildProcess,
    stdout: Lines<BufReader<ChildStdout>>,
}

impl Recognizer {
    /// Starts worker `instance` of `workers` on `prefix` and waits for its `ready`.
    /// `extra` is passed as is (e.g. `--spin-micros 0`).
    pub fn start(
        exe: &Path,
        prefix: &str,
        state: &Path,
        policy: &Path,
        (instance, workers): (u32, u32),
        extra: &[String],
    ) -> anyhow::Result<Self> {
        set_iceoryx_log_level(gdgr_msg::iceoryx2::prelude::LogLevel::Error);
        let mut child = ChildProcess::spawn(
            "gdgr-recognizer",
            Command::new(exe)
                .args(["--log", "error", "--prefix", prefix])
                .arg("--instance")
                .arg(instance.to_string())
                .arg("--workers")
                .arg(workers.to_string())
                .arg("--policy")
                .arg(policy)
                .arg("--state")
                .arg(state)
                .args(extra)
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::inherit()),
        )?
        .with_stop_grace(Duration::from_secs(10));
        let stdout = child
            .child_mut()
            .stdout
            .take()
            .context("recognizer stdout")?;
        let mut stdout = BufReader::new(stdout).lines();
        match stdout.next() {
            Some(Ok(l)) if l == "ready" => {}
            other => bail!(
                "{} did not start (stdout: {other:?}; its error is above)",
                exe.display()
            ),
        }
        Ok(Self { child, stdout })
    }

    pub fn pid(&self) -> u32 {
        self.child.pid()
    }

    /// Stops it (SIGTERM: it flushes what it queued) and returns its last line, the `bye ...`
    /// counters.
    pub fn stop(mut self) -> anyhow::Result<String> {
        self.child.stop(Duration::from_secs(10))?;
        let mut last = String::new();
        for l in self.stdout.by_ref() {
            last = l?;
        }
        Ok(last)
    }
}

/// A counter `name=<u64>` of a recognizer's `bye` line.
pub fn bye_counter(line: &str, name: &str) -> Option<u64> {
    line.split_whitespace()
        .filter_map(|kv| kv.split_once('='))
        .find(|(k, _)| *k == name)
        .and_then(|(_, v)| v.parse().ok())
}

/// The store owner's two services, played by a bench: every outcome and trace is acknowledged
/// as stored; the outcomes are kept for the bench to read.
pub struct FakeOwner {
    outcomes: Server<TaskOutcome, OutcomeAck>,
    demos: Server<DemoRequest, OutcomeAck>,
    pub received: Vec<TaskOutcome>,
    pub demos_received: u64,
}

impl FakeOwner {
    pub fn open(ep: &Endpoints) -> anyhow::Result<Self> {
        Ok(Self {
            outcomes: ep.outcome_server()?,
            demos: ep.demo_server()?,
            received: Vec::new(),
            demos_received: 0,
        })
    }

    /// Answers every queued request; returns how many it answered.
    pub fn serve(&mut self) -> anyhow::Result<usize> {
        let mut n = 0;
        while let Some(req) = self.outcomes.try_receive()? {
            let o = *req.payload();
            self.outcomes
                .respond(req, &OutcomeAck::new(o.task_id, AckStatus::Stored))?;
            self.received.push(o);
            n += 1;
        }
        while let Some(req) = self.demos.try_receive()? {
            let id = req.payload().task_id;
            self.demos
                .respond(req, &OutcomeAck::new(id, AckStatus::Stored))?;
            self.demos_received += 1;
            n += 1;
        }
        Ok(n)
    }

    /// Serves until `outcomes` outcomes and `demos` traces arrived, or `timeout` passed.
    pub fn serve_until(
        &mut self,
        outcomes: usize,
        demos: usize,
        timeout: Duration,
    ) -> anyhow::Result<()> {
        let deadline = Instant::now() + timeout;
        while (self.received.len() < outcomes || (self.demos_received as usize) < demos)
            && Instant::now() < deadline
        {
            if self.serve()? == 0 {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        Ok(())
    }
}

/// A node of this bench process for its own ports.
pub fn bench_node(what: &str) -> anyhow::Result<gdgr_msg::iceoryx2::prelude::Node<gdgr_msg::Ipc>> {
    Ok(create_node(&format!(
        "gdgr-bench-{what}-{}",
        std::process::id()
    ))?)
}

/// CPU time (user + system) and memory of a process, from `/proc/<pid>/stat` and `status`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProcSample {
    pub at: Instant,
    /// utime + stime, seconds.
    pub cpu_secs: f64,
    /// Resident set now and its peak (VmRSS, VmHWM), KiB.
    pub rss_kib: u64,
    pub hwm_kib: u64,
}

/// Clock ticks per second of `/proc/<pid>/stat` (USER_HZ, 100 on Linux; `getconf CLK_TCK`).
const USER_HZ: f64 = 100.0;

impl ProcSample {
    pub fn of(pid: u32) -> anyhow::Result<Self> {
        let at = Instant::now();
        let stat_path = format!("/proc/{pid}/stat");
        let stat =
            std::fs::read_to_string(&stat_path).with_context(|| format!("reading {stat_path}"))?;
        // the command name (field 2) may hold spaces: count fields after its closing ')'
        let rest = stat
            .rsplit_once(')')
            .map(|(_, r)| r)
            .with_context(|| format!("{stat_path}: no ')' after the command name"))?;
        let fields: Vec<&str> = rest.split_whitespace().collect();
        // fields 14 and 15 of the file (utime, stime) are 11 and 12 after the name
        let tick = |i: usize| -> anyhow::Result<f64> {
            fields
                .get(i)
                .with_context(|| format!("{stat_path}: field {} missing", i + 3))?
                .parse::<f64>()
                .with_context(|| format!("{stat_path}: field {} not a number", i + 3))
        };
        let cpu_secs = (tick(11)? + tick(12)?) / USER_HZ;
        let status_path = format!("/proc/{pid}/status");
        let status = std::fs::read_to_string(&status_path)
            .with_context(|| format!("reading {status_path}"))?;
        let kib = |key: &str| -> anyhow::Result<u64> {
            status
                .lines()
                .find_map(|l| l.strip_prefix(key))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
                .with_context(|| format!("{status_path}: no {key} line in kB"))
        };
        Ok(Self {
            at,
            cpu_secs,
            rss_kib: kib("VmRSS:")?,
            hwm_kib: kib("VmHWM:")?,
        })
    }

    /// CPU used between `earlier` and this sample, as a fraction of one core.
    pub fn cpu_since(&self, earlier: &ProcSample) -> f64 {
        let wall = self.at.duration_since(earlier.at).as_secs_f64();
        if wall <= 0.0 {
            return 0.0;
        }
        (self.cpu_secs - earlier.cpu_secs) / wall
    }
}

/// The machine's load averages (`/proc/loadavg`: 1, 5 and 15 minutes), for the report.
pub fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|| "unknown".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn own_process_is_sampled() {
        let a = ProcSample::of(std::process::id()).unwrap();
        let mut x = 0u64;
        let t = Instant::now();
        while t.elapsed() < Duration::from_millis(300) {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
        }
        std::hint::black_box(x);
        let b = ProcSample::of(std::process::id()).unwrap();
        // a busy 300 ms gets at least one 10 ms tick even on a loaded machine, and at most the
        // one core it ran on
        assert!(b.cpu_secs > a.cpu_secs, "{a:?} {b:?}");
        let cpu = b.cpu_since(&a);
        assert!(cpu <= 1.2, "{cpu}");
        assert!(b.rss_kib > 0 && b.hwm_kib >= b.rss_kib);
        assert!(ProcSample::of(u32::MAX).is_err());
    }

    #[test]
    fn bye_counters_are_read_by_name() {
        let l = "bye accepted=3 duplicates=0 observations=120 lost=2";
        assert_eq!(bye_counter(l, "lost"), Some(2));
        assert_eq!(bye_counter(l, "observations"), Some(120));
        assert_eq!(bye_counter(l, "missing"), None);
    }
}
