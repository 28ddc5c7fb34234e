//! `gdgr train` through the supervisor, as a user runs it: the learner and two simulators under
//! `gdgr-supervisor`, logs in `<run>/logs/`, a killed simulator restarted, Ctrl-C a clean stop,
//! and a learner refusing its input an exit code 2 naming it.
//!
//! Needs the release binaries `gdgr-supervisor`, `gdgr-learner` and `gdgr-simulator` next to
//! `gdgr` (`cargo build --release --workspace --bins`; `cargo test --release --workspace` builds
//! them). The two training tests take turns (each is about 20-40 s on 2 cores alone).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use gdgr_learn::Trainer;
use gdgr_learn::distributed::training_setup;
use gdgr_service::deployment::Deployment;
use gdgr_service::process::{BIN_DIR_ENV, send_signal};

/// The training tests run one at a time: two learners would share the 2 cores.
static TRAINING: Mutex<()> = Mutex::new(());

const FLOOR: f32 = 0.7;
const BEFORE_MAX: f32 = 0.25;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// gdgr-learn's learning-test settings (as tests/distributed_training.rs): fast preset, 64x64
/// nets, 8 worlds, 200-step episodes.
fn sets(extra: &[&str]) -> Vec<String> {
    gdgr_learn::config::LEARNING_TEST_OVERRIDES
        .iter()
        .chain(extra)
        .map(|s| s.to_string())
        .collect()
}

/// `gdgr train` on the empty map into `run`, stdout and stderr into files of `dir`.
fn spawn_train(dir: &Path, run: &Path, updates: u64, sets: &[String]) -> Child {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_gdgr"));
    cmd.args([
        "train",
        "--map",
        "empty",
        "--preset",
        "fast",
        "--simulators",
        "2",
    ])
    .arg("--config")
    .arg(repo().join("config/learner.toml"))
    .arg("--out")
    .arg(run)
    .args([
        "--updates",
        &updates.to_string(),
        "--sim-steps-per-sec",
        "6000",
    ]);
    for s in sets {
        cmd.args(["--set", s]);
    }
    cmd.current_dir(dir)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(dir.join("stdout")).unwrap())
        .stderr(std::fs::File::create(dir.join("stderr")).unwrap())
        .spawn()
        .expect("gdgr runs")
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

/// The pids the supervisor logged starting `child` (e.g. `simulator-1`), in order.
fn started_pids(run: &Path, child: &str) -> Vec<u32> {
    read(&run.join("logs/supervisor.log"))
        .lines()
        .filter(|l| l.contains("child started") && l.contains(&format!("child={child} ")))
        .filter_map(|l| {
            let pid = l.split_whitespace().find_map(|f| f.strip_prefix("pid="))?;
            pid.parse().ok()
        })
        .collect()
}

fn progress_updates(run: &Path) -> u64 {
    let v: serde_json::Value =
        serde_json::from_str(&read(&run.join("progress.json"))).unwrap_or_default();
    v["updates"].as_u64().unwrap_or(0)
}

/// Waits for `ok`, failing with `what`, the output so far and the supervisor's log.
fn wait_until(dir: &Path, run: &Path, what: &str, timeout: Duration, ok: impl Fn() -> bool) {
    let deadline = Instant::now() + timeout;
    while !ok() {
        assert!(
            Instant::now() < deadline,
            "{what}: not within {timeout:?}\nstderr:\n{}\nsupervisor log:\n{}",
            read(&dir.join("stderr")),
            read(&run.join("logs/supervisor.log"))
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// Waits for `child` to exit: its exit code.
fn wait_exit(child: &mut Child, timeout: Duration) -> Option<i32> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s.code();
        }
        if Instant::now() >= deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("gdgr train did not exit within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn alive(pid: u32) -> bool {
    // a zombie is dead too: only its parent (reaped by now) could still see it
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .is_ok_and(|s| s.split_whitespace().nth(2).is_none_or(|st| st != "Z"))
}

#[test]
fn train_learns_under_the_supervisor_and_survives_a_killed_simulator() {
    let _turn = TRAINING.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::Builder::new()
        .prefix("gdgr-cli-train-")
        .tempdir()
        .unwrap();
    let dir = tmp.path();
    let run = dir.join("run");
    let sets = sets(&["eval_every=1000", "checkpoint_every=1000"]);
    // the untrained policy of this seed, measured in process (the learner starts from it)
    let (cfg, maze, env) = training_setup(
        &repo().join("config/learner.toml"),
        "fast",
        &sets,
        "empty",
        None,
    )
    .unwrap();
    let before = Trainer::new(cfg, maze, env, 1).unwrap().evaluate().unwrap();
    assert!(before.success_rate <= BEFORE_MAX, "{before:?}");

    let t0 = Instant::now();
    let mut train = spawn_train(dir, &run, 3000, &sets);
    // mid-run (learning under way), SIGKILL the second simulator: a crash
    wait_until(dir, &run, "1000 updates", Duration::from_secs(60), || {
        progress_updates(&run) >= 1000
    });
    let first = started_pids(&run, "simulator-1");
    assert_eq!(first.len(), 1, "{first:?}");
    send_signal(first[0], libc::SIGKILL).unwrap();
    let code = wait_exit(&mut train, Duration::from_secs(120));
    let out = read(&dir.join("stdout"));
    let err = read(&dir.join("stderr"));
    let log = read(&run.join("logs/supervisor.log"));
    eprintln!("{:.1} s\n{out}\n{err}", t0.elapsed().as_secs_f64());
    assert_eq!(code, Some(0), "stdout:\n{out}\nstderr:\n{err}\nlog:\n{log}");
    assert!(out.contains("trained 3000 updates"), "{out}");
    // the supervisor restarted it, and logged the crash
    let pids = started_pids(&run, "simulator-1");
    assert_eq!(
        pids.len(),
        2,
        "simulator-1 not restarted once: {pids:?}\n{log}"
    );
    assert!(
        log.contains("child exited unexpectedly") && log.contains("child finished"),
        "{log}"
    );
    // the crash showed above the bar (a warning), the routine lines did not
    assert!(err.contains("simulator-1"), "{err}");
    assert!(!err.contains(" INFO "), "{err}");
    // every process logged into the run folder
    for f in ["supervisor", "learner-0", "simulator-0", "simulator-1"] {
        assert!(run.join(format!("logs/{f}.log")).is_file(), "no {f}.log");
    }
    // the deployment it ran, in the supervisor's schema
    let d = Deployment::load(&run.join("deployment.toml")).unwrap();
    assert!(d.is_job());
    assert_eq!(d.child_specs().len(), 3, "{d:?}");
    // it learned: the curve's last evaluation over the floor
    let curve: Vec<f32> = read(&run.join("curve.csv"))
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(3).unwrap().parse().unwrap())
        .collect();
    assert_eq!(curve.len(), 3, "{curve:?}");
    let after = *curve.last().unwrap();
    assert!(
        after >= FLOOR,
        "success {after:.3} below {FLOOR} (before {:.3}): {curve:?}",
        before.success_rate
    );
    assert_eq!(Trainer::resume(&run).unwrap().updates(), 3000);
    // nothing is left running
    for p in started_pids(&run, "simulator-0")
        .into_iter()
        .chain(started_pids(&run, "learner-0"))
        .chain(pids)
    {
        assert!(!alive(p), "pid {p} still running");
    }
}

#[test]
fn sigterm_stops_the_training_cleanly_after_a_checkpoint() {
    let _turn = TRAINING.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::Builder::new()
        .prefix("gdgr-cli-train-stop-")
        .tempdir()
        .unwrap();
    let dir = tmp.path();
    let run = dir.join("run");
    let sets = sets(&[
        "eval_every=0",
        "checkpoint_every=200",
        "learning_starts=1000",
    ]);
    let mut train = spawn_train(dir, &run, 1_000_000, &sets);
    wait_until(dir, &run, "300 updates", Duration::from_secs(60), || {
        progress_updates(&run) >= 300
    });
    let t = Instant::now();
    let gdgr = train.id();
    send_signal(gdgr, libc::SIGTERM).unwrap();
    let code = wait_exit(&mut train, Duration::from_secs(60));
    let err = read(&dir.join("stderr"));
    assert_eq!(code, Some(4), "stopped before finishing: {err}");
    assert!(
        err.contains("interrupted: the learner stopped cleanly"),
        "{err}"
    );
    eprintln!("stopped in {:.1} s\n{err}", t.elapsed().as_secs_f64());
    // the learner's final checkpoint is where it stopped, past the last periodic one
    let stopped_at = progress_updates(&run);
    assert!(stopped_at >= 300, "{stopped_at}");
    assert_eq!(Trainer::resume(&run).unwrap().updates(), stopped_at);
    let log = read(&run.join("logs/supervisor.log"));
    assert!(log.contains("every child stopped"), "{log}");
    for child in ["learner-0", "simulator-0", "simulator-1"] {
        for p in started_pids(&run, child) {
            assert!(!alive(p), "{child} pid {p} still running");
        }
    }
}

#[test]
fn a_learner_stopped_from_outside_is_stopped_before_finishing_exit_4() {
    // Someone else (not gdgr train) SIGTERMs the learner: it checkpoints and exits 4, the
    // supervisor ends the job unfinished instead of reading it as done (or restarting it), and
    // gdgr train says so with exit code 4.
    let _turn = TRAINING.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::Builder::new()
        .prefix("gdgr-cli-train-outside-")
        .tempdir()
        .unwrap();
    let dir = tmp.path();
    let run = dir.join("run");
    let sets = sets(&["eval_every=0", "learning_starts=1000"]);
    let mut train = spawn_train(dir, &run, 1_000_000, &sets);
    wait_until(dir, &run, "100 updates", Duration::from_secs(90), || {
        progress_updates(&run) >= 100
    });
    let learner = started_pids(&run, "learner-0");
    assert_eq!(learner.len(), 1, "{learner:?}");
    send_signal(learner[0], libc::SIGTERM).unwrap();
    let code = wait_exit(&mut train, Duration::from_secs(60));
    let err = read(&dir.join("stderr"));
    assert_eq!(code, Some(4), "{err}");
    assert!(
        err.contains("stopped before finishing: the learner was stopped by a signal from outside"),
        "{err}"
    );
    let stopped_at = progress_updates(&run);
    assert!(stopped_at >= 100, "{stopped_at}");
    assert!(
        err.contains(&format!("at {stopped_at} of 1000000 updates")),
        "{err}"
    );
    assert_eq!(Trainer::resume(&run).unwrap().updates(), stopped_at);
    let log = read(&run.join("logs/supervisor.log"));
    assert!(
        log.contains("child stopped by a signal from outside before it finished"),
        "{log}"
    );
    // not restarted: one learner process in all
    assert_eq!(started_pids(&run, "learner-0"), learner, "{log}");
    let learner_log = read(&run.join("logs/learner-0.log"));
    assert!(
        learner_log.contains("stopped by a signal before the target"),
        "{learner_log}"
    );
    for child in ["learner-0", "simulator-0", "simulator-1"] {
        for p in started_pids(&run, child) {
            assert!(!alive(p), "{child} pid {p} still running");
        }
    }
}

#[test]
fn a_learner_refusing_its_input_is_exit_2_naming_it() {
    // The real supervisor and simulator beside a learner that exits with code 2 (bad input)
    // at once: the supervisor gives up on it at once, stops the simulator and fails the job.
    let tmp = tempfile::Builder::new()
        .prefix("gdgr-cli-train-bad-")
        .tempdir()
        .unwrap();
    let dir = tmp.path();
    let bin = dir.join("bin");
    std::fs::create_dir(&bin).unwrap();
    let release = Path::new(env!("CARGO_BIN_EXE_gdgr")).parent().unwrap();
    for b in ["gdgr-supervisor", "gdgr-simulator"] {
        std::os::unix::fs::symlink(release.join(b), bin.join(b)).unwrap();
    }
    let learner = bin.join("gdgr-learner");
    std::fs::write(
        &learner,
        "#!/bin/sh\necho 'gdgr-learner: error: no' >&2\nexit 2\n",
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&learner, std::fs::Permissions::from_mode(0o755)).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_gdgr"))
        .args(["train", "--map", "empty", "--updates", "10", "--out", "run"])
        .env(BIN_DIR_ENV, &bin)
        .current_dir(dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("gdgr-learner: error: no"), "{err}");
    assert!(
        err.contains("learner-0 exited with code 2 (bad input"),
        "the supervisor names the child: {err}"
    );
    assert!(
        err.contains("gdgr: error: the training deployment was refused"),
        "{err}"
    );
    assert!(dir.join("run/logs/supervisor.log").is_file());
}
