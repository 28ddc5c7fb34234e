//! `gdgr bench recognize`: per-observation latency for a task of N goals, in process (one
//! `LiveTask::observe`, what the recognizer does per sample) and end to end over iceoryx2
//! (feed published -> posterior received, through a real `gdgr-recognizer` process started
//! here, or the recognizer of a running deployment with `--prefix`). p50 and p99; nothing is
//! asserted.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Args;
use gdgr_core::stats::Summary;
use gdgr_core::{Goal, Maze};
use gdgr_live::{LiveTask, Models};
use gdgr_msg::{Endpoints, FeedObservation as Wire, RecognitionTask, RequestStatus, ServiceNames};
use gdgr_recognize::expert_trace;
use rand::seq::{IndexedRandom, SliceRandom};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::process::{FakeOwner, ProcSample, Recognizer, bench_node, recognizer_binary};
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
    /// Timed observations per measurement. 30,000 (about half a second end to end): a shorter
    /// run right after the machine idled measures the cores waking up (3,000 after 3 s idle: p99
    /// 102-306 us; 30,000: 77-87 us, the 2-vCPU VM).
    #[arg(long, default_value_t = 30_000)]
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
    /// The recognizer's `--spin-micros` (how long it polls the feeds after each observation
    /// before it sleeps on their events; 0 always sleeps). Default: the recognizer's own default,
    /// as a deployment runs it.
    #[arg(long, value_name = "MICROS")]
    pub spin_micros: Option<u64>,
    /// How long this client polls for each posterior before it sleeps on the posterior's event
    /// (`Receiver::recv_answer`). Default: `gdgr_msg::qos::ANSWER_SPIN` (300 us), a client's
    /// default wait for an answer; 0 sleeps at once and pays a wake-up per posterior.
    #[arg(long, default_value_t = gdgr_msg::qos::ANSWER_SPIN.as_micros() as u64, value_name = "MICROS")]
    pub client_spin_micros: u64,
    /// Also measure the recognizer's CPU use with no task for this long, before the task and
    /// after it (from /proc/<pid>/stat); 0 skips it.
    #[arg(long, default_value_t = 10.0, value_name = "SECONDS")]
    pub idle_seconds: f64,
    /// Measure end to end against the recognizer of the running deployment with this instance
    /// prefix instead of starting one (e.g. beside `python/bench.py` on the same recognizer).
    /// Its task gets a fresh id and ends as aborted, so the deployment learns no demonstration
    /// from it; `--recognizer`, `--spin-micros` and `--idle-seconds` do not apply.
    #[arg(long, value_name = "PREFIX")]
    pub prefix: Option<String>,
    /// The task's goals as cells, `XxY,...` (e.g. "1x1,8x8"), instead of `--goals` random free
    /// cells: with `--feed`, the very task another client measures (`python/bench.py` passes its
    /// own, so both clients time the same observations).
    #[arg(long, value_name = "CELLS", allow_hyphen_values = true)]
    pub goal_cells: Option<String>,
    /// Replay these observations instead of generated expert traces: a CSV as `gdgr recognize
    /// --observations` reads (`t,x,y,vx,vy[,ax,ay]`). The first 50 warm up, every other one is
    /// timed (`--observations` does not apply).
    #[arg(long, value_name = "FILE")]
    pub feed: Option<PathBuf>,
}

/// A task id for a task on someone else's deployment: unlikely to be taken (the recognizer
/// answers Duplicate for an id it has seen), from the clock and this process.
fn attached_task_id() -> u64 {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    (nanos ^ (u64::from(std::process::id()) << 40)) | (1 << 63)
}

/// Prints the CPU a process used over `secs` seconds of waiting here.
fn idle_cpu(what: &str, pid: u32, secs: f64) -> anyhow::Result<f64> {
    let a = ProcSample::of(pid)?;
    std::thread::sleep(Duration::from_secs_f64(secs));
    let b = ProcSample::of(pid)?;
    let cpu = b.cpu_since(&a);
    println!(
        "recognizer CPU, {what:<22} {:>6.2} % of a core over {secs} s ({:.2} s of CPU)",
        cpu * 100.0,
        b.cpu_secs - a.cpu_secs
    );
    Ok(cpu)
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
pub(crate) fn feed(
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
        if start == goal {
            continue; // no trace from a goal to itself
        }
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

/// The observations of a CSV file (`gdgr recognize --observations`'s format) as the feed of
/// `task`, the last one ending the trace; at least `WARMUP + 10` of them.
fn replayed(path: &std::path::Path, task: u64) -> anyhow::Result<Vec<Wire>> {
    let obs = gdgr_recognize::read_observations_csv(path).map_err(input)?;
    if obs.len() < WARMUP + 10 {
        return Err(input(format!(
            "--feed {}: {} observations, at least {} needed ({WARMUP} warm up)",
            path.display(),
            obs.len(),
            WARMUP + 10
        )));
    }
    let mut step = 0u64;
    let mut out = Vec::with_capacity(obs.len());
    for o in &obs {
        step = o.step.unwrap_or(step);
        out.push(
            Wire::new(task, step, o.state, o.action, 0)
                .map_err(|e| input(format!("--feed {}: step {step}: {e}", path.display())))?,
        );
        step += 1;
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
    let goals: Vec<Goal> = match &a.goal_cells {
        Some(spec) => gdgr_core::parse_goal_cells(spec, &maze)
            .map_err(|e| input(format!("--goal-cells: {e}")))?,
        None => cells
            .iter()
            .take(a.goals)
            .map(|c| Goal(maze.cell_center(*c)))
            .collect(),
    };
    if a.goal_cells.is_none() && goals.len() < a.goals {
        return Err(input(format!(
            "{} has only {} free cells",
            maze.name(),
            goals.len()
        )));
    }
    if !(2..=gdgr_msg::MAX_GOALS).contains(&goals.len()) {
        return Err(input(format!(
            "--goal-cells: {} goals given, a task takes 2..={}",
            goals.len(),
            gdgr_msg::MAX_GOALS
        )));
    }
    let g: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
    let wire = match &a.feed {
        Some(path) => replayed(path, 1)?,
        None => feed(&maze, &goals, a.observations + WARMUP, 1, &mut rng)?,
    };
    let n = wire.len();
    println!(
        "recognition latency, {} goals, GC policy {}, {} timed observations (+{WARMUP} warm-up{}), {}",
        g.len(),
        a.policy.display(),
        n - WARMUP,
        a.feed.as_ref().map_or(String::new(), |f| format!(
            ", replayed from {}",
            f.display()
        )),
        match a.spin_micros {
            None => "the recognizer's default waiting".to_string(),
            Some(0) => "the recognizer sleeps on events".to_string(),
            Some(s) => format!("the recognizer polls {s} us after each observation"),
        } + &if a.client_spin_micros == 0 {
            ", the client sleeps on events".to_string()
        } else {
            format!(
                ", the client polls {} us, then sleeps",
                a.client_spin_micros
            )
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
    let exe = match a.prefix {
        Some(_) => None,
        None => Some(recognizer_binary(a.recognizer.as_deref())?),
    };
    let prefix = a
        .prefix
        .clone()
        .unwrap_or_else(|| format!("bench-{}", std::process::id()));
    let recognizer = match &exe {
        Some(exe) => Some(Recognizer::start(
            exe,
            &prefix,
            &state,
            &a.policy,
            (0, 1),
            &a.spin_micros
                .map(|s| vec!["--spin-micros".to_string(), s.to_string()])
                .unwrap_or_default(),
        )?),
        None => {
            println!("attached to the running deployment {prefix:?} (its recognizer, its waiting)");
            None
        }
    };
    let idle_seconds = if recognizer.is_some() {
        a.idle_seconds
    } else {
        0.0
    };
    if let (Some(r), true) = (&recognizer, idle_seconds > 0.0) {
        idle_cpu("idle before the task", r.pid(), idle_seconds)?;
    }
    let node = bench_node("recognize")?;
    let names = ServiceNames::new(&prefix)?;
    let ep = Endpoints::new(&node, &names);
    let task_id = if recognizer.is_some() {
        2
    } else {
        attached_task_id()
    };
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
        .with_context(|| format!("the recognizer on prefix {prefix:?} did not answer the task"))?;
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
    let attached = recognizer.is_none();
    for o in &wire {
        let mut o = *o;
        o.task_id = task_id;
        if attached && o.is_end_of_trace() {
            o.flags = Wire::ABORTED;
        }
        let t = Instant::now();
        tx.send(&o)?;
        let spin = Duration::from_micros(a.client_spin_micros);
        loop {
            let p = rx
                .recv_answer(spin, Duration::from_secs(5))?
                .with_context(|| format!("no posterior for step {} within 5 s", o.step))?;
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
    let Some(recognizer) = recognizer else {
        // the deployment's store owner takes the outcome
        let _ = std::fs::remove_dir_all(&state);
        return Ok(());
    };
    // play the store owner for the task's outcome and its trace, so the recognizer stops with
    // nothing queued (both acknowledged; the bench keeps no store)
    let mut owner = FakeOwner::open(&ep)?;
    owner.serve_until(1, 1, Duration::from_secs(3))?;
    if idle_seconds > 0.0 {
        idle_cpu("idle after the task", recognizer.pid(), idle_seconds)?;
    }
    recognizer.stop()?;
    let _ = std::fs::remove_dir_all(&state);
    Ok(())
}
