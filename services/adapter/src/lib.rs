//! `gdgr-adapter`: the goal-adaptation worker and the **sole owner of the information-state
//! store** (sled allows one process per database). Every other process reaches the store through
//! it: `adapt` (GrTask -> AdaptationReply) and `outcome` (TaskOutcome -> OutcomeAck), and reads
//! the policies it needs from the folders exported at `gdgr_store::export_dir`.
//!
//! * Start: opens the store (`--state DIR`, `GDGR_STATE`, `./gdgr-state`), imports the GC policy
//!   (`--policy DIR`, default `policies/four_rooms`) on first use, exports it as policy 0 and
//!   every stored goal policy of its GC version, publishes a StoreSummary, beats Ready.
//! * `adapt`: DomainAdaptationPhase for the task's domain ([`Domains::resolve_with`]: a domain it
//!   serves or the store holds a policy for; a new one from the map the task carries, measured
//!   zero-shot by `gdgr_adapt::measure_domain`; a domain it cannot know is refused, every goal
//!   `UnknownDomain`), then GoalsAdaptationPhase (`gdgr_adapt::Adapter::goals_adaptation`), both
//!   on a worker thread while the main thread keeps beating; exports fine-tuned policies,
//!   records the task as pending (durable) and replies. A repeated request for an adapted task
//!   gets the recorded decisions again. A new domain whose measurement asks for training
//!   ([`training`]) is handed to the learner over `domain-train` (or trained on a thread here
//!   when no learner answers, as `domain_learner_absent` says); its tasks are answered
//!   *pending* (`DomainReport::pending`, with the training's updates of its budget) and asked
//!   again by the client, while every other domain's tasks are served as usual; once the
//!   policy is ready it is measured and stored (`gdgr_adapt::store_domain`) and the next ask is
//!   adapted. The domains being adapted are published on `domain-progress` (`gdgr status`).
//! * `outcome`: `Store::update_information_state` (one transaction, flushed) then `Stored`; a repeat is
//!   `Duplicate`; an unknown task id is `Rejected` (logged).
//! * `demo`: the observed agent's trace ([`handle_demo`]): a hindsight demonstration learned
//!   into the agent's observer model (one flushed transaction, idempotent per task), exported
//!   to `gdgr_store::observer_export_path` for the recognizer.
//! * SIGTERM/SIGINT: the request in flight is finished, the store flushed, exit 0.

#![forbid(unsafe_code)]

pub mod training;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use clap::Parser;
use std::collections::HashMap;

use gdgr_adapt::{AdaptConfig, Adapter, GoalOutcome, TaskOptions};
use gdgr_core::Goal;
use gdgr_msg::{
    AckStatus, AdaptationDecision, AdaptationReply, DemoRequest, DomainReport, GrTask,
    GrTaskOptions, OutcomeAck, ProcessKind, ProcessState, RefusalReason, StoreSummary, TaskOutcome,
};
use gdgr_service::{Runtime, ServiceArgs, exit};
use gdgr_store::{
    AdaptedState, AdaptedTask, DecisionKind, DomainDecision, DomainDecisionKind, DomainId,
    PosteriorSample, Store, StoreError, TaskRecord, TaskTimings, now_ms,
};

/// The GC policy imported into a fresh store when `--policy` is not given.
pub use gdgr_learn::SHIPPED_POLICY_DIR as DEFAULT_POLICY_DIR;
/// How often the StoreSummary is republished without writes.
pub const SUMMARY_PERIOD: Duration = Duration::from_secs(2);
/// Longest wait on one service before the loop beats and looks at the other.
const POLL: Duration = Duration::from_millis(50);
/// How often the adapter beats while a worker thread adapts a task.
const BUSY_BEAT: Duration = Duration::from_millis(20);

/// The goal-adaptation worker: serves `adapt` and `outcome`, owns the store.
#[derive(Parser, Debug)]
#[command(name = "gdgr-adapter", version, max_term_width = 100)]
pub struct Args {
    #[command(flatten)]
    pub service: ServiceArgs,
    /// The GC policy folder (Policy::save format) imported into a fresh store.
    #[arg(long, value_name = "DIR", default_value = DEFAULT_POLICY_DIR)]
    pub policy: PathBuf,
}

pub fn main() -> std::process::ExitCode {
    let args = Args::parse();
    if let Err(e) = gdgr_service::logging::init(&args.service.log) {
        eprintln!("gdgr-adapter: {e:#}");
        return std::process::ExitCode::from(exit::INPUT);
    }
    exit::report_as("gdgr-adapter", run(&args))
}

/// The `[adapt]` settings: `--config FILE` if given, else `config/adapt.toml` if present, else
/// the embedded defaults.
pub fn load_config(flag: Option<&Path>) -> anyhow::Result<AdaptConfig> {
    let p = flag.map(Path::to_path_buf).or_else(|| {
        let d = PathBuf::from("config/adapt.toml");
        d.exists().then_some(d)
    });
    AdaptConfig::load(p.as_deref()).map_err(exit::input)
}

fn wire_decision(i: usize, g: &GoalOutcome) -> anyhow::Result<AdaptationDecision> {
    Ok(AdaptationDecision::new(
        i as u32,
        g.kind,
        g.refusal,
        g.success_rate.clamp(0.0, 1.0),
        g.episodes,
        g.mean_steps.max(0.0),
        (g.elapsed_s.max(0.0) * 1e6) as u64,
    )?
    .with_policy_id(g.policy_id))
}

/// The reply recorded for an adapted task (a repeated request gets it again).
fn reply_of(a: &AdaptedTask) -> anyhow::Result<AdaptationReply> {
    let ds: Vec<AdaptationDecision> = a
        .task
        .decisions
        .iter()
        .zip(&a.policy_ids)
        .enumerate()
        .map(|(i, (d, &pid))| {
            Ok(AdaptationDecision::new(
                i as u32,
                d.kind,
                d.refusal,
                d.success_rate.clamp(0.0, 1.0),
                d.episodes,
                d.mean_steps.max(0.0),
                (d.elapsed_s.max(0.0) * 1e6) as u64,
            )?
            .with_policy_id(pid))
        })
        .collect::<anyhow::Result<_>>()?;
    Ok(AdaptationReply::new(a.wire_id, &ds)?)
}

fn options(o: &GrTaskOptions, adapter: &Adapter) -> TaskOptions {
    let learner = &adapter.gc_meta.config;
    TaskOptions {
        success_threshold: (o.success_threshold > 0.0).then_some(o.success_threshold),
        eval_episodes: (o.eval_episodes > 0).then_some(o.eval_episodes),
        // env steps -> gradient updates at the learner's update-to-data ratio
        fine_tune_updates: (o.fine_tune_steps > 0).then(|| {
            (u64::from(o.fine_tune_steps) * u64::from(learner.gradient_steps)
                / (learner.num_envs as u64 * u64::from(learner.train_freq)).max(1))
            .max(1)
        }),
        no_fine_tune: o.flags & GrTaskOptions::NO_FINE_TUNE != 0,
        no_cache: o.flags & GrTaskOptions::NO_CACHE != 0,
    }
}

/// What [`Domains::resolve_with`] found for a task's domain.
pub enum Resolved {
    /// Served (known, or decided zero-shot now), with its report.
    Known(DomainId, DomainReport),
    /// A new domain whose measurement asks for training (transfer or from scratch).
    Train(Box<gdgr_adapt::DomainPlan>),
    /// Unknown and the task brings no valid map for it.
    Refused,
}

/// Every domain the adapter serves: the primary one (the imported `--policy`'s, whose GC
/// policy is export 0) and each domain a task brought, by dynamics hash, each with its own
/// [`Adapter`] (its GC policy, maze and goal cache).
pub struct Domains {
    pub primary: DomainId,
    pub cfg: AdaptConfig,
    adapters: HashMap<DomainId, Adapter>,
    /// The GC policy of each domain as a goal model (the observed agents' gates), made on first
    /// use.
    gc_models: HashMap<DomainId, gdgr_learn::PolicyGoalModel>,
}

/// The wire code of a domain decision.
fn decision_code(k: DomainDecisionKind) -> u8 {
    match k {
        DomainDecisionKind::Imported => DomainReport::IMPORTED,
        DomainDecisionKind::ZeroShot => DomainReport::ZERO_SHOT,
        DomainDecisionKind::Transfer => DomainReport::TRANSFER,
        DomainDecisionKind::FromScratch => DomainReport::FROM_SCRATCH,
    }
}

/// A stored decision as the reply's [`DomainReport`].
pub fn domain_report(d: Option<&DomainDecision>, cache_hit: bool) -> DomainReport {
    let Some(d) = d else {
        return DomainReport {
            cache_hit: cache_hit as u8,
            ..DomainReport::default()
        };
    };
    DomainReport {
        elapsed_micros: if cache_hit {
            0
        } else {
            (d.decided_in_s.max(0.0) * 1e6) as u64
        },
        train_updates: if d.kind == DomainDecisionKind::Imported {
            0
        } else {
            d.train_updates
        },
        success_rate: d.served.success_rate.clamp(0.0, 1.0),
        best_zero_shot: d
            .candidates
            .iter()
            .map(|c| c.eval.success_rate)
            .fold(0.0f32, f32::max)
            .clamp(0.0, 1.0),
        eval_episodes: 0,
        decision: decision_code(d.kind),
        cache_hit: cache_hit as u8,
        budget_updates: if d.kind == DomainDecisionKind::Imported {
            0
        } else {
            d.train_updates
        },
        pending: 0,
        trainer: DomainReport::TRAINER_NONE,
    }
}

impl Domains {
    /// Starts with the primary domain's adapter (exported as policy 0 and as its domain folder).
    pub fn new(primary: Adapter) -> Self {
        Self {
            primary: primary.domain,
            cfg: primary.cfg.clone(),
            adapters: HashMap::from([(primary.domain, primary)]),
            gc_models: HashMap::new(),
        }
    }

    pub fn primary(&self) -> &Adapter {
        &self.adapters[&self.primary]
    }

    pub fn get(&self, d: DomainId) -> Option<&Adapter> {
        self.adapters.get(&d)
    }

    pub fn get_mut(&mut self, d: DomainId) -> Option<&mut Adapter> {
        self.adapters.get_mut(&d)
    }

    /// The adapters, primary first.
    pub fn all(&self) -> impl Iterator<Item = &Adapter> {
        std::iter::once(self.primary())
            .chain(self.adapters.values().filter(|a| a.domain != self.primary))
    }

    /// DomainAdaptationPhase for a task's domain, in this process: [`Domains::resolve_with`],
    /// and a training the measurement asks for run here (this may take minutes) and stored.
    pub fn resolve(
        &mut self,
        store: &Store,
        state: &Path,
        task: &GrTask,
    ) -> anyhow::Result<Option<(DomainId, DomainReport)>> {
        match self.resolve_with(store, state, task)? {
            Resolved::Known(id, r) => Ok(Some((id, r))),
            Resolved::Refused => Ok(None),
            Resolved::Train(plan) => {
                let id = plan.id();
                let trained = plan.train_in_process(&mut |p| {
                    tracing::debug!(updates = p.updates, "training for a new domain");
                })?;
                let o = gdgr_adapt::store_domain(store, plan, Some(trained))?;
                Ok(Some((id, self.adopt(store, state, &o)?)))
            }
        }
    }

    /// DomainAdaptationPhase for a task's domain, without training: a domain this adapter
    /// serves or the store holds a policy for is a cache hit; a new one carried by the task (its
    /// map, whose hash must be the task's) is measured ([`gdgr_adapt::measure_domain`]): a
    /// zero-shot decision is stored at once ([`Resolved::Known`]), one that needs training is
    /// [`Resolved::Train`] for the caller to train (in the learner or here) and store with
    /// [`gdgr_adapt::store_domain`], then [`Domains::adopt`]. [`Resolved::Refused`] (with a
    /// warning): a domain the store does not know and the task brings no valid map for.
    pub fn resolve_with(
        &mut self,
        store: &Store,
        state: &Path,
        task: &GrTask,
    ) -> anyhow::Result<Resolved> {
        let id = DomainId(task.domain_hash);
        if self.adapters.contains_key(&id) {
            return Ok(Resolved::Known(
                id,
                domain_report(store.domain_decision(id)?.as_ref(), true),
            ));
        }
        if store.latest_gc(id)?.is_some() {
            let a = Adapter::for_domain(store, state, id, self.cfg.clone())?;
            tracing::info!(domain = %id, map = a.maze.name(), gc = a.gc_version, "serving a stored domain");
            self.adapters.insert(id, a);
            return Ok(Resolved::Known(
                id,
                domain_report(store.domain_decision(id)?.as_ref(), true),
            ));
        }
        let Some(maze) = self.task_maze(task)? else {
            return Ok(Resolved::Refused);
        };
        tracing::info!(task = task.task_id, domain = %id, map = maze.name(), "a new domain: DomainAdaptationPhase");
        let env = self.primary().env.clone();
        let plan = match gdgr_adapt::measure_domain(store, &maze, &env, &self.cfg)? {
            gdgr_adapt::DomainStart::Known(o) => {
                return Ok(Resolved::Known(id, self.adopt(store, state, &o)?));
            }
            gdgr_adapt::DomainStart::New(plan) => plan,
        };
        if plan.job().is_some() {
            return Ok(Resolved::Train(plan));
        }
        let o = gdgr_adapt::store_domain(store, plan, None)?;
        Ok(Resolved::Known(id, self.adopt(store, state, &o)?))
    }

    /// The map a task of a new domain carries, checked against its domain hash (`None`, with a
    /// warning: no map, a bad one, or another domain's).
    pub fn task_maze(&self, task: &GrTask) -> anyhow::Result<Option<gdgr_core::Maze>> {
        let id = DomainId(task.domain_hash);
        let maze = match task.maze() {
            None => {
                tracing::warn!(task = task.task_id, domain = %id, "refusing a task of a domain the store does not know (the task carries no map)");
                return Ok(None);
            }
            Some(Err(e)) => {
                tracing::warn!(task = task.task_id, domain = %id, error = %e, "refusing a task: its map");
                return Ok(None);
            }
            Some(Ok(m)) => m,
        };
        let real = gdgr_core::dynamics_hash(&maze, &self.primary().env);
        if real != id.0 {
            tracing::warn!(task = task.task_id, domain = %id, map_hash = format!("{real:016x}"), "refusing a task whose map is not its domain (another hash)");
            return Ok(None);
        }
        Ok(Some(maze))
    }

    /// Serves a domain DomainAdaptationPhase just decided and stored: its adapter, and the
    /// decision as a report (decided now: not a cache hit).
    pub fn adopt(
        &mut self,
        store: &Store,
        state: &Path,
        o: &gdgr_adapt::DomainOutcome,
    ) -> anyhow::Result<DomainReport> {
        let a = Adapter::for_domain(store, state, o.domain, self.cfg.clone())?;
        self.adapters.insert(o.domain, a);
        let mut r = domain_report(o.decision.as_ref(), o.cache_hit);
        r.elapsed_micros = (o.elapsed_s.max(0.0) * 1e6) as u64;
        r.eval_episodes = o.eval_episodes.min(u64::from(u32::MAX)) as u32;
        Ok(r)
    }

    /// Domains served (each with a GC policy in the store).
    pub fn known(&self) -> usize {
        self.adapters.len()
    }

    /// The maze and GC goal model of a domain this adapter serves (the primary's for an unknown
    /// one).
    pub fn for_demo(&mut self, d: DomainId) -> (gdgr_core::Maze, &gdgr_learn::PolicyGoalModel) {
        let a = self
            .adapters
            .get(&d)
            .unwrap_or(&self.adapters[&self.primary]);
        let (id, maze) = (a.domain, a.maze.clone());
        let m = self.gc_models.entry(id).or_insert_with(|| {
            gdgr_learn::PolicyGoalModel::new(a.gc.clone(), &a.gc_meta, a.maze.clone())
        });
        (maze, m)
    }
}

/// The store's counts as a StoreSummary (the GC version: the primary domain's).
pub fn summary(store: &Store, adapter: &Adapter) -> anyhow::Result<StoreSummary> {
    let r = store.inspect_with(0)?;
    let count = |t: &str| {
        r.trees
            .iter()
            .find(|c| c.tree == t)
            .map_or(0, |c| c.records)
    };
    Ok(StoreSummary {
        timestamp_micros: gdgr_service::now_micros(),
        domains: count("domains"),
        gc_policies: count("gc_policies"),
        goal_evals: count("goal_evals"),
        goal_policies: count("goal_policies"),
        tasks: count("tasks"),
        experiences: r.experiences.count,
        latest_gc_version: u64::from(adapter.gc_version),
        size_bytes: store.size_on_disk().unwrap_or(0),
        schema_version: store.schema_version(),
        reserved: 0,
    })
}

/// Adapts one task (DomainAdaptationPhase for its domain, trained in this process if the
/// domain is new and needs it, then GoalsAdaptationPhase) and records it as pending; the reply.
pub fn handle_adapt(
    store: &Store,
    domains: &mut Domains,
    state: &Path,
    task: &GrTask,
) -> anyhow::Result<AdaptationReply> {
    match handle_adapt_with(store, domains, state, task, false)? {
        Adapted::Reply(r) => Ok(*r),
        Adapted::Train(plan) => {
            let trained = plan.train_in_process(&mut |p| {
                tracing::debug!(updates = p.updates, "training for a new domain");
            })?;
            let o = gdgr_adapt::store_domain(store, plan, Some(trained))?;
            domains.adopt(store, state, &o)?;
            match handle_adapt_with(store, domains, state, task, true)? {
                Adapted::Reply(r) => Ok(*r),
                Adapted::Train(_) => {
                    anyhow::bail!("domain {} still unknown after its training", o.domain)
                }
            }
        }
    }
}

/// What [`handle_adapt_with`] did with a task.
pub enum Adapted {
    Reply(Box<AdaptationReply>),
    /// The task's domain is new and needs training first (the task is not adapted yet).
    Train(Box<gdgr_adapt::DomainPlan>),
}

/// [`handle_adapt`] without training: a task of a new domain that needs training returns
/// [`Adapted::Train`] (its plan) for the caller. `waited`: the task waited for its domain's
/// training (its report says decided now, not a cache hit).
pub fn handle_adapt_with(
    store: &Store,
    domains: &mut Domains,
    state: &Path,
    task: &GrTask,
    waited: bool,
) -> anyhow::Result<Adapted> {
    let n = task.goals().len();
    if let Some(a) = store.adapted(task.task_id)? {
        tracing::info!(
            task = task.task_id,
            "task already adapted: replying with its decisions"
        );
        let report = domain_report(store.domain_decision(a.task.domain)?.as_ref(), true);
        return Ok(Adapted::Reply(Box::new(reply_of(&a)?.with_domain(report)?)));
    }
    let (domain, mut report) = match domains.resolve_with(store, state, task)? {
        Resolved::Known(d, r) => (d, r),
        Resolved::Train(plan) => return Ok(Adapted::Train(plan)),
        Resolved::Refused => {
            return Ok(Adapted::Reply(Box::new(refusal(
                task,
                RefusalReason::UnknownDomain,
            )?)));
        }
    };
    if waited && let Some(d) = store.domain_decision(domain)? {
        report = domain_report(Some(&d), false);
    }
    let adapter = domains
        .get_mut(domain)
        .expect("resolve returns a domain it serves");
    adapter.export_domain(state)?;
    let goals: Vec<Goal> = task.goals().iter().map(|g| Goal(*g)).collect();
    let opts = options(&task.options, adapter);
    let t0 = Instant::now();
    let res = adapter.goals_adaptation(store, &goals, opts, &mut |_, _| {})?;
    // The exports are a derived cache: rebuild any that went missing.
    adapter.export(store, state, 0)?;
    for g in &res.goals {
        if g.policy_id != 0 && g.refusal.is_none() {
            adapter.export(store, state, g.policy_id)?;
        }
    }
    let mut rec = TaskRecord::new(adapter.domain, Some(adapter.gc_version), goals.clone());
    rec.decisions = res.goals.iter().map(GoalOutcome::decision).collect();
    rec.timings = TaskTimings {
        ready_s: t0.elapsed().as_secs_f32(),
        inference_s: 0.0,
    };
    rec.label = format!("wire task {}", task.task_id);
    let adapted = AdaptedTask {
        wire_id: task.task_id,
        task: rec,
        goal_evals: res.new_evals.clone(),
        policy_ids: res.goals.iter().map(|g| g.policy_id).collect(),
        experiences: res.experiences.clone(),
        state: AdaptedState::Pending,
        adapted_at_ms: now_ms(),
    };
    store.put_adapted(&adapted)?;
    let ds: Vec<_> = res
        .goals
        .iter()
        .enumerate()
        .map(|(i, g)| wire_decision(i, g))
        .collect::<anyhow::Result<_>>()?;
    tracing::info!(
        task = task.task_id,
        goals = n,
        seconds = res.elapsed_s,
        domain = %domain,
        domain_decision = report.decision_name(),
        domain_cache_hit = report.cache_hit == 1,
        "adapted a task"
    );
    Ok(Adapted::Reply(Box::new(
        AdaptationReply::new(task.task_id, &ds)?.with_domain(report)?,
    )))
}

/// Every goal of `task` refused for `why`.
pub fn refusal(task: &GrTask, why: RefusalReason) -> anyhow::Result<AdaptationReply> {
    let ds: Vec<_> = (0..task.goals().len())
        .map(|i| {
            AdaptationDecision::new(i as u32, DecisionKind::Refused, Some(why), 0.0, 0, 0.0, 0)
        })
        .collect::<Result<_, _>>()?;
    Ok(AdaptationReply::new(task.task_id, &ds)?)
}

/// UpdateInformationStatePhase for an observed agent's trace (`demo`): if it ended within reach
/// of one of its task's goals it is a demonstration of that goal, and the agent's stored model
/// learns it in one flushed transaction (`gdgr_adapt::observers::learn_trace`), then the
/// recognizer's copy is exported. Idempotent per wire task: a trace handed over again (the
/// acknowledgement was lost in a crash) is not learned twice. The ack status: `Stored` once
/// durable (also when the trace taught nothing), `Duplicate` for a trace already learned,
/// `Rejected` for a trace whose goals differ from its adapted task's, goals in a wall (a task
/// started at the recognizer) or a trace the store refused. With `gc` (the GC policy as a goal
/// model), the agent's learned parts are weighed on the trace first (their gates: the recognizer's
/// default settings, the GC policy for every goal).
pub fn handle_demo(
    store: &Store,
    maze: &gdgr_core::Maze,
    state: &Path,
    d: &DemoRequest,
    gc: Option<&dyn gdgr_recognize::GoalModel>,
) -> AckStatus {
    let task = d.task_id;
    // The goals it was recognized against: those this store adapted for the task, or, for a
    // task started at the recognizer directly (`gdgr feed --goal-cells`), the request's own.
    let (goals, learn_key) = match store.adapted(task) {
        Ok(Some(a)) => {
            let same = a.task.goals.len() == d.goals().len()
                && a.task.goals.iter().zip(d.goals()).all(|(g, w)| g.0 == *w);
            if !same {
                tracing::warn!(
                    task,
                    "rejecting a trace: its goals differ from the task this store adapted"
                );
                return AckStatus::Rejected;
            }
            (a.task.goals, task)
        }
        Ok(None) => match direct_task_goals(maze, d.goals()) {
            Ok(g) => (g, direct_trace_key(d)),
            Err(why) => {
                tracing::warn!(
                    task,
                    why,
                    "rejecting the trace of a task started at the recognizer"
                );
                return AckStatus::Rejected;
            }
        },
        Err(e) => {
            tracing::error!(task, error = %e, "rejecting a trace: reading its adapted task failed");
            return AckStatus::Rejected;
        }
    };
    let agent = d.agent();
    let obs: Vec<gdgr_recognize::Observation> = d
        .rows()
        .iter()
        .map(|r| gdgr_recognize::Observation {
            step: r.step(),
            state: r.state,
            action: r.action(),
        })
        .collect();
    let mut weights = vec![(
        gdgr_learn::GC_POLICY_MODEL.to_string(),
        f64::from(d.policy_weight),
    )];
    if let Some(w) = d.observer_weight() {
        weights.push((
            gdgr_recognize::observer::OBSERVER_MODEL.to_string(),
            f64::from(w),
        ));
    }
    let base = gdgr_recognize::RecognizerConfig::for_observed_agents();
    let learned = gdgr_adapt::observers::learn_trace(
        store,
        agent,
        maze,
        &goals,
        &obs,
        Some(&weights),
        Some(learn_key),
        gc.map(|m| (m, &base)),
    );
    match learned {
        Ok(l) if l.already_learned => {
            tracing::info!(task, agent, "trace already learned (handed over again)");
            AckStatus::Duplicate
        }
        Ok(l) => {
            tracing::info!(
                task,
                agent,
                demonstrated_goal = ?l.demonstrated_goal,
                demonstrations = l.demonstrations,
                fitted = l.fitted,
                gains = ?l.gains,
                seconds = l.seconds,
                "learned the observed agent from its trace"
            );
            // A demonstration or not, the record changed (a trace cut short updates the
            // agent's arrival rate): the recognizer's next task of this agent reads it.
            export_observer(store, state, agent);
            AckStatus::Stored
        }
        Err(e) => {
            tracing::error!(task, agent, error = %e, "rejecting a trace: the store refused it");
            AckStatus::Rejected
        }
    }
}

/// The goals of a task the store never adapted, checked as a task's would be: each in a free cell
/// of `maze`, no two equal.
fn direct_task_goals(maze: &gdgr_core::Maze, goals: &[[f32; 2]]) -> Result<Vec<Goal>, String> {
    for (i, g) in goals.iter().enumerate() {
        maze.check_free("goal", *g, 0.0)
            .map_err(|e| format!("goal {i}: {e}"))?;
        if let Some(j) = goals[..i].iter().position(|h| h == g) {
            return Err(format!("goals {j} and {i} are the same point"));
        }
    }
    Ok(goals.iter().map(|g| Goal(*g)).collect())
}

/// The idempotency key of a trace from a task started at the recognizer: its wire id is the
/// user's choice (`gdgr feed --task`) and is reused across deployments, so the key is the
/// content (id, goals, rows), top bit set so that it never equals an adapted task's wire id.
/// The same trace handed over again is a duplicate; a new trace under an old id is learned.
fn direct_trace_key(d: &DemoRequest) -> u64 {
    let mut bytes = d.task_id.to_le_bytes().to_vec();
    for v in d.goals().iter().flatten() {
        bytes.extend(v.to_le_bytes());
    }
    for r in d.rows() {
        bytes.extend(r.step.to_le_bytes());
        bytes.extend(r.flags.to_le_bytes());
        for v in r.state.iter().chain(&r.action) {
            bytes.extend(v.to_le_bytes());
        }
    }
    gdgr_core::hash::fnv1a(&bytes) | 1 << 63
}

/// Exports the observer record of `agent` for the recognizer (a derived cache: a failure is
/// logged and the next update or start-up writes it again).
pub fn export_observer(store: &Store, state: &Path, agent: &str) {
    match store.observer(agent) {
        Ok(Some(r)) => {
            if let Err(e) = r.export(state) {
                tracing::warn!(agent, error = %e, "observer model not exported");
            }
        }
        Ok(None) => {}
        Err(e) => tracing::warn!(agent, error = %e, "observer model not read for export"),
    }
}

/// UpdateInformationStatePhase for an outcome; the ack status.
pub fn handle_outcome(store: &Store, o: &TaskOutcome) -> AckStatus {
    let a = match store.adapted(o.task_id) {
        Ok(Some(a)) => a,
        Ok(None) => {
            // A task started at the recognizer (`gdgr feed`): there is no adaptation record to
            // complete (its trace was learned on `demo`).
            tracing::info!(
                task = o.task_id,
                "outcome of a task this store never adapted (started at the recognizer): not kept"
            );
            return AckStatus::NotKept;
        }
        Err(e) => {
            tracing::error!(task = o.task_id, error = %e, "rejecting an outcome: reading its adapted task failed");
            return AckStatus::Rejected;
        }
    };
    if let AdaptedState::Done { task } = a.state {
        tracing::info!(task = o.task_id, record = %task, "duplicate outcome");
        return AckStatus::Duplicate;
    }
    let n = a.task.goals.len();
    if o.final_posterior().len() != n {
        tracing::warn!(
            task = o.task_id,
            goals = n,
            posterior = o.final_posterior().len(),
            "rejecting an outcome whose posterior does not have one entry per goal"
        );
        return AckStatus::Rejected;
    }
    let mut rec = a.task.clone();
    rec.recognized = Some(o.recognized_goal);
    rec.true_goal = o.true_goal();
    rec.observed_steps = o.n_observations.min(u64::from(u32::MAX)) as u32;
    rec.posterior = vec![PosteriorSample {
        step: rec.observed_steps,
        probs: o.final_posterior().to_vec(),
    }];
    rec.timings.inference_s = o.recognition_micros as f32 / 1e6;
    rec.label = format!(
        "wire task {}; settled_after {}; rejected observations {}; wall {:.3} s",
        o.task_id,
        o.settled_after,
        o.n_rejected,
        o.wall_micros as f64 / 1e6
    );
    match store.update_information_state(Some(o.task_id), rec, &a.goal_evals, &[], &a.experiences) {
        Ok(id) => {
            tracing::info!(task = o.task_id, record = %id, "stored a task outcome");
            AckStatus::Stored
        }
        Err(StoreError::DuplicateTask { .. }) => AckStatus::Duplicate,
        Err(e) => {
            tracing::error!(task = o.task_id, error = %e, "rejecting an outcome: the store refused it");
            AckStatus::Rejected
        }
    }
}

/// The backup rotation (`backup_every_tasks`, `backup_keep`), after a stored outcome was
/// acknowledged; a failed backup is logged, never fatal.
fn backup_after_task(store: &Store, cfg: &AdaptConfig) {
    let Ok(next) = store.next_task_id() else {
        return;
    };
    let task = gdgr_store::TaskId(next.0.saturating_sub(1));
    match store.rotate_backups(task, cfg.backup_every_tasks, cfg.backup_keep) {
        Ok(Some(b)) => {
            tracing::info!(backup = %b.dir.display(), bytes = b.bytes, "backed the store up")
        }
        Ok(None) => {}
        Err(e) => tracing::error!(error = %e, "backing the store up failed"),
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    let state = gdgr_store::state_dir(args.service.state.as_deref());
    let cfg = load_config(args.service.config.as_deref())?;
    let mut rt = Runtime::start(ProcessKind::Adapter, &args.service)?;
    // A damaged store will not heal by a restart: exit 2 (the supervisor gives up at once and
    // the command that waits on the deployment quotes this error); a store locked by another
    // process may be released, so that stays a failure the supervisor retries.
    let store = Store::open(&state).map_err(|e| {
        let permanent = e.needs_repair();
        let e = anyhow::Error::new(e).context("opening the store as its owner");
        if permanent { exit::input(e) } else { e }
    })?;
    let primary = Adapter::domain_adaptation(&store, &args.policy, cfg)?;
    primary.export(&store, &state, 0)?;
    primary.export_domain(&state)?;
    let mut domains = Domains::new(primary);
    // Every stored domain with a policy: served (and exported) from the start.
    for d in store.domains()? {
        if domains.get(d.id).is_none() && store.latest_gc(d.id)?.is_some() {
            match Adapter::for_domain(&store, &state, d.id, domains.cfg.clone()) {
                Ok(a) => {
                    domains.adapters.insert(d.id, a);
                }
                Err(e) => {
                    tracing::warn!(domain = %d.id, error = %e, "a stored domain's policy not served")
                }
            }
        }
    }
    for a in domains.all() {
        for m in store.goal_policies(a.domain, a.gc_version)? {
            a.export(&store, &state, gdgr_store::goal_policy_id(&m))?;
        }
    }
    for r in store.observers()? {
        export_observer(&store, &state, &r.agent);
    }
    let pending = store.pending_adapted()?.len();
    tracing::info!(state = %state.display(), domain = %domains.primary, gc = domains.primary().gc_version, domains = domains.adapters.len(), pending, "store open; serving adapt and outcome");
    let ep = rt.endpoints();
    let adapt = ep.adapt_server()?;
    let outcome = ep.outcome_server()?;
    let demos = ep.demo_server()?;
    let summary_tx = ep.store_summary_sender()?;
    let progress_tx = ep.domain_progress_sender()?;
    let train_client = match ep.domain_train_client() {
        Ok(c) => Some(c),
        Err(e) => {
            tracing::warn!(error = %e, "the domain-train client could not be opened: new domains train in this process");
            None
        }
    };
    let mut trainings = training::Trainings::new(&domains.cfg);
    let publish = |adapter: &Adapter| match summary(&store, adapter) {
        Ok(s) => {
            if let Err(e) = summary_tx.send(&s) {
                tracing::debug!(error = %e, "store summary not sent");
            }
        }
        Err(e) => tracing::warn!(error = %e, "store summary failed"),
    };
    // the domain being measured now (on the worker), for `domain-progress`
    let evaluating: std::cell::RefCell<Option<(gdgr_msg::DomainProgressEntry, Instant)>> =
        None.into();
    let publish_progress = |known: usize, trainings: &training::Trainings| {
        let mut entries: Vec<_> = evaluating
            .borrow()
            .iter()
            .map(|(e, t0)| gdgr_msg::DomainProgressEntry {
                elapsed_micros: t0.elapsed().as_micros() as u64,
                ..*e
            })
            .collect();
        entries.extend(trainings.entries());
        match gdgr_msg::DomainProgress::new(gdgr_service::now_micros(), known as u32, &entries) {
            Ok(p) => {
                if let Err(e) = progress_tx.send(&p) {
                    tracing::debug!(error = %e, "domain progress not sent");
                }
            }
            Err(e) => tracing::warn!(error = %e, "domain progress not built"),
        }
    };
    publish(domains.primary());
    publish_progress(domains.known(), &trainings);
    let mut last_summary = Instant::now();
    rt.beat_now(ProcessState::Ready);
    // A new reader (`gdgr status`) gets the last summary from the publisher's history only once
    // the publisher notices it: look for readers on every turn, busy or not.
    let greet_readers = || {
        if let Err(e) = summary_tx.update_connections() {
            tracing::debug!(error = %e, "store summary readers not updated");
        }
        if let Err(e) = progress_tx.update_connections() {
            tracing::debug!(error = %e, "domain progress readers not updated");
        }
    };
    while !rt.stop_requested() {
        rt.beat(ProcessState::Ready);
        greet_readers();
        // New domains in training: progress, and those finished stored (measured on the
        // worker: a second or two).
        for ev in trainings.poll(train_client.as_ref()) {
            let training::Event::Done(plan, trained, dir) = ev else {
                continue;
            };
            let id = plan.id();
            let r = while_beating(&mut rt, &greet_readers, || -> anyhow::Result<()> {
                let o = gdgr_adapt::store_domain(&store, plan, Some(*trained))?;
                domains.adopt(&store, &state, &o)?;
                domains.get(id).expect("adopted").export_domain(&state)?;
                Ok(())
            });
            match r {
                Ok(Ok(())) => {
                    let _ = std::fs::remove_dir_all(&dir);
                }
                Ok(Err(e)) => {
                    tracing::error!(domain = %id, error = %format!("{e:#}"), "storing a trained domain failed");
                    trainings
                        .refused
                        .insert(id, format!("storing its trained policy: {e:#}"));
                }
                Err(_) => {
                    tracing::error!(domain = %id, "storing a trained domain panicked");
                    trainings
                        .refused
                        .insert(id, "storing its trained policy panicked".into());
                }
            }
            publish(domains.primary());
            publish_progress(domains.known(), &trainings);
            last_summary = Instant::now();
        }
        // A signal interrupts the wait: the loop condition then ends the service cleanly.
        let next = match adapt.wait_request(POLL) {
            Ok(r) => r,
            Err(_) if rt.stop_requested() => break,
            // another signal (a child process of a training thread ending: SIGCHLD)
            Err(e) if e.is_interrupt() => continue,
            Err(e) => return Err(e.into()),
        };
        if let Some(req) = next {
            let task = *req.payload();
            let id = DomainId(task.domain_hash);
            let reply = if let Some(why) = trainings.refused.get(&id) {
                tracing::warn!(task = task.task_id, domain = %id, reason = why, "refusing a task: its domain's training failed");
                refusal(&task, RefusalReason::Internal).ok()
            } else {
                match trainings.pending_reply(&task) {
                    Ok(Some(r)) => Some(r),
                    Ok(None) => {
                        rt.beat_now(ProcessState::Busy);
                        let new_domain = domains.get(id).is_none()
                            && store.latest_gc(id).ok().flatten().is_none()
                            && store.adapted(task.task_id).ok().flatten().is_none();
                        if new_domain {
                            *evaluating.borrow_mut() = Some((
                                gdgr_msg::DomainProgressEntry {
                                    domain_hash: id.0,
                                    stage: gdgr_msg::DomainProgressEntry::EVALUATING,
                                    map_name: task.maze_name,
                                    ..Default::default()
                                },
                                Instant::now(),
                            ));
                            publish_progress(domains.known(), &trainings);
                        }
                        let waited = trainings.waited.remove(&task.task_id);
                        let known = domains.known();
                        // Adapt on a worker thread; this one keeps beating (a fine-tune takes
                        // seconds).
                        let result = while_beating(
                            &mut rt,
                            &|| {
                                greet_readers();
                                if new_domain {
                                    publish_progress(known, &trainings);
                                }
                            },
                            || handle_adapt_with(&store, &mut domains, &state, &task, waited),
                        );
                        *evaluating.borrow_mut() = None;
                        match result {
                            Ok(Ok(Adapted::Reply(r))) => {
                                let mut r = *r;
                                if waited {
                                    r.domain.trainer = trainings
                                        .trained_by
                                        .get(&id)
                                        .copied()
                                        .unwrap_or(DomainReport::TRAINER_NONE);
                                }
                                Some(r)
                            }
                            Ok(Ok(Adapted::Train(plan))) => match trainings.start(&state, plan) {
                                Ok(()) => trainings.pending_reply(&task).ok().flatten(),
                                Err(e) => {
                                    tracing::error!(task = task.task_id, error = %format!("{e:#}"), "starting a domain training failed");
                                    internal_refusal(&task)
                                }
                            },
                            Ok(Err(e)) => {
                                tracing::error!(task = task.task_id, error = %format!("{e:#}"), "adaptation failed");
                                internal_refusal(&task)
                            }
                            Err(_) => {
                                tracing::error!(task = task.task_id, "adaptation panicked");
                                internal_refusal(&task)
                            }
                        }
                    }
                    Err(e) => {
                        tracing::error!(task = task.task_id, error = %format!("{e:#}"), "a pending reply failed");
                        internal_refusal(&task)
                    }
                }
            };
            match reply {
                Some(r) => {
                    if let Err(e) = adapt.respond(req, &r) {
                        tracing::warn!(task = task.task_id, error = %e, "reply not delivered (client gone?)");
                    }
                }
                None => {
                    let _ = adapt.refuse(req);
                }
            }
            publish(domains.primary());
            publish_progress(domains.known(), &trainings);
            last_summary = Instant::now();
        }
        while let Some(req) = outcome.try_receive()? {
            let o = *req.payload();
            let status = handle_outcome(&store, &o);
            if let Err(e) = outcome.respond(req, &OutcomeAck::new(o.task_id, status)) {
                tracing::warn!(task = o.task_id, error = %e, "ack not delivered (client gone?)");
            }
            if status == AckStatus::Stored {
                backup_after_task(&store, &domains.cfg);
            }
            publish(domains.primary());
            last_summary = Instant::now();
            rt.beat(ProcessState::Ready);
        }
        while let Some(req) = demos.try_receive()? {
            let d = req.payload();
            // the trace's domain: its adapted task's (the primary's for a task started at
            // the recognizer)
            let domain = store
                .adapted(d.task_id)
                .ok()
                .flatten()
                .map_or(domains.primary, |a| a.task.domain);
            let (maze, gc_model) = domains.for_demo(domain);
            let (task, status) = (
                d.task_id,
                handle_demo(&store, &maze, &state, d, Some(gc_model)),
            );
            if let Err(e) = demos.respond(req, &OutcomeAck::new(task, status)) {
                tracing::warn!(task, error = %e, "trace ack not delivered (client gone?)");
            }
            rt.beat(ProcessState::Ready);
        }
        let progress_due = if trainings.jobs.is_empty() {
            SUMMARY_PERIOD
        } else {
            training::ASK_EVERY
        };
        if last_summary.elapsed() >= progress_due {
            publish(domains.primary());
            publish_progress(domains.known(), &trainings);
            last_summary = Instant::now();
        }
    }
    rt.beat_now(ProcessState::Stopping);
    store.flush()?;
    tracing::info!("stopped; store flushed");
    Ok(())
}

/// Runs `work` on a scoped worker thread while this one beats (Busy) and runs `tick` every
/// [`BUSY_BEAT`]; the work's result (`Err` if it panicked).
fn while_beating<T: Send>(
    rt: &mut Runtime,
    tick: &dyn Fn(),
    work: impl FnOnce() -> T + Send,
) -> std::thread::Result<T> {
    let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
    std::thread::scope(|s| {
        let h = s.spawn(move || {
            let r = work();
            let _ = done_tx.send(());
            r
        });
        // Woken the moment the work is done (a panicked worker just finishes).
        while done_rx.recv_timeout(BUSY_BEAT).is_err() && !h.is_finished() {
            rt.beat(ProcessState::Busy);
            tick();
        }
        h.join()
    })
}

fn internal_refusal(task: &GrTask) -> Option<AdaptationReply> {
    let ds: Vec<_> = (0..task.goals().len())
        .map(|i| {
            AdaptationDecision::new(
                i as u32,
                DecisionKind::Refused,
                Some(RefusalReason::Internal),
                0.0,
                0,
                0.0,
                0,
            )
        })
        .collect::<Result<_, _>>()
        .ok()?;
    AdaptationReply::new(task.task_id, &ds).ok()
}
