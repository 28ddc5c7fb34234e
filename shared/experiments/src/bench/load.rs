//! `gdgr bench load`: many concurrent tasks through live recognizer workers, each task with its
//! own feed at a fixed rate: end-to-end latency per observation (feed published -> its
//! posterior received), observations lost, and the recognizers' CPU and memory.
//!
//! The recognizer workers (`gdgr-recognizer` beside `gdgr`, `--workers N`, sharded by task id as
//! a deployment runs them) are started here on a private prefix; this process plays the store
//! owner (every outcome acknowledged; each task ends as aborted, so no trace is handed over) and is
//! the observed agents and the watcher.
//!
//! Two threads. The sender, open loop: after a handshake (step 0 of every feed and its first
//! posterior back), observation `k >= 1` of task `i` is due at
//! `start + ((k - 1) * tasks + i) / (tasks * rate)` (the tasks' feeds are staggered evenly), sent
//! when due (numbered `seq = k + 1` on its feed). The watcher polls every posterior receiver
//! (sleeping `WATCH_NAP` when none is queued) and times each posterior against its observation's send.
//! How late the sends were is reported (`send lag`): a bench that cannot keep its schedule (or a
//! recognizer that pushes back, the feed being reliable) shows there. Loss is counted three ways:
//! by the recognizer (gaps in the feed's sequence numbers, its `bye` counters), as the difference
//! between observations sent and observations the recognizer took, and at the watcher (gaps in
//! the posteriors' steps; posteriors are latest-wins, so a watcher that falls behind misses some
//! by design without losing an observation). Nothing is asserted: the figures are printed, and
//! written as CSV and JSON.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Args;
use gdgr_core::Goal;
use gdgr_core::stats::Summary;
use gdgr_live::Models;
use gdgr_msg::{
    Endpoints, FeedObservation as Wire, Posterior, Receiver, RecognitionTask, RequestStatus,
    Sender, ServiceNames,
};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::process::{FakeOwner, ProcSample, Recognizer, bench_node, bye_counter, load_average};
use crate::table::Table;
use gdgr_learn::SHIPPED_POLICY_DIR;
use gdgr_service::exit::input;

/// The target for 100 feeds at 1 kHz: p99 at most this, and nothing lost.
pub const TARGET_P99_MICROS: f64 = 1000.0;
/// Observations of the trace pool every feed cycles through (at its own offset).
const POOL: usize = 20_000;
/// Send times kept per task to match posteriors (a posterior this many observations late is
/// not timed, but counted as `untimed`).
const RING: usize = 1 << 14;
/// File descriptors iceoryx2 keeps open per task, on each side (measured: a feed and a
/// posterior port with their event services, about 20 in all, half of them the feed's), and a
/// process's own.
const FDS_PER_TASK: u64 = 20;
const FDS_PER_FEED: u64 = 10;
const FDS_BASE: u64 = 200;

/// The soft limit on open files of this process (inherited by the recognizers), from
/// `/proc/self/limits`; `None` when unlimited or unreadable.
fn open_files_limit() -> Option<u64> {
    let limits = std::fs::read_to_string("/proc/self/limits").ok()?;
    let line = limits.lines().find(|l| l.starts_with("Max open files"))?;
    line.split_whitespace().nth(3)?.parse().ok()
}

/// Refuses a load this process or a worker cannot open the ports for (this process opens
/// every feed and the posteriors of the `watched` tasks).
fn check_open_files(
    tasks: usize,
    watched: usize,
    workers: u32,
    limit: Option<u64>,
) -> anyhow::Result<()> {
    let Some(limit) = limit else {
        return Ok(());
    };
    let bench =
        tasks as u64 * FDS_PER_FEED + watched as u64 * (FDS_PER_TASK - FDS_PER_FEED) + FDS_BASE;
    let worker = (tasks as u64).div_ceil(u64::from(workers)) * FDS_PER_TASK + FDS_BASE;
    if bench > limit || worker > limit {
        return Err(input(format!(
            "{tasks} tasks ({watched} watched) need about {bench} open files in this bench and {worker} in each of {workers} recognizer worker(s) (iceoryx2 keeps about {FDS_PER_TASK} per task open), but the limit is {limit} (`ulimit -n`): raise it, watch fewer tasks (--watched), add workers, or run fewer tasks"
        )));
    }
    Ok(())
}

/// How long the watcher sleeps after a sweep of every posterior found nothing new (the timer's
/// slack, about 50 us, comes on top): an upper bound on what the watcher adds to a latency.
const WATCH_NAP: Duration = Duration::from_micros(50);

/// The recognizers' `--idle-timeout` here, seconds.
const IDLE_TIMEOUT_SECS: u64 = 600;
/// How long the end of the run waits for final posteriors and outcomes.
const DRAIN: Duration = Duration::from_secs(30);

#[derive(Args, Debug)]
pub struct LoadBench {
    /// Concurrent tasks, each with its own feed.
    #[arg(long, default_value_t = 100)]
    pub tasks: usize,
    /// Observations per second of each feed.
    #[arg(long, default_value_t = 1000.0)]
    pub rate: f64,
    /// Length of each measurement, seconds.
    #[arg(long, default_value_t = 60.0)]
    pub seconds: f64,
    /// Several measurements, one after another, each TASKSxRATE (e.g. "100x1000,1000x100");
    /// replaces --tasks and --rate.
    #[arg(long, value_delimiter = ',', value_name = "TASKSxRATE")]
    pub loads: Vec<String>,
    /// Candidate goals of every task.
    #[arg(long, default_value_t = 10)]
    pub goals: usize,
    /// Tasks whose posteriors are timed, spread evenly over the tasks (all of them when there are
    /// fewer). Every task is fed the same and its losses counted (sequence numbers, outcomes);
    /// a watched task costs this process another 10 open files (1,000 tasks all watched pass
    /// the usual limit of 20,000).
    #[arg(long, default_value_t = 200)]
    pub watched: usize,
    /// Recognizer workers, sharded by task id as a deployment runs them
    /// (`children.recognizer.count`).
    #[arg(long, default_value_t = 1)]
    pub workers: u32,
    /// The recognizers' `--spin-micros` (default: theirs).
    #[arg(long, value_name = "MICROS")]
    pub spin_micros: Option<u64>,
    /// Observations of the first this many seconds are sent but not timed (first connections,
    /// caches).
    #[arg(long, default_value_t = 1.0, value_name = "SECONDS")]
    pub warmup: f64,
    /// The GC policy the recognizer scores with.
    #[arg(long, default_value = SHIPPED_POLICY_DIR)]
    pub policy: PathBuf,
    /// The recognizer binary (default: `gdgr-recognizer` next to this `gdgr`).
    #[arg(long)]
    pub recognizer: Option<PathBuf>,
    /// Seed of the goals and traces.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Where the figures go: `<out>/load.csv` and `<out>/load.json` (one row per load).
    #[arg(long, default_value = "runs/bench-load")]
    pub out: PathBuf,
}

/// One measurement's figures (a row of the CSV, an object of the JSON).
#[derive(Debug, Clone, Serialize)]
pub struct LoadRow {
    pub tasks: usize,
    pub rate_hz: f64,
    pub seconds: f64,
    pub goals: usize,
    pub workers: u32,
    /// Tasks whose posteriors were timed.
    pub watched: usize,
    pub spin_micros: Option<u64>,
    /// Observations sent (with the handshake's), and per second over the timed run (below
    /// `tasks * rate` when the recognizers pushed back: saturated).
    pub sent: u64,
    pub sent_per_sec: f64,
    /// The feeds could not keep their rate: fewer than 98% of `tasks * rate` per second sent.
    pub saturated: bool,
    /// Sends that failed (the reliable feed's backpressure timed out): lost at the source.
    pub send_failures: u64,
    /// How late the sends were against the schedule, p99 and max, microseconds.
    pub send_lag_p99_us: f64,
    pub send_lag_max_us: f64,
    /// Observations the recognizers took (their `bye` counters).
    pub recognized: u64,
    /// Lost between the feed and the recognizer: by the feed's sequence numbers (the
    /// recognizers' count), and as sent minus taken.
    pub lost_by_seq: u64,
    pub lost: i64,
    /// Tasks whose outcome arrived (every task; the watched ones' final posteriors too).
    pub finished: usize,
    /// Timed posteriors and their latency, microseconds.
    pub timed: usize,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    /// Posteriors the watcher never saw (latest-wins: overwritten before it read them).
    pub posteriors_missed: u64,
    /// Posteriors too late to match their send time.
    pub untimed: u64,
    /// CPU of all recognizer workers over the sending time, in cores, and their memory at the
    /// end (resident now, and peak), MiB summed over workers.
    pub recognizer_cpu_cores: f64,
    pub recognizer_rss_mib: f64,
    pub recognizer_hwm_mib: f64,
    /// CPU of this bench over the same time, in cores.
    pub bench_cpu_cores: f64,
    /// The machine's 1, 5 and 15 minute load averages at the end.
    pub load_average: String,
}

fn parse_load(s: &str) -> anyhow::Result<(usize, f64)> {
    let (t, r) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| input(format!("--loads {s:?}: expected TASKSxRATE, e.g. 100x1000")))?;
    let tasks = t
        .trim()
        .parse()
        .map_err(|e| input(format!("--loads {s:?}: tasks {t:?}: {e}")))?;
    let rate = r
        .trim()
        .parse()
        .map_err(|e| input(format!("--loads {s:?}: rate {r:?}: {e}")))?;
    Ok((tasks, rate))
}

fn check_load(tasks: usize, rate: f64) -> anyhow::Result<()> {
    if tasks == 0 || tasks > 100_000 {
        return Err(input(format!("tasks must be 1..=100000, got {tasks}")));
    }
    if !(rate.is_finite() && rate > 0.0 && rate <= 100_000.0) {
        return Err(input(format!(
            "rate must be a positive number of Hz (at most 100000), got {rate}"
        )));
    }
    Ok(())
}

pub fn run(a: &LoadBench) -> anyhow::Result<()> {
    let loads = if a.loads.is_empty() {
        vec![(a.tasks, a.rate)]
    } else {
        a.loads
            .iter()
            .map(|s| parse_load(s))
            .collect::<anyhow::Result<Vec<_>>>()?
    };
    for &(t, r) in &loads {
        check_load(t, r)?;
        check_open_files(t, t.min(a.watched), a.workers.max(1), open_files_limit())?;
    }
    if a.goals < 2 || a.goals > gdgr_msg::MAX_GOALS {
        return Err(input(format!(
            "--goals must be 2..={}, got {}",
            gdgr_msg::MAX_GOALS,
            a.goals
        )));
    }
    if !(a.seconds.is_finite() && a.seconds > 0.0) {
        return Err(input(format!(
            "--seconds must be a positive number, got {}",
            a.seconds
        )));
    }
    if !(a.warmup.is_finite() && a.warmup >= 0.0 && a.warmup < a.seconds) {
        return Err(input(format!(
            "--warmup must be at least 0 and less than --seconds, got {}",
            a.warmup
        )));
    }
    let max = gdgr_msg::qos::MAX_RECOGNIZER_WORKERS as u32;
    if a.workers == 0 || a.workers > max {
        return Err(input(format!(
            "--workers must be 1..={max}, got {}",
            a.workers
        )));
    }
    let exe = super::process::recognizer_binary(a.recognizer.as_deref())?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("creating the output folder {}", a.out.display()))?;
    let state = std::env::temp_dir().join(format!("gdgr-bench-load-{}", std::process::id()));
    std::fs::create_dir_all(&state)?;
    let models = Models::open(&state, &a.policy).map_err(input)?;
    let mut rows = Vec::new();
    for (k, &(tasks, rate)) in loads.iter().enumerate() {
        println!(
            "load {}/{}: {tasks} tasks x {rate} Hz for {} s, {} goals, {} worker(s), load average {}",
            k + 1,
            loads.len(),
            a.seconds,
            a.goals,
            a.workers,
            load_average()
        );
        let row = measure(a, &exe, &state, &models, tasks, rate, k)?;
        print_row(&row);
        rows.push(row);
        write_rows(&a.out, &rows)?;
    }
    let _ = std::fs::remove_dir_all(&state);
    println!();
    println!("{}", table(&rows).markdown());
    println!(
        "target: 100 feeds at 1 kHz with p99 <= {TARGET_P99_MICROS} us and 0 lost; figures in {} and {}",
        a.out.join("load.csv").display(),
        a.out.join("load.json").display()
    );
    Ok(())
}

fn table(rows: &[LoadRow]) -> Table {
    let mut t = Table::new([
        "tasks",
        "Hz",
        "workers",
        "watched",
        "sent/s",
        "saturated",
        "lag p99 us",
        "lost",
        "lost (seq)",
        "missed post.",
        "p50 us",
        "p99 us",
        "max us",
        "rec. CPU",
        "rec. RSS MiB",
        "rec. peak MiB",
        "bench CPU",
    ]);
    for r in rows {
        t.push(vec![
            r.tasks.to_string(),
            format!("{}", r.rate_hz),
            r.workers.to_string(),
            r.watched.to_string(),
            format!("{:.0}", r.sent_per_sec),
            if r.saturated { "yes" } else { "no" }.to_string(),
            format!("{:.0}", r.send_lag_p99_us),
            (r.lost + r.send_failures as i64).to_string(),
            r.lost_by_seq.to_string(),
            r.posteriors_missed.to_string(),
            format!("{:.1}", r.p50_us),
            format!("{:.1}", r.p99_us),
            format!("{:.0}", r.max_us),
            format!("{:.2}", r.recognizer_cpu_cores),
            format!("{:.1}", r.recognizer_rss_mib),
            format!("{:.1}", r.recognizer_hwm_mib),
            format!("{:.2}", r.bench_cpu_cores),
        ]);
    }
    t
}

fn write_rows(out: &Path, rows: &[LoadRow]) -> anyhow::Result<()> {
    let csv_path = out.join("load.csv");
    let mut w = csv::Writer::from_path(&csv_path)
        .with_context(|| format!("writing {}", csv_path.display()))?;
    for r in rows {
        w.serialize(r)
            .with_context(|| format!("writing {}", csv_path.display()))?;
    }
    w.flush()
        .with_context(|| format!("writing {}", csv_path.display()))?;
    let json_path = out.join("load.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(rows)? + "\n")
        .with_context(|| format!("writing {}", json_path.display()))?;
    Ok(())
}

fn print_row(r: &LoadRow) {
    println!(
        "  sent {} ({:.0}/s, lag p99 {:.0} us, max {:.0} us, {} failed); recognized {}; lost {} (by sequence numbers {}); finished {}/{}",
        r.sent,
        r.sent_per_sec,
        r.send_lag_p99_us,
        r.send_lag_max_us,
        r.send_failures,
        r.recognized,
        r.lost + r.send_failures as i64,
        r.lost_by_seq,
        r.finished,
        r.tasks
    );
    println!(
        "  feed -> posterior: n {} p50 {:.1} us p99 {:.1} us max {:.0} us; posteriors missed by the watcher {}, untimed {}",
        r.timed, r.p50_us, r.p99_us, r.max_us, r.posteriors_missed, r.untimed
    );
    println!(
        "  recognizer: CPU {:.2} cores, RSS {:.1} MiB (peak {:.1} MiB); bench CPU {:.2} cores; load average {}",
        r.recognizer_cpu_cores,
        r.recognizer_rss_mib,
        r.recognizer_hwm_mib,
        r.bench_cpu_cores,
        r.load_average
    );
}

/// Send times shared by the sending thread and the watcher: per task, the send time (ns since
/// t0, 0 = not sent) of the last [`RING`] steps, and which step each slot holds.
struct SendTimes {
    ns: Vec<AtomicU64>,
    step: Vec<AtomicU64>,
}

impl SendTimes {
    fn new(tasks: usize) -> Self {
        let n = tasks * RING;
        Self {
            ns: (0..n).map(|_| AtomicU64::new(0)).collect(),
            step: (0..n).map(|_| AtomicU64::new(u64::MAX)).collect(),
        }
    }

    fn record(&self, task: usize, step: u64, ns: u64) {
        let i = task * RING + step as usize % RING;
        self.ns[i].store(ns, Ordering::Relaxed);
        self.step[i].store(step, Ordering::Release);
    }

    fn get(&self, task: usize, step: u64) -> Option<u64> {
        let i = task * RING + step as usize % RING;
        (self.step[i].load(Ordering::Acquire) == step).then(|| self.ns[i].load(Ordering::Relaxed))
    }
}

/// What the watcher saw.
#[derive(Default)]
struct Watched {
    lat: Vec<f64>,
    missed: u64,
    untimed: u64,
    finals: usize,
}

/// The watcher thread: polls every task's posterior (sleeping `WATCH_NAP` after a sweep that found none), times each
/// against its send, counts the steps it never saw. `handshaken` counts the tasks whose first
/// posterior arrived; it returns when every final posterior arrived or `stop` is set.
#[allow(clippy::too_many_arguments)]
fn watch(
    prefix: &str,
    ids: &[u64],
    sel: &[usize],
    times: &SendTimes,
    t0: Instant,
    warm_step: u64,
    opened: &AtomicUsize,
    handshaken: &AtomicUsize,
    stop: &AtomicBool,
) -> anyhow::Result<Watched> {
    let node = bench_node("load-watch")?;
    let names = ServiceNames::new(prefix)?;
    let ep = Endpoints::new(&node, &names);
    let rx: Vec<Receiver<Posterior>> = sel
        .iter()
        .map(|&i| ep.posterior_receiver(ids[i]))
        .collect::<Result<_, _>>()?;
    for r in &rx {
        r.update_connections()?;
    }
    opened.store(rx.len(), Ordering::Release);
    let mut last: Vec<Option<u64>> = vec![None; sel.len()];
    let mut finals = vec![false; sel.len()];
    let mut w = Watched::default();
    while w.finals < sel.len() && !stop.load(Ordering::Acquire) {
        let mut got = 0;
        for (i, r) in rx.iter().enumerate() {
            while let Some(p) = r.try_recv()? {
                got += 1;
                let at = t0.elapsed().as_nanos() as u64;
                let p = *p.payload();
                if p.is_final() {
                    if !finals[i] {
                        finals[i] = true;
                        w.finals += 1;
                    }
                    continue;
                }
                let expected = last[i].map_or(0, |s| s + 1);
                if p.step < expected {
                    continue;
                }
                if last[i].is_none() {
                    handshaken.fetch_add(1, Ordering::AcqRel);
                }
                w.missed += p.step - expected;
                last[i] = Some(p.step);
                match times.get(sel[i], p.step) {
                    None => w.untimed += 1,
                    Some(sent) if p.step >= warm_step => {
                        w.lat.push(at.saturating_sub(sent) as f64 / 1e3)
                    }
                    Some(_) => {}
                }
            }
        }
        if got == 0 {
            // sleeping, not spinning: the cores are the recognizers' (a sweep finds a posterior
            // at most this plus the timer slack late, which the figures include)
            std::thread::sleep(WATCH_NAP);
        }
    }
    Ok(w)
}

/// The indexes of the `n` tasks (of `tasks`) whose posteriors are timed: all, or an even spread.
fn watched_tasks(tasks: usize, n: usize) -> Vec<usize> {
    if n >= tasks {
        return (0..tasks).collect();
    }
    (0..n).map(|j| j * tasks / n).collect()
}

#[allow(clippy::too_many_arguments)]
fn measure(
    a: &LoadBench,
    exe: &Path,
    state: &Path,
    models: &Models,
    tasks: usize,
    rate: f64,
    k: usize,
) -> anyhow::Result<LoadRow> {
    let maze = models.maze().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(a.seed + k as u64);
    let mut cells = maze.free_cells();
    if cells.len() < a.goals {
        return Err(input(format!(
            "{} has only {} free cells",
            maze.name(),
            cells.len()
        )));
    }
    // the trace pool: expert traces toward random goals, every feed at its own offset
    cells.shuffle(&mut rng);
    let pool_goals: Vec<Goal> = cells
        .iter()
        .take(a.goals)
        .map(|c| Goal(maze.cell_center(*c)))
        .collect();
    let pool = super::recognize::feed(&maze, &pool_goals, POOL, 0, &mut rng)?;

    let prefix = format!("bench-load-{}-{k}", std::process::id());
    // starting a thousand tasks takes longer than the recognizer's default idle timeout (a task
    // whose feed stays silent that long ends)
    let mut extra = vec!["--idle-timeout".to_string(), IDLE_TIMEOUT_SECS.to_string()];
    if let Some(s) = a.spin_micros {
        extra.extend(["--spin-micros".to_string(), s.to_string()]);
    }
    let mut workers = Vec::new();
    for i in 0..a.workers {
        workers.push(Recognizer::start(
            exe,
            &prefix,
            state,
            &a.policy,
            (i, a.workers),
            &extra,
        )?);
    }
    let node = bench_node("load")?;
    let names = ServiceNames::new(&prefix)?;
    let ep = Endpoints::new(&node, &names);
    let mut owner = FakeOwner::open(&ep)?;
    let client = ep.recognize_client()?;

    // start every task: a few requests in flight at a time (the service's per-client limit)
    let bar = indicatif::ProgressBar::new(tasks as u64).with_message("starting tasks");
    let in_flight = gdgr_msg::qos::RECOGNIZE.max_active_requests_per_client;
    let ids: Vec<u64> = (1..=tasks as u64).collect();
    let sel = watched_tasks(tasks, a.watched);
    let mut feeds: Vec<Sender<Wire>> = Vec::with_capacity(tasks);
    for chunk in ids.chunks(in_flight) {
        let mut pending = Vec::new();
        for &id in chunk {
            let mut c = maze.free_cells();
            c.shuffle(&mut rng);
            let g: Vec<[f32; 2]> = c
                .iter()
                .take(a.goals)
                .map(|c| maze.cell_center(*c))
                .collect();
            let task =
                RecognitionTask::new(id, models.domain_hash(), &g, &vec![0; g.len()], None, 0, 0)?;
            pending.push((id, client.send(&task)?));
        }
        for (id, p) in pending {
            let ack = client
                .wait_response(&p, Duration::from_secs(30))?
                .with_context(|| format!("the recognizer did not answer task {id}"))?;
            if ack.status()? != RequestStatus::Accepted {
                bail!(
                    "the recognizer did not accept task {id}: {:?}",
                    ack.status()?
                );
            }
            owner.serve()?;
        }
        for &id in chunk {
            feeds.push(ep.feed_sender(id)?);
        }
        bar.inc(chunk.len() as u64);
    }
    bar.finish_and_clear();
    let t = Instant::now();
    for (f, id) in feeds.iter().zip(&ids) {
        while f.receivers() == 0 {
            if t.elapsed() > Duration::from_secs(30) {
                bail!("the recognizer never subscribed to the feed of task {id}");
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        f.update_connections()?;
    }

    let per_task = (a.seconds * rate).ceil().max(2.0) as u64;
    let global_rate = rate * tasks as f64;
    let warm_step = (a.warmup * rate).ceil() as u64;
    let times = SendTimes::new(tasks);
    let (opened, handshaken, stop) = (
        AtomicUsize::new(0),
        AtomicUsize::new(0),
        AtomicBool::new(false),
    );
    let t0 = Instant::now();
    let pids: Vec<u32> = workers.iter().map(|w| w.pid()).collect();
    let sample_all = || {
        pids.iter()
            .map(|&p| ProcSample::of(p))
            .collect::<anyhow::Result<Vec<_>>>()
    };
    let obs = |i: usize, k: u64, end: bool| {
        let mut o = pool[(ids[i] as usize * 7919 + k as usize) % pool.len()];
        o.task_id = ids[i];
        o.step = k;
        // the last one ends the task as aborted: the recognizer then hands no demonstration
        // to the owner (the bench measures recognition; 100 traces of 60,000 rows queued for
        // the owner at once were not all acknowledged before the workers stopped)
        o.flags = if end {
            Wire::END_OF_TRACE | Wire::ABORTED
        } else {
            0
        };
        o.with_seq((k + 1) as u32)
    };
    let run = std::thread::scope(|scope| -> anyhow::Result<_> {
        let watcher = scope.spawn(|| {
            let r = watch(
                &prefix,
                &ids,
                &sel,
                &times,
                t0,
                warm_step,
                &opened,
                &handshaken,
                &stop,
            );
            stop.store(true, Ordering::Release);
            r
        });
        let result = (|| -> anyhow::Result<_> {
            let wait = |what: &str, n: &AtomicUsize| -> anyhow::Result<()> {
                let t = Instant::now();
                while n.load(Ordering::Acquire) < sel.len() {
                    if t.elapsed() > Duration::from_secs(60) || stop.load(Ordering::Acquire) {
                        bail!(
                            "{what}: {} of {} watched tasks within 60 s",
                            n.load(Ordering::Acquire),
                            sel.len()
                        );
                    }
                    std::thread::sleep(Duration::from_millis(2));
                }
                Ok(())
            };
            wait("the watcher did not open the posteriors", &opened)?;
            // handshake: step 0 of every feed, and its posterior back, before the timed run (the
            // recognizer attaches to a new publisher at its first receive, as `gdgr feed` waits)
            for (i, f) in feeds.iter().enumerate() {
                times.record(i, 0, t0.elapsed().as_nanos() as u64);
                f.send(&obs(i, 0, false))?;
            }
            wait("no first posterior", &handshaken)?;
            owner.serve()?;

            // the run: observation k >= 1 of task i due at (k - 1) / rate + i / (tasks * rate)
            let cpu0 = sample_all()?;
            let me0 = ProcSample::of(std::process::id())?;
            let bar = indicatif::ProgressBar::new(a.seconds.ceil() as u64).with_message("seconds");
            // the schedule ends at --seconds even when behind (the reliable feed pushes back on
            // a saturated recognizer): then every feed ends at the step it reached
            let total = (per_task - 1) * tasks as u64;
            let mut lag = Vec::with_capacity(total as usize);
            let mut send_failures = 0u64;
            let mut next = vec![1u64; tasks];
            let mut sent = tasks as u64;
            let start = Instant::now();
            let length = Duration::from_secs_f64(a.seconds);
            let mut last_owner = start;
            for g in 0..total {
                if start.elapsed() > length {
                    break;
                }
                let due = start + Duration::from_secs_f64(g as f64 / global_rate);
                let mut now = Instant::now();
                if now < due {
                    // sleeping (timer slack: tens of microseconds) bunches the sends a little;
                    // polling here would take the core the recognizer needs
                    std::thread::sleep(due - now);
                    now = Instant::now();
                }
                let (i, k) = ((g % tasks as u64) as usize, 1 + g / tasks as u64);
                next[i] = k + 1;
                sent += 1;
                times.record(i, k, t0.elapsed().as_nanos() as u64);
                if let Err(e) = feeds[i].send(&obs(i, k, k + 1 == per_task)) {
                    send_failures += 1;
                    if send_failures == 1 {
                        tracing::warn!(task = ids[i], step = k, error = %e, "feed send failed");
                    }
                }
                lag.push(now.duration_since(due).as_secs_f64() * 1e6);
                if now.duration_since(last_owner) > Duration::from_millis(50) {
                    owner.serve()?;
                    last_owner = now;
                    bar.set_position(start.elapsed().as_secs().min(a.seconds.ceil() as u64));
                }
            }
            let secs = start.elapsed().as_secs_f64();
            for (i, f) in feeds.iter().enumerate() {
                if next[i] < per_task {
                    times.record(i, next[i], t0.elapsed().as_nanos() as u64);
                    sent += 1;
                    if f.send(&obs(i, next[i], true)).is_err() {
                        send_failures += 1;
                    }
                }
            }
            let cpu1 = sample_all()?;
            let me1 = ProcSample::of(std::process::id())?;
            bar.finish_and_clear();
            owner.serve_until(tasks, 0, DRAIN)?;
            Ok((sent, secs, lag, send_failures, cpu0, cpu1, me0, me1))
        })();
        if result.is_err() {
            stop.store(true, Ordering::Release);
        } else {
            // the final posteriors had time while the outcomes were served; give them a little more
            let t = Instant::now();
            while !stop.load(Ordering::Acquire) && t.elapsed() < Duration::from_secs(5) {
                std::thread::sleep(Duration::from_millis(10));
            }
            stop.store(true, Ordering::Release);
        }
        let watched = watcher
            .join()
            .map_err(|_| anyhow::anyhow!("the watcher thread panicked"))??;
        Ok((result?, watched))
    })?;
    let ((total, secs, lag, send_failures, cpu0, cpu1, me0, me1), watched) = run;
    let mem = sample_all()?;
    let mut recognized = 0;
    let mut lost_by_seq = 0;
    for w in workers {
        let bye = w.stop()?;
        recognized += bye_counter(&bye, "observations")
            .with_context(|| format!("the recognizer's last line has no counters: {bye:?}"))?;
        lost_by_seq += bye_counter(&bye, "lost").unwrap_or(0);
    }
    let sent = total - send_failures;
    let s = Summary::of(&watched.lat);
    let l = Summary::of(&lag);
    let mib = |v: u64| v as f64 / 1024.0;
    Ok(LoadRow {
        tasks,
        rate_hz: rate,
        seconds: a.seconds,
        goals: a.goals,
        workers: a.workers,
        watched: sel.len(),
        spin_micros: a.spin_micros,
        sent,
        sent_per_sec: (sent - tasks as u64) as f64 / secs,
        saturated: ((sent - tasks as u64) as f64 / secs) < 0.98 * rate * tasks as f64,
        send_failures,
        send_lag_p99_us: l.p99,
        send_lag_max_us: l.max,
        recognized,
        lost_by_seq,
        lost: sent as i64 - recognized as i64,
        finished: owner.received.len(),
        timed: s.n,
        p50_us: s.p50,
        p99_us: s.p99,
        max_us: s.max,
        posteriors_missed: watched.missed,
        untimed: watched.untimed,
        recognizer_cpu_cores: cpu1.iter().zip(&cpu0).map(|(b, a)| b.cpu_since(a)).sum(),
        recognizer_rss_mib: mib(mem.iter().map(|m| m.rss_kib).sum()),
        recognizer_hwm_mib: mib(mem.iter().map(|m| m.hwm_kib).sum()),
        bench_cpu_cores: me1.cpu_since(&me0),
        load_average: load_average(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loads_parse_and_bad_ones_are_named() {
        assert_eq!(parse_load("100x1000").unwrap(), (100, 1000.0));
        assert_eq!(parse_load(" 1000 X 100 ").unwrap(), (1000, 100.0));
        let e = parse_load("100").unwrap_err().to_string();
        assert!(e.contains("expected TASKSxRATE"), "{e}");
        let e = parse_load("ax10").unwrap_err().to_string();
        assert!(e.contains("tasks \"a\""), "{e}");
        assert!(check_load(0, 10.0).is_err());
        assert!(check_load(10, f64::NAN).is_err());
        assert!(check_load(10, -1.0).is_err());
        assert!(check_load(10, 100.0).is_ok());
        assert!(check_open_files(100, 100, 1, Some(20_000)).is_ok());
        assert!(check_open_files(100, 100, 1, None).is_ok());
        assert!(check_open_files(1000, 200, 2, Some(20_000)).is_ok());
        let e = check_open_files(1000, 1000, 2, Some(20_000))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("1000 tasks (1000 watched) need about 20200 open files"),
            "{e}"
        );
        assert_eq!(watched_tasks(3, 200), vec![0, 1, 2]);
        let w = watched_tasks(1000, 200);
        assert_eq!((w.len(), w[0], w[1], w[199]), (200, 0, 5, 995));
        assert!(open_files_limit().is_none_or(|l| l > 0));
    }
}
