//! `gdgr-simulator`: the simulator service: a rollout worker that runs batched Point Maze worlds
//! with the latest policy weights and publishes transition chunks.
//!
//! The process is a loop over items, each polled in turn and none blocking longer than the
//! heartbeat period ([`Item::poll`]); today the one item is the [`RolloutLoop`]:
//! * take the newest weights from `weights` (any version other than the current one, so a new
//!   learner that starts again from version 0 is followed too); weights of another layout are
//!   refused with an error naming both layouts and the worker keeps its current policy;
//! * before any weights arrive act uniformly at random (SAC's `learning_starts`);
//! * fill a [`TransitionChunk`] (256 steps over all worlds) and publish it on `transitions`;
//!   with no learner subscribed, wait (nothing is produced for nobody); a failed send (a learner
//!   that died with a full buffer) is logged and counted, and the worker carries on;
//! * pace itself to at most `--max-steps-per-sec` env steps per second (0: no limit).
//!
//! Beside it, on its own thread and node, the observed agent ([`agent`]): the worker with
//! `--instance 0` serves `agent` requests, simulating the requested agent and streaming its trace
//! onto `feed/<task>`.
//!
//! Stdout: `ready worker=W worlds=N layout=L` once the ports are open, then a `stats ...` line
//! about every 2 s (chunks sent, send failures, policy version, env steps, episodes, successes).

#![forbid(unsafe_code)]

pub mod agent;

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result};
use clap::Parser;
use gdgr_learn::distributed::{Rollout, RolloutConfig, RolloutStep, TrainingArgs};
use gdgr_learn::{Encoder, LearnerConfig};
use gdgr_msg::{
    CHUNK_CAPACITY, ProcessKind, ProcessState, Sender, Transition, TransitionChunk, WeightsReceiver,
};
use gdgr_service::exit::{input, report_as};
use gdgr_service::{HEARTBEAT_PERIOD, Runtime, ServiceArgs, logging};

/// A rollout worker: batched simulated worlds acting with the learner's latest weights.
///
/// Subscribes to `gdgr/<prefix>/weights`, publishes `gdgr/<prefix>/transitions`. The worker id is
/// `--instance`. The settings must be the learner's: give its run folder (`--run`, which reads
/// run.json) or the same --map/--preset/--learner-config/--set/--goal. Exit codes: 0 stopped by a
/// signal, 1 failure, 2 bad input.
#[derive(Parser, Debug)]
#[command(name = "gdgr-simulator", version, max_term_width = 100)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
    /// The learner's run folder: take map, environment and config from its run.json (waits up
    /// to 60 s for the file to appear).
    #[arg(long, value_name = "DIR")]
    run: Option<PathBuf>,
    // the settings without --run
    #[command(flatten)]
    training: TrainingArgs,
    /// Worlds stepped together (default: the config's num_envs).
    #[arg(long)]
    worlds: Option<usize>,
    /// Seed of the worlds and the action noise (mixed with the worker id).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// At most this many env steps per second over all worlds (0: no limit).
    #[arg(long, default_value_t = 4000)]
    max_steps_per_sec: u64,
    /// Serve observed agents on `agent` (expert or GC policy, streamed onto `feed/<task>`):
    /// `auto` = only the worker with --instance 0.
    #[arg(long, value_enum, default_value_t = AgentMode::Auto)]
    agent: AgentMode,
    /// The GC policy a GC-policy agent acts with.
    #[arg(long, default_value = gdgr_learn::SHIPPED_POLICY_DIR, value_name = "DIR")]
    agent_policy: PathBuf,
}

#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
enum AgentMode {
    Auto,
    On,
    Off,
}

/// The binary's entry point (also run by the multi-process tests' helper binaries).
pub fn main() -> ExitCode {
    let args = Args::parse();
    if let Err(e) = logging::init(&args.service.log) {
        eprintln!("gdgr-simulator: {e:#}");
        return ExitCode::from(gdgr_service::exit::INPUT);
    }
    report_as("gdgr-simulator", run(&args))
}

/// One thing the service loop does; `poll` does a bounded amount of work (at most about one
/// heartbeat period) and returns.
trait Item {
    fn poll(&mut self, rt: &mut Runtime) -> Result<()>;
}

/// The training settings; with `--run`, waits for the learner's run.json while beating (the
/// supervisor would take a silent wait for a hang).
fn settings(
    a: &Args,
    rt: &mut Runtime,
) -> Result<(LearnerConfig, gdgr_core::Maze, gdgr_core::EnvConfig)> {
    if let Some(dir) = &a.run {
        let path = dir.join("run.json");
        let deadline = Instant::now() + Duration::from_secs(60);
        while !path.is_file() && Instant::now() < deadline {
            rt.beat(ProcessState::Starting);
            if rt.stop_requested() {
                return Err(anyhow::anyhow!(
                    "stopped while waiting for {}",
                    path.display()
                ));
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let (cfg, maze, env, _) = gdgr_learn::run_dir::read_run(dir)
            .map_err(|e| input(format!("--run {}: {e}", dir.display())))?;
        return Ok((cfg, maze, env));
    }
    a.training.setup().map_err(input)
}

fn wire(worker: u32, e: &RolloutStep) -> Result<Transition> {
    Transition::new(
        e.episode_id,
        e.step_in_episode,
        e.obs,
        e.desired_goal,
        e.action,
        e.reward,
        e.next_obs,
        e.terminated,
        e.truncated,
    )
    .with_context(|| format!("worker {worker}: a simulated step is invalid"))
}

/// The rollout worker item.
struct RolloutLoop {
    worker: u32,
    rollout: Rollout,
    chunks_tx: Sender<TransitionChunk>,
    weights_rx: WeightsReceiver,
    steps: Vec<RolloutStep>,
    seq: u64,
    sent: u64,
    send_failures: u64,
    refused_weights: u64,
    max_steps_per_sec: u64,
    paced_from: (Instant, u64),
    last_stats: Instant,
    /// The counts of the last stats line and when it was printed.
    last_counts: [u64; 4],
    last_printed: Instant,
}

/// How often the rollout loop looks at its counts (and forgets dead peers' ports).
const STATS_EVERY: Duration = Duration::from_secs(2);
/// How often an idle worker (nothing sent, nothing simulated) still prints its stats line.
const IDLE_STATS_EVERY: Duration = Duration::from_secs(60);

impl RolloutLoop {
    fn take_weights(&mut self) -> Result<()> {
        if let Some(sample) = self.weights_rx.latest()? {
            self.apply(&sample);
        }
        Ok(())
    }

    fn apply(&mut self, sample: &gdgr_msg::WeightsSample) {
        {
            let h = *sample.user_header();
            if h.version != self.rollout.policy_version() || !self.rollout.has_policy() {
                match self
                    .rollout
                    .set_weights(h.version, h.layout_id, sample.payload())
                {
                    Ok(()) => tracing::debug!(version = h.version, "new policy weights"),
                    Err(e) => {
                        self.refused_weights += 1;
                        tracing::error!(worker = self.worker, version = h.version, error = %e, "weights refused");
                    }
                }
            }
        }
    }

    fn counts(&self) -> [u64; 4] {
        [
            self.sent,
            self.send_failures,
            self.refused_weights,
            self.rollout.env_steps(),
        ]
    }

    fn print_stats(&self) {
        let (episodes, successes) = self.rollout.episodes();
        println!(
            "stats worker={} chunks={} send_failures={} refused_weights={} policy_version={} env_steps={} episodes={} successes={}",
            self.worker,
            self.sent,
            self.send_failures,
            self.refused_weights,
            self.rollout.policy_version(),
            self.rollout.env_steps(),
            episodes,
            successes
        );
    }
}

impl Item for RolloutLoop {
    fn poll(&mut self, rt: &mut Runtime) -> Result<()> {
        if self.last_stats.elapsed() >= STATS_EVERY {
            // Quiet when idle: a line when the counts moved, else one per IDLE_STATS_EVERY.
            let counts = self.counts();
            if counts != self.last_counts || self.last_printed.elapsed() >= IDLE_STATS_EVERY {
                self.print_stats();
                self.last_counts = counts;
                self.last_printed = Instant::now();
            }
            self.last_stats = Instant::now();
            // forget the ports of processes that died (a killed learner's subscriber)
            rt.node().try_cleanup_dead_nodes();
        }
        self.take_weights()?;
        if self.chunks_tx.receivers() == 0 {
            // no learner: wait for one, watching for new weights
            rt.beat(ProcessState::Ready);
            if let Some(sample) = self.weights_rx.recv_timeout(HEARTBEAT_PERIOD / 2)? {
                self.apply(&sample);
            }
            self.chunks_tx.update_connections()?;
            self.paced_from = (Instant::now(), self.rollout.env_steps());
            return Ok(());
        }
        // pacing
        if self.max_steps_per_sec > 0 {
            let (t0, s0) = self.paced_from;
            let due = (self.rollout.env_steps() - s0) as f64 / self.max_steps_per_sec as f64;
            let ahead = due - t0.elapsed().as_secs_f64();
            if ahead > 0.0 {
                std::thread::sleep(Duration::from_secs_f64(ahead).min(HEARTBEAT_PERIOD / 2));
                return Ok(());
            }
            if t0.elapsed() > Duration::from_secs(10) {
                self.paced_from = (Instant::now(), self.rollout.env_steps());
            }
        }
        self.rollout.next_chunk(CHUNK_CAPACITY, &mut self.steps)?;
        let mut chunk = self.chunks_tx.loan()?;
        let c = chunk.payload_mut();
        c.worker_id = self.worker;
        c.policy_version = self.rollout.policy_version();
        c.chunk_seq = self.seq;
        c.len = 0;
        for e in &self.steps {
            c.push(wire(self.worker, e)?)
                .context("filling a transition chunk")?;
        }
        self.seq += 1;
        match self.chunks_tx.send_loaned(chunk) {
            Ok(_) => self.sent += 1,
            Err(e) => {
                // a learner that died with a full buffer, or one that is stuck: keep going
                self.send_failures += 1;
                tracing::warn!(worker = self.worker, error = %e, "chunk not delivered");
                rt.node().try_cleanup_dead_nodes();
            }
        }
        rt.beat(ProcessState::Busy);
        Ok(())
    }
}

fn run(a: &Args) -> Result<()> {
    // The runtime (and its heartbeat) first: the wait for run.json below beats.
    let mut rt = Runtime::start(ProcessKind::Simulator, &a.service)?;
    let (cfg, maze, env) = settings(a, &mut rt)?;
    let worker = a.service.instance;
    let worlds = a.worlds.unwrap_or(cfg.num_envs);
    if worlds == 0 {
        return Err(input("--worlds must be at least 1"));
    }
    let scaling = Encoder::for_config(&cfg, &maze);
    let train_env = gdgr_core::EnvConfig {
        max_episode_steps: cfg.train_episode_steps,
        ..env
    };
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let rollout = Rollout::new(
        &maze,
        train_env,
        scaling,
        RolloutConfig {
            num_envs: worlds,
            actor_hidden: cfg.actor_hidden.clone(),
            log_std_min: cfg.log_std_min,
            log_std_max: cfg.log_std_max,
            seed: a
                .seed
                .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                .wrapping_add(worker as u64 + 1),
            // distinct ids across restarts of the same worker: start time in the high bits
            episode_base: (nanos & 0xffff_ffff) << 32,
        },
    )
    .map_err(input)?;
    let serve_agents = match a.agent {
        AgentMode::On => true,
        AgentMode::Off => false,
        AgentMode::Auto => worker == 0,
    };
    let _agent_thread = if serve_agents {
        Some(
            agent::spawn(
                a.service.prefix.clone(),
                maze.clone(),
                vec![a.agent_policy.clone()],
                a.service.state.clone(),
            )
            .context("starting the agent thread")?,
        )
    } else {
        None
    };
    let endpoints = rt.endpoints();
    let chunks_tx = endpoints.transitions_sender()?;
    let weights_rx = endpoints.weights_receiver()?;

    println!(
        "ready worker={worker} worlds={worlds} layout={:#010x}",
        rollout.layout_id()
    );
    let mut items: Vec<Box<dyn Item>> = vec![Box::new(RolloutLoop {
        worker,
        rollout,
        chunks_tx,
        weights_rx,
        steps: Vec::with_capacity(CHUNK_CAPACITY),
        seq: 0,
        sent: 0,
        send_failures: 0,
        refused_weights: 0,
        max_steps_per_sec: a.max_steps_per_sec,
        paced_from: (Instant::now(), 0),
        last_stats: Instant::now(),
        last_counts: [u64::MAX; 4],
        last_printed: Instant::now(),
    })];
    rt.beat_now(ProcessState::Ready);
    while !rt.stop_requested() {
        for item in items.iter_mut() {
            if let Err(e) = item.poll(&mut rt) {
                // a wait interrupted by SIGINT/SIGTERM is a stop, not a failure
                if rt.stop_requested() {
                    break;
                }
                return Err(e);
            }
        }
        rt.beat(ProcessState::Ready);
    }
    rt.beat_now(ProcessState::Stopping);
    Ok(())
}
