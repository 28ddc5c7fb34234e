//! `gdgr train` without `--inline`: one `gdgr-learner` and N `gdgr-simulator` processes on a
//! private instance prefix, a progress bar fed by the learner's `progress.json`, a clean stop.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail};
use gdgr_service::process::{ChildProcess, sibling_binary};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Deserialize;

use crate::train::TrainArgs;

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

/// Runs the multi-process training; returns once the learner finished.
pub fn train_processes(a: &TrainArgs) -> Result<()> {
    if a.simulators == 0 {
        return Err(crate::exit::input("--simulators must be at least 1"));
    }
    let learner_bin = sibling_binary("gdgr-learner")?;
    let sim_bin = sibling_binary("gdgr-simulator")?;
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let prefix = format!("train-{}-{:x}", std::process::id(), nanos & 0xffff_ffff);
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    // a stale progress file of an earlier run must not be read as this one's
    let _ = std::fs::remove_file(a.out.join("progress.json"));

    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let mut largs: Vec<String> = vec![
        "--prefix".into(),
        prefix.clone(),
        "--run".into(),
        a.out.display().to_string(),
        "--map".into(),
        a.map.clone(),
        "--preset".into(),
        a.preset.clone(),
        "--learner-config".into(),
        a.config.display().to_string(),
        "--seed".into(),
        a.seed.to_string(),
        "--updates".into(),
        a.updates.to_string(),
        "--until-success".into(),
        a.until_success.to_string(),
        "--command-line".into(),
        command,
    ];
    for s in &a.sets {
        largs.extend(["--set".into(), s.clone()]);
    }
    if let Some(g) = &a.goal {
        largs.extend(["--goal".into(), g.clone()]);
    }
    let mut learner = ChildProcess::spawn(
        "gdgr-learner",
        Command::new(&learner_bin)
            .args(&largs)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit()),
    )?;
    let stdout = learner
        .child_mut()
        .stdout
        .take()
        .context("learner stdout")?;
    let (tx, lines) = mpsc::channel::<String>();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    // the learner prints `ready ...` once run.json exists and its ports are open
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        match lines.recv_timeout(Duration::from_millis(200)) {
            Ok(l) if l.starts_with("ready") => break,
            Ok(_) => {}
            Err(mpsc::RecvTimeoutError::Timeout) if Instant::now() < deadline => {}
            Err(_) => {
                let status = learner.stop(Duration::from_secs(1))?;
                bail!("gdgr-learner did not start (exit status {status:?}); see its error above");
            }
        }
        if let Ok(Some(s)) = learner.try_wait() {
            bail!("gdgr-learner exited while starting ({s}); see its error above");
        }
    }

    let mut sims = Vec::new();
    for i in 0..a.simulators {
        let name = format!("gdgr-simulator {i}");
        let mut cmd = Command::new(&sim_bin);
        cmd.args([
            "--prefix",
            &prefix,
            "--run",
            &a.out.display().to_string(),
            "--instance",
            &i.to_string(),
            "--seed",
            &a.seed.to_string(),
            "--max-steps-per-sec",
            &a.sim_steps_per_sec.to_string(),
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit());
        sims.push(ChildProcess::spawn(name, &mut cmd)?.with_stop_grace(Duration::from_secs(5)));
    }

    let bar = ProgressBar::new(a.updates.max(1));
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} updates {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.enable_steady_tick(Duration::from_millis(500));
    let status = loop {
        std::thread::sleep(Duration::from_millis(250));
        if let Some(p) = read_progress(&a.out) {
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
        if let Ok(Some(s)) = learner.try_wait() {
            break s;
        }
        for s in sims.iter_mut() {
            if let Ok(Some(st)) = s.try_wait() {
                bar.abandon();
                let name = s.name().to_string();
                // stop the learner cleanly (it checkpoints) and the other simulators
                learner.stop(Duration::from_secs(60))?;
                for o in sims.iter_mut() {
                    o.stop(Duration::from_secs(5))?;
                }
                bail!(
                    "{name} exited unexpectedly ({st}); the learner was stopped after a checkpoint"
                );
            }
        }
    };
    bar.finish();
    for s in sims.iter_mut() {
        s.stop(Duration::from_secs(5))?;
    }
    if !status.success() {
        bail!("gdgr-learner failed ({status}); see its error above");
    }
    Ok(())
}
