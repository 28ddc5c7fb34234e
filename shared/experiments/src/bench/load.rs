//! `gdgr bench load`: many concurrent tasks through live recognizer workers, each task with its
//! own feed at a fixed rate: end-to-end latency per observation (feed published -> its
//! posterior received), observations lost, and the recognizers' CPU and memory.
//!
//! The recognizer workers (`gdgr-recognizer` beside `gdgr`, `--workers N`, sharded by task id as
//! a deployment runs them) are started here on a private prefix; this process plays the store
//! owner (every outcome and trace acknowledged) and is the observed agents and the watcher.
//!
//! One thread does it all, open loop: observation `k` of task `i` is due at
//! `t0 + (k * tasks + i) / (tasks * rate)` (the tasks' feeds are staggered evenly), sent when due
//! (numbered `seq = k + 1` on its feed), and between sends every posterior receiver is polled.
//! How late the sends were is reported (`send lag`): a bench that cannot keep its schedule (or a
//! recognizer that pushes back, the feed being reliable) shows there. Loss is counted three ways:
//! by the recognizer (gaps in the feed's sequence numbers, its `bye` counters), as the difference
//! between observations sent and observations the recognizer took, and at the watcher (gaps in
//! the posteriors' steps; posteriors are latest-wins, so a watcher that falls behind misses some
//! by design without losing an observation). Nothing is asserted: the figures are printed, and
//! written as CSV and JSON.

use std::path::{Path, PathBuf};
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
/// Sends between two polls of the posteriors when the schedule is behind.
const BURST: usize = 64;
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
    pub spin_micros: Option<u64>,
    /// Observations sent, and per second over the sending time.
    pub sent: u64,
    pub sent_per_sec: f64,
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
    /// Tasks whose final posterior and outcome arrived.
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
        "sent/s",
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
            format!("{:.0}", r.sent_per_sec),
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

/// One task's ports and counters on the bench side.
struct Feed {
    tx: Sender<Wire>,
    rx: Receiver<Posterior>,
    /// Pool offset of its observations.
    offset: usize,
    /// Send time (ns since t0) and step of the last RING observations.
    sent_ns: Vec<u64>,
    sent_step: Vec<u64>,
    last_seen: Option<u64>,
    missed: u64,
    final_seen: bool,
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
    let extra: Vec<String> = a
        .spin_micros
        .map(|s| vec!["--spin-micros".to_string(), s.to_string()])
        .unwrap_or_default();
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
    let mut feeds = Vec::with_capacity(tasks);
    let ids: Vec<u64> = (1..=tasks as u64).collect();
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
            let tx = ep.feed_sender(id)?;
            let rx = ep.posterior_receiver(id)?;
            rx.update_connections()?;
            feeds.push(Feed {
                tx,
                rx,
                offset: (id as usize * 7919) % pool.len(),
                sent_ns: vec![0; RING],
                sent_step: vec![u64::MAX; RING],
                last_seen: None,
                missed: 0,
                final_seen: false,
            });
        }
        bar.inc(chunk.len() as u64);
    }
    bar.finish_and_clear();
    let t = Instant::now();
    for (f, id) in feeds.iter().zip(&ids) {
        while f.tx.receivers() == 0 {
            if t.elapsed() > Duration::from_secs(30) {
                bail!("the recognizer never subscribed to the feed of task {id}");
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    // the run
    let per_task = (a.seconds * rate).ceil().max(1.0) as u64;
    let total = per_task * tasks as u64;
    let global_rate = rate * tasks as f64;
    let warm_index = (a.warmup * global_rate) as u64;
    let mut lat = Vec::with_capacity((total - warm_index.min(total)) as usize);
    let mut lag = Vec::with_capacity(total as usize);
    let (mut send_failures, mut untimed) = (0u64, 0u64);
    let pids: Vec<u32> = workers.iter().map(|w| w.pid()).collect();
    let cpu0 = pids
        .iter()
        .map(|&p| ProcSample::of(p))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let me0 = ProcSample::of(std::process::id())?;
    let bar = indicatif::ProgressBar::new(a.seconds.ceil() as u64).with_message("seconds");
    let t0 = Instant::now();
    let mut g = 0u64;
    let mut last_owner = t0;
    let mut sent_end = None;
    let mut cpu1 = None;
    while g < total || feeds.iter().any(|f| !f.final_seen) {
        let now = Instant::now();
        let now_ns = now.duration_since(t0).as_nanos() as u64;
        let mut burst = 0;
        while g < total && burst < BURST {
            let due_ns = (g as f64 / global_rate * 1e9) as u64;
            if due_ns > now_ns {
                break;
            }
            let (i, k) = ((g % tasks as u64) as usize, g / tasks as u64);
            let f = &mut feeds[i];
            let mut o = pool[(f.offset + k as usize) % pool.len()];
            o.task_id = ids[i];
            o.step = k;
            o.flags = if k + 1 == per_task {
                Wire::END_OF_TRACE
            } else {
                0
            };
            let o = o.with_seq((k + 1) as u32);
            let sent = Instant::now().duration_since(t0).as_nanos() as u64;
            match f.tx.send(&o) {
                Ok(_) => {
                    f.sent_ns[k as usize % RING] = sent;
                    f.sent_step[k as usize % RING] = k;
                }
                Err(e) => {
                    send_failures += 1;
                    if send_failures == 1 {
                        tracing::warn!(task = ids[i], step = k, error = %e, "feed send failed");
                    }
                }
            }
            lag.push(sent.saturating_sub(due_ns) as f64 / 1e3);
            g += 1;
            burst += 1;
        }
        if g == total && sent_end.is_none() {
            sent_end = Some(Instant::now());
            cpu1 = Some(
                pids.iter()
                    .map(|&p| ProcSample::of(p))
                    .collect::<anyhow::Result<Vec<_>>>()?,
            );
        }
        let mut got = 0;
        for f in feeds.iter_mut() {
            while let Some(p) = f.rx.try_recv()? {
                got += 1;
                let p = *p.payload();
                let at = Instant::now().duration_since(t0).as_nanos() as u64;
                if p.is_final() {
                    f.final_seen = true;
                    continue;
                }
                let expected = f.last_seen.map_or(0, |s| s + 1);
                if p.step < expected {
                    continue;
                }
                f.missed += p.step - expected;
                f.last_seen = Some(p.step);
                let slot = p.step as usize % RING;
                if f.sent_step[slot] != p.step {
                    untimed += 1;
                } else if p.step * tasks as u64 >= warm_index {
                    lat.push(at.saturating_sub(f.sent_ns[slot]) as f64 / 1e3);
                }
            }
        }
        if now.duration_since(last_owner) > Duration::from_millis(20) {
            owner.serve()?;
            last_owner = now;
            bar.set_position(
                now.duration_since(t0)
                    .as_secs()
                    .min(a.seconds.ceil() as u64),
            );
        }
        if let Some(end) = sent_end
            && end.elapsed() > DRAIN
        {
            tracing::warn!("some final posteriors never arrived");
            break;
        }
        if got == 0 && burst == 0 {
            std::thread::yield_now();
        }
    }
    bar.finish_and_clear();
    let sent_end = sent_end.unwrap_or_else(Instant::now);
    let me1 = ProcSample::of(std::process::id())?;
    let cpu1 = match cpu1 {
        Some(c) => c,
        None => pids
            .iter()
            .map(|&p| ProcSample::of(p))
            .collect::<anyhow::Result<Vec<_>>>()?,
    };
    owner.serve_until(tasks, DRAIN)?;
    let mem = pids
        .iter()
        .map(|&p| ProcSample::of(p))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut recognized = 0;
    let mut lost_by_seq = 0;
    for w in workers {
        let bye = w.stop()?;
        recognized += bye_counter(&bye, "observations")
            .with_context(|| format!("the recognizer's last line has no counters: {bye:?}"))?;
        lost_by_seq += bye_counter(&bye, "lost").unwrap_or(0);
    }
    let sent = total - send_failures;
    let s = Summary::of(&lat);
    let l = Summary::of(&lag);
    let secs = sent_end.duration_since(t0).as_secs_f64();
    let mib = |v: u64| v as f64 / 1024.0;
    Ok(LoadRow {
        tasks,
        rate_hz: rate,
        seconds: a.seconds,
        goals: a.goals,
        workers: a.workers,
        spin_micros: a.spin_micros,
        sent,
        sent_per_sec: sent as f64 / secs,
        send_failures,
        send_lag_p99_us: l.p99,
        send_lag_max_us: l.max,
        recognized,
        lost_by_seq,
        lost: sent as i64 - recognized as i64,
        finished: owner
            .received
            .len()
            .min(feeds.iter().filter(|f| f.final_seen).count()),
        timed: s.n,
        p50_us: s.p50,
        p99_us: s.p99,
        max_us: s.max,
        posteriors_missed: feeds.iter().map(|f| f.missed).sum(),
        untimed,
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
    }
}
