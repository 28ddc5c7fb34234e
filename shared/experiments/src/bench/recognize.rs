//! `gdgr bench recognize`: per-observation latency for a task of N goals, in process (one
//! `LiveTask::observe`, what the recognizer does per sample) and end to end over iceoryx2
//! (feed published -> posterior received, through a real `gdgr-recognizer` process started
//! here). p50 and p99; nothing is asserted.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Args;
use gdgr_core::stats::Summary;
use gdgr_core::{Goal, Maze};
use gdgr_live::{LiveTask, Models};
use gdgr_msg::iceoryx2::prelude::LogLevel;
use gdgr_msg::{
    AckStatus, Endpoints, FeedObservation as Wire, OutcomeAck, RecognitionTask, RequestStatus,
    ServiceNames, create_node, set_iceoryx_log_level,
};
use gdgr_recognize::expert_trace;
use gdgr_service::process::{self, ChildProcess};
use rand::seq::{IndexedRandom, SliceRandom};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use gdgr_learn::SHIPPED_POLICY_DIR;
use gdgr_service::exit::input;

/// The target for the end-to-end p99, microseconds.
pub const TARGET_P99_MICROS: f64 = 100.0;
/// Observations not timed at the start of each measurement (caches, first connections).
const WARMUP: usize = 50;

#[derive(Args, Debug)]
pub struct RecognizeBench {
    /// Candidate goals of the task.
    #[arg(long, default_value_t = 10)]
    pub goals: usize,
    /// Timed observations per measurement.
    #[arg(long, default_value_t = 3000)]
    pub observations: usize,
    /// The GC policy the recognizer scores with.
    #[arg(long, default_value = SHIPPED_POLICY_DIR)]
    pub policy: PathBuf,
    /// The recognizer binary (default: `gdgr-recognizer` next to this `gdgr`).
    #[arg(long)]
    pub recognizer: Option<PathBuf>,
    /// Seed of the goals and traces.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Poll instead of sleeping for this many microseconds after each message, on both sides:
    /// the recognizer's `--spin-micros` and this client's wait for the posterior. 0 (default):
    /// both sleep on iceoryx2 events, and each hop pays the wake-up of an idle core.
    #[arg(long, default_value_t = 0, value_name = "MICROS")]
    pub spin_micros: u64,
}

fn summary(name: &str, v: Vec<f64>) -> (f64, f64) {
    let s = Summary::of(&v);
    println!(
        "{name:<34} n {:>5}  p50 {:>8.1} us  p99 {:>8.1} us  max {:>8.1} us",
        s.n, s.p50, s.p99, s.max
    );
    (s.p50, s.p99)
}

/// Expert traces toward the task's goals, concatenated with increasing steps.
fn feed(
    maze: &Maze,
    goals: &[Goal],
    n: usize,
    task: u64,
    rng: &mut ChaCha8Rng,
) -> anyhow::Result<Vec<Wire>> {
    let free = maze.free_cells();
    let mut out = Vec::with_capacity(n);
    let mut step = 0u64;
    while out.len() < n {
        let start = maze.cell_center(*free.choose(rng).context("no free cell")?);
        let goal = goals[rng.random_range(0..goals.len())].0;
        let t = expert_trace(maze, start, goal, 0.1, rng.random(), 1000)?;
        for o in t.observations() {
            if out.len() == n {
                break;
            }
            out.push(Wire::new(task, step, o.state, o.action, 0)?);
            step += 1;
        }
        step += 1; // a gap between traces
    }
    if let Some(last) = out.last_mut() {
        last.flags = Wire::END_OF_TRACE;
    }
    Ok(out)
}

pub fn run(a: &RecognizeBench) -> anyhow::Result<()> {
    if a.goals < 2 || a.goals > gdgr_msg::MAX_GOALS {
        return Err(input(format!(
            "--goals must be 2..={}, got {}",
            gdgr_msg::MAX_GOALS,
            a.goals
        )));
    }
    if a.observations < 10 {
        return Err(input("--observations must be at least 10"));
    }
    let state = std::env::temp_dir().join(format!("gdgr-bench-recognize-{}", std::process::id()));
    std::fs::create_dir_all(&state)?;
    let models = Models::open(&state, &a.policy).map_err(input)?;
    let maze = models.maze().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(a.seed);
    let mut cells = maze.free_cells();
    cells.shuffle(&mut rng);
    let goals: Vec<Goal> = cells
        .iter()
        .take(a.goals)
        .map(|c| Goal(maze.cell_center(*c)))
        .collect();
    if goals.len() < a.goals {
        return Err(input(format!(
            "{} has only {} free cells",
            maze.name(),
            goals.len()
        )));
    }
    let g: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
    let n = a.observations + WARMUP;
    let wire = feed(&maze, &goals, n, 1, &mut rng)?;
    println!(
        "recognition latency, {} goals, GC policy {}, {} timed observations (+{WARMUP} warm-up), {}",
        a.goals,
        a.policy.display(),
        a.observations,
        if a.spin_micros == 0 {
            "both ends sleep on events".to_string()
        } else {
            format!("both ends poll {} us after each message", a.spin_micros)
        }
    );

    // in process
    let task = RecognitionTask::new(1, models.domain_hash(), &g, &vec![0; g.len()], None, 0, 0)?;
    let mut live = LiveTask::new(&task, &models)?;
    let mut lat = Vec::with_capacity(n);
    for o in &wire {
        let t = Instant::now();
        live.observe(o)?;
        lat.push(t.elapsed().as_secs_f64() * 1e6);
    }
    summary("in process (LiveTask::observe)", lat.split_off(WARMUP));

    // end to end
    let exe = match &a.recognizer {
        Some(p) if p.is_file() => p.clone(),
        Some(p) => {
            return Err(input(format!("--recognizer {}: no such file", p.display())));
        }
        None => process::sibling_binary("gdgr-recognizer").map_err(input)?,
    };
    set_iceoryx_log_level(LogLevel::Error);
    let prefix = format!("bench-{}", std::process::id());
    // SIGTERM first when dropped so the recognizer releases its shared memory; SIGKILL if it
    // hangs.
    let mut reaper = ChildProcess::spawn(
        "gdgr-recognizer",
        Command::new(&exe)
            .args(["--log", "error", "--prefix", &prefix])
            .arg("--spin-micros")
            .arg(a.spin_micros.to_string())
            .arg("--policy")
            .arg(&a.policy)
            .arg("--state")
            .arg(&state)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit()),
    )?
    .with_stop_grace(Duration::from_secs(5));
    let stdout = reaper
        .child_mut()
        .stdout
        .take()
        .context("recognizer stdout")?;
    let mut lines = BufReader::new(stdout).lines();
    match lines.next() {
        Some(Ok(l)) if l == "ready" => {}
        other => bail!("the recognizer did not start (stdout: {other:?})"),
    }
    let node = create_node(&format!("gdgr-bench-{}", std::process::id()))?;
    let names = ServiceNames::new(&prefix)?;
    let ep = Endpoints::new(&node, &names);
    let task_id = 2;
    let task = RecognitionTask::new(
        task_id,
        models.domain_hash(),
        &g,
        &vec![0; g.len()],
        None,
        0,
        0,
    )?;
    let client = ep.recognize_client()?;
    let ack = client
        .wait_response(&client.send(&task)?, Duration::from_secs(10))?
        .context("the recognizer did not answer the task")?;
    if ack.status()? != RequestStatus::Accepted {
        bail!(
            "the recognizer did not accept the task: {:?}",
            ack.status()?
        );
    }
    let tx = ep.feed_sender(task_id)?;
    let rx = ep.posterior_receiver(task_id)?;
    let t0 = Instant::now();
    while tx.receivers() == 0 {
        if t0.elapsed() > Duration::from_secs(10) {
            bail!("the recognizer never subscribed to the feed");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let bar = indicatif::ProgressBar::new(n as u64);
    let mut lat = Vec::with_capacity(n);
    for o in &wire {
        let mut o = *o;
        o.task_id = task_id;
        let t = Instant::now();
        tx.send(&o)?;
        let spin = Duration::from_micros(a.spin_micros);
        loop {
            let polled = if spin.is_zero() {
                None
            } else {
                let mut got = None;
                while got.is_none() && t.elapsed() < spin {
                    got = rx.try_recv()?;
                }
                // the recognizer's notifications are not waited for: drop them
                rx.drain_events()?;
                got
            };
            let p = match polled {
                Some(p) => p,
                None => rx
                    .recv_timeout(Duration::from_secs(5))?
                    .with_context(|| format!("no posterior for step {} within 5 s", o.step))?,
            };
            if p.payload().step == o.step {
                break;
            }
        }
        lat.push(t.elapsed().as_secs_f64() * 1e6);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let (_, p99) = summary("end to end (feed -> posterior)", lat.split_off(WARMUP));
    println!(
        "target: end-to-end p99 <= {TARGET_P99_MICROS} us: {}",
        if p99 <= TARGET_P99_MICROS {
            "met"
        } else {
            "NOT met"
        }
    );
    // play the store owner for the task's outcome and its trace, so the recognizer stops with
    // nothing queued (both acknowledged; the bench keeps no store)
    let outcomes = ep.outcome_server()?;
    if let Some(req) = outcomes.wait_request(Duration::from_secs(3))? {
        let id = req.payload().task_id;
        outcomes.respond(req, &OutcomeAck::new(id, AckStatus::Stored))?;
    }
    let demos = ep.demo_server()?;
    if let Some(req) = demos.wait_request(Duration::from_secs(3))? {
        let id = req.payload().task_id;
        demos.respond(req, &OutcomeAck::new(id, AckStatus::Stored))?;
    }
    drop(reaper);
    let _ = std::fs::remove_dir_all(&state);
    Ok(())
}
