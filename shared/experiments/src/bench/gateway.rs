//! `gdgr bench gateway`: observation-to-posterior latency and feed throughput across two
//! `gdgr-gateway`s over zenoh on loopback, beside the same figures inside one host, in one run.
//!
//! Two "hosts" on this machine, each its own instance prefix: the hub (a real
//! `gdgr-recognizer` and a hub gateway listening on loopback) and the edge (this bench as the
//! observed agent, and an edge gateway connecting to the hub). Latency: one observation sent,
//! its posterior received, then the next (local: on the hub's prefix; across: on the edge's,
//! through both gateways and back). Throughput: a burst of observations on a feed nobody
//! recognizes, received by this bench on the hub's prefix (local: from a publisher on the
//! hub's prefix; across: from one on the edge's, through both gateways). Nothing is asserted.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Args;
use gdgr_core::Goal;
use gdgr_core::stats::Summary;
use gdgr_live::Models;
use gdgr_msg::{Endpoints, FeedObservation as Wire, RecognitionTask, RequestStatus, ServiceNames};
use gdgr_service::exit::input;
use gdgr_service::process::{self, ChildProcess};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use std::io::{BufRead, BufReader};

use super::process::{FakeOwner, Recognizer, bench_node, recognizer_binary};
use super::recognize::feed;
use gdgr_gateway::hops::{HOPS_ENV, Stage, now_ns};
use gdgr_learn::SHIPPED_POLICY_DIR;
use gdgr_msg::carry::{fingerprint, to_bytes};

/// The targets: cross-host p99 and observations per second through one gateway.
pub const TARGET_P99_MICROS: f64 = 1000.0;
pub const TARGET_OBS_PER_SEC: f64 = 50_000.0;
const WARMUP: usize = 50;
/// The throughput receiver's longest sleep on its feed's events.
const WAKE_CHECK: Duration = Duration::from_millis(100);

#[derive(Args, Debug)]
pub struct GatewayBench {
    /// Candidate goals of the task.
    #[arg(long, default_value_t = 10)]
    pub goals: usize,
    /// Timed observations per latency measurement.
    #[arg(long, default_value_t = 5_000)]
    pub observations: usize,
    /// Observations per throughput burst.
    #[arg(long, default_value_t = 200_000)]
    pub burst: usize,
    /// The GC policy the recognizer scores with.
    #[arg(long, default_value = SHIPPED_POLICY_DIR)]
    pub policy: PathBuf,
    /// The zenoh TCP port the hub gateway listens on (127.0.0.1). Default: from this process id.
    #[arg(long)]
    pub port: Option<u16>,
    /// Seed of the goals and traces.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The gateways' `spin_micros` (how long they poll after a sample before sleeping on the
    /// services' events). Default: `config/gateway.toml`'s default, 2000.
    #[arg(long, value_name = "MICROS")]
    pub gateway_spin_micros: Option<u64>,
    /// The gateways' `express` (zenoh sends every sample at once instead of batching).
    #[arg(long)]
    pub express: bool,
    /// Also break the across latency down per hop: both gateways stamp every sample they carry
    /// (`GDGR_GATEWAY_HOPS`), and the bench prints the median, p99 and the median within the
    /// slowest 1% of each hop (bench send -> edge egress takes it -> zenoh put -> hub ingress
    /// callback -> inbox -> local publish -> recognizer and hub egress takes the posterior -> put
    /// -> edge callback -> inbox -> local publish -> bench receives). A put's stamp is when
    /// `put` returned, so the next hop (put -> the peer's callback) can be below zero.
    #[arg(long)]
    pub hops: bool,
    /// `ZENOH_RUNTIME` for both gateways (RON, e.g. `(rx: (worker_threads: 1))`): the threads
    /// of zenoh's runtimes. Default: the gateway's own (see `services/gateway`).
    #[arg(long, value_name = "RON")]
    pub zenoh_runtime: Option<String>,
    /// Also train with remote simulators (behind a rollout-edge gateway, feeding the learner on
    /// a rollout hub) beside the same training with local ones, and report the learner's
    /// updates/s and the transitions/s of both (target: remote within 10% of local).
    #[arg(long)]
    pub rollouts: bool,
    /// Only the rollout section (no latency or throughput).
    #[arg(long)]
    pub rollouts_only: bool,
    /// Updates each rollout training runs.
    #[arg(long, default_value_t = 5000)]
    pub rollout_updates: u64,
    /// Simulator workers in each rollout training.
    #[arg(long, default_value_t = 2)]
    pub rollout_sims: u32,
    /// Each simulator's pace in env steps per second (0: as fast as it can; the remote-rollouts
    /// test uses 6000).
    #[arg(long, default_value_t = 6000)]
    pub sim_steps_per_sec: u64,
}

fn summary(name: &str, v: &[f64]) -> Summary {
    let s = Summary::of(v);
    let mut sorted = v.to_vec();
    sorted.sort_by(f64::total_cmp);
    let p999 = gdgr_core::stats::quantile_sorted(&sorted, 0.999);
    println!(
        "{name:<40} n {:>5}  p50 {:>8.1} us  p99 {:>8.1} us  p99.9 {:>8.1} us  max {:>8.1} us",
        s.n, s.p50, s.p99, p999, s.max
    );
    s
}

/// One timed observation: its latency, and (for the hop breakdown) the fingerprints and wall
/// times of the observation sent and of its posterior received.
struct Timed {
    micros: f64,
    feed: u64,
    sent_ns: u64,
    posterior: u64,
    got_ns: u64,
}

struct Gw {
    child: ChildProcess,
    /// Its stdout after `ready` (the `bye <counters>` line on stop).
    lines: mpsc::Receiver<String>,
}

impl Gw {
    /// Stops it; its final counters.
    fn stop(mut self) -> anyhow::Result<String> {
        self.child.stop(Duration::from_secs(5))?;
        Ok(self
            .lines
            .recv_timeout(Duration::from_secs(1))
            .ok()
            .and_then(|l| l.strip_prefix("bye ").map(str::to_string))
            .unwrap_or_else(|| "(no counters)".into()))
    }
}

fn gateway(
    prefix: &str,
    role: &str,
    file: &std::path::Path,
    env: &[(&str, String)],
) -> anyhow::Result<Gw> {
    let exe = process::sibling_binary("gdgr-gateway").map_err(input)?;
    let mut cmd = Command::new(&exe);
    cmd.envs(env.iter().map(|(k, v)| (k, v)));
    let mut child = ChildProcess::spawn(
        "gdgr-gateway",
        cmd.args(["--log", "warn", "--prefix", prefix, "--role", role])
            .arg("--gateway-config")
            .arg(file)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit()),
    )?
    .with_stop_grace(Duration::from_secs(5));
    let out = child.child_mut().stdout.take().context("gateway stdout")?;
    let mut lines = BufReader::new(out).lines();
    match lines.next() {
        Some(Ok(l)) if l == "ready" => {}
        other => bail!("{} did not start (stdout: {other:?})", exe.display()),
    }
    // keep reading so the pipe never fills
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for l in lines.map_while(Result::ok) {
            if l.starts_with("bye ") {
                let _ = tx.send(l);
            }
        }
    });
    Ok(Gw { child, lines: rx })
}

/// Sends each observation and waits for its posterior; the latencies in microseconds.
fn latency(ep: &Endpoints, task: &RecognitionTask, wire: &[Wire]) -> anyhow::Result<Vec<Timed>> {
    let client = ep.recognize_client()?;
    let rx = ep.posterior_receiver(task.task_id)?;
    let ack = client
        .wait_response(&client.send(task)?, Duration::from_secs(10))?
        .context("the recognizer did not answer the task")?;
    if ack.status()? != RequestStatus::Accepted {
        bail!(
            "the recognizer did not accept the task: {:?}",
            ack.status()?
        );
    }
    let tx = ep.feed_sender(task.task_id)?;
    let t0 = Instant::now();
    while tx.receivers() == 0 {
        if t0.elapsed() > Duration::from_secs(10) {
            bail!("nobody subscribed to feed/{}", task.task_id);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let bar = indicatif::ProgressBar::new(wire.len() as u64);
    let mut lat = Vec::with_capacity(wire.len());
    for (i, o) in wire.iter().enumerate() {
        let o = Wire {
            task_id: task.task_id,
            ..*o
        }
        .with_seq(i as u32 + 1);
        let sent_ns = now_ns();
        let t = Instant::now();
        tx.send(&o)?;
        let posterior = loop {
            let p = rx
                .recv_answer(gdgr_msg::qos::ANSWER_SPIN, Duration::from_secs(5))?
                .with_context(|| {
                    format!(
                        "task {}: no posterior for step {} within 5 s",
                        task.task_id, o.step
                    )
                })?;
            if p.payload().step == o.step {
                break p;
            }
        };
        let micros = t.elapsed().as_secs_f64() * 1e6;
        lat.push(Timed {
            micros,
            feed: fingerprint(to_bytes(&o)),
            sent_ns,
            posterior: fingerprint(to_bytes(posterior.payload())),
            got_ns: now_ns(),
        });
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(lat.split_off(WARMUP.min(lat.len())))
}

/// A burst of `n` observations published on `from` and received on `to` (another thread):
/// observations per second, first send to last receipt.
fn throughput(from: &str, to: &str, task: u64, n: usize) -> anyhow::Result<f64> {
    let (ready_tx, ready_rx) = mpsc::channel();
    let to_prefix = to.to_string();
    let receiver = std::thread::spawn(move || -> anyhow::Result<(usize, Instant, usize)> {
        let node = bench_node("gw-rx")?;
        let names = ServiceNames::new(&to_prefix)?;
        let rx = Endpoints::new(&node, &names).feed_receiver(task)?;
        let _ = ready_tx.send(());
        let mut got = 0usize;
        let mut last = Instant::now();
        // short waits: one that times out with samples queued is a wake-up that never came
        // (counted), and the bench goes on instead of sleeping out the sender's 5 s
        let mut missed = 0usize;
        while got < n && last.elapsed() < Duration::from_secs(5) {
            let woke = rx.recv_timeout(WAKE_CHECK)?;
            let timed_out = woke.is_none();
            let mut k = usize::from(woke.is_some());
            while rx.try_recv()?.is_some() {
                k += 1;
            }
            if k > 0 {
                missed += usize::from(timed_out);
                got += k;
                last = Instant::now();
            }
        }
        Ok((got, last, missed))
    });
    ready_rx
        .recv_timeout(Duration::from_secs(10))
        .context("the receiving thread did not start")?;
    let node = bench_node("gw-tx")?;
    let names = ServiceNames::new(from)?;
    let tx = Endpoints::new(&node, &names).feed_sender(task)?;
    let t0 = Instant::now();
    while tx.receivers() == 0 {
        if t0.elapsed() > Duration::from_secs(10) {
            bail!("nobody subscribed to {from}'s feed/{task}");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // the first one connects the path end to end before the clock starts
    let first = Wire::new(task, 0, [1.0, 1.0, 0.0, 0.0], Some([0.0, 0.0]), 0)?;
    tx.send(&first)?;
    std::thread::sleep(Duration::from_millis(200));
    let start = Instant::now();
    for i in 1..n as u64 {
        let o = Wire::new(task, i, [1.0, 1.0, 0.0, 0.0], Some([0.1, 0.1]), 0)?.with_seq(i as u32);
        tx.send(&o)?;
    }
    let (got, last, missed) = receiver
        .join()
        .map_err(|_| anyhow::anyhow!("the receiving thread panicked"))??;
    if got < n {
        println!("  ({from} -> {to}: {got} of {n} arrived)");
    }
    if missed > 0 {
        println!(
            "  ({from} -> {to}: {missed} waits of the receiver ended by their {} ms timeout with samples queued: wake-ups that never came)",
            WAKE_CHECK.as_millis()
        );
    }
    Ok((got.saturating_sub(1)) as f64 / last.duration_since(start).as_secs_f64())
}

pub fn run(a: &GatewayBench) -> anyhow::Result<()> {
    if a.goals < 2 || a.goals > gdgr_msg::MAX_GOALS {
        return Err(input(format!(
            "--goals must be 2..={}, got {}",
            gdgr_msg::MAX_GOALS,
            a.goals
        )));
    }
    if a.observations < 10 || a.burst < 1000 {
        return Err(input(
            "--observations must be at least 10 and --burst at least 1000",
        ));
    }
    let pid = std::process::id();
    let state = std::env::temp_dir().join(format!("gdgr-bench-gateway-{pid}"));
    std::fs::create_dir_all(&state)?;
    let port = a.port.unwrap_or(20_000 + (pid % 20_000) as u16);
    if a.rollouts_only {
        let r = rollouts(a, &state, port);
        let _ = std::fs::remove_dir_all(&state);
        return r;
    }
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
    let wire = feed(&maze, &goals, a.observations + WARMUP, 1, &mut rng)?;

    let (hub, edge) = (format!("bench-gwhub-{pid}"), format!("bench-gwedge-{pid}"));
    let file = state.join("gateway.toml");
    std::fs::write(
        &file,
        format!(
            "key_prefix = \"gdgr-bench/{pid}\"\n{}\
             [roles.hub]\nlisten = [\"tcp/127.0.0.1:{port}\"]\nin = [\"feed/*\", \"recognize\"]\nout = [\"posterior/*\"]\n\
             [roles.edge]\nconnect = [\"tcp/127.0.0.1:{port}\"]\nout = [\"feed/*\", \"recognize\"]\nin = [\"posterior/*\"]\n",
            a.gateway_spin_micros
                .map(|m| format!("spin_micros = {m}\n"))
                .unwrap_or_default()
                + if a.express { "express = true\n" } else { "" }
        ),
    )?;
    println!(
        "gateway bench: {} goals, {} timed observations per latency run (+{WARMUP} warm-up), bursts of {}, zenoh over tcp/127.0.0.1:{port}, load average {}",
        g.len(),
        a.observations,
        a.burst,
        super::process::load_average()
    );
    let exe = recognizer_binary(None)?;
    let recognizer = Recognizer::start(&exe, &hub, &state, &a.policy, (0, 1), &[])?;
    let gw_env = |role: &str| {
        let mut env = Vec::new();
        if a.hops {
            env.push((
                HOPS_ENV,
                state.join(format!("hops-{role}")).display().to_string(),
            ));
        }
        if let Some(r) = &a.zenoh_runtime {
            env.push(("ZENOH_RUNTIME", r.clone()));
        }
        env
    };
    let gw_hub = gateway(&hub, "hub", &file, &gw_env("hub"))?;
    let gw_edge = gateway(&edge, "edge", &file, &gw_env("edge"))?;
    let node = bench_node("gateway")?;
    let (hub_names, edge_names) = (ServiceNames::new(&hub)?, ServiceNames::new(&edge)?);
    let (hub_ep, edge_ep) = (
        Endpoints::new(&node, &hub_names),
        Endpoints::new(&node, &edge_names),
    );
    let task =
        |id| RecognitionTask::new(id, models.domain_hash(), &g, &vec![0; g.len()], None, 0, 0);
    // wait for the edge to reach the hub: a task through it answered
    std::thread::sleep(Duration::from_millis(500));

    // play the store owner for the two tasks' outcomes and traces (the bench keeps no store)
    let mut owner = FakeOwner::open(&hub_ep)?;
    let local = latency(&hub_ep, &task(2)?, &wire)?;
    owner.serve_until(1, 1, Duration::from_secs(3))?;
    let across = latency(&edge_ep, &task(3)?, &wire)?;
    println!("observation -> posterior latency ({} goals):", g.len());
    let micros = |v: &[Timed]| v.iter().map(|t| t.micros).collect::<Vec<_>>();
    let _ = summary("  inside one host (iceoryx2)", &micros(&local));
    let s = summary("  across the gateways (zenoh, loopback)", &micros(&across));
    println!(
        "  target: across p99 <= {TARGET_P99_MICROS} us: {}",
        if s.p99 <= TARGET_P99_MICROS {
            "met"
        } else {
            "NOT met"
        }
    );
    let t_local = throughput(&hub, &hub, 900, a.burst)?;
    let t_across = throughput(&edge, &hub, 901, a.burst)?;
    println!("feed throughput (48-byte observations, reliable):");
    println!("  inside one host (iceoryx2)             {t_local:>12.0} obs/s");
    println!("  through the gateways (zenoh, loopback) {t_across:>12.0} obs/s");
    println!(
        "  target: >= {TARGET_OBS_PER_SEC} obs/s through one gateway: {}",
        if t_across >= TARGET_OBS_PER_SEC {
            "met"
        } else {
            "NOT met"
        }
    );
    owner.serve_until(2, 2, Duration::from_secs(5))?;
    let (edge_stats, hub_stats) = (gw_edge.stop()?, gw_hub.stop()?);
    println!(
        "gateway counters (send_failures: a local receiver full for 5 s or gone; refused: a peer's envelope of another type):"
    );
    println!("  edge: {edge_stats}");
    println!("  hub:  {hub_stats}");
    recognizer.stop()?;
    if a.hops {
        hop_table(&state, &across)?;
    }
    if a.rollouts {
        rollouts(a, &state, port)?;
    }
    let _ = std::fs::remove_dir_all(&state);
    Ok(())
}

/// The rollout section (its gateways listen on `port + 1`).
fn rollouts(a: &GatewayBench, state: &std::path::Path, port: u16) -> anyhow::Result<()> {
    super::gateway_rollouts::run(
        state,
        port.wrapping_add(1).max(1024),
        &format!("gdgr-bench/{}-rollouts", std::process::id()),
        &super::gateway_rollouts::RolloutSettings {
            updates: a.rollout_updates,
            sims: a.rollout_sims,
            steps_per_sec: a.sim_steps_per_sec,
            seed: a.seed,
        },
    )
}

/// The stamps of one gateway thread's hop file: (stage, fingerprint) -> first time.
fn read_hops(
    path: &std::path::Path,
    into: &mut std::collections::HashMap<(&'static str, Stage, u64), u64>,
    side: &'static str,
) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading the hop rows {}", path.display()))?;
    for (i, line) in text.lines().enumerate() {
        let mut f = line.split(' ');
        let (Some(stage), Some(id), Some(t)) = (
            f.next().and_then(Stage::from_name),
            f.next().and_then(|x| x.parse::<u64>().ok()),
            f.next().and_then(|x| x.parse::<u64>().ok()),
        ) else {
            bail!("{}:{}: not a hop row: {line:?}", path.display(), i + 1);
        };
        into.entry((side, stage, id)).or_insert(t);
    }
    Ok(())
}

/// The across latency per hop, from the gateways' hop files and the bench's own stamps.
fn hop_table(state: &std::path::Path, across: &[Timed]) -> anyhow::Result<()> {
    let mut st = std::collections::HashMap::new();
    for side in ["hub", "edge"] {
        for thread in ["out", "in"] {
            read_hops(&state.join(format!("hops-{side}.{thread}")), &mut st, side)?;
        }
    }
    use Stage::*;
    // (name, from, to): a point is (side, stage, of the feed (true) or the posterior)
    type Point = Option<(&'static str, Stage, bool)>;
    let hops: [(&str, Point, Point); 11] = [
        (
            "bench send -> edge egress takes it",
            None,
            Some(("edge", Taken, true)),
        ),
        (
            "edge: zenoh put",
            Some(("edge", Taken, true)),
            Some(("edge", Put, true)),
        ),
        (
            "zenoh edge -> hub callback",
            Some(("edge", Put, true)),
            Some(("hub", Arrived, true)),
        ),
        (
            "hub: inbox -> ingress thread",
            Some(("hub", Arrived, true)),
            Some(("hub", Dequeued, true)),
        ),
        (
            "hub: local publish",
            Some(("hub", Dequeued, true)),
            Some(("hub", Published, true)),
        ),
        (
            "recognizer + hub egress takes posterior",
            Some(("hub", Published, true)),
            Some(("hub", Taken, false)),
        ),
        (
            "hub: zenoh put",
            Some(("hub", Taken, false)),
            Some(("hub", Put, false)),
        ),
        (
            "zenoh hub -> edge callback",
            Some(("hub", Put, false)),
            Some(("edge", Arrived, false)),
        ),
        (
            "edge: inbox -> ingress thread",
            Some(("edge", Arrived, false)),
            Some(("edge", Dequeued, false)),
        ),
        (
            "edge: local publish",
            Some(("edge", Dequeued, false)),
            Some(("edge", Published, false)),
        ),
        (
            "edge publish -> bench receives",
            Some(("edge", Published, false)),
            None,
        ),
    ];
    // rows: per observation with every stamp, the hop durations in us
    let mut rows: Vec<(f64, Vec<f64>)> = Vec::new();
    let mut missing = 0usize;
    'obs: for t in across {
        let at = |p: Point, start: bool| -> Option<u64> {
            match p {
                None => Some(if start { t.sent_ns } else { t.got_ns }),
                Some((side, stage, feed)) => st
                    .get(&(side, stage, if feed { t.feed } else { t.posterior }))
                    .copied(),
            }
        };
        let mut d = Vec::with_capacity(hops.len());
        for (_, from, to) in &hops {
            let (Some(a), Some(b)) = (at(*from, true), at(*to, false)) else {
                missing += 1;
                continue 'obs;
            };
            d.push((b as f64 - a as f64) / 1e3);
        }
        rows.push((t.micros, d));
    }
    if rows.is_empty() {
        bail!("no observation has every hop stamped ({missing} incomplete)");
    }
    rows.sort_by(|x, y| x.0.total_cmp(&y.0));
    let slow = &rows[rows.len() - (rows.len() / 100).max(1)..];
    let col = |r: &[(f64, Vec<f64>)], i: usize| -> Vec<f64> { r.iter().map(|x| x.1[i]).collect() };
    println!(
        "across latency per hop (us; {} observations with every stamp, {missing} without; the slowest 1% is the {} with the largest total, from {:.1} us):",
        rows.len(),
        slow.len(),
        slow[0].0
    );
    // the hops follow one another, so their means over the slowest 1% add up to its mean
    // total: the hop whose mean is large there is where the tail is spent
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    println!(
        "  {:<42} {:>9} {:>9} {:>12} {:>13}",
        "hop", "p50", "p99", "slowest-1% p50", "slowest-1% mean"
    );
    for (i, (name, _, _)) in hops.iter().enumerate() {
        let all = Summary::of(&col(&rows, i));
        let tail_col = col(slow, i);
        let tail = Summary::of(&tail_col);
        println!(
            "  {name:<42} {:>9.1} {:>9.1} {:>14.1} {:>15.1}",
            all.p50,
            all.p99,
            tail.p50,
            mean(&tail_col)
        );
    }
    let totals: Vec<f64> = rows.iter().map(|r| r.0).collect();
    let slow_totals = &totals[totals.len() - slow.len()..];
    let (all, tail) = (Summary::of(&totals), Summary::of(slow_totals));
    println!(
        "  {:<42} {:>9.1} {:>9.1} {:>14.1} {:>15.1}",
        "total (bench clock)",
        all.p50,
        all.p99,
        tail.p50,
        mean(slow_totals)
    );
    Ok(())
}
