//! The learner's exit code says how a training run ended: 0 its target reached (or no target),
//! 4 (`gdgr_service::exit::STOPPED`) stopped by a signal before it; a `--learner-config` that
//! does not exist is bad input (2), never replaced by the built-in presets.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use gdgr_service::exit::{INPUT, OK, STOPPED};
use gdgr_service::process::send_signal;

/// A prefix and state of this test process alone.
fn prefix(tag: &str) -> String {
    format!("learner-exit-{tag}-{}", std::process::id())
}

fn learner(state: &Path, tag: &str, args: &[&str]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_gdgr-learner"));
    cmd.args(["--prefix", &prefix(tag), "--state"])
        .arg(state)
        .args(["--map", "empty", "--preset", "fast"])
        .args(args)
        .current_dir(state)
        .stdin(Stdio::null());
    cmd
}

/// Waits for a stdout line starting with `what`; the lines so far on timeout.
fn expect_line(lines: &mpsc::Receiver<String>, what: &str, timeout: Duration) -> String {
    let deadline = Instant::now() + timeout;
    let mut seen = Vec::new();
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match lines.recv_timeout(left) {
            Ok(l) if l.starts_with(what) => return l,
            Ok(l) => seen.push(l),
            Err(_) => panic!("no {what:?} line within {timeout:?}; stdout: {seen:?}"),
        }
    }
}

fn stdout_lines(child: &mut Child) -> mpsc::Receiver<String> {
    let out = child.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for l in BufReader::new(out).lines().map_while(Result::ok) {
            if tx.send(l).is_err() {
                break;
            }
        }
    });
    rx
}

fn wait_exit(child: &mut Child, timeout: Duration) -> Option<i32> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s.code();
        }
        if Instant::now() >= deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("gdgr-learner did not exit within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Starts a training run, SIGTERMs it once ready: its exit code and the `done` line.
fn stopped_run(tag: &str, updates: &str) -> (Option<i32>, String, tempfile::TempDir) {
    let state = tempfile::Builder::new()
        .prefix(&format!("gdgr-learner-exit-{tag}-"))
        .tempdir()
        .unwrap();
    let run = state.path().join("run");
    let mut child = learner(state.path(), tag, &["--updates", updates, "--run"])
        .arg(&run)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let lines = stdout_lines(&mut child);
    expect_line(&lines, "ready", Duration::from_secs(60));
    send_signal(child.id(), libc::SIGTERM).unwrap();
    let done = expect_line(&lines, "done", Duration::from_secs(60));
    let code = wait_exit(&mut child, Duration::from_secs(30));
    (code, done, state)
}

#[test]
fn a_signal_before_the_target_is_exit_4_and_without_a_target_exit_0() {
    let (code, done, state) = stopped_run("target", "1000000");
    assert_eq!(code, Some(STOPPED as i32), "{done}");
    assert!(done.contains("stopped=1"), "{done}");
    // the final checkpoint and progress.json say where it stopped
    let progress = std::fs::read_to_string(state.path().join("run/progress.json")).unwrap();
    assert!(progress.contains("\"state\": \"stopped\""), "{progress}");

    // --updates 0 (no --until-success): a run until stopped, so a stop is its end
    let (code, done, _state) = stopped_run("none", "0");
    assert_eq!(code, Some(OK as i32), "{done}");
    assert!(done.contains("stopped=1"), "{done}");
}

#[test]
fn a_missing_learner_config_is_bad_input_naming_it() {
    let state = tempfile::tempdir().unwrap();
    let missing = state.path().join("no-such-learner.toml");
    let o = learner(state.path(), "config", &["--updates", "10", "--run", "run"])
        .arg("--learner-config")
        .arg(&missing)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(INPUT as i32), "{err}");
    assert!(
        err.contains("--learner-config") && err.contains("no-such-learner.toml"),
        "{err}"
    );
    assert!(err.contains("No such file"), "the OS error: {err}");
    // nothing was started or trained
    assert!(!state.path().join("run").exists());

    // without --learner-config (and no config/learner.toml here) the built-in presets are used
    let mut child = learner(state.path(), "preset", &["--updates", "10", "--run", "run"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let lines = stdout_lines(&mut child);
    expect_line(&lines, "ready", Duration::from_secs(60));
    send_signal(child.id(), libc::SIGTERM).unwrap();
    assert_eq!(
        wait_exit(&mut child, Duration::from_secs(60)),
        Some(STOPPED as i32)
    );
}
