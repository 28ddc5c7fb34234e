//! The training loop, once: every schedule decision of a training run is made here.
//!
//! [`train`] reads top to bottom like CleanRL's `sac_continuous_action.py`; each round:
//! 1. **collect and store**: the [`Experience`] source adds transitions to the trainer's HER
//!    replay buffer (inline: one vector step of the trainer's own worlds; the learner service:
//!    the transition chunks simulator processes sent);
//! 2. **sample with HER and update**: once the buffer is ready, as many SAC updates as the
//!    source allows now (inline: `gradient_steps` every `train_freq` vector steps; the service:
//!    its update budget), each on a fresh HER-relabelled batch;
//! 3. **evaluate** every `eval_every` updates (in the loop, or on a thread for a service that
//!    must keep beating), appending to the curve;
//! 4. **checkpoint** every `checkpoint_every` updates when the trainer has a run folder.
//!
//! The updates of a round are cut at every boundary of `eval_every`, `checkpoint_every` and the
//! source's [`Experience::sync_every`], so each of them falls exactly on its update count.
//! The loop stops at the update target, at the first evaluation reaching `until_success`, or when
//! the source reports a stop; then it writes a final checkpoint (with a run folder).

use std::thread::JoinHandle;
use std::time::Instant;

use crate::error::{LearnError, Result};
use crate::eval::{EvalReport, evaluate};
use crate::sac::UpdateStats;
use crate::trainer::Trainer;

/// Why the observer is called.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// Periodic progress (every 100 updates).
    Tick,
    /// An evaluation finished (`Progress::eval` is the new one).
    Evaluated,
    /// A checkpoint was written.
    Checkpointed,
}

/// What the observer of [`train`] sees.
#[derive(Debug, Clone)]
pub struct Progress {
    pub event: Event,
    pub updates: u64,
    /// The update count this run stops at (0: no limit).
    pub target_updates: u64,
    pub env_steps: u64,
    pub episodes: u64,
    /// Training wall time, seconds, summed over resumes.
    pub wall_secs: f64,
    /// Updates per second during this call (collection and evaluation included).
    pub updates_per_sec: f64,
    /// Success rate of the last 100 finished training episodes.
    pub train_success_rate: f32,
    /// Losses of the latest update with statistics.
    pub stats: UpdateStats,
    /// The latest evaluation.
    pub eval: Option<EvalReport>,
}

/// Where the experience of a training run comes from, and what its driver does between rounds.
pub trait Experience {
    /// Errors of the source; the loop's own errors convert into it.
    type Error: From<LearnError>;

    /// Step 1: adds experience to the trainer's replay buffer (without blocking for long).
    /// Returns whether any arrived.
    fn collect(&mut self, trainer: &mut Trainer) -> std::result::Result<bool, Self::Error>;

    /// Step 2: how many SAC updates the experience collected so far allows now (asked only
    /// once the buffer is ready).
    fn updates_allowed(&mut self, trainer: &Trainer) -> u64;

    /// Updates between two points where the source must see the trainer (0: none), e.g. the
    /// learner service's weight publication; [`Experience::after_updates`] runs at each.
    fn sync_every(&self) -> u64 {
        0
    }

    /// After every run of updates (they end on each boundary of [`Experience::sync_every`]).
    fn after_updates(&mut self, _trainer: &Trainer) -> std::result::Result<(), Self::Error> {
        Ok(())
    }

    /// Nothing arrived and no update ran this round: wait (bounded) for experience.
    fn wait(&mut self, _trainer: &mut Trainer) -> std::result::Result<(), Self::Error> {
        Ok(())
    }

    /// The end of every round, after `ran` updates (heartbeats, progress files).
    fn end_round(&mut self, _trainer: &Trainer, _ran: u64) -> std::result::Result<(), Self::Error> {
        Ok(())
    }

    /// A stop requested from outside (a signal): the loop ends at the top of the next round.
    fn stop_requested(&self) -> bool {
        false
    }
}

/// Experience from the trainer's own `num_envs` worlds: one vector step per round, uniform
/// random actions until `learning_starts` env steps, then the stochastic policy; SAC's
/// `gradient_steps` updates every `train_freq` vector steps.
#[derive(Debug, Default, Clone, Copy)]
pub struct InlineEnvs;

impl Experience for InlineEnvs {
    type Error = LearnError;

    fn collect(&mut self, trainer: &mut Trainer) -> Result<bool> {
        trainer.collect_step()?;
        Ok(true)
    }

    fn updates_allowed(&mut self, trainer: &Trainer) -> u64 {
        if trainer
            .vec_steps()
            .is_multiple_of(u64::from(trainer.cfg.train_freq))
        {
            u64::from(trainer.cfg.gradient_steps)
        } else {
            0
        }
    }
}

/// Where the evaluations every `eval_every` updates run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Evaluation {
    /// In the loop: training waits for it.
    InLoop,
    /// On a thread, with a copy of the policy at the boundary (skipped while the previous one
    /// still runs); recorded when it finishes, and the loop waits for it before it ends.
    OnThread,
}

/// When a training run stops, and where it evaluates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    /// Total gradient updates to reach (None: until the source stops).
    pub until_updates: Option<u64>,
    /// Stop at the first evaluation with at least this success rate (None: never).
    pub until_success: Option<f32>,
    pub evaluation: Evaluation,
}

impl Schedule {
    /// Evaluating in the loop.
    pub fn inline(until_updates: Option<u64>, until_success: Option<f32>) -> Self {
        Self {
            until_updates,
            until_success,
            evaluation: Evaluation::InLoop,
        }
    }
}

/// Why [`train`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Finish {
    /// The update target was reached.
    Updates,
    /// An evaluation reached `until_success`.
    Success,
    /// The source reported a stop.
    Stopped,
}

/// An evaluation running on a thread, of the policy at `updates` and `env_steps`.
struct PendingEval {
    updates: u64,
    env_steps: u64,
    handle: JoinHandle<Result<EvalReport>>,
}

/// Wall time of this call, added to the trainer's (summed over resumes).
struct Clock {
    t0: Instant,
    wall0: f64,
    u0: u64,
    target: u64,
}

impl Clock {
    fn start(trainer: &Trainer, schedule: &Schedule) -> Self {
        Self {
            t0: Instant::now(),
            wall0: trainer.wall_secs,
            u0: trainer.updates(),
            target: schedule.until_updates.unwrap_or(0),
        }
    }

    fn sync(&self, trainer: &mut Trainer) {
        trainer.wall_secs = self.wall0 + self.t0.elapsed().as_secs_f64();
    }

    fn progress(&self, event: Event, trainer: &Trainer) -> Progress {
        let dt = self.t0.elapsed().as_secs_f64();
        let updates = trainer.updates();
        Progress {
            event,
            updates,
            target_updates: self.target,
            env_steps: trainer.env_steps,
            episodes: trainer.episodes,
            wall_secs: self.wall0 + dt,
            updates_per_sec: if dt > 0.0 {
                (updates - self.u0) as f64 / dt
            } else {
                0.0
            },
            train_success_rate: trainer.train_success_rate(),
            stats: trainer.last_stats(),
            eval: trainer.latest_eval(),
        }
    }
}

/// Updates from `u` to the next multiple of each nonzero period in `every`.
fn to_next_boundary(u: u64, every: [u64; 3]) -> u64 {
    every
        .into_iter()
        .filter(|&e| e > 0)
        .map(|e| e - u % e)
        .min()
        .unwrap_or(u64::MAX)
}

/// Trains `trainer` on the experience of `source` until `schedule` says stop (see the module
/// documentation for the order of a round), calling `observer` every 100 updates and at every
/// evaluation and checkpoint.
pub fn train<S: Experience>(
    trainer: &mut Trainer,
    source: &mut S,
    schedule: &Schedule,
    observer: &mut dyn FnMut(&Progress),
) -> std::result::Result<Finish, S::Error> {
    let (eval_every, checkpoint_every) = (trainer.cfg.eval_every, trainer.cfg.checkpoint_every);
    let clock = Clock::start(trainer, schedule);
    let reaches = |r: &EvalReport| schedule.until_success.is_some_and(|s| r.success_rate >= s);
    let mut pending: Option<PendingEval> = None;
    let mut reached = false;

    let finish = loop {
        if source.stop_requested() {
            break Finish::Stopped;
        }
        let left = schedule
            .until_updates
            .map_or(u64::MAX, |t| t.saturating_sub(trainer.updates()));
        if (left == 0 || reached) && pending.is_none() {
            break if reached {
                Finish::Success
            } else {
                Finish::Updates
            };
        }

        // 1. collect experience and store it in the replay buffer
        let got = source.collect(trainer)?;

        // 2. sample HER-relabelled batches and update, as far as the experience allows
        let mut allowed = if reached || !trainer.ready() {
            0
        } else {
            source.updates_allowed(trainer).min(left)
        };
        let mut ran = 0;
        while allowed > 0 {
            let every = [eval_every, checkpoint_every, source.sync_every()];
            let n = allowed.min(to_next_boundary(trainer.updates(), every));
            for _ in 0..n {
                let tick = (trainer.updates() + 1).is_multiple_of(100);
                trainer.update(tick);
                if tick {
                    observer(&clock.progress(Event::Tick, trainer));
                }
            }
            (allowed, ran) = (allowed - n, ran + n);
            let u = trainer.updates();

            // 3. evaluate every eval_every updates
            if eval_every > 0 && u.is_multiple_of(eval_every) {
                match schedule.evaluation {
                    Evaluation::InLoop => {
                        clock.sync(trainer);
                        let r = trainer.evaluate()?;
                        trainer.record_eval(u, trainer.env_steps, r)?;
                        tracing::info!(updates = u, success = r.success_rate, "evaluated");
                        observer(&clock.progress(Event::Evaluated, trainer));
                        reached |= reaches(&r);
                    }
                    Evaluation::OnThread => {
                        reached |= finish_eval(&mut pending, trainer, &clock, observer)?
                            .is_some_and(|r| reaches(&r));
                        if pending.is_none() {
                            let policy = trainer.policy();
                            let (maze, env) = (trainer.maze.clone(), trainer.env_cfg.clone());
                            let (episodes, seed) =
                                (trainer.cfg.eval_episodes, trainer.cfg.eval_seed);
                            pending = Some(PendingEval {
                                updates: u,
                                env_steps: trainer.env_steps,
                                handle: std::thread::spawn(move || {
                                    evaluate(&policy, &maze, &env, episodes, seed)
                                }),
                            });
                        }
                    }
                }
            }

            // 4. checkpoint every checkpoint_every updates
            if checkpoint_every > 0
                && u.is_multiple_of(checkpoint_every)
                && trainer.run_dir().is_some()
            {
                clock.sync(trainer);
                trainer.checkpoint()?;
                tracing::info!(updates = u, "checkpoint written");
                observer(&clock.progress(Event::Checkpointed, trainer));
            }
            source.after_updates(trainer)?;
            if reached {
                break;
            }
        }

        // an evaluation on a thread that has finished
        reached |=
            finish_eval(&mut pending, trainer, &clock, observer)?.is_some_and(|r| reaches(&r));
        if ran == 0 && !got {
            source.wait(trainer)?;
        }
        clock.sync(trainer);
        source.end_round(trainer, ran)?;
    };

    clock.sync(trainer);
    if trainer.run_dir().is_some() {
        trainer.checkpoint()?;
    }
    Ok(finish)
}

/// Records the evaluation in `pending` if its thread has finished; returns it.
fn finish_eval(
    pending: &mut Option<PendingEval>,
    trainer: &mut Trainer,
    clock: &Clock,
    observer: &mut dyn FnMut(&Progress),
) -> Result<Option<EvalReport>> {
    let Some(p) = pending.take_if(|p| p.handle.is_finished()) else {
        return Ok(None);
    };
    let r = p
        .handle
        .join()
        .map_err(|_| LearnError::Sim("the evaluation thread panicked".into()))??;
    clock.sync(trainer);
    trainer.record_eval(p.updates, p.env_steps, r)?;
    tracing::info!(updates = p.updates, success = r.success_rate, "evaluated");
    observer(&clock.progress(Event::Evaluated, trainer));
    Ok(Some(r))
}
