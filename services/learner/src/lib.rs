//! `gdgr-learner`: the GC-RL learner service (InitInformationStatePhase across processes).
//!
//! One loop, never blocking longer than the heartbeat period:
//! 1. drain `transitions`: every valid chunk's steps go through the episode assembler (keyed by
//!    worker and episode id) and complete episodes into the HER replay buffer;
//! 2. if the buffer is ready and the update budget allows it, run a slice of SAC updates
//!    (the budget: at most `max_update_ratio` updates per `num_envs` transitions received since
//!    `learning_starts`, so a learner whose simulators died waits instead of overfitting);
//! 3. every `weights_every` updates publish the actor on `weights` (version = update count);
//! 4. every `eval_every` updates evaluate a copy of the policy on a thread (`curve.csv`,
//!    `curve.svg`); every `checkpoint_every` updates checkpoint into the run folder;
//! 5. write `progress.json` (for `gdgr train`'s progress bar) about once a second, beat.
//!
//! The run folder is resumed from its newest checkpoint if it has one. Stops at `--updates`
//! (or an evaluation reaching `--until-success`) or on SIGINT/SIGTERM, after a final checkpoint.
//! Simulators may come and go: chunks simply stop or start arriving.
//!
//! Stdout (for tests and the CLI): `ready updates=U env_steps=E` once the ports are open,
//! `done updates=U env_steps=E episodes=N` at the end.

#![forbid(unsafe_code)]

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use gdgr_learn::distributed::{EpisodeAssembler, RolloutStep, TrainingArgs};
use gdgr_learn::trainer::list_checkpoints;
use gdgr_learn::{EvalReport, Trainer, evaluate};
use gdgr_msg::{ProcessKind, ProcessState, TransitionChunk};
use gdgr_service::exit::{input, report_as};
use gdgr_service::{HEARTBEAT_PERIOD, Runtime, ServiceArgs, logging};
use serde::Serialize;

/// The GC-RL learner: transition chunks in, SAC+HER updates, policy weights out.
///
/// Consumes `gdgr/<prefix>/transitions`, publishes `gdgr/<prefix>/weights` every
/// `weights_every` updates (config/learner.toml), checkpoints and evaluates into the run folder
/// and resumes from it. Exit codes: 0 done or stopped by a signal, 1 failure, 2 bad input.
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
    eval_updates: Option<u64>,
}

/// What the service loop counts beside the trainer.
#[derive(Debug, Default)]
struct Tally {
    /// Version (update count) of the weights last published.
    weights_version: u64,
    /// Transition chunks received.
    chunks: u64,
    /// Updates of the evaluation the curve ends with.
    eval_updates: Option<u64>,
    updates_per_sec: f64,
}

impl ProgressFile {
    /// The progress of `trainer` and the loop's `tally` in `state`.
    fn of(
        state: &'static str,
        trainer: &Trainer,
        target_updates: u64,
        tally: &Tally,
        transitions_dropped: u64,
    ) -> Self {
        Self {
            pid: std::process::id(),
            state,
            updates: trainer.updates(),
            target_updates,
            env_steps: trainer.env_steps,
            episodes: trainer.episodes,
            updates_per_sec: tally.updates_per_sec,
            train_success_rate: trainer.train_success_rate(),
            wall_secs: trainer.wall_secs(),
            weights_version: tally.weights_version,
            chunks: tally.chunks,
            transitions_dropped,
            eval: trainer.latest_eval(),
            eval_updates: tally.eval_updates,
        }
    }
}

struct PendingEval {
    updates: u64,
    env_steps: u64,
    handle: JoinHandle<gdgr_learn::Result<EvalReport>>,
}

/// The binary's entry point (also run by the multi-process tests' helper binaries).
pub fn main() -> ExitCode {
    let args = Args::parse();
    if let Err(e) = logging::init(&args.service.log) {
        eprintln!("gdgr-learner: {e:#}");
        return ExitCode::from(gdgr_service::exit::INPUT);
    }
    report_as("gdgr-learner", run(&args))
}

fn open_trainer(a: &Args, run: &std::path::Path) -> Result<Trainer> {
    let has_checkpoint = list_checkpoints(&run.join("checkpoints")).is_ok_and(|c| !c.is_empty());
    if has_checkpoint {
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

/// The run folder's `curve.svg` from the trainer's learning curve.
fn write_curve_svg(dir: &Path, trainer: &Trainer) -> Result<()> {
    let curve = trainer.curve().iter();
    gdgr_plot::learning_curve_svg(
        &dir.join("curve.svg"),
        curve.map(|c| (c.updates, c.success_rate)),
    )?;
    Ok(())
}

fn write_progress(dir: &Path, p: &ProgressFile) -> Result<()> {
    let path = dir.join("progress.json");
    let tmp = dir.join("progress.json.tmp");
    let text = serde_json::to_string_pretty(p)?;
    std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Updates per loop slice: small enough to keep the heartbeat and the transitions drained.
const SLICE_UPDATES: u64 = 25;

/// No run folder: nothing to train. Beat until SIGINT/SIGTERM.
fn standby(rt: &mut Runtime) -> Result<()> {
    tracing::info!("standby: no --run folder, nothing to train; waiting for a stop");
    println!("standby");
    rt.beat_now(ProcessState::Ready);
    while !rt.stop_requested() {
        std::thread::sleep(gdgr_service::HEARTBEAT_PERIOD / 2);
        rt.beat(ProcessState::Ready);
    }
    rt.beat_now(ProcessState::Stopping);
    Ok(())
}

fn run(a: &Args) -> Result<()> {
    if !(0.0..=1.0).contains(&a.until_success) {
        return Err(input(format!(
            "--until-success {}: must be in [0, 1]",
            a.until_success
        )));
    }
    let mut rt = Runtime::start(ProcessKind::Learner, &a.service)?;
    let Some(run_dir) = a.run.as_deref() else {
        return standby(&mut rt);
    };
    let mut trainer = open_trainer(a, run_dir)?;
    let cfg = trainer.cfg.clone();
    let endpoints = rt.endpoints();
    let chunks_rx = endpoints.transitions_receiver()?;
    let weights_tx = endpoints.weights_sender()?;

    let mut assembler = EpisodeAssembler::new(cfg.buffer_size, 4096);
    let mut steps = Vec::with_capacity(gdgr_msg::CHUNK_CAPACITY);
    let u_start = trainer.updates();
    let env_start = trainer.env_steps;
    let mut tally = Tally {
        eval_updates: trainer.curve().last().map(|c| c.updates),
        ..Tally::default()
    };
    let mut pending_eval: Option<PendingEval> = None;
    let mut last_progress = Instant::now() - Duration::from_secs(10);
    let mut rate = (Instant::now(), trainer.updates());
    let mut reached = false;

    let publish = |trainer: &Trainer, published: &mut u64| -> Result<()> {
        let w = trainer.policy().actor_weights();
        weights_tx
            .publish(trainer.updates(), w.layout_id, &w.values)
            .context("publishing weights")?;
        *published = trainer.updates();
        tracing::debug!(version = trainer.updates(), "weights published");
        Ok(())
    };
    if trainer.updates() > 0 {
        publish(&trainer, &mut tally.weights_version)?;
    }
    println!(
        "ready updates={} env_steps={}",
        trainer.updates(),
        trainer.env_steps
    );
    rt.beat_now(ProcessState::Ready);

    let mut stopped = false;
    loop {
        if rt.stop_requested() {
            stopped = true;
            break;
        }
        let done_updates = a.updates > 0 && trainer.updates() >= a.updates;
        if (done_updates || reached) && pending_eval.is_none() {
            break;
        }
        let t_loop = Instant::now();
        // 1. experience
        let mut got = false;
        while let Some(sample) = chunks_rx.try_recv()? {
            ingest(&mut trainer, &mut assembler, sample.payload(), &mut steps)?;
            tally.chunks += 1;
            got = true;
        }
        // 2. updates within budget
        let budget = u_start
            + (trainer.env_steps.saturating_sub(env_start))
                .saturating_sub(cfg.learning_starts)
                .saturating_mul((cfg.max_update_ratio * 100.0).round() as u64)
                / (100 * cfg.num_envs as u64);
        let mut n = SLICE_UPDATES.min(budget.saturating_sub(trainer.updates()));
        if a.updates > 0 {
            n = n.min(a.updates.saturating_sub(trainer.updates()));
        }
        if reached {
            n = 0;
        }
        // stop exactly on the publication, evaluation and checkpoint boundaries
        let u = trainer.updates();
        for every in [cfg.weights_every, cfg.eval_every, cfg.checkpoint_every] {
            if every > 0 {
                n = n.min(every - u % every);
            }
        }
        let ran = if n > 0 {
            trainer.train_updates(n, &mut |_| {})?
        } else {
            0
        };
        if ran == 0 && !got {
            // idle: wait for experience (bounded by the heartbeat period)
            let t = Instant::now();
            let received = match chunks_rx.recv_timeout(HEARTBEAT_PERIOD) {
                Ok(r) => r,
                // a wait interrupted by SIGINT/SIGTERM is a stop, not a failure
                Err(_) if rt.stop_requested() => {
                    stopped = true;
                    break;
                }
                Err(e) => return Err(e.into()),
            };
            if let Some(sample) = received {
                ingest(&mut trainer, &mut assembler, sample.payload(), &mut steps)?;
                tally.chunks += 1;
            }
            trainer.add_wall_secs(t.elapsed().as_secs_f64());
        } else if ran == 0 {
            trainer.add_wall_secs(t_loop.elapsed().as_secs_f64());
        }
        let u = trainer.updates();
        // 3. weights
        if ran > 0 && u % cfg.weights_every == 0 && u != tally.weights_version {
            publish(&trainer, &mut tally.weights_version)?;
        }
        // 4. evaluation (on a thread) and checkpoints
        if let Some(p) = pending_eval.take() {
            if p.handle.is_finished() {
                let r = p
                    .handle
                    .join()
                    .map_err(|_| anyhow::anyhow!("the evaluation thread panicked"))?
                    .context("evaluating")?;
                trainer.record_eval_report(p.updates, p.env_steps, r)?;
                write_curve_svg(run_dir, &trainer)?;
                tally.eval_updates = Some(p.updates);
                tracing::info!(updates = p.updates, success = r.success_rate, "evaluated");
                if a.until_success > 0.0 && r.success_rate >= a.until_success {
                    reached = true;
                }
            } else {
                pending_eval = Some(p);
            }
        }
        if ran > 0 && cfg.eval_every > 0 && u % cfg.eval_every == 0 && pending_eval.is_none() {
            let policy = trainer.policy();
            let (maze, env) = (trainer.maze.clone(), trainer.env_cfg.clone());
            let (episodes, seed) = (cfg.eval_episodes, cfg.eval_seed);
            pending_eval = Some(PendingEval {
                updates: u,
                env_steps: trainer.env_steps,
                handle: std::thread::spawn(move || evaluate(&policy, &maze, &env, episodes, seed)),
            });
        }
        if ran > 0 && cfg.checkpoint_every > 0 && u % cfg.checkpoint_every == 0 {
            trainer.checkpoint().context("checkpointing")?;
            tracing::info!(updates = u, "checkpoint written");
        }
        // 5. progress
        if last_progress.elapsed() >= Duration::from_secs(1) {
            let (t0, u0) = rate;
            let dt = t0.elapsed().as_secs_f64();
            if dt >= 2.0 {
                rate = (Instant::now(), u);
                tally.updates_per_sec = (u - u0) as f64 / dt;
            }
            let s = assembler.stats();
            let p = ProgressFile::of("running", &trainer, a.updates, &tally, s.dropped);
            write_progress(run_dir, &p)?;
            last_progress = Instant::now();
        }
        rt.beat(if ran > 0 {
            ProcessState::Busy
        } else {
            ProcessState::Ready
        });
    }

    rt.beat_now(ProcessState::Stopping);
    trainer.checkpoint().context("final checkpoint")?;
    write_curve_svg(run_dir, &trainer)?;
    if trainer.updates() != tally.weights_version && trainer.updates() > 0 {
        publish(&trainer, &mut tally.weights_version)?;
    }
    let s = assembler.stats();
    let state = if stopped { "stopped" } else { "done" };
    let p = ProgressFile::of(state, &trainer, a.updates, &tally, s.dropped);
    write_progress(run_dir, &p)?;
    println!(
        "done updates={} env_steps={} episodes={} chunks={} dropped={} stopped={}",
        trainer.updates(),
        trainer.env_steps,
        trainer.episodes,
        tally.chunks,
        s.dropped,
        stopped as u8
    );
    Ok(())
}

fn ingest(
    trainer: &mut Trainer,
    assembler: &mut EpisodeAssembler,
    chunk: &TransitionChunk,
    steps: &mut Vec<RolloutStep>,
) -> Result<()> {
    steps.clear();
    steps.extend(chunk.as_slice().iter().map(experience));
    for ep in assembler.add_chunk(chunk.worker_id, steps) {
        trainer
            .ingest_episode(&ep.transitions, ep.success)
            .context("storing an episode")?;
    }
    Ok(())
}
