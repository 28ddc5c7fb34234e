//! Fail fast, with the cause (issue 12): every way the services can fail `gdgr run` ends it
//! within seconds, with the failed process's own error, the log path (which exists) and a
//! meaningful exit code; the files a deployment leaves are private and its lock files go away on
//! a clean stop; a SIGKILLed deployment's iceoryx2 resources do not block the next one.
//!
//! The elapsed-time bounds are failure deadlines (the issue asks for 5 s), asserted at 10 s for
//! CI noise; they are not speed targets.
//!
//! Needs the release binaries (`cargo test --release --workspace` builds them).

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use gdgr_service::process::ChildProcess;
use gdgr_tests::{release_bin, release_dir, repo_root, send_signal, unique_prefix};

/// One deployment at a time (2 cores).
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
/// The failure deadline asserted (the target is 5 s; see the crate docs).
const DEADLINE: Duration = Duration::from_secs(10);

struct Env {
    dir: PathBuf,
    _tmp: tempfile::TempDir,
}

impl Env {
    fn new(tag: &str) -> Result<Self> {
        let tmp = tempfile::Builder::new()
            .prefix(&format!("gdgr-fail-{tag}-"))
            .tempdir()?;
        let dir = tmp.path().to_path_buf();
        // gdgr run finds the shipped policy in its working directory.
        std::os::unix::fs::symlink(repo_root().join("policies"), dir.join("policies"))?;
        Ok(Self { dir, _tmp: tmp })
    }

    fn run_dir(&self) -> PathBuf {
        self.dir.join("run")
    }

    /// A deployment file: adapter, one simulator, recognizer (no learner), fast restarts.
    fn config(&self, name: &str, prefix: &str, state: &Path) -> Result<PathBuf> {
        let cfg = format!(
            "prefix = \"{prefix}\"\nstate_dir = \"{}\"\nlog_level = \"info\"\nbin_dir = \"{}\"\n\
             status_period_ms = 500\n[restart]\nbackoff_initial_ms = 200\nbackoff_max_ms = 400\n\
             limit = 2\nwindow_secs = 60\n[children.learner]\nenabled = false\n\
             [children.simulator]\ncount = 1\n",
            state.display(),
            release_dir().display()
        );
        let p = self.dir.join(name);
        std::fs::write(&p, cfg)?;
        Ok(p)
    }

    fn command(&self, program: &Path) -> Command {
        let mut c = Command::new(program);
        c.current_dir(&self.dir)
            .env("GDGR_RUN_DIR", self.run_dir())
            .env_remove("GDGR_PREFIX")
            .env_remove("GDGR_STATE")
            .stdin(Stdio::null());
        c
    }

    /// Starts `gdgr run args` with stderr to a file; returns it and the file.
    fn spawn_run(&self, args: &[&str], tag: &str) -> Result<(ChildProcess, PathBuf)> {
        let err = self.dir.join(format!("{tag}.stderr"));
        let mut c = self.command(&release_bin("gdgr")?);
        c.arg("run")
            .args(["--limit", "1", "--out"])
            .arg(self.dir.join("out"))
            .args(args)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&err)?);
        Ok((ChildProcess::spawn("gdgr run", &mut c)?, err))
    }

    /// `gdgr run args` to its end (at most 120 s): exit code, stderr, elapsed.
    fn run(&self, args: &[&str], tag: &str) -> Result<(Option<i32>, String, Duration)> {
        let t0 = Instant::now();
        let (mut child, err) = self.spawn_run(args, tag)?;
        let st = child
            .wait_timeout(Duration::from_secs(120))?
            .with_context(|| format!("gdgr run {args:?} did not end within 120 s"))?;
        Ok((st.code(), std::fs::read_to_string(err)?, t0.elapsed()))
    }

    /// deploy/gdgr-up --detach with `config`; returns the pid file.
    fn up(&self, config: &Path, tag: &str) -> Result<PathBuf> {
        let pid_file = self.run_dir().join(format!("{tag}.pid"));
        let out = self
            .command(&repo_root().join("deploy/gdgr-up"))
            .arg("-c")
            .arg(config)
            .args(["--detach", "--pid-file"])
            .arg(&pid_file)
            .output()?;
        ensure!(
            out.status.success(),
            "gdgr-up failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        Ok(pid_file)
    }

    fn down(&self, pid_file: &Path) -> Result<()> {
        let out = self
            .command(&repo_root().join("deploy/gdgr-down"))
            .arg("--pid-file")
            .arg(pid_file)
            .output()?;
        ensure!(
            out.status.success(),
            "gdgr-down failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        Ok(())
    }

    /// Waits until `gdgr status` shows every child up.
    fn wait_up(&self, prefix: &str, timeout: Duration) -> Result<()> {
        let deadline = Instant::now() + timeout;
        let mut last = String::new();
        while Instant::now() < deadline {
            let out = self
                .command(&release_bin("gdgr")?)
                .args(["status", "--json", "--wait", "1", "--prefix", prefix])
                .output()?;
            last = String::from_utf8_lossy(&out.stdout).into_owned();
            if let Ok(v) = serde_json::from_str::<serde_json::Value>(&last)
                && let Some(children) = v["supervisor"]["children"].as_array()
                && !children.is_empty()
                && children.iter().all(|c| c["health"] == "up")
            {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(300));
        }
        bail!("the deployment on {prefix} was not up within {timeout:?}: {last}")
    }
}

fn pid_of(pid_file: &Path) -> Result<u32> {
    Ok(std::fs::read_to_string(pid_file)?.trim().parse()?)
}

fn assert_failed(
    (code, err, took): &(Option<i32>, String, Duration),
    want_code: i32,
    causes: &[&str],
) {
    assert_eq!(*code, Some(want_code), "exit code; stderr:\n{err}");
    for c in causes {
        assert!(err.contains(c), "stderr lacks {c:?}:\n{err}");
    }
    assert!(*took < DEADLINE, "took {took:?}; stderr:\n{err}");
    // Every log folder it names exists.
    for (i, _) in err.match_indices("logs in ") {
        let path = err[i + 8..].split([')', '\n']).next().unwrap_or("");
        assert!(Path::new(path).is_dir(), "{path:?} does not exist:\n{err}");
    }
}

#[test]
fn a_supervisor_that_cannot_start_ends_gdgr_run_with_its_own_error() -> Result<()> {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let env = Env::new("start")?;
    let d = &env.dir;
    std::fs::write(d.join("syntax.toml"), "prefix = \"x\nstate_dir = \"s\"\n")?;
    std::fs::write(d.join("type.toml"), "prefix = \"x\"\nstate_dir = 3\n")?;
    let run = |cfg: &str, tag: &str| {
        let p = unique_prefix(tag);
        env.run(&["--config", cfg, "--prefix", &p, "--state", "st"], tag)
    };
    assert_failed(
        &run("syntax.toml", "syntax")?,
        2,
        &[
            "supervisor",
            "syntax.toml: line 1, column",
            "exited (exit code 2)",
        ],
    );
    assert_failed(
        &run("type.toml", "type")?,
        2,
        &["type.toml: line 2, column 13", "invalid type"],
    );
    assert_failed(
        &run("missing.toml", "missing")?,
        2,
        &["missing.toml: cannot read", "No such file"],
    );

    // The state dir held by a deployment of deploy/gdgr-up (as by another gdgr run): the second
    // supervisor's refusal, with the holder's pid.
    let held = unique_prefix("holder");
    let state = d.join("held-state");
    let cfg = env.config("held.toml", &held, &state)?;
    let pid_file = env.up(&cfg, "holder")?;
    let holder = pid_of(&pid_file)?;
    let other = unique_prefix("second");
    let r = env.run(
        &[
            "--prefix",
            &other,
            "--state",
            state.to_str().context("path")?,
        ],
        "second",
    );
    let stopped = env.down(&pid_file);
    let r = r?;
    assert_failed(
        &r,
        1,
        &[
            "exited (exit code 1)",
            &format!("is already supervised by pid {holder}"),
        ],
    );
    stopped
}

#[test]
fn a_store_the_adapter_cannot_open_ends_gdgr_run_with_the_adapters_error() -> Result<()> {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let env = Env::new("store")?;
    let state = env.dir.join("state");
    std::fs::create_dir_all(&state)?;
    // A store whose sled config is garbage: every open fails.
    std::fs::write(state.join("conf"), b"\x00\xffnot a sled config\x13\x37")?;
    std::fs::write(state.join("db"), b"garbage")?;
    let prefix = unique_prefix("store");
    let cfg = env.config("deploy.toml", &prefix, &state)?;
    let r = env.run(
        &[
            "--config",
            cfg.to_str().context("path")?,
            "--prefix",
            &prefix,
            "--state",
            state.to_str().context("path")?,
        ],
        "store",
    )?;
    let log = state.join("logs/adapter-0.log");
    // A damaged store is the adapter's bad input (exit 2): the supervisor does not restart it,
    // so the command ends at once, whatever the restart limit.
    assert_failed(
        &r,
        2,
        &[
            "adapter-0 exited with code 2",
            &format!("its log: {}", log.display()),
            "opening the store",
        ],
    );
    assert!(log.is_file());
    Ok(())
}

#[test]
fn a_killed_deployment_ends_gdgr_run_and_the_next_one_starts_clean_and_private() -> Result<()> {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let env = Env::new("killed")?;
    let prefix = unique_prefix("killed");
    let state = env.dir.join("state");
    let cfg = env.config("deploy.toml", &prefix, &state)?;
    let pid_file = env.up(&cfg, "first")?;
    env.wait_up(&prefix, Duration::from_secs(90))?;

    // gdgr run attached to it; SIGKILL the supervisor once the task is under way.
    let (mut run, err) = env.spawn_run(&["--prefix", &prefix], "attached")?;
    let deadline = Instant::now() + Duration::from_secs(60);
    while !std::fs::read_to_string(&err)?.contains("== task 1/") {
        ensure!(
            Instant::now() < deadline && run.try_wait()?.is_none(),
            "gdgr run never started its task:\n{}",
            std::fs::read_to_string(&err)?
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    send_signal(pid_of(&pid_file)?, libc::SIGKILL)?;
    let killed = Instant::now();
    let st = run
        .wait_timeout(Duration::from_secs(60))?
        .context("gdgr run did not end after its deployment was killed")?;
    let took = killed.elapsed();
    let text = std::fs::read_to_string(&err)?;
    assert_failed(
        &(st.code(), text, took),
        1,
        &["(killed?)", "the deployment is down", "supervisor.log"],
    );

    // The next deployment on the same prefix comes up: the dead one's iceoryx2 resources and
    // its prefix lock do not stand in the way.
    let state2 = env.dir.join("state2");
    let cfg2 = env.config("deploy2.toml", &prefix, &state2)?;
    let pid_file2 = env.up(&cfg2, "second")?;
    env.wait_up(&prefix, Duration::from_secs(90))?;

    // Private: the state dir and every folder in it 0700, every file 0600; the runtime dir too.
    let mode = |p: &Path| std::fs::metadata(p).map(|m| m.permissions().mode() & 0o777);
    assert_eq!(mode(&env.run_dir())?, 0o700);
    let mut seen = 0;
    let mut stack = vec![state2.clone()];
    while let Some(p) = stack.pop() {
        let m = mode(&p)?;
        if p.is_dir() {
            assert_eq!(m, 0o700, "{}", p.display());
            for e in std::fs::read_dir(&p)? {
                stack.push(e?.path());
            }
        } else {
            assert_eq!(m, 0o600, "{}", p.display());
            seen += 1;
        }
    }
    assert!(seen >= 5, "store, logs and exports: only {seen} files");
    assert!(state2.join("logs/adapter-0.log").is_file());

    // A clean stop: lock and pid files gone, and no ERROR in any log.
    env.down(&pid_file2)?;
    let left: Vec<_> = std::fs::read_dir(env.run_dir())?
        .map(|e| e.map(|e| e.file_name()))
        .collect::<std::io::Result<_>>()?;
    assert!(
        !left
            .iter()
            .any(|n| n.to_string_lossy().starts_with("supervisor-")),
        "lock files left: {left:?}"
    );
    assert!(!pid_file2.exists() && !state2.join("supervisor.lock").exists());
    for e in std::fs::read_dir(state2.join("logs"))? {
        let p = e?.path();
        let text = std::fs::read_to_string(&p)?;
        assert!(
            !text.lines().any(|l| l.contains(" ERROR ")),
            "{}:\n{text}",
            p.display()
        );
    }
    let sup = std::fs::read_to_string(state2.join("logs/supervisor.log"))?;
    assert!(sup.contains("every child stopped"), "{sup}");
    Ok(())
}
