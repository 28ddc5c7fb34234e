//! The supervisor as deployed: started through `deploy/gdgr-up` with a test configuration whose
//! children are `gdgr-test-child` processes (which beat like real services and crash, hang or
//! ignore SIGTERM on request), observed through `gdgr status --json`, its log file, and the
//! children's mark files.
//!
//! Needs the release binaries `gdgr-supervisor` and `gdgr` next to this test's target directory
//! (`cargo test --release --workspace` builds them; with `-p gdgr-tests` alone, run
//! `cargo build --release -p gdgr-supervisor -p gdgr-cli` first).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use gdgr_tests::{ChildGuard, release_bin, release_dir, repo_root, send_signal, unique_prefix};
use serde_json::Value;

const HEARTBEAT_TIMEOUT_MS: u64 = 1500;
const BACKOFF_MS: u64 = 300;
const DRAIN_MS: u64 = 3000;
/// Upper bound on any wait for the system to reach a state.
const T: Duration = Duration::from_secs(20);

struct Deployment {
    prefix: String,
    dir: PathBuf,
    sup: Option<ChildGuard>,
    /// Removes `dir` on drop: a field, so after `Drop::drop` has stopped the supervisor and
    /// killed every child.
    _tmp: tempfile::TempDir,
}

impl Deployment {
    /// A config whose four kinds run the test child with `extra` args per kind.
    fn config(prefix: &str, dir: &Path, extra: &dyn Fn(&str) -> Vec<String>) -> String {
        let mut cfg = format!(
            "prefix = \"{prefix}\"\nstate_dir = \"{}\"\nlog_level = \"info\"\nbin_dir = \"{}\"\n\
             heartbeat_timeout_ms = {HEARTBEAT_TIMEOUT_MS}\ndrain_timeout_ms = {DRAIN_MS}\n\
             status_period_ms = 500\n[restart]\nbackoff_initial_ms = {BACKOFF_MS}\n\
             backoff_max_ms = 2000\nbackoff_multiplier = 2.0\nlimit = 5\nwindow_secs = 60\n",
            dir.join("state").display(),
            release_dir().display()
        );
        for (kind, count) in [
            ("simulator", 2),
            ("learner", 1),
            ("adapter", 1),
            ("recognizer", 1),
        ] {
            let mut args = vec![
                "--kind".to_string(),
                kind.to_string(),
                "--mark-dir".into(),
                dir.join("marks").display().to_string(),
            ];
            args.extend(extra(kind));
            let args: Vec<String> = args.iter().map(|a| format!("{a:?}")).collect();
            cfg += &format!(
                "[children.{kind}]\nbinary = \"gdgr-test-child\"\ncount = {count}\nargs = [{}]\n",
                args.join(", ")
            );
        }
        cfg
    }

    /// Starts the supervisor in the foreground through gdgr-up (which execs it).
    fn start(tag: &str, extra: &dyn Fn(&str) -> Vec<String>) -> Result<Self> {
        release_bin("gdgr-supervisor")?;
        release_bin("gdgr")?;
        let prefix = unique_prefix(tag);
        let tmp = tempfile::Builder::new()
            .prefix(&format!("gdgr-sup-{prefix}-"))
            .tempdir()?;
        let dir = tmp.path().to_path_buf();
        std::fs::create_dir_all(dir.join("marks"))?;
        std::fs::write(dir.join("config.toml"), Self::config(&prefix, &dir, extra))?;
        let up = repo_root().join("deploy/gdgr-up");
        // TMPDIR: the supervisor's prefix lock (under the system temp dir) goes into `dir` too.
        let sup = ChildGuard::spawn_cmd(
            Command::new(&up)
                .args([
                    "-c",
                    dir.join("config.toml").to_str().unwrap(),
                    "--pid-file",
                    dir.join("sup.pid").to_str().unwrap(),
                ])
                .env("TMPDIR", &dir),
            &up,
        )?;
        Ok(Self {
            prefix,
            dir,
            sup: Some(sup),
            _tmp: tmp,
        })
    }

    fn log(&self) -> String {
        std::fs::read_to_string(self.dir.join("state/logs/supervisor.log")).unwrap_or_default()
    }

    fn status(&self) -> Result<(Value, i32)> {
        let out = Command::new(release_bin("gdgr")?)
            .args(["status", "--json", "--wait", "1", "--prefix", &self.prefix])
            .output()?;
        let v: Value = serde_json::from_slice(&out.stdout)
            .with_context(|| format!("status output: {}", String::from_utf8_lossy(&out.stdout)))?;
        Ok((v, out.status.code().unwrap_or(-1)))
    }

    /// Polls `gdgr status` until `cond` holds for the children array.
    fn wait_status(&self, what: &str, cond: impl Fn(&[Value]) -> bool) -> Result<Vec<Value>> {
        let deadline = Instant::now() + T;
        let mut last = Value::Null;
        while Instant::now() < deadline {
            let (v, _) = self.status()?;
            if let Some(children) = v["supervisor"]["children"].as_array()
                && cond(children)
            {
                return Ok(children.clone());
            }
            last = v;
            std::thread::sleep(Duration::from_millis(100));
        }
        bail!(
            "{what}: not reached within {T:?}; last status {last:#}\nlog:\n{}",
            self.log()
        )
    }

    fn marks(&self, name: &str) -> Vec<u32> {
        std::fs::read_to_string(self.dir.join("marks").join(name))
            .unwrap_or_default()
            .lines()
            .filter_map(|l| l.trim().parse().ok())
            .collect()
    }

    fn all_started_pids(&self) -> Vec<u32> {
        let mut pids = Vec::new();
        for e in std::fs::read_dir(self.dir.join("marks"))
            .into_iter()
            .flatten()
            .flatten()
        {
            let n = e.file_name().to_string_lossy().into_owned();
            if n.ends_with(".started") {
                pids.extend(self.marks(&n));
            }
        }
        pids
    }
}

impl Drop for Deployment {
    fn drop(&mut self) {
        if let Some(sup) = self.sup.take() {
            let _ = send_signal(sup.id(), libc::SIGTERM);
            let _ = sup.wait_exit(Duration::from_secs(10));
        }
        for pid in self.all_started_pids() {
            let _ = send_signal(pid, libc::SIGKILL);
        }
    }
}

fn alive(pid: u32) -> bool {
    // kill(pid, 0) also succeeds on zombies; a reaped child is gone.
    let exists = send_signal(pid, 0).is_ok();
    let zombie = std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .is_ok_and(|s| s.split(") ").nth(1).is_some_and(|r| r.starts_with('Z')));
    exists && !zombie
}

fn find<'a>(children: &'a [Value], kind: &str, instance: u64) -> &'a Value {
    children
        .iter()
        .find(|c| c["kind"] == kind && c["instance"] == instance)
        .unwrap_or_else(|| panic!("no {kind}-{instance} in {children:?}"))
}

fn all_up(children: &[Value]) -> bool {
    children.len() == 5 && children.iter().all(|c| c["health"] == "up")
}

fn no_extra(_: &str) -> Vec<String> {
    Vec::new()
}

#[test]
fn all_children_come_up_and_status_shows_them() -> Result<()> {
    let d = Deployment::start("up", &no_extra)?;
    let children = d.wait_status("all five up", all_up)?;
    let (v, code) = d.status()?;
    assert_eq!(code, 0, "gdgr status exit code with a supervisor running");
    assert!(v["supervisor"]["pid"].as_u64().unwrap() > 0);
    for (kind, n) in [
        ("adapter", 1),
        ("learner", 1),
        ("simulator", 2),
        ("recognizer", 1),
    ] {
        for i in 0..n {
            let c = find(&children, kind, i);
            assert_eq!(c["restarts"], 0);
            assert_eq!(c["state"], "ready");
            assert!(c["pid"].as_u64().unwrap() > 0);
            assert!(c["last_beat_age_ms"].as_u64().unwrap() < HEARTBEAT_TIMEOUT_MS);
        }
    }
    // Each child got its own --instance and log file.
    assert_eq!(d.marks("simulator-1.started").len(), 1);
    let log = d.log();
    assert_eq!(log.matches("child started").count(), 5, "{log}");
    Ok(())
}

#[test]
fn a_killed_child_is_restarted_with_backoff() -> Result<()> {
    let d = Deployment::start("kill", &no_extra)?;
    let children = d.wait_status("all five up", all_up)?;
    let old = find(&children, "learner", 0)["pid"].as_u64().unwrap();
    let t0 = Instant::now();
    send_signal(u32::try_from(old)?, libc::SIGKILL)?;
    let children = d.wait_status("learner restarted", |c| {
        let l = find(c, "learner", 0);
        l["restarts"] == 1 && l["health"] == "up" && l["pid"].as_u64() != Some(old)
    })?;
    let latency = t0.elapsed();
    let l = find(&children, "learner", 0);
    assert_eq!(l["last_exit_code"], -2, "killed by a signal");
    assert!(
        latency >= Duration::from_millis(BACKOFF_MS),
        "restarted after {latency:?}, before the {BACKOFF_MS} ms backoff"
    );
    eprintln!("kill -9 to restarted child up (status seen): {latency:?}");
    let log = d.log();
    assert!(
        log.lines()
            .any(|l| l.contains("restarting child after backoff") && l.contains("learner-0")),
        "no restart line in the log:\n{log}"
    );
    assert!(
        log.lines()
            .any(|l| l.contains("child exited unexpectedly") && l.contains("signal 9"))
    );
    // The others were not touched.
    for c in &children {
        if c["kind"] != "learner" {
            assert_eq!(c["restarts"], 0, "{c}");
        }
    }
    Ok(())
}

#[test]
fn a_hung_child_is_detected_and_restarted() -> Result<()> {
    // The child's --once marker file, in a directory removed when the test ends (declared
    // before the deployment, so it drops after the children are killed).
    let once_dir = tempfile::Builder::new()
        .prefix(&format!("gdgr-hang-once-{}-", unique_prefix("h")))
        .tempdir()?;
    let dir_once = once_dir.path().join("once");
    let once = dir_once.display().to_string();
    let d = Deployment::start("hang", &|kind| {
        if kind == "recognizer" {
            vec![
                "--hang-after".into(),
                "1".into(),
                "--once".into(),
                once.clone(),
            ]
        } else {
            Vec::new()
        }
    })?;
    let t0 = Instant::now();
    let children = d.wait_status("recognizer restarted after hanging", |c| {
        let r = find(c, "recognizer", 0);
        r["restarts"] == 1 && r["health"] == "up"
    })?;
    eprintln!(
        "hang (1 s after start) to restarted child up: {:?}",
        t0.elapsed()
    );
    let _ = std::fs::remove_file(&dir_once);
    assert_eq!(find(&children, "recognizer", 0)["last_exit_code"], -2);
    assert_eq!(d.marks("recognizer-0.started").len(), 2);
    let log = d.log();
    assert!(
        log.lines()
            .any(|l| l.contains("child hung") && l.contains("recognizer-0")),
        "no hang line in the log:\n{log}"
    );
    Ok(())
}

/// The whole deployment stopped (SIGSTOP: a paused container or VM, a debugger) for longer
/// than the heartbeat timeout and continued: the supervisor sees that it did not run itself,
/// and kills nobody for the silence of the pause.
#[test]
fn a_paused_deployment_resumes_without_restarts() -> Result<()> {
    let d = Deployment::start("pause", &no_extra)?;
    let children = d.wait_status("all five up", all_up)?;
    let sup = d.sup.as_ref().context("supervisor")?.id();
    let mut pids = vec![sup];
    pids.extend(
        children
            .iter()
            .map(|c| u32::try_from(c["pid"].as_u64().unwrap()).unwrap()),
    );
    for &p in &pids {
        send_signal(p, libc::SIGSTOP)?;
    }
    std::thread::sleep(Duration::from_millis(3 * HEARTBEAT_TIMEOUT_MS));
    // the supervisor first, as a resumed machine may schedule it
    for &p in &pids {
        send_signal(p, libc::SIGCONT)?;
    }
    std::thread::sleep(Duration::from_millis(2 * HEARTBEAT_TIMEOUT_MS));
    let children = d.wait_status("all five up after the pause", all_up)?;
    for c in &children {
        assert_eq!(c["restarts"], 0, "restarted after the pause: {c}");
    }
    assert!(
        pids.iter().all(|&p| alive(p)),
        "a process ended in the pause"
    );
    let log = d.log();
    assert!(
        log.contains("the supervisor did not run for a while"),
        "no pause line in the log:\n{log}"
    );
    Ok(())
}

fn mtime(p: &Path) -> Result<std::time::SystemTime> {
    Ok(std::fs::metadata(p)
        .with_context(|| p.display().to_string())?
        .modified()?)
}

#[test]
fn sigterm_drains_in_order_and_kills_stragglers() -> Result<()> {
    let mut d = Deployment::start("drain", &|kind| {
        if kind == "learner" {
            vec!["--ignore-sigterm".into()]
        } else {
            Vec::new()
        }
    })?;
    d.wait_status("all five up", all_up)?;
    let pids = d.all_started_pids();
    assert_eq!(pids.len(), 5);
    let sup = d.sup.take().unwrap();
    let t0 = Instant::now();
    send_signal(sup.id(), libc::SIGTERM)?;
    let status = sup.wait_exit(Duration::from_millis(DRAIN_MS) + Duration::from_secs(5))?;
    let took = t0.elapsed();
    eprintln!("SIGTERM to supervisor exit (one straggler): {took:?}");
    assert_eq!(status.code(), Some(0), "supervisor exit status {status:?}");
    assert!(
        took < Duration::from_millis(DRAIN_MS) + Duration::from_secs(1),
        "took {took:?}, drain timeout {DRAIN_MS} ms"
    );
    for pid in &pids {
        assert!(!alive(*pid), "child {pid} still alive");
    }
    let m = |n: &str| d.dir.join("marks").join(format!("{n}.term"));
    for n in [
        "recognizer-0",
        "simulator-0",
        "simulator-1",
        "learner-0",
        "adapter-0",
    ] {
        assert_eq!(d.marks(&format!("{n}.term")).len(), 1, "{n} got no SIGTERM");
    }
    // Order: recognizer, simulators, learner, adapter last.
    assert!(mtime(&m("recognizer-0"))? <= mtime(&m("simulator-0"))?);
    assert!(mtime(&m("simulator-1"))? <= mtime(&m("learner-0"))?);
    assert!(mtime(&m("learner-0"))? <= mtime(&m("adapter-0"))?);
    let log = d.log();
    assert!(
        log.lines()
            .any(|l| l.contains("SIGKILL") && l.contains("learner-0")),
        "the straggler was not killed:\n{log}"
    );
    // No supervisor any more: gdgr status says so with exit code 1 (and opens the store itself).
    let (v, code) = d.status()?;
    assert_eq!(code, 1);
    assert!(v["supervisor"].is_null());
    Ok(())
}

#[test]
fn a_second_supervisor_on_the_same_prefix_is_refused() -> Result<()> {
    let d = Deployment::start("twice", &no_extra)?;
    d.wait_status("all five up", all_up)?;
    // Same prefix, another state dir and pid file: the prefix lock refuses it.
    let other = d.dir.join("other");
    let out = Command::new(release_bin("gdgr-supervisor")?)
        .args(["--config", d.dir.join("config.toml").to_str().unwrap()])
        .args(["--state", other.to_str().unwrap()])
        .env("TMPDIR", &d.dir)
        .stdin(Stdio::null())
        .output()?;
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "stderr: {err}");
    assert!(err.contains("already supervised"), "stderr: {err}");
    // And through gdgr-up with the same pid file too.
    let out = Command::new(repo_root().join("deploy/gdgr-up"))
        .args(["-c", d.dir.join("config.toml").to_str().unwrap()])
        .args(["--pid-file", d.dir.join("sup.pid").to_str().unwrap()])
        .env("TMPDIR", &d.dir)
        .stdin(Stdio::null())
        .output()?;
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("already runs"));
    // The first one is unharmed.
    d.wait_status("still all up", |c| {
        all_up(c) && c.iter().all(|c| c["restarts"] == 0)
    })?;
    Ok(())
}

#[test]
fn detached_start_and_gdgr_down() -> Result<()> {
    release_bin("gdgr-supervisor")?;
    let prefix = unique_prefix("detach");
    let tmp = tempfile::Builder::new()
        .prefix(&format!("gdgr-sup-{prefix}-"))
        .tempdir()?;
    let dir = tmp.path().to_path_buf();
    std::fs::create_dir_all(dir.join("marks"))?;
    std::fs::write(
        dir.join("config.toml"),
        Deployment::config(&prefix, &dir, &no_extra),
    )?;
    let pid_file = dir.join("sup.pid");
    let up = Command::new(repo_root().join("deploy/gdgr-up"))
        .args(["-c", dir.join("config.toml").to_str().unwrap(), "--detach"])
        .args(["--pid-file", pid_file.to_str().unwrap()])
        .env("TMPDIR", &dir)
        .stdin(Stdio::null())
        .output()?;
    assert_eq!(
        up.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&up.stderr)
    );
    let d = Deployment {
        prefix,
        dir: dir.clone(),
        sup: None,
        _tmp: tmp,
    };
    d.wait_status("all five up", all_up)?;
    let pid: u32 = std::fs::read_to_string(&pid_file)?.trim().parse()?;
    let down = Command::new(repo_root().join("deploy/gdgr-down"))
        .args(["--pid-file", pid_file.to_str().unwrap(), "--timeout", "15"])
        .output()?;
    assert_eq!(
        down.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&down.stderr)
    );
    assert!(!alive(pid));
    assert!(!pid_file.exists());
    for p in d.all_started_pids() {
        assert!(!alive(p), "child {p} still alive");
    }
    // Stopping again: nothing to stop.
    let again = Command::new(repo_root().join("deploy/gdgr-down"))
        .args(["--pid-file", pid_file.to_str().unwrap()])
        .output()?;
    assert_eq!(again.status.code(), Some(1));
    Ok(())
}
