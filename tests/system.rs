//! The whole system, as a user deploys it: the supervisor started through `deploy/gdgr-up`
//! with the real services (simulator, learner, adapter, recognizer), then `gdgr run` driving a
//! task sequence over the live feed.
//!
//! * A short sequence: every task ends with a recognized goal, the gr_libs tasks correctly; a
//!   second run on the same store performs no training and every goal is a cache hit.
//! * Kill -9 of each service once while a task is in flight: the supervisor restarts it, the
//!   sequence completes, the restarts show in `gdgr status` and the log, and the store holds
//!   every completed task after a clean shutdown.
//!
//! Needs the release binaries (`cargo test --release --workspace` builds them).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use gdgr_tests::{ChildGuard, release_bin, release_dir, repo_root, send_signal, unique_prefix};
use serde_json::Value;

/// One deployment at a time: two would fight over the 2 cores and time out.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

const KINDS: [&str; 4] = ["simulator", "learner", "adapter", "recognizer"];

struct System {
    prefix: String,
    dir: PathBuf,
    sup: Option<ChildGuard>,
    /// Removes `dir` on drop: a field, so after `Drop::drop` has stopped the supervisor.
    _tmp: tempfile::TempDir,
}

impl System {
    fn state(&self) -> PathBuf {
        self.dir.join("state")
    }

    fn start(tag: &str) -> Result<Self> {
        Self::start_with(tag, &[])
    }

    /// [`System::start`] with extra arguments per child kind (`(kind, args)`).
    fn start_with(tag: &str, extra: &[(&str, &[&str])]) -> Result<Self> {
        let gdgr_up = repo_root().join("deploy/gdgr-up");
        release_bin("gdgr-supervisor")?;
        for k in KINDS {
            release_bin(&format!("gdgr-{k}"))?;
        }
        let prefix = unique_prefix(tag);
        let tmp = tempfile::Builder::new()
            .prefix(&format!("gdgr-sys-{prefix}-"))
            .tempdir()?;
        let dir = tmp.path().to_path_buf();
        let mut cfg = format!(
            "prefix = \"{prefix}\"\nstate_dir = \"{}\"\nlog_level = \"info\"\nbin_dir = \"{}\"\n\
             heartbeat_timeout_ms = 10000\ndrain_timeout_ms = 20000\nstatus_period_ms = 500\n\
             [restart]\nbackoff_initial_ms = 300\nbackoff_max_ms = 3000\nbackoff_multiplier = 2.0\n\
             limit = 5\nwindow_secs = 60\n",
            dir.join("state").display(),
            release_dir().display()
        );
        for k in KINDS {
            let args: Vec<String> = extra
                .iter()
                .filter(|(kind, _)| *kind == k)
                .flat_map(|(_, a)| a.iter().map(|x| format!("{x:?}")))
                .collect();
            cfg += &format!(
                "[children.{k}]\nenabled = true\nbinary = \"gdgr-{k}\"\ncount = 1\nargs = [{}]\n",
                args.join(", ")
            );
        }
        let cfg_path = dir.join("deploy.toml");
        std::fs::write(&cfg_path, cfg)?;
        // TMPDIR: the supervisor's prefix lock and the services' scratch folders (under the
        // system temp dir) go into `dir` too.
        let sup = ChildGuard::spawn_cmd(
            Command::new(&gdgr_up)
                .current_dir(repo_root())
                .args([
                    "-c",
                    cfg_path.to_str().context("temp path")?,
                    "--pid-file",
                    dir.join("sup.pid").to_str().context("temp path")?,
                ])
                .env("TMPDIR", &dir),
            &gdgr_up,
        )?;
        let sys = Self {
            prefix,
            dir,
            sup: Some(sup),
            _tmp: tmp,
        };
        sys.wait_until("every service up", Duration::from_secs(90), |st| {
            KINDS
                .iter()
                .all(|k| child(st, k).is_some_and(|c| c["health"] == "up"))
        })?;
        Ok(sys)
    }

    fn status(&self) -> Result<Value> {
        let out = Command::new(release_bin("gdgr")?)
            .args(["status", "--json", "--wait", "1", "--prefix", &self.prefix])
            .arg("--state")
            .arg(self.state())
            .output()?;
        serde_json::from_slice(&out.stdout).with_context(|| {
            format!(
                "gdgr status --json printed no JSON: {}",
                String::from_utf8_lossy(&out.stderr)
            )
        })
    }

    fn wait_until(
        &self,
        what: &str,
        timeout: Duration,
        ok: impl Fn(&Value) -> bool,
    ) -> Result<Value> {
        let deadline = Instant::now() + timeout;
        let mut last = Value::Null;
        while Instant::now() < deadline {
            if let Ok(st) = self.status() {
                if ok(&st) {
                    return Ok(st);
                }
                last = st;
            }
            std::thread::sleep(Duration::from_millis(200));
        }
        bail!("{what}: not within {timeout:?}; last status {last:#}")
    }

    fn run_command(&self, tasks: &str, out: &str) -> Result<Command> {
        self.run_tasks(&repo_root().join("tests/data/system").join(tasks), out)
    }

    fn run_tasks(&self, tasks: &Path, out: &str) -> Result<Command> {
        let mut c = Command::new(release_bin("gdgr")?);
        c.current_dir(repo_root())
            .args(["run", "--json", "--prefix", &self.prefix])
            .arg("--state")
            .arg(self.state())
            .arg("--tasks")
            .arg(tasks)
            .arg("--out")
            .arg(self.dir.join(out))
            .env("GDGR_LOG", "warn");
        Ok(c)
    }

    fn log(&self) -> String {
        std::fs::read_to_string(self.state().join("logs/supervisor.log")).unwrap_or_default()
    }

    /// SIGTERM to the supervisor; it must exit 0 (children drained, store flushed).
    fn stop(&mut self) -> Result<()> {
        let sup = self.sup.take().context("already stopped")?;
        send_signal(sup.id(), libc::SIGTERM)?;
        let st = sup.wait_exit(Duration::from_secs(60))?;
        ensure!(st.success(), "the supervisor exited with {st}");
        Ok(())
    }
}

impl Drop for System {
    fn drop(&mut self) {
        if let Some(sup) = self.sup.take() {
            let _ = send_signal(sup.id(), libc::SIGTERM);
            let _ = sup.wait_exit(Duration::from_secs(30));
        }
    }
}

fn child<'a>(status: &'a Value, kind: &str) -> Option<&'a Value> {
    status["supervisor"]["children"]
        .as_array()?
        .iter()
        .find(|c| {
            c["kind"]
                .as_str()
                .is_some_and(|k| k.eq_ignore_ascii_case(kind))
        })
}

fn summary(out: &Output) -> Result<Vec<Value>> {
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout
        .lines()
        .rev()
        .find(|l| l.starts_with('['))
        .with_context(|| {
            format!(
                "gdgr run printed no JSON summary; stderr:\n{}",
                String::from_utf8_lossy(&out.stderr)
            )
        })?;
    Ok(serde_json::from_str::<Vec<Value>>(line)?)
}

fn decisions(results: &[Value]) -> Vec<String> {
    results
        .iter()
        .flat_map(|r| r["decisions"].as_array().cloned().unwrap_or_default())
        .map(|d| d["kind"].as_str().unwrap_or("?").to_string())
        .collect()
}

fn check_all_recognized(results: &[Value], stderr: &str) -> Result<()> {
    for r in results {
        let name = r["task"]["name"].as_str().unwrap_or("?");
        ensure!(
            r["error"].is_null() && r["recognized"].is_u64(),
            "task {name} ended without a recognized goal: {}\n{stderr}",
            r["error"]
        );
    }
    Ok(())
}

#[test]
fn a_task_sequence_is_recognized_live_and_a_second_run_hits_the_cache() -> Result<()> {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut sys = System::start("run")?;

    let first = sys.run_command("tasks.toml", "run1")?.output()?;
    let err1 = String::from_utf8_lossy(&first.stderr).to_string();
    ensure!(first.status.success(), "first gdgr run failed:\n{err1}");
    let r1 = summary(&first)?;
    ensure!(r1.len() == 3, "3 tasks expected, got {}", r1.len());
    check_all_recognized(&r1, &err1)?;
    for r in &r1[..2] {
        ensure!(
            r["correct"] == true,
            "the easy gr_libs task {} was not recognized correctly:\n{err1}",
            r["task"]["name"]
        );
    }
    let d1 = decisions(&r1);
    ensure!(
        !d1.is_empty() && d1.iter().all(|d| d != "Refused"),
        "first run decisions: {d1:?}"
    );
    ensure!(
        r1[0]["decisions"]
            .as_array()
            .is_some_and(|d| d.iter().all(|x| x["kind"] != "CacheHit")),
        "a fresh store cannot hit its cache on the first task: {:?}",
        r1[0]["decisions"]
    );
    for f in ["summary.md", "summary.json", "task-01-L1.svg"] {
        ensure!(sys.dir.join("run1").join(f).is_file(), "run1/{f} missing");
    }

    let second = sys.run_command("tasks.toml", "run2")?.output()?;
    let err2 = String::from_utf8_lossy(&second.stderr).to_string();
    ensure!(second.status.success(), "second gdgr run failed:\n{err2}");
    let r2 = summary(&second)?;
    check_all_recognized(&r2, &err2)?;
    let d2 = decisions(&r2);
    ensure!(
        d2.len() == d1.len() && d2.iter().all(|d| d == "CacheHit"),
        "the second run must hit the cache for every goal: {d2:?}\n{err2}"
    );
    ensure!(
        err2.contains("every goal was a cache hit"),
        "the second run must say it reused the store:\n{err2}"
    );
    // (A cache hit reports the cached evaluation as its evidence; that no rollout ran for it is
    // counted by shared/adapt's tests.)
    let st = sys.status()?;
    ensure!(
        st["store"]["tasks"].as_u64().unwrap_or(0) >= 6,
        "the store must hold both runs' tasks: {st:#}"
    );

    // A task started at the recognizer by `gdgr feed` (the store owner never adapted it): its
    // trace still teaches the store the observed agent.
    let trace = sys.dir.join("feed.csv");
    gdgr_tests::demo_trace(&trace)?;
    let fed = Command::new(release_bin("gdgr")?)
        .current_dir(repo_root())
        .args([
            "feed",
            "--prefix",
            &sys.prefix,
            "--task",
            "4242",
            "--goal-cells",
            "4x4,7x3,3x7",
        ])
        .args(["--agent", "walker", "--timeout", "30", "--observations"])
        .arg(&trace)
        .output()?;
    let fed_out = String::from_utf8_lossy(&fed.stdout).to_string();
    ensure!(
        fed.status.success() && fed_out.contains("final posterior: goal 1"),
        "gdgr feed: {fed_out}\n{}",
        String::from_utf8_lossy(&fed.stderr)
    );
    let deadline = Instant::now() + Duration::from_secs(30);
    // ... and its outcome is acknowledged as not kept (no adaptation record), not refused.
    for line in [
        "learned the observed agent from its trace",
        "keeps no record of it (a task it did not adapt)",
    ] {
        while !logs(&sys.state()).contains(line) {
            ensure!(
                Instant::now() < deadline,
                "not logged within 30 s of the fed trace: {line:?}\n{}",
                logs(&sys.state())
            );
            std::thread::sleep(Duration::from_millis(200));
        }
    }
    ensure!(
        !logs(&sys.state()).contains("the store owner refused it"),
        "a refusal in the logs:\n{}",
        logs(&sys.state())
    );
    sys.stop()?;
    let inspect = Command::new(release_bin("gdgr")?)
        .args(["store", "inspect", "--state"])
        .arg(sys.state())
        .output()?;
    let text = String::from_utf8_lossy(&inspect.stdout).to_string();
    let walker = text.lines().find(|l| l.starts_with("walker "));
    ensure!(
        inspect.status.success()
            && walker.is_some_and(|l| l.split_whitespace().nth(1) == Some("1")),
        "gdgr store inspect must list walker with 1 demonstration:\n{text}"
    );
    Ok(())
}

/// Tasks across domains through the live services: the shipped `config/tasks/mixed.toml`
/// (four_rooms, the two_corridors map file, the built-in medium map) with the adapter on tiny
/// budgets.
/// The first run decides each new domain once (measured, trained in the learner process while
/// the task waits on pending replies), recognizes every task, and
/// names each domain's decision in its summary; the second run on the same store finds every
/// domain known and every goal cached; `gdgr domains` lists the three domains with their
/// decisions.
#[test]
fn a_mixed_sequence_decides_each_domain_once_and_a_second_run_reuses_every_domain() -> Result<()> {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let tiny = repo_root().join("tests/data/system/adapt_tiny.toml");
    let tiny = tiny.to_str().context("path")?;
    let mut sys = System::start_with("mixed", &[("adapter", &["--config", tiny])])?;
    let mixed = repo_root().join("config/tasks/mixed.toml");
    let domain_of = |r: &Value| r["task"]["domain_hash"].as_u64().unwrap_or(0);

    let first = sys.run_tasks(&mixed, "mixed1")?.output()?;
    let err1 = String::from_utf8_lossy(&first.stderr).to_string();
    ensure!(first.status.success(), "first gdgr run failed:\n{err1}");
    let r1 = summary(&first)?;
    ensure!(r1.len() == 6, "6 tasks expected, got {}", r1.len());
    check_all_recognized(&r1, &err1)?;
    let mut seen = std::collections::HashMap::new();
    for r in &r1 {
        let d = &r["domain"];
        let name = r["task"]["name"].as_str().unwrap_or("?");
        let first_of_domain = !seen.contains_key(&domain_of(r));
        let map = r["task"]["map"].as_str().unwrap_or("?");
        if map == "four_rooms" {
            ensure!(
                d["cache_hit"] == true && d["decision"] == "imported",
                "{name}: the imported policy's domain is known: {d}"
            );
        } else if first_of_domain {
            ensure!(
                d["cache_hit"] == false
                    && ["zero_shot", "transfer", "from_scratch"]
                        .contains(&d["decision"].as_str().unwrap_or("")),
                "{name}: a new domain is decided on its first task: {d}\n{err1}"
            );
            // trained in the learner process while the task waited (pending replies)
            if d["train_updates"].as_u64().unwrap_or(0) > 0 {
                ensure!(
                    d["trainer"] == "learner" && d["wait_secs"].as_f64().unwrap_or(0.0) > 0.0,
                    "{name}: a new domain trained in the learner, the task waiting: {d}\n{err1}"
                );
            }
        } else {
            ensure!(
                d["cache_hit"] == true,
                "{name}: a domain decided before is known: {d}"
            );
        }
        seen.insert(domain_of(r), d["decision"].clone());
    }
    ensure!(seen.len() == 3, "three domains expected: {seen:?}");
    ensure!(
        err1.contains("| domain | map | decision |") && err1.contains("two_corridors"),
        "the summary names each domain's decision:\n{err1}"
    );

    let second = sys.run_tasks(&mixed, "mixed2")?.output()?;
    let err2 = String::from_utf8_lossy(&second.stderr).to_string();
    ensure!(second.status.success(), "second gdgr run failed:\n{err2}");
    let r2 = summary(&second)?;
    check_all_recognized(&r2, &err2)?;
    for r in &r2 {
        ensure!(
            r["domain"]["cache_hit"] == true && r["domain"]["decision"] == seen[&domain_of(r)],
            "second run: every domain known with its first decision: {}",
            r["domain"]
        );
    }
    let d2 = decisions(&r2);
    ensure!(
        !d2.is_empty() && d2.iter().all(|d| d == "CacheHit"),
        "second run: every goal a cache hit: {d2:?}\n{err2}"
    );
    ensure!(
        err2.contains("every domain and every goal was a cache hit"),
        "the second run says it reused the store:\n{err2}"
    );
    sys.stop()?;
    let listed = Command::new(release_bin("gdgr")?)
        .args(["domains", "--json", "--state"])
        .arg(sys.state())
        .output()?;
    ensure!(
        listed.status.success(),
        "gdgr domains: {}",
        String::from_utf8_lossy(&listed.stderr)
    );
    let rows: Vec<Value> = serde_json::from_slice(&listed.stdout)?;
    // the tasks' three domains, and the candidate policies of `domain_candidates` (the
    // transferable policy, policies/transfer) imported as the policies of their own domains
    let task_domains: std::collections::HashSet<String> =
        seen.keys().map(|h| format!("{h:016x}")).collect();
    let (rows, candidates): (Vec<Value>, Vec<Value>) = rows
        .into_iter()
        .partition(|r| task_domains.contains(r["domain"].as_str().unwrap_or("")));
    ensure!(
        rows.len() == 3,
        "gdgr domains lists the 3 task domains: {rows:?}"
    );
    ensure!(
        candidates
            .iter()
            .all(|r| r["decision"] == "imported" && r["tasks"].as_u64() == Some(0)),
        "the other domains are imported candidates without tasks: {candidates:?}"
    );
    for row in &rows {
        ensure!(
            row["gc_version"].is_u64()
                && row["decision"].is_string()
                && row["tasks"].as_u64().unwrap_or(0) >= 4
                && row["goals_cached"].as_u64().unwrap_or(0) >= 3,
            "each domain: its policy, decision, goals cached and 4 tasks (2 per run): {row}"
        );
    }
    Ok(())
}

/// Every log file of a deployment's state dir, concatenated.
fn logs(state: &Path) -> String {
    let mut all = String::new();
    if let Ok(dir) = std::fs::read_dir(state.join("logs")) {
        for e in dir.flatten() {
            all += &std::fs::read_to_string(e.path()).unwrap_or_default();
        }
    }
    all
}

#[test]
fn killing_each_service_mid_task_loses_nothing() -> Result<()> {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut sys = System::start("kill")?;
    let err_path = sys.dir.join("run.stderr");
    // stdout to a file too: the JSON summary outgrows a pipe's 64 KiB buffer, and a pipe
    // nobody reads until the run exits would block the run on its last write
    let out_path = sys.dir.join("run.stdout");
    let mut run = sys
        .run_command("tasks_slow.toml", "run")?
        .stdout(std::fs::File::create(&out_path)?)
        .stderr(std::fs::File::create(&err_path)?)
        .spawn()?;
    let streaming = |p: &Path| {
        std::fs::read_to_string(p)
            .unwrap_or_default()
            .matches("agent streaming")
            .count()
    };
    let mut killed = Vec::new();
    for kind in ["recognizer", "adapter", "simulator", "learner"] {
        // wait for a task in flight (a trace streaming that started after the last kill)
        let seen = streaming(&err_path);
        let deadline = Instant::now() + Duration::from_secs(120);
        while streaming(&err_path) <= seen && Instant::now() < deadline {
            ensure!(
                run.try_wait()?.is_none(),
                "gdgr run ended before {kind} could be killed:\n{}",
                std::fs::read_to_string(&err_path).unwrap_or_default()
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        std::thread::sleep(Duration::from_millis(500));
        let st = sys.status()?;
        let c = child(&st, kind).with_context(|| format!("no {kind} in {st:#}"))?;
        let pid = c["pid"].as_u64().context("pid")? as u32;
        let restarts = c["restarts"].as_u64().unwrap_or(0);
        send_signal(pid, libc::SIGKILL)?;
        killed.push((kind, pid));
        sys.wait_until(
            &format!("{kind} restarted after kill -9 of pid {pid}"),
            Duration::from_secs(60),
            |st| {
                child(st, kind).is_some_and(|c| {
                    c["restarts"].as_u64().unwrap_or(0) > restarts
                        && c["health"] == "up"
                        && c["pid"].as_u64() != Some(pid as u64)
                })
            },
        )?;
    }
    let deadline = Instant::now() + Duration::from_secs(600);
    let status = loop {
        if let Some(s) = run.try_wait()? {
            break s;
        }
        ensure!(Instant::now() < deadline, "gdgr run did not finish");
        std::thread::sleep(Duration::from_millis(200));
    };
    let stdout = std::fs::read(&out_path)?;
    let stderr = std::fs::read_to_string(&err_path)?;
    ensure!(
        status.success(),
        "gdgr run failed after the kills {killed:?}:\n{stderr}"
    );
    let out = Output {
        status,
        stdout,
        stderr: stderr.clone().into_bytes(),
    };
    let results = summary(&out)?;
    ensure!(results.len() == 5, "5 tasks expected");
    check_all_recognized(&results, &stderr)?;

    let st = sys.status()?;
    let log = sys.log();
    for (kind, pid) in &killed {
        let c = child(&st, kind).context("child")?;
        ensure!(
            c["restarts"].as_u64().unwrap_or(0) >= 1,
            "{kind}'s restart must show in gdgr status: {c}"
        );
        ensure!(
            log.lines().any(|l| l.contains("child exited unexpectedly")
                && l.contains(&format!("{kind}-0"))
                && l.contains(&pid.to_string())),
            "the supervisor log must record the kill of {kind} (pid {pid}):\n{log}"
        );
    }
    sys.stop()?;
    // After a clean shutdown the store (opened by `gdgr status` itself now) holds every task
    // that completed: their outcomes were acknowledged only once durable.
    let out = Command::new(release_bin("gdgr")?)
        .args(["status", "--json", "--wait", "0.5", "--prefix", &sys.prefix])
        .arg("--state")
        .arg(sys.state())
        .output()?;
    let st: Value = serde_json::from_slice(&out.stdout)?;
    let tasks = st["store"]["tasks"].as_u64().unwrap_or(0);
    ensure!(
        tasks >= results.len() as u64,
        "the store holds {tasks} tasks, fewer than the {} completed: {st:#}",
        results.len()
    );
    Ok(())
}
