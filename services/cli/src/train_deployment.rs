//! `gdgr train` without `--inline`: the training run as a job deployment of `gdgr-supervisor`
//! (one `gdgr-learner` whose clean exit finishes it and `--simulators` `gdgr-simulator` rollout
//! workers, on a private instance prefix), with a progress bar fed by the learner's
//! `progress.json`.
//!
//! The deployment is built with the supervisor's own schema ([`gdgr_service::deployment`]) and
//! written to `<run>/deployment.toml` (rerunnable by hand: `gdgr-supervisor -c FILE`). The
//! supervisor restarts a crashed learner (it resumes from its newest checkpoint) or simulator
//! with backoff, ends the job when the learner exits 0 at its target, fails it when a child is
//! down for good, and writes its own and every child's log to `<run>/logs/`. Ctrl-C or SIGTERM
//! of `gdgr train` stops the supervisor, which stops the simulators and then the learner (a
//! final checkpoint).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, anyhow, bail};
use gdgr_msg::{MAX_CHILDREN, ProcessKind};
use gdgr_service::deployment::Deployment;
use gdgr_service::process::{ChildProcess, bin_dir, sibling_binary};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Deserialize;

use crate::exit::{input, with_code};
use crate::train::TrainArgs;

/// The deployment file in the run folder.
pub const DEPLOYMENT_FILE: &str = "deployment.toml";
/// The log folder in the run folder (the supervisor's `log_dir`).
pub const LOG_DIR: &str = "logs";
/// How long the children get to stop (the learner's final checkpoint) before SIGKILL.
const DRAIN_TIMEOUT: Duration = Duration::from_secs(60);
/// How long the supervisor gets beyond its drain before `gdgr train` kills it.
const SUPERVISOR_MARGIN: Duration = Duration::from_secs(15);
/// How often the progress bar is redrawn from progress.json.
const POLL: Duration = Duration::from_millis(250);

/// The part of the learner's `progress.json` the bar shows.
#[derive(Debug, Deserialize)]
struct Progress {
    state: String,
    updates: u64,
    env_steps: u64,
    updates_per_sec: f64,
    train_success_rate: f32,
    eval: Option<gdgr_learn::EvalReport>,
    eval_updates: Option<u64>,
}

fn read_progress(run: &Path) -> Option<Progress> {
    let text = std::fs::read_to_string(run.join("progress.json")).ok()?;
    serde_json::from_str(&text).ok()
}

/// A prefix of this `gdgr train` alone: pid and time.
fn private_prefix() -> String {
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    format!("train-{}-{:x}", std::process::id(), nanos & 0xffff_ffff)
}

/// The training deployment of `a` on `prefix` in the run folder `run` (absolute): the learner
/// (finishing) and the simulators with the training arguments, no adapter and no recognizer;
/// state and logs in the run folder. Bad values are bad input.
pub fn training_deployment(
    a: &TrainArgs,
    prefix: &str,
    run: &Path,
    bin_dir: PathBuf,
) -> Result<Deployment> {
    let max = MAX_CHILDREN as u32 - 1;
    if !(1..=max).contains(&a.simulators) {
        return Err(input(format!(
            "--simulators {}: must be 1 to {max} (at most {MAX_CHILDREN} processes with the learner)",
            a.simulators
        )));
    }
    let run_arg = run.display().to_string();
    let mut learner: Vec<String> = vec![
        "--run".into(),
        run_arg.clone(),
        "--map".into(),
        a.map.clone(),
        "--preset".into(),
        a.preset.clone(),
        "--seed".into(),
        a.seed.to_string(),
        "--updates".into(),
        a.updates.to_string(),
        "--until-success".into(),
        a.until_success.to_string(),
        "--command-line".into(),
        std::env::args().collect::<Vec<_>>().join(" "),
    ];
    // The file given, or the default one where it exists; else none, and the learner uses the
    // built-in presets as this command would (it refuses a --learner-config it cannot read).
    if a.config.is_some() || a.config_file().is_file() {
        let config = std::path::absolute(a.config_file())
            .with_context(|| format!("--config {}", a.config_file().display()))?;
        learner.extend(["--learner-config".into(), config.display().to_string()]);
    }
    for s in &a.sets {
        learner.extend(["--set".into(), s.clone()]);
    }
    if let Some(g) = &a.goal {
        learner.extend(["--goal".into(), g.clone()]);
    }
    let simulator: Vec<String> = vec![
        "--run".into(),
        run_arg,
        "--seed".into(),
        a.seed.to_string(),
        "--max-steps-per-sec".into(),
        a.sim_steps_per_sec.to_string(),
    ];
    let mut d = Deployment {
        prefix: prefix.to_string(),
        state_dir: run.to_path_buf(),
        log_dir: LOG_DIR.into(),
        log_file: "supervisor.log".into(),
        log_level: "info".into(),
        bin_dir: Some(bin_dir),
        drain_timeout: DRAIN_TIMEOUT,
        ..Deployment::default()
    };
    d.group_mut(ProcessKind::Adapter).enabled = false;
    d.group_mut(ProcessKind::Recognizer).enabled = false;
    let l = d.group_mut(ProcessKind::Learner);
    l.args = learner;
    l.finish = true;
    let s = d.group_mut(ProcessKind::Simulator);
    s.count = a.simulators;
    s.args = simulator;
    d.validate()
        .map_err(|e| input(format!("the training deployment: {e}")))?;
    Ok(d)
}

/// Whether a line the supervisor or a child wrote to stderr is shown above the bar: everything
/// but routine log lines (`<time>  INFO ...`; those are in the log files).
fn worth_showing(line: &str) -> bool {
    !matches!(
        line.split_whitespace().nth(1),
        Some("INFO" | "DEBUG" | "TRACE")
    )
}

/// Runs the training deployment to its end; `Ok` once the learner reached its target (or
/// `--until-success`). Stopped before that (Ctrl-C or SIGTERM of this command, or a signal from
/// outside to the learner): an error with exit code [`gdgr_service::exit::STOPPED`] (the run is
/// checkpointed and resumable).
pub fn train_supervised(a: &TrainArgs) -> Result<()> {
    let supervisor = sibling_binary("gdgr-supervisor")?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let run = std::path::absolute(&a.out).with_context(|| format!("--out {}", a.out.display()))?;
    let prefix = private_prefix();
    let deployment = training_deployment(a, &prefix, &run, bin_dir()?)?;
    // A stale progress file of an earlier run must not be read as this one's; without a
    // checkpoint the learner starts a new run, so an old run.json must not reach the simulators
    // (they start with the learner and read it) before the learner rewrote it.
    let _ = std::fs::remove_file(run.join("progress.json"));
    if !crate::train::has_checkpoint(&run) {
        let _ = std::fs::remove_file(run.join("run.json"));
    }
    let file = run.join(DEPLOYMENT_FILE);
    std::fs::write(&file, deployment.to_toml()?)
        .with_context(|| format!("writing {}", file.display()))?;
    eprintln!(
        "gdgr-supervisor runs gdgr-learner and {} gdgr-simulator(s) on prefix {prefix} ({}); \
         logs in {}",
        a.simulators,
        file.display(),
        deployment.log_dir_path().display()
    );

    // From here Ctrl-C/SIGTERM reach this loop, which stops the supervisor cleanly. (A Ctrl-C in
    // the terminal reaches the supervisor as well; either starts its stop.)
    gdgr_service::catch_stop_signals();
    let grace = DRAIN_TIMEOUT + SUPERVISOR_MARGIN;
    let mut sup = ChildProcess::spawn(
        "gdgr-supervisor",
        Command::new(&supervisor)
            .arg("--config")
            .arg(&file)
            .stdin(Stdio::null())
            // the children's stdout (ready/stats lines) goes nowhere; their logs go to files
            .stdout(Stdio::null())
            .stderr(Stdio::piped()),
    )?
    .with_stop_grace(grace);
    let stderr = sup.child_mut().stderr.take().context("supervisor stderr")?;
    let (tx, lines) = mpsc::channel::<String>();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });

    let bar = ProgressBar::new(a.updates.max(1));
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} updates {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.enable_steady_tick(Duration::from_millis(500));
    let show = |line: String| {
        if worth_showing(&line) {
            bar.suspend(|| eprintln!("{line}"));
        }
    };
    let mut stop_deadline: Option<Instant> = None;
    let status: ExitStatus = loop {
        let wake = Instant::now() + POLL;
        while let Ok(line) = lines.recv_timeout(wake.saturating_duration_since(Instant::now())) {
            show(line);
        }
        if let Some(p) = read_progress(&run) {
            bar.set_position(p.updates);
            let eval = match (p.eval, p.eval_updates) {
                (Some(e), Some(u)) => format!(", eval success {:.2} @{u}", e.success_rate),
                _ => String::new(),
            };
            bar.set_message(format!(
                "{:.0} u/s, {} env steps, train success {:.2}{eval} [{}]",
                p.updates_per_sec, p.env_steps, p.train_success_rate, p.state
            ));
        }
        if let Some(s) = sup.try_wait()? {
            break s;
        }
        match stop_deadline {
            None if gdgr_service::stop_signalled() => {
                bar.set_message("stopping: simulators, then the learner (a final checkpoint)");
                sup.terminate()?;
                stop_deadline = Some(Instant::now() + grace);
            }
            Some(d) if Instant::now() >= d => {
                bar.abandon();
                sup.stop(Duration::ZERO)?;
                bail!(
                    "gdgr-supervisor did not stop within {} s of its SIGTERM: killed (its \
                     children get SIGTERM when it dies); logs in {}",
                    grace.as_secs(),
                    deployment.log_dir_path().display()
                );
            }
            _ => {}
        }
    };
    // what it wrote last (its error, if any), up to the end of its stderr
    while let Ok(line) = lines.recv_timeout(Duration::from_secs(1)) {
        show(line);
    }
    let progress = read_progress(&run);
    let updates = progress.as_ref().map_or(0, |p| p.updates);
    let logs = deployment.log_dir_path();
    let target = if a.updates > 0 {
        format!(" of {}", a.updates)
    } else {
        String::new()
    };
    const STOPPED: i32 = gdgr_service::exit::STOPPED as i32;
    let stopped = gdgr_service::exit::STOPPED;
    match status.code() {
        // our own stop (Ctrl-C/SIGTERM of gdgr train): the learner exits 4 or, stopped by the
        // supervisor first, is recorded as stopped by it (exit 0)
        Some(0 | STOPPED) if stop_deadline.is_some() => {
            bar.abandon();
            Err(with_code(
                stopped,
                format!(
                    "interrupted: the learner stopped cleanly at {updates}{target} updates, \
                     before finishing (checkpointed in {}); run the same command to resume",
                    run.display()
                ),
            ))
        }
        // someone else stopped the learner (exit code 4): the job ended unfinished
        Some(STOPPED) => {
            bar.abandon();
            Err(with_code(
                stopped,
                format!(
                    "stopped before finishing: the learner was stopped by a signal from outside \
                     at {updates}{target} updates (checkpointed in {}); run the same command to \
                     resume; logs in {}",
                    run.display(),
                    logs.display()
                ),
            ))
        }
        // a learner of an older build exits 0 when stopped; its progress file says so
        Some(0) if progress.as_ref().is_some_and(|p| p.state == "stopped") => {
            bar.abandon();
            Err(with_code(
                stopped,
                format!(
                    "stopped before finishing: the learner was stopped (SIGTERM from outside) at \
                     {updates}{target} updates; run the same command to resume"
                ),
            ))
        }
        Some(0) => {
            bar.finish();
            Ok(())
        }
        Some(2) => {
            bar.abandon();
            Err(input(format!(
                "the training deployment was refused (the error above); logs in {}",
                logs.display()
            )))
        }
        _ => {
            bar.abandon();
            Err(anyhow!(
                "the training failed: gdgr-supervisor {status} (the error above); logs in {}",
                logs.display()
            ))
        }
    }
}
