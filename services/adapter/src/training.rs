//! New domains whose GC policy is being trained while the adapter keeps serving: the job
//! handed to the learner over `domain-train` (or, when no learner answers, to a thread of this
//! process, as `domain_learner_absent` says), its progress for the waiting tasks' replies and
//! for `domain-progress`, and its result stored through `gdgr_adapt::store_domain`.
//!
//! Every job lives in `<state>/domain-jobs/<domain hash>/` (`gdgr_adapt::domain`'s job
//! folder: `job.json`, `from/`, then `out/` and `result.json`), removed once stored. A new
//! adapter (after a crash) measures the domain again when its task is asked again, writes the
//! same job (same id) and asks the learner, which answers with the job it is running or its
//! result: the training is resumed, not repeated.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use gdgr_adapt::{DomainPlan, JobResult, Trained};
use gdgr_msg::{
    AdaptationReply, AgentName, Client, DomainProgressEntry, DomainReport, DomainTrainRequest,
    DomainTrainStatus, GrTask, IpcError, Pending, RefusalReason,
};
use gdgr_store::{DomainDecisionKind, DomainId};

/// How often a running job's state is asked for.
pub const ASK_EVERY: Duration = Duration::from_millis(500);
/// A learner that answered once and then went silent this long is reported (the supervisor
/// restarts it; the next answer restarts the job there).
const SILENT_WARN: Duration = Duration::from_secs(10);

/// The folder of a domain's training job.
pub fn job_dir(state: &Path, d: DomainId) -> PathBuf {
    state.join("domain-jobs").join(format!("{:016x}", d.0))
}

type Shared = Arc<Mutex<(u64, f32)>>;

enum Via {
    Learner {
        pending: Option<(Pending<DomainTrainRequest, DomainTrainStatus>, Instant)>,
        request: Box<DomainTrainRequest>,
        first_ask: Instant,
        last_answer: Option<Instant>,
        next_ask: Instant,
        warned_silent: bool,
    },
    Here {
        handle: Option<JoinHandle<Result<JobResult, String>>>,
        progress: Shared,
    },
}

/// One domain being trained.
pub struct Training {
    plan: Box<DomainPlan>,
    dir: PathBuf,
    job_id: u64,
    budget: u64,
    transfer: bool,
    map: String,
    started: Instant,
    updates: u64,
    success: f32,
    via: Via,
}

/// What a poll of the trainings produced.
pub enum Event {
    /// A domain's training finished: store it (its plan, the trained policy, the job folder to
    /// remove after).
    Done(Box<DomainPlan>, Box<Trained>, PathBuf),
    /// A domain's training failed or cannot run: its tasks are refused with this reason.
    Failed(DomainId, String),
}

/// The trainings of one adapter.
pub struct Trainings {
    pub jobs: HashMap<DomainId, Training>,
    /// Domains refused until the adapter restarts (a failed training, or no learner with
    /// `domain_learner_absent = "refuse"`), with the reason.
    pub refused: HashMap<DomainId, String>,
    /// Task ids that got a pending reply (their final reply says decided now).
    pub waited: std::collections::HashSet<u64>,
    /// Where each domain trained by this adapter was trained (a report's `trainer` code).
    pub trained_by: HashMap<DomainId, u8>,
    in_learner: bool,
    fallback_here: bool,
    wait: Duration,
}

fn spawn_here(dir: &Path) -> Via {
    let progress: Shared = Arc::new(Mutex::new((0, 0.0)));
    let (p, dir) = (progress.clone(), dir.to_path_buf());
    let handle = std::thread::Builder::new()
        .name("domain-train".into())
        .spawn(move || {
            gdgr_adapt::run_domain_job(&dir, &mut |pr| {
                *p.lock().unwrap_or_else(|e| e.into_inner()) = (pr.updates, pr.train_success_rate);
            })
            .map_err(|e| format!("{e:#}"))
        })
        .ok();
    Via::Here { handle, progress }
}

impl Trainings {
    pub fn new(cfg: &gdgr_adapt::AdaptConfig) -> Self {
        Self {
            jobs: HashMap::new(),
            refused: HashMap::new(),
            waited: Default::default(),
            trained_by: HashMap::new(),
            in_learner: cfg.domain_trainer == "learner",
            fallback_here: cfg.domain_learner_absent == "adapter",
            wait: Duration::from_secs_f32(cfg.domain_learner_wait_s),
        }
    }

    /// Starts training a plan's job: written to its folder, then asked of the learner (or run
    /// on a thread here when `domain_trainer = "adapter"` or the folder's path does not fit a
    /// request).
    pub fn start(&mut self, state: &Path, plan: Box<DomainPlan>) -> anyhow::Result<()> {
        let id = plan.id();
        let job = plan.job().expect("a plan to train has a job");
        let dir = job_dir(state, id);
        let job_id = plan.write_job(&dir)?;
        let now = Instant::now();
        let via = match DomainTrainRequest::new(
            id.0,
            job_id,
            job.updates,
            job.transfer,
            &dir.display().to_string(),
        ) {
            Ok(request) if self.in_learner => Via::Learner {
                pending: None,
                request: Box::new(request),
                first_ask: now,
                last_answer: None,
                next_ask: now,
                warned_silent: false,
            },
            Ok(_) => spawn_here(&dir),
            Err(e) => {
                tracing::warn!(domain = %id, dir = %dir.display(), error = %e, "the job folder cannot be named in a request: training in the adapter process");
                spawn_here(&dir)
            }
        };
        tracing::info!(domain = %id, map = plan.maze().name(), decision = %plan.kind, best = plan.best_success(), updates = job.updates, learner = matches!(via, Via::Learner { .. }), "a new domain needs training: started");
        self.jobs.insert(
            id,
            Training {
                map: plan.maze().name().to_string(),
                plan,
                dir,
                job_id,
                budget: job.updates,
                transfer: job.transfer,
                started: now,
                updates: 0,
                success: 0.0,
                via,
            },
        );
        Ok(())
    }

    /// Asks the learner about every job (due), looks at the threads; what finished or failed.
    pub fn poll(
        &mut self,
        client: Option<&Client<DomainTrainRequest, DomainTrainStatus>>,
    ) -> Vec<Event> {
        let mut events = Vec::new();
        let mut finished = Vec::new();
        let now = Instant::now();
        for (&id, t) in self.jobs.iter_mut() {
            let mut outcome: Option<Result<(), String>> = None;
            let mut absent = false;
            match &mut t.via {
                Via::Learner {
                    pending,
                    request,
                    first_ask,
                    last_answer,
                    next_ask,
                    warned_silent,
                } => {
                    // no client port (it could not be opened): no learner to ask
                    let Some(client) = client else {
                        finished.push((id, None, true));
                        continue;
                    };
                    if let Some((p, _)) = pending {
                        match client.try_response(p) {
                            Ok(Some(s)) => {
                                *pending = None;
                                *last_answer = Some(now);
                                *warned_silent = false;
                                match s.state {
                                    DomainTrainStatus::RUNNING => {
                                        (t.updates, t.success) = (s.updates, s.success_rate);
                                    }
                                    DomainTrainStatus::BUSY => {
                                        tracing::debug!(domain = %id, reason = s.reason(), "the learner is busy: asking again");
                                    }
                                    DomainTrainStatus::DONE => {
                                        (t.updates, t.success) = (s.updates, s.success_rate);
                                        outcome = Some(Ok(()));
                                    }
                                    _ => {
                                        outcome = Some(Err(format!(
                                            "the learner {} the training: {}",
                                            s.state_name(),
                                            s.reason()
                                        )));
                                    }
                                }
                            }
                            Ok(None) => {}
                            Err(IpcError::NoResponse { .. }) => *pending = None,
                            Err(e) => {
                                tracing::warn!(domain = %id, error = %e, "asking the learner failed");
                                *pending = None;
                            }
                        }
                    }
                    if outcome.is_none() && pending.is_none() && now >= *next_ask {
                        match client.send(request) {
                            Ok(p) => *pending = Some((p, now)),
                            Err(e) => {
                                tracing::debug!(domain = %id, error = %e, "training request not sent")
                            }
                        }
                        *next_ask = now + ASK_EVERY;
                    }
                    match last_answer {
                        None if first_ask.elapsed() >= self.wait => absent = true,
                        Some(t0) if t0.elapsed() >= SILENT_WARN && !*warned_silent => {
                            tracing::warn!(domain = %id, silent_s = t0.elapsed().as_secs(), "the learner training this domain stopped answering; asking on (a restarted learner starts the job again)");
                            *warned_silent = true;
                        }
                        _ => {}
                    }
                }
                Via::Here { handle, progress } => {
                    (t.updates, t.success) = *progress.lock().unwrap_or_else(|e| e.into_inner());
                    match handle {
                        None => outcome = Some(Err("the training thread could not start".into())),
                        Some(h) if h.is_finished() => {
                            let r = handle.take().expect("checked").join();
                            outcome = Some(match r {
                                Ok(Ok(_)) => Ok(()),
                                Ok(Err(e)) => Err(e),
                                Err(_) => Err("the training thread panicked".into()),
                            });
                        }
                        Some(_) => {}
                    }
                }
            }
            if absent {
                finished.push((id, None, true));
            } else if let Some(o) = outcome {
                finished.push((id, Some(o), false));
            }
        }
        for (id, outcome, absent) in finished {
            if absent {
                let t = self.jobs.get_mut(&id).expect("listed");
                if self.fallback_here {
                    tracing::warn!(domain = %id, map = t.map, wait_s = self.wait.as_secs_f32(), "no learner answered the training request: training the domain in the adapter process instead (domain_learner_absent = \"adapter\")");
                    t.via = spawn_here(&t.dir);
                } else {
                    let why = format!(
                        "no learner answered the training request of domain {id} within {:.1} s \
                         and domain_learner_absent = \"refuse\": start gdgr-learner (the \
                         deployment runs it on standby) or set domain_learner_absent = \"adapter\"",
                        self.wait.as_secs_f32()
                    );
                    let t = self.jobs.remove(&id).expect("listed");
                    let _ = std::fs::remove_dir_all(&t.dir);
                    events.push(Event::Failed(id, why));
                }
                continue;
            }
            let t = self.jobs.remove(&id).expect("listed");
            self.trained_by.insert(id, t.trainer());
            match outcome.expect("not absent") {
                Ok(()) => match gdgr_adapt::load_job_result(&t.dir, t.job_id) {
                    Ok(trained) => events.push(Event::Done(t.plan, Box::new(trained), t.dir)),
                    Err(e) => events.push(Event::Failed(
                        id,
                        format!("reading the trained policy of domain {id}: {e:#}"),
                    )),
                },
                Err(why) => {
                    let _ = std::fs::remove_dir_all(&t.dir);
                    events.push(Event::Failed(id, why));
                }
            }
        }
        for e in &events {
            if let Event::Failed(id, why) = e {
                tracing::error!(domain = %id, reason = why, "a new domain's training failed: its tasks are refused until the adapter restarts");
                self.refused.insert(*id, why.clone());
            }
        }
        events
    }

    /// The pending reply of a task whose domain trains (`None`: it does not).
    pub fn pending_reply(&mut self, task: &GrTask) -> anyhow::Result<Option<AdaptationReply>> {
        let Some(t) = self.jobs.get(&DomainId(task.domain_hash)) else {
            return Ok(None);
        };
        self.waited.insert(task.task_id);
        let r = crate::refusal(task, RefusalReason::Internal)?;
        let report = DomainReport {
            elapsed_micros: t.started.elapsed().as_micros() as u64,
            train_updates: t.updates,
            budget_updates: t.budget,
            success_rate: t.success.clamp(0.0, 1.0),
            best_zero_shot: t.plan.best_success().clamp(0.0, 1.0),
            eval_episodes: 0,
            decision: if t.transfer {
                DomainReport::TRANSFER
            } else {
                DomainReport::FROM_SCRATCH
            },
            cache_hit: 0,
            pending: 1,
            trainer: t.trainer(),
        };
        Ok(Some(r.with_domain(report)?))
    }

    /// `domain-progress` entries of the trainings.
    pub fn entries(&self) -> Vec<DomainProgressEntry> {
        self.jobs
            .iter()
            .map(|(id, t)| DomainProgressEntry {
                domain_hash: id.0,
                updates: t.updates,
                budget_updates: t.budget,
                elapsed_micros: t.started.elapsed().as_micros() as u64,
                success_rate: t.success.clamp(0.0, 1.0),
                stage: if t.plan.kind == DomainDecisionKind::Transfer {
                    DomainProgressEntry::TRANSFER
                } else {
                    DomainProgressEntry::FROM_SCRATCH
                },
                trainer: t.trainer(),
                reserved: [0; 2],
                map_name: wire_name(&t.map),
            })
            .collect()
    }
}

impl Training {
    fn trainer(&self) -> u8 {
        match self.via {
            Via::Learner { .. } => DomainReport::TRAINER_LEARNER,
            Via::Here { .. } => DomainReport::TRAINER_ADAPTER,
        }
    }
}

/// A map name as a wire name (characters other than letters, digits, '-', '_' and '.' become
/// '_'; empty or unfit: none).
pub fn wire_name(name: &str) -> AgentName {
    AgentName::new(&AgentName::sanitize(name)).unwrap_or_default()
}
