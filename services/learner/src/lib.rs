//! `gdgr-learner`: the GC-RL learner service (InitInformationStatePhase across processes).
//!
//! The schedule is gdgr-learn's one training loop ([`gdgr_learn::train`]); this service is its
//! [`Experience`] source and keeps the process's side of it:
//! 1. collect: drain `transitions`; every valid chunk's steps go through the episode assembler
//!    (keyed by worker and episode id) and complete episodes into the HER replay buffer;
//! 2. the update budget: at most `max_update_ratio` updates per `num_envs` transitions received
//!    since `learning_starts` (so a learner whose simulators died waits instead of overfitting),
//!    in slices of [`SLICE_UPDATES`] so the heartbeat and the transitions stay drained;
//! 3. every `weights_every` updates publish the actor on `weights` (version = update count);
//! 4. (the loop) evaluate every `eval_every` updates, on a thread (`curve.csv`, `curve.svg`),
//!    checkpoint every `checkpoint_every` updates into the run folder;
//! 5. write `progress.json` (for `gdgr train`'s progress bar) about once a second, beat; with
//!    nothing to do, wait for a chunk (bounded by the heartbeat period).
//!
//! The run folder is resumed from its newest checkpoint if it has one. Stops at `--updates`
//! (or an evaluation reaching `--until-success`) or on SIGINT/SIGTERM, after a final checkpoint.
//! The exit code says which: 0 the target was reached, [`gdgr_service::exit::STOPPED`] a signal
//! came first (a run without a target ends only by a signal: 0).
//! Simulators may come and go: chunks simply stop or start arriving.
//!
//! Beside that job (and in standby), the learner serves `domain-train`: a new domain's training
//! asked for by the store owner ([`domain_jobs`]), one at a time on a thread.
//!
//! Stdout (for tests and the CLI): `ready updates=U env_steps=E` once the ports are open,
//! `done updates=U env_steps=E episodes=N` at the end.

#![forbid(unsafe_code)]

pub mod domain_jobs;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use gdgr_learn::distributed::{EpisodeAssembler, RolloutStep, TrainingArgs};
use gdgr_learn::run_dir::has_checkpoint;
use gdgr_learn::{EvalReport, Evaluation, Experience, Finish, Schedule, Trainer, train};
use gdgr_msg::{ProcessKind, ProcessState, TransitionChunk};
use gdgr_service::exit::{input, report_as};
use gdgr_service::{HEARTBEAT_PERIOD, Runtime, ServiceArgs, logging};
use serde::Serialize;

/// The GC-RL learner: transition chunks in, SAC+HER updates, policy weights out.
///
/// Consumes `gdgr/<prefix>/transitions`, publishes `gdgr/<prefix>/weights` every
/// `weights_every` updates (config/learner.toml), checkpoints and evaluates into the run folder
/// and resumes from it. Exit codes: 0 done (its --updates or --until-success reached; without
/// either, stopped by a signal; standby stopped), 1 failure, 2 bad input, 4 stopped by
/// SIGINT/SIGTERM before its --updates or --until-success (after a final checkpoint: the same
/// command resumes it).
#[derive(Parser, Debug)]
#[command(name = "gdgr-learner", version, max_term_width = 100)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
    /// Run folder: run.json, checkpoints, curve.csv, curve.svg, progress.json. Resumed from its
    /// newest checkpoint if it has one (then the settings below are those of the run).
    /// Without it the learner is on standby: it beats and waits, training nothing. That is how
    /// the deployment (config/default.toml) runs it while the store holds a GC policy; a training
    /// run is started by `gdgr train`, which gives it a run folder.
    #[arg(long, value_name = "DIR")]
    run: Option<PathBuf>,
    #[command(flatten)]
    training: TrainingArgs,
    /// Training seed (a new run).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Total gradient updates to reach, then stop (0: until stopped).
    #[arg(long, default_value_t = 0)]
    updates: u64,
    /// Stop at the first evaluation with at least this success rate (0: never).
    #[arg(long, default_value_t = 0.0)]
    until_success: f32,
    /// The command line to record in run.json (default: this process's own).
    #[arg(long, value_name = "TEXT")]
    command_line: Option<String>,
}

/// What `progress.json` holds (rewritten about once a second).
#[derive(Debug, Serialize)]
struct ProgressFile {
    pid: u32,
    /// `starting`, `running`, `done` or `stopped`.
    state: &'static str,
    updates: u64,
    target_updates: u64,
    env_steps: u64,
    episodes: u64,
    updates_per_sec: f64,
    train_success_rate: f32,
    wall_secs: f64,
    weights_version: u64,
    chunks: u64,
    transitions_dropped: u64,
    eval: Option<EvalReport>,
    /// Updates of the evaluation the curve ends with.
    eval_updates: Option<u64>,
}

/// The binary's entry point (also run by the multi-process tests' helper binaries).
pub fn main() -> ExitCode {
    let args = Args::parse();
    if let Err(e) = logging::init(&args.service.log) {
        eprintln!("gdgr-learner: {e:#}");
        return ExitCode::from(gdgr_service::exit::INPUT);
    }
    match run(&args) {
        Ok(Ended::Stopped {
            updates,
            target_updates,
        }) => {
            tracing::info!(
                updates,
                target_updates,
                code = gdgr_service::exit::STOPPED,
                "stopped by a signal before the target (final checkpoint written): exit code 4"
            );
            ExitCode::from(gdgr_service::exit::STOPPED)
        }
        Ok(Ended::Done) => ExitCode::from(gdgr_service::exit::OK),
        Err(e) => report_as("gdgr-learner", Err(e)),
    }
}

/// How a run that did not fail ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ended {
    /// Its target reached, or stopped without one (standby, or `--updates 0` without
    /// `--until-success`): exit code 0.
    Done,
    /// Stopped by SIGINT/SIGTERM before its `--updates` or `--until-success`: exit code
    /// [`gdgr_service::exit::STOPPED`]. `target_updates` 0: only `--until-success`.
    Stopped { updates: u64, target_updates: u64 },
}

fn open_trainer(a: &Args, run: &std::path::Path) -> Result<Trainer> {
    if has_checkpoint(run) {
        tracing::info!(run = %run.display(), "resuming from the newest checkpoint");
        return Trainer::resume(run).with_context(|| format!("resuming {}", run.display()));
    }
    let (cfg, maze, env) = a.training.setup().map_err(input)?;
    let command = a
        .command_line
        .clone()
        .unwrap_or_else(|| std::env::args().collect::<Vec<_>>().join(" "));
    Trainer::new(cfg, maze, env, a.seed)
        .map_err(input)?
        .with_command(command)
        .with_run_dir(run)
        .with_context(|| format!("creating the run folder {}", run.display()))
}

fn experience(t: &gdgr_msg::Transition) -> RolloutStep {
    RolloutStep {
        episode_id: t.episode_id,
        step_in_episode: t.step_in_episode,
        obs: t.obs,
        desired_goal: t.desired_goal,
        action: t.action,
        next_obs: t.next_obs,
        reward: t.reward,
        terminated: t.is_terminated(),
        truncated: t.is_truncated(),
    }
}

fn write_progress(dir: &Path, p: &ProgressFile) -> Result<()> {
    let path = dir.join("progress.json");
    let tmp = dir.join("progress.json.tmp");
    let text = serde_json::to_string_pretty(p)?;
    std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Updates per round at most: few enough to keep the heartbeat and the transitions drained.
pub const SLICE_UPDATES: u64 = 25;

/// No run folder: no InitInformationStatePhase to run. Serve `domain-train` (a new domain's
/// training) and beat until SIGINT/SIGTERM.
fn standby(rt: &mut Runtime) -> Result<Ended> {
    tracing::info!("standby: no --run folder; serving domain training until a stop");
    let mut jobs = domain_jobs::DomainJobs::open(&rt.endpoints())?;
    println!("standby");
    rt.beat_now(ProcessState::Ready);
    while !rt.stop_requested() {
        match jobs.wait_and_serve(gdgr_service::HEARTBEAT_PERIOD / 2) {
            Ok(()) => {}
            Err(_) if rt.stop_requested() => break,
            // another signal (the training thread's child process ended: SIGCHLD)
            Err(e)
                if e.downcast_ref::<gdgr_msg::IpcError>()
                    .is_some_and(|e| e.is_interrupt()) => {}
            Err(e) => return Err(e),
        }
        rt.beat(if jobs.busy() {
            ProcessState::Busy
        } else {
            ProcessState::Ready
        });
    }
    rt.beat_now(ProcessState::Stopping);
    Ok(Ended::Done)
}

/// The learner's experience: transition chunks of the simulator processes over IPC, and the
/// process's side of each round (weights, progress.json, heartbeats).
struct Chunks<'a> {
    rt: &'a mut Runtime,
    chunks_rx: gdgr_msg::Receiver<TransitionChunk>,
    weights_tx: gdgr_msg::WeightsSender,
    assembler: EpisodeAssembler,
    steps: Vec<RolloutStep>,
    run_dir: &'a Path,
    /// Update count and env steps when this process started (the budget counts from there).
    start: (u64, u64),
    target_updates: u64,
    /// The config's `weights_every`.
    weights_every: u64,
    /// Version (update count) of the weights last published.
    weights_version: u64,
    /// Transition chunks received.
    chunks: u64,
    updates_per_sec: f64,
    /// (time, update count) the rate is measured from.
    rate_from: (Instant, u64),
    last_progress: Instant,
    /// The learner's other job: a new domain's training for the store owner.
    jobs: domain_jobs::DomainJobs,
}

impl Chunks<'_> {
    fn ingest(&mut self, trainer: &mut Trainer, chunk: &TransitionChunk) -> Result<()> {
        self.steps.clear();
        self.steps.extend(chunk.as_slice().iter().map(experience));
        for ep in self.assembler.add_chunk(chunk.worker_id, &self.steps) {
            trainer
                .ingest_episode(&ep.transitions, ep.success)
                .context("storing an episode")?;
        }
        self.chunks += 1;
        Ok(())
    }

    fn publish(&mut self, trainer: &Trainer) -> Result<()> {
        let w = trainer.policy().actor_weights();
        self.weights_tx
            .publish(trainer.updates(), w.layout_id, &w.values)
            .context("publishing weights")?;
        self.weights_version = trainer.updates();
        tracing::debug!(version = trainer.updates(), "weights published");
        Ok(())
    }

    fn progress(&self, state: &'static str, trainer: &Trainer) -> ProgressFile {
        ProgressFile {
            pid: std::process::id(),
            state,
            updates: trainer.updates(),
            target_updates: self.target_updates,
            env_steps: trainer.env_steps,
            episodes: trainer.episodes,
            updates_per_sec: self.updates_per_sec,
            train_success_rate: trainer.train_success_rate(),
            wall_secs: trainer.wall_secs(),
            weights_version: self.weights_version,
            chunks: self.chunks,
            transitions_dropped: self.assembler.stats().dropped,
            eval: trainer.latest_eval(),
            eval_updates: trainer.curve().last().map(|c| c.updates),
        }
    }
}

impl Experience for Chunks<'_> {
    type Error = anyhow::Error;

    fn collect(&mut self, trainer: &mut Trainer) -> Result<bool> {
        let mut got = false;
        while let Some(sample) = self.chunks_rx.try_recv()? {
            self.ingest(trainer, sample.payload())?;
            got = true;
        }
        Ok(got)
    }

    fn updates_allowed(&mut self, trainer: &Trainer) -> u64 {
        let cfg = &trainer.cfg;
        let (u_start, env_start) = self.start;
        let budget = u_start
            + (trainer.env_steps.saturating_sub(env_start))
                .saturating_sub(cfg.learning_starts)
                .saturating_mul((cfg.max_update_ratio * 100.0).round() as u64)
                / (100 * cfg.num_envs as u64);
        SLICE_UPDATES.min(budget.saturating_sub(trainer.updates()))
    }

    fn sync_every(&self) -> u64 {
        // weights_every is at least 1 (LearnerConfig::validate)
        self.weights_every
    }

    fn after_updates(&mut self, trainer: &Trainer) -> Result<()> {
        let u = trainer.updates();
        if u.is_multiple_of(self.weights_every) && u != self.weights_version {
            self.publish(trainer)?;
        }
        Ok(())
    }

    fn wait(&mut self, trainer: &mut Trainer) -> Result<()> {
        match self.chunks_rx.recv_timeout(HEARTBEAT_PERIOD) {
            Ok(Some(sample)) => self.ingest(trainer, sample.payload()),
            Ok(None) => Ok(()),
            // a wait interrupted by SIGINT/SIGTERM is a stop, not a failure
            Err(_) if self.rt.stop_requested() => Ok(()),
            Err(e) => Err(e.into()),
        }
    }

    fn end_round(&mut self, trainer: &Trainer, ran: u64) -> Result<()> {
        self.jobs.serve()?;
        if self.last_progress.elapsed() >= Duration::from_secs(1) {
            let (t0, u0) = self.rate_from;
            let dt = t0.elapsed().as_secs_f64();
            if dt >= 2.0 {
                self.rate_from = (Instant::now(), trainer.updates());
                self.updates_per_sec = (trainer.updates() - u0) as f64 / dt;
            }
            write_progress(self.run_dir, &self.progress("running", trainer))?;
            self.last_progress = Instant::now();
        }
        self.rt.beat(if ran > 0 {
            ProcessState::Busy
        } else {
            ProcessState::Ready
        });
        Ok(())
    }

    fn stop_requested(&self) -> bool {
        self.rt.stop_requested()
    }
}

fn run(a: &Args) -> Result<Ended> {
    if !(0.0..=1.0).contains(&a.until_success) {
        return Err(input(format!(
            "--until-success {}: must be in [0, 1]",
            a.until_success
        )));
    }
    if a.run.is_some() {
        // A --learner-config given must be readable, also when resuming (where run.json's
        // settings are used): a missing file is a mistake, never replaced by the built-in
        // presets. Checked before anything starts.
        a.training.check_config_file().map_err(input)?;
    }
    let mut rt = Runtime::start(ProcessKind::Learner, &a.service)?;
    let Some(run_dir) = a.run.as_deref() else {
        return standby(&mut rt);
    };
    let mut trainer = open_trainer(a, run_dir)?;
    let endpoints = rt.endpoints();
    let chunks_rx = endpoints.transitions_receiver()?;
    let weights_tx = endpoints.weights_sender()?;
    let jobs = domain_jobs::DomainJobs::open(&endpoints)?;
    let mut source = Chunks {
        chunks_rx,
        weights_tx,
        assembler: EpisodeAssembler::new(trainer.cfg.buffer_size, 4096),
        steps: Vec::with_capacity(gdgr_msg::CHUNK_CAPACITY),
        run_dir,
        start: (trainer.updates(), trainer.env_steps),
        target_updates: a.updates,
        weights_every: trainer.cfg.weights_every,
        weights_version: 0,
        chunks: 0,
        updates_per_sec: 0.0,
        rate_from: (Instant::now(), trainer.updates()),
        last_progress: Instant::now() - Duration::from_secs(10),
        jobs,
        rt: &mut rt,
    };
    if trainer.updates() > 0 {
        source.publish(&trainer)?;
    }
    println!(
        "ready updates={} env_steps={}",
        trainer.updates(),
        trainer.env_steps
    );
    source.rt.beat_now(ProcessState::Ready);

    let schedule = Schedule {
        until_updates: (a.updates > 0).then_some(a.updates),
        until_success: (a.until_success > 0.0).then_some(a.until_success),
        evaluation: Evaluation::OnThread,
    };
    let finish = train(&mut trainer, &mut source, &schedule, &mut |_| {})?;

    // the loop wrote the final checkpoint
    source.rt.beat_now(ProcessState::Stopping);
    if trainer.updates() != source.weights_version && trainer.updates() > 0 {
        source.publish(&trainer)?;
    }
    let stopped = finish == Finish::Stopped;
    let state = if stopped { "stopped" } else { "done" };
    write_progress(run_dir, &source.progress(state, &trainer))?;
    println!(
        "done updates={} env_steps={} episodes={} chunks={} dropped={} stopped={}",
        trainer.updates(),
        trainer.env_steps,
        trainer.episodes,
        source.chunks,
        source.assembler.stats().dropped,
        stopped as u8
    );
    let has_target = schedule.until_updates.is_some() || schedule.until_success.is_some();
    Ok(if stopped && has_target {
        Ended::Stopped {
            updates: trainer.updates(),
            target_updates: a.updates,
        }
    } else {
        Ended::Done
    })
}
