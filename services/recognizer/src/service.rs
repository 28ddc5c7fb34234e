//! The recognizer's loop: serves `recognize`, follows `feed/<task>` of every accepted task,
//! publishes `posterior/<task>` after every update, and hands each finished task's outcome to
//! the store owner on `outcome` and its trace on `demo` (UpdateInformationStatePhase learns
//! the observed agent from it), each retried until it is acknowledged.
//!
//! One thread, one loop: it blocks on an iceoryx2 WaitSet over the `recognize` server, the
//! `outcome` and `demo` clients and every task's feed, with a timeout of at most [`HEARTBEAT_PERIOD`], and
//! beats after every wake-up. The WaitSet is rebuilt when the set of tasks changes.
//!
//! Adaptive waiting ([`crate::waiting`]): after a wake-up that took an observation, the loop
//! polls the feeds for [`ServeConfig::spin`] (each observation restarts the window, yielding the
//! core between polls) before it blocks again, so a task's next observation is taken without the
//! wake-up of a sleeping thread (tens of microseconds on a VM), but only while observations
//! arrive faster than the window on average; with no task active, feeds slower than the window,
//! or feeds silent for longer than it, it sleeps on the events and spends no CPU.
//!
//! Workers: a deployment may run several recognizers ([`ServeConfig::workers`]); every one serves
//! `recognize` and sees every task start, and worker `i` takes the tasks with
//! `gdgr_msg::qos::recognizer_worker(task_id, workers) == i`, dropping the others unanswered.

use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};
use std::rc::Rc;
use std::time::{Duration, Instant};

use gdgr_msg::iceoryx2::prelude::*;
use gdgr_msg::iceoryx2::waitset::{WaitSetAttachmentId, WaitSetRunResult};
use gdgr_msg::{
    AckStatus, Client, DemoRequest, FeedObservation, Ipc, IpcError, OutcomeAck, Pending, Posterior,
    ProcessState, Receiver, RecognitionTask, RequestStatus, Sender, Server, TaskAck, TaskOutcome,
};
use gdgr_service::{HEARTBEAT_PERIOD, Runtime};

use crate::waiting::Arrivals;
use gdgr_live::Models;
use gdgr_live::{LiveTask, TaskRefusal};

/// First wait before re-sending an unacknowledged outcome; doubles up to [`OUTCOME_RETRY_MAX`].
pub const OUTCOME_RETRY_MIN: Duration = Duration::from_millis(250);
/// Longest wait between two attempts to deliver an outcome.
pub const OUTCOME_RETRY_MAX: Duration = Duration::from_secs(5);
/// An outcome sent but not answered within this is sent again.
pub const OUTCOME_ACK_TIMEOUT: Duration = Duration::from_secs(10);
/// Outcomes in flight at once (below the service's `max_active_requests_per_client`).
pub const OUTCOMES_IN_FLIGHT: usize = 8;
/// How long a finished task's posterior stays published for late watchers.
pub const POSTERIOR_LINGER: Duration = Duration::from_secs(30);
/// How long the recognizer keeps trying to deliver queued outcomes when asked to stop.
pub const SHUTDOWN_FLUSH: Duration = Duration::from_secs(3);
/// Polling ([`ServeConfig::spin`]) only while at most this many tasks run: a pass polls every
/// feed, and with many feeds one is nearly always ready when the loop waits, so the wait returns
/// at once and names the feeds that have samples (measured: 100 feeds polled per pass cost the
/// loop more than the wake-ups it saved).
pub const SPIN_MAX_TASKS: usize = 8;
/// Every feed is looked at (idle timeouts, late watchers of finished tasks) at least this often;
/// between these sweeps a wake-up serves only the feeds whose events woke it.
pub const SWEEP_PERIOD: Duration = Duration::from_millis(100);

/// Which feeds a pass serves.
#[derive(Debug, Clone, Copy)]
enum Feeds<'a> {
    /// Every feed; the events of those with samples are consumed (a sweep, a polling pass).
    All,
    /// The feeds whose events woke the loop: their events are consumed first.
    Woken(&'a [u64]),
}

/// Settings of the loop.
#[derive(Debug, Clone)]
pub struct ServeConfig {
    /// A task without observations for this long ends (feed vanished) with what it has.
    pub idle_timeout: Duration,
    /// After each wake-up that took an observation, poll the feeds (no sleep) for this long before
    /// blocking again; each observation taken restarts the window. Zero: always block. Polling
    /// saves the wake-up of an idle core per observation (tens of microseconds on a VM) at the
    /// cost of a busy core while a feed is faster than the window.
    pub spin: Duration,
    /// Recognizer workers of the deployment (at least 1) and this one's number, `0..workers`.
    pub workers: u32,
    pub worker: u32,
}

impl ServeConfig {
    /// One worker, blocking waits only: what tests that need no latency use.
    pub fn new(idle_timeout: Duration, spin: Duration) -> Self {
        Self {
            idle_timeout,
            spin,
            workers: 1,
            worker: 0,
        }
    }

    /// Whether task `task_id` is this worker's.
    pub fn serves(&self, task_id: u64) -> bool {
        gdgr_msg::qos::recognizer_worker(task_id, self.workers) == self.worker
    }
}

/// Counters of one run, printed at the end and readable by tests.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Stats {
    pub accepted: u64,
    pub duplicates: u64,
    pub rejected_tasks: u64,
    pub observations: u64,
    pub skipped_observations: u64,
    /// Observations lost on the way: gaps in the producers' sequence numbers
    /// (`FeedObservation::seq`; unnumbered feeds count nothing).
    pub lost_observations: u64,
    /// Task starts left to another worker (their task id is not this worker's).
    pub other_workers: u64,
    pub finished: u64,
    pub abandoned: u64,
    pub outcomes_acked: u64,
    /// Traces the store owner acknowledged (learned from, or found teaching nothing).
    pub demos_acked: u64,
}

struct Active {
    live: LiveTask,
    feed: Rc<Receiver<FeedObservation>>,
    posterior: Sender<Posterior>,
    wire_rejections_seen: u64,
    /// The last sequence number received on the feed, and the samples lost so far by its gaps.
    last_seq: u32,
    lost: u64,
}

/// How a task ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum End {
    /// Its feed ended the trace (`END_OF_TRACE`).
    Trace,
    /// Its feed gave the trace up (`ABORTED`): nothing is learned from it (docs/WIRE.md).
    Aborted,
    /// Its feed fell silent for longer than the idle timeout: it ends with what it has.
    Idle,
    /// The recognizer stopped while it ran: it ends with what it has.
    Stopped,
}

/// Takes every queued observation of one task's feed, publishing a posterior after each;
/// returns how the task ended when it does (end of trace, or silent longer than
/// `idle_timeout` when one is given). `woken`: its events woke the loop (consumed first);
/// otherwise they are consumed once a sample is found.
fn follow_feed(
    id: u64,
    a: &mut Active,
    stats: &mut Stats,
    woken: bool,
    idle_timeout: Option<Duration>,
) -> Option<End> {
    if woken {
        let _ = a.feed.drain_events();
    }
    let mut end = None;
    let mut took = false;
    loop {
        let o = match a.feed.try_recv() {
            Ok(Some(s)) => *s.payload(),
            Ok(None) => break,
            Err(e) => {
                tracing::warn!(task = id, error = %e, "feed: receive failed");
                break;
            }
        };
        if !took && !woken {
            let _ = a.feed.drain_events();
        }
        took = true;
        stats.observations += 1;
        let lost = o.lost_before(a.last_seq);
        if lost > 0 {
            a.lost += lost;
            stats.lost_observations += lost;
            tracing::warn!(
                task = id,
                seq = o.seq,
                lost,
                "feed: observations lost before this one (sequence gap)"
            );
        }
        a.last_seq = o.seq;
        match a.live.observe(&o) {
            Ok(p) => {
                if let Err(e) = a.posterior.send(&p) {
                    tracing::warn!(task = id, error = %e, "posterior not published");
                }
            }
            Err(e) => {
                stats.skipped_observations += 1;
                tracing::warn!(task = id, step = o.step, skipped = a.live.n_rejected(), error = %e, "observation skipped");
            }
        }
        if o.is_end_of_trace() {
            end = Some(if o.is_aborted() {
                End::Aborted
            } else {
                End::Trace
            });
            break;
        }
    }
    let wire = a.feed.rejections().count;
    if wire > a.wire_rejections_seen {
        let n = wire - a.wire_rejections_seen;
        stats.skipped_observations += n;
        a.live.count_rejected(n);
        a.wire_rejections_seen = wire;
    }
    match (end, idle_timeout) {
        (Some(end), _) => Some(end),
        (None, Some(t)) if a.live.idle() > t => {
            tracing::warn!(task = id, observations = a.live.n_observations(), idle = ?a.live.idle(), "feed silent: task ends with what it has");
            stats.abandoned += 1;
            Some(End::Idle)
        }
        _ => None,
    }
}

/// A message for the store owner, sent until it is acknowledged: a task's outcome or its trace.
trait ForOwner: gdgr_msg::Message {
    const WHAT: &'static str;
    fn task_id(&self) -> u64;
}

impl ForOwner for TaskOutcome {
    const WHAT: &'static str = "outcome";
    fn task_id(&self) -> u64 {
        self.task_id
    }
}

impl ForOwner for DemoRequest {
    const WHAT: &'static str = "demonstration";
    fn task_id(&self) -> u64 {
        self.task_id
    }
}

struct Queued<M: ForOwner> {
    msg: Box<M>,
    pending: Option<Pending<M, OutcomeAck>>,
    sent_at: Instant,
    next_try: Instant,
    backoff: Duration,
    attempts: u32,
}

impl<M: ForOwner> Queued<M> {
    fn new(msg: Box<M>) -> Self {
        let now = Instant::now();
        Self {
            msg,
            pending: None,
            sent_at: now,
            next_try: now,
            backoff: OUTCOME_RETRY_MIN,
            attempts: 0,
        }
    }

    fn retry_later(&mut self, why: &str) {
        self.pending = None;
        self.next_try = Instant::now() + self.backoff;
        let (task, what) = (self.msg.task_id(), M::WHAT);
        if self.attempts == 1 {
            tracing::warn!(task, what, why, retry_in = ?self.backoff, "not acknowledged by the store owner yet; kept queued");
        } else {
            tracing::debug!(task, what, why, attempts = self.attempts, retry_in = ?self.backoff, "still queued for the store owner");
        }
        self.backoff = (self.backoff * 2).min(OUTCOME_RETRY_MAX);
    }
}

/// Messages for the store owner, oldest first, each re-sent until acknowledged.
struct Outbox<M: ForOwner>(VecDeque<Queued<M>>);

impl<M: ForOwner> Outbox<M> {
    fn next_retry(&self, now: Instant) -> Option<Duration> {
        self.0
            .iter()
            .filter(|q| q.pending.is_none())
            .map(|q| q.next_try.saturating_duration_since(now))
            .min()
    }

    /// Reads acknowledgements and (re)sends what is due; returns how many were acknowledged.
    fn deliver(&mut self, client: &Client<M, OutcomeAck>) -> u64 {
        let now = Instant::now();
        let mut in_flight = self.0.iter().filter(|q| q.pending.is_some()).count();
        let mut done = Vec::new();
        for (i, q) in self.0.iter_mut().enumerate() {
            let task = q.msg.task_id();
            if let Some(p) = &q.pending {
                match client.try_response(p) {
                    Ok(Some(ack)) if ack.task_id == task => match ack.status() {
                        Ok(AckStatus::Stored) | Ok(AckStatus::Duplicate) => {
                            tracing::info!(
                                task,
                                what = M::WHAT,
                                attempts = q.attempts,
                                "stored by the store owner"
                            );
                            done.push(i);
                        }
                        Ok(AckStatus::NotKept) => {
                            tracing::info!(
                                task,
                                what = M::WHAT,
                                "the store owner keeps no record of it (a task it did not adapt)"
                            );
                            done.push(i);
                        }
                        Ok(AckStatus::Rejected) | Err(_) => {
                            tracing::error!(
                                task,
                                what = M::WHAT,
                                "the store owner refused it; dropped (its log says why)"
                            );
                            done.push(i);
                        }
                    },
                    Ok(Some(ack)) => {
                        tracing::warn!(
                            task,
                            what = M::WHAT,
                            acked = ack.task_id,
                            "ack for another task"
                        );
                        q.retry_later("ack for another task");
                    }
                    Ok(None) if q.sent_at.elapsed() > OUTCOME_ACK_TIMEOUT => {
                        q.retry_later("no answer");
                    }
                    Ok(None) => {}
                    Err(IpcError::NoResponse { .. }) => q.retry_later("no store owner answered"),
                    Err(e) => q.retry_later(&e.to_string()),
                }
                if q.pending.is_none() {
                    in_flight -= 1;
                }
            } else if now >= q.next_try && in_flight < OUTCOMES_IN_FLIGHT {
                q.attempts += 1;
                match client.send(&q.msg) {
                    Ok(p) => {
                        q.pending = Some(p);
                        q.sent_at = Instant::now();
                        in_flight += 1;
                    }
                    Err(e) => q.retry_later(&e.to_string()),
                }
            }
        }
        for i in done.iter().rev() {
            self.0.remove(*i);
        }
        done.len() as u64
    }

    fn log_lost(&self) {
        for q in &self.0 {
            tracing::error!(
                task = q.msg.task_id(),
                what = M::WHAT,
                "stopping with it unacknowledged: it is lost"
            );
        }
    }
}

/// The store owner's two services, as the recognizer's clients.
pub struct OwnerClients {
    outcomes: Client<TaskOutcome, OutcomeAck>,
    demos: Client<DemoRequest, OutcomeAck>,
}

impl OwnerClients {
    pub fn open(rt: &Runtime) -> Result<Self, IpcError> {
        let ep = rt.endpoints();
        Ok(Self {
            outcomes: ep.outcome_client()?,
            demos: ep.demo_client()?,
        })
    }

    fn drain_events(&self) {
        let _ = self.outcomes.drain_events();
        let _ = self.demos.drain_events();
    }
}

/// The recognizer's state between wake-ups.
pub struct Service {
    models: Models,
    config: ServeConfig,
    tasks: BTreeMap<u64, Active>,
    seen: HashSet<u64>,
    lingering: VecDeque<(Instant, Sender<Posterior>)>,
    outbox: Outbox<TaskOutcome>,
    demos: Outbox<DemoRequest>,
    arrivals: Arrivals,
    pub stats: Stats,
}

impl Service {
    pub fn new(models: Models, config: ServeConfig) -> Self {
        Self {
            models,
            config: config.clone(),
            tasks: BTreeMap::new(),
            seen: HashSet::new(),
            lingering: VecDeque::new(),
            outbox: Outbox(VecDeque::new()),
            demos: Outbox(VecDeque::new()),
            arrivals: Arrivals::new(config.spin),
            stats: Stats::default(),
        }
    }

    /// Runs until SIGINT/SIGTERM. `on_ready` is called once every port exists.
    pub fn run(&mut self, rt: &mut Runtime, on_ready: impl FnOnce()) -> anyhow::Result<()> {
        let server = rt.endpoints().recognize_server()?;
        let outcomes = OwnerClients::open(rt)?;
        rt.beat_now(ProcessState::Ready);
        on_ready();
        let mut stop = false;
        let mut woken: Vec<u64> = Vec::new();
        let mut last_sweep = Instant::now();
        while !stop {
            // The WaitSet borrows the listeners; it is rebuilt whenever the tasks change.
            let feeds: Vec<(u64, Rc<Receiver<FeedObservation>>)> = self
                .tasks
                .iter()
                .map(|(&id, a)| (id, a.feed.clone()))
                .collect();
            let waitset = WaitSetBuilder::new().create::<Ipc>()?;
            let _g_server = waitset.attach_notification(server.listener())?;
            let _g_outcome = waitset.attach_notification(outcomes.outcomes.listener())?;
            let _g_demo = waitset.attach_notification(outcomes.demos.listener())?;
            let g_feeds = feeds
                .iter()
                .map(|(_, f)| waitset.attach_notification(f.listener()))
                .collect::<Result<Vec<_>, _>>()?;
            // which task's feed each attachment is
            let task_of: HashMap<WaitSetAttachmentId<Ipc>, u64> = g_feeds
                .iter()
                .zip(&feeds)
                .map(|(g, (id, _))| (WaitSetAttachmentId::from_guard(g), *id))
                .collect();
            loop {
                let timeout = self.wait_timeout();
                woken.clear();
                let r = waitset.wait_and_process_once_with_timeout(
                    |a| {
                        if let Some(&id) = task_of.get(&a) {
                            woken.push(id);
                        }
                        CallbackProgression::Continue
                    },
                    timeout,
                )?;
                // `Interrupt` is any signal, SIGCONT after a SIGSTOP included: only a
                // termination request (SIGINT/SIGTERM, sticky in `stop_requested`) stops.
                if matches!(r, WaitSetRunResult::TerminationRequest) || rt.stop_requested() {
                    stop = true;
                    break;
                }
                let seen = self.stats.observations;
                let sweep = last_sweep.elapsed() >= SWEEP_PERIOD;
                if sweep {
                    last_sweep = Instant::now();
                }
                let changed = self.step_with(
                    rt,
                    &server,
                    &outcomes,
                    if sweep {
                        Feeds::All
                    } else {
                        Feeds::Woken(&woken)
                    },
                    sweep,
                );
                rt.beat(if self.tasks.is_empty() {
                    ProcessState::Ready
                } else {
                    ProcessState::Busy
                });
                let took = self.stats.observations != seen;
                if took {
                    self.arrivals.took(Instant::now());
                }
                if changed || (took && self.spin_for_observations(rt, &server, &outcomes)) {
                    break;
                }
            }
        }
        rt.beat_now(ProcessState::Stopping);
        self.flush_on_stop(rt, &outcomes);
        Ok(())
    }

    /// Polls (no sleep) for [`ServeConfig::spin`] after the last observation taken; true when
    /// the task set changed (the WaitSet must be rebuilt).
    fn spin_for_observations(
        &mut self,
        rt: &mut Runtime,
        server: &Server<RecognitionTask, TaskAck>,
        outcomes: &OwnerClients,
    ) -> bool {
        if self.tasks.is_empty()
            || self.tasks.len() > SPIN_MAX_TASKS
            || !self.arrivals.worth_polling()
        {
            return false;
        }
        let mut last = Instant::now();
        let mut until = last + self.config.spin;
        while Instant::now() < until && !rt.stop_requested() {
            let seen = self.stats.observations;
            if self.step_with(rt, server, outcomes, Feeds::All, false) {
                return true;
            }
            rt.beat(ProcessState::Busy);
            if self.stats.observations != seen {
                let now = Instant::now();
                self.arrivals.took(now);
                if !self.arrivals.worth_polling() {
                    return false;
                }
                until = now + self.config.spin;
                last = now;
            } else {
                gdgr_msg::qos::pause_while_polling(last.elapsed());
            }
        }
        false
    }

    fn wait_timeout(&self) -> Duration {
        let now = Instant::now();
        let next_retry = [self.outbox.next_retry(now), self.demos.next_retry(now)]
            .into_iter()
            .flatten()
            .min()
            .unwrap_or(HEARTBEAT_PERIOD);
        next_retry.min(HEARTBEAT_PERIOD)
    }

    /// Handles everything that is ready, every feed included; returns whether the set of tasks
    /// changed.
    pub fn step(
        &mut self,
        rt: &Runtime,
        server: &Server<RecognitionTask, TaskAck>,
        outcomes: &OwnerClients,
    ) -> bool {
        self.step_with(rt, server, outcomes, Feeds::All, true)
    }

    /// One pass: the task starts, the `feeds` given, the owner's answers; `sweep` also ends
    /// idle tasks and connects late watchers of finished ones (every feed must be in `feeds`).
    fn step_with(
        &mut self,
        rt: &Runtime,
        server: &Server<RecognitionTask, TaskAck>,
        outcomes: &OwnerClients,
        feeds: Feeds,
        sweep: bool,
    ) -> bool {
        let _ = server.drain_events();
        outcomes.drain_events();
        let mut changed = self.serve_requests(rt, server);
        changed |= self.follow_feeds(feeds, sweep);
        self.deliver(outcomes);
        if sweep {
            let now = Instant::now();
            while self
                .lingering
                .front()
                .is_some_and(|(t, _)| now.duration_since(*t) > POSTERIOR_LINGER)
            {
                self.lingering.pop_front();
            }
            for (_, s) in &self.lingering {
                // hands the final posterior (history 1) to watchers that arrived after the end
                let _ = s.update_connections();
            }
        }
        changed
    }

    fn serve_requests(&mut self, rt: &Runtime, server: &Server<RecognitionTask, TaskAck>) -> bool {
        let mut changed = false;
        loop {
            let req = match server.try_receive() {
                Ok(Some(r)) => r,
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!(error = %e, "recognize: receive failed");
                    break;
                }
            };
            let task = *req.payload();
            let id = task.task_id;
            if !self.config.serves(id) {
                // another worker's: it answers (dropping it here notifies nobody)
                self.stats.other_workers += 1;
                tracing::debug!(
                    task = id,
                    worker = self.config.worker,
                    workers = self.config.workers,
                    "recognize: another worker's task"
                );
                drop(req);
                continue;
            }
            let ack = if self.seen.contains(&id) {
                self.stats.duplicates += 1;
                tracing::info!(
                    task = id,
                    "recognize: duplicate task id (running or finished); nothing new started"
                );
                TaskAck::new(id, RequestStatus::Duplicate, 0)
            } else {
                match self.accept(rt, &task) {
                    Ok(()) => {
                        changed = true;
                        TaskAck::new(id, RequestStatus::Accepted, 0)
                    }
                    Err(e) => {
                        self.stats.rejected_tasks += 1;
                        tracing::warn!(
                            task = id,
                            error = format!("{e:#}"),
                            "recognize: task rejected"
                        );
                        // a refusal says why; a failure to open the task's services gives no reason
                        match e.downcast_ref::<TaskRefusal>() {
                            Some(r) => TaskAck::rejected(id, r.rejection()),
                            None => TaskAck::new(id, RequestStatus::Rejected, 0),
                        }
                    }
                }
            };
            if let Err(e) = server.respond(req, &ack) {
                tracing::warn!(task = id, error = %e, "recognize: could not answer (client gone?)");
            }
        }
        changed
    }

    fn accept(&mut self, rt: &Runtime, task: &RecognitionTask) -> anyhow::Result<()> {
        let live = LiveTask::new(task, &self.models)?;
        let id = task.task_id;
        let ep = rt.endpoints();
        let feed = Rc::new(ep.feed_receiver(id)?);
        let posterior = ep.posterior_sender(id)?;
        self.seen.insert(id);
        self.stats.accepted += 1;
        tracing::info!(
            task = id,
            goals = live.n_goals(),
            passes = live.model().passes(),
            states_only = task.flags & RecognitionTask::STATES_ONLY != 0,
            agent = live.agent(),
            observer_demos = ?live.observer_demos(),
            "recognize: task accepted"
        );
        self.tasks.insert(
            id,
            Active {
                live,
                feed,
                posterior,
                wire_rejections_seen: 0,
                last_seq: 0,
                lost: 0,
            },
        );
        Ok(())
    }

    /// Takes every queued observation of every task; ends tasks at end of trace or when idle.
    /// Every feed's pending wake-ups are consumed first (`drain_all`), or only those of the feeds
    /// that had samples (a wake-up left pending wakes the next wait, which drains it).
    fn follow_feeds(&mut self, feeds: Feeds, sweep: bool) -> bool {
        let mut ended: Vec<(u64, End)> = Vec::new();
        let idle_timeout = sweep.then_some(self.config.idle_timeout);
        match feeds {
            Feeds::All => {
                for (&id, a) in self.tasks.iter_mut() {
                    if let Some(end) = follow_feed(id, a, &mut self.stats, false, idle_timeout) {
                        ended.push((id, end));
                    }
                }
            }
            Feeds::Woken(ids) => {
                for &id in ids {
                    // a task that ended in this pass is gone
                    if let Some(a) = self.tasks.get_mut(&id)
                        && let Some(end) = follow_feed(id, a, &mut self.stats, true, idle_timeout)
                    {
                        ended.push((id, end));
                    }
                }
            }
        }
        for (id, end) in &ended {
            self.finish(*id, *end);
        }
        !ended.is_empty()
    }

    fn finish(&mut self, id: u64, end: End) {
        let Some(a) = self.tasks.remove(&id) else {
            return;
        };
        self.stats.finished += 1;
        match a.live.posterior(Posterior::FINAL) {
            Ok(p) => {
                if let Err(e) = a.posterior.send(&p) {
                    tracing::warn!(task = id, error = %e, "final posterior not published");
                }
            }
            Err(e) => tracing::error!(task = id, error = %e, "final posterior invalid"),
        }
        match a.live.outcome() {
            Ok(o) => {
                let (in_wall, too_fast) = a.live.n_implausible();
                tracing::info!(
                    task = id,
                    recognized = o.recognized_goal,
                    confidence = o.confidence,
                    observations = o.n_observations,
                    rejected = o.n_rejected,
                    implausible_in_wall = in_wall,
                    implausible_too_fast = too_fast,
                    lost = a.lost,
                    settled_after = o.settled_after,
                    ended = ?end,
                    "task finished"
                );
                self.outbox.0.push_back(Queued::new(Box::new(o)));
            }
            Err(e) => tracing::error!(task = id, error = %e, "outcome invalid; not sent"),
        }
        match a.live.demonstration() {
            // a trace its producer gave up teaches the store nothing (docs/WIRE.md)
            _ if end == End::Aborted => {}
            Some(Ok(d)) => self.demos.0.push_back(Queued::new(d)),
            Some(Err(e)) => {
                tracing::error!(task = id, error = %e, "demonstration invalid; not sent")
            }
            None => {}
        }
        self.lingering.push_back((Instant::now(), a.posterior));
    }

    fn deliver(&mut self, owner: &OwnerClients) {
        self.stats.outcomes_acked += self.outbox.deliver(&owner.outcomes);
        self.stats.demos_acked += self.demos.deliver(&owner.demos);
    }

    fn flush_on_stop(&mut self, rt: &mut Runtime, owner: &OwnerClients) {
        let ids: Vec<u64> = self.tasks.keys().copied().collect();
        for id in ids {
            self.finish(id, End::Stopped);
        }
        let deadline = Instant::now() + SHUTDOWN_FLUSH;
        while !(self.outbox.0.is_empty() && self.demos.0.is_empty()) && Instant::now() < deadline {
            self.deliver(owner);
            let _ = owner
                .outcomes
                .listener()
                .timed_wait(|_| {}, Duration::from_millis(25));
            let _ = owner
                .demos
                .listener()
                .timed_wait(|_| {}, Duration::from_millis(25));
            rt.beat(ProcessState::Stopping);
        }
        self.outbox.log_lost();
        self.demos.log_lost();
    }

    /// Tasks being followed.
    pub fn active(&self) -> usize {
        self.tasks.len()
    }

    /// Outcomes waiting for an acknowledgement.
    pub fn queued_outcomes(&self) -> usize {
        self.outbox.0.len()
    }

    /// Demonstrations (traces for the store owner) waiting for an acknowledgement.
    pub fn queued_demonstrations(&self) -> usize {
        self.demos.0.len()
    }
}
