//! The supervisor's children as a state machine, without processes: the caller spawns, kills and
//! reaps, and tells the table what happened; the table says what to do next and when.
//!
//! Per child: `Waiting` (to be started at a time) -> `Running` (a pid, beats) -> exit ->
//! `Waiting` again after the restart policy's delay, or `Down` (given up, bad input, stopped,
//! finished). A running child silent for longer than the heartbeat timeout (or that never beat
//! within it of its start) is to be killed; its exit then goes through the same restart policy.
//!
//! A job deployment (`gdgr train`) has a finishing child (`finish = true`): its exit with code 0
//! ends the deployment ([`Ending::Finished`]); any child down for good (restart limit, bad input)
//! ends it too, as a failure ([`Ending::Failed`]), since the job can no longer finish. A service
//! deployment (no finishing child) only ends on a stop signal and runs on without a child that is
//! down for good.

use std::fmt;
use std::time::{Duration, Instant};

use gdgr_msg::{ChildStatus, Health, ProcessKind, ProcessState};

use gdgr_service::deployment::kind_name;
use gdgr_service::restart::{Decision, FailureHistory, RestartPolicy};

/// Index of a child in the table.
pub type Slot = usize;

/// How a process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExitInfo {
    Code(i32),
    Signal(i32),
    /// `wait` itself failed; treated as a crash.
    Unknown,
}

impl ExitInfo {
    /// As in [`ChildStatus::last_exit_code`]: the code, or -2 for a signal (and unknown).
    pub fn status_code(self) -> i32 {
        match self {
            ExitInfo::Code(c) => c,
            ExitInfo::Signal(_) | ExitInfo::Unknown => -2,
        }
    }
}

impl fmt::Display for ExitInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ExitInfo::Code(c) => write!(f, "exit code {c}"),
            ExitInfo::Signal(s) => write!(f, "signal {s}"),
            ExitInfo::Unknown => write!(f, "unknown status"),
        }
    }
}

/// Why a child is down for good.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DownReason {
    /// It failed `limit` times within the restart window.
    GaveUp { failures: u32 },
    /// It exited with code 2 (bad input): a restart would fail the same way.
    BadInput,
    /// The supervisor is stopping.
    Stopped,
    /// It exited with code 0 and it finishes the deployment.
    Finished,
    /// It finishes the deployment and exited with code [`gdgr_service::exit::STOPPED`]: a
    /// signal from outside (not the supervisor's stop) stopped it before it finished its work.
    StoppedEarly,
}

impl fmt::Display for DownReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DownReason::GaveUp { failures } => {
                write!(f, "failed {failures} times within the restart window")
            }
            DownReason::BadInput => {
                write!(
                    f,
                    "exited with code 2 (bad input: its arguments or configuration)"
                )
            }
            DownReason::Stopped => write!(f, "stopped"),
            DownReason::Finished => write!(f, "finished (exit code 0)"),
            DownReason::StoppedEarly => write!(
                f,
                "was stopped by a signal before it finished (exit code {})",
                gdgr_service::exit::STOPPED
            ),
        }
    }
}

/// How a deployment ends other than by a stop signal.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Ending {
    /// The finishing child of `slot` exited with code 0: the job is done.
    Finished { slot: Slot },
    /// The finishing child of `slot` was stopped from outside before it finished (exit code
    /// [`gdgr_service::exit::STOPPED`]): the job ends unfinished (resumable).
    StoppedEarly { slot: Slot },
    /// In a job deployment, the child of `slot` is down for good: the job cannot finish.
    /// `last_exit`: its last exit status (none if it never started).
    Failed {
        slot: Slot,
        reason: DownReason,
        last_exit: Option<ExitInfo>,
    },
}

#[derive(Debug, Clone, PartialEq)]
enum Run {
    Waiting {
        at: Instant,
    },
    Running {
        pid: u32,
        since: Instant,
        beat: Option<Instant>,
        /// Killed for silence, exit pending.
        killed_hung: bool,
        /// Sent SIGTERM by the supervisor's stop, exit pending.
        terminated: bool,
    },
    Down(DownReason),
}

#[derive(Debug, Clone)]
struct Child {
    kind: ProcessKind,
    instance: u32,
    run: Run,
    restarts: u32,
    spawns: u32,
    last_exit_code: i32,
    last_state: Option<ProcessState>,
    last_beat: Option<Instant>,
    last_exit: Option<ExitInfo>,
    failures: FailureHistory,
    /// Its exit with code 0 ends the deployment.
    finish: bool,
}

/// What the caller must do now.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Action {
    /// Start the child of this slot (then call [`ChildTable::spawned`] or
    /// [`ChildTable::spawn_failed`]). `restart` is its restart number, 0 for the first start.
    Spawn { slot: Slot, restart: u32 },
    /// SIGKILL this pid: silent for `silent`.
    KillHung {
        slot: Slot,
        pid: u32,
        silent: Duration,
    },
}

/// What became of an exit.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ExitOutcome {
    /// Restart after `delay`.
    Restart {
        delay: Duration,
        failures: u32,
    },
    Down(DownReason),
    /// Not the current incarnation's pid, or already handled: nothing changed.
    Ignored,
}

/// The children and the restart policy.
#[derive(Debug, Clone)]
pub struct ChildTable {
    children: Vec<Child>,
    policy: RestartPolicy,
    heartbeat_timeout: Duration,
    /// Silence is counted from here at the earliest: the supervisor itself was not running
    /// before it ([`ChildTable::resumed_after_pause`]).
    grace_from: Option<Instant>,
    stopping: bool,
    ending: Option<Ending>,
}

impl ChildTable {
    /// Every child `Waiting` to be started at `now`.
    pub fn new(
        children: &[(ProcessKind, u32)],
        policy: RestartPolicy,
        heartbeat_timeout: Duration,
        now: Instant,
    ) -> Self {
        let children = children
            .iter()
            .map(|&(kind, instance)| Child {
                kind,
                instance,
                run: Run::Waiting { at: now },
                restarts: 0,
                spawns: 0,
                last_exit_code: -1,
                last_state: None,
                last_beat: None,
                last_exit: None,
                failures: FailureHistory::default(),
                finish: false,
            })
            .collect();
        Self {
            children,
            policy,
            heartbeat_timeout,
            grace_from: None,
            stopping: false,
            ending: None,
        }
    }

    /// The supervisor itself did not run until `now` (it was stopped with SIGSTOP, or the
    /// machine slept): its children's silence meanwhile says nothing about them, so every
    /// heartbeat deadline starts again from `now`. A child that stays silent for the timeout
    /// after it is still killed as hung.
    pub fn resumed_after_pause(&mut self, now: Instant) {
        self.grace_from = Some(now);
    }

    /// When a running child last showed it was alive, as far as silence is counted: its last
    /// beat (or its start), but never before the supervisor's own resume.
    fn alive_at(&self, since: Instant, beat: Option<Instant>) -> Instant {
        let last = beat.unwrap_or(since);
        self.grace_from.map_or(last, |g| last.max(g))
    }

    /// Makes the children of `kind` finishing ones (`finish = true`): the table is then a job's.
    pub fn finishing(mut self, kind: ProcessKind) -> Self {
        for c in self.children.iter_mut().filter(|c| c.kind == kind) {
            c.finish = true;
        }
        self
    }

    /// Whether a child's clean exit ends the deployment.
    pub fn is_job(&self) -> bool {
        self.children.iter().any(|c| c.finish)
    }

    /// How the deployment ended, once it did (the caller then stops the others and exits).
    pub fn ending(&self) -> Option<&Ending> {
        self.ending.as_ref()
    }

    /// A child down for good: in a job deployment, the end (the first one is kept).
    fn down_for_good(&mut self, slot: Slot, reason: DownReason) -> ExitOutcome {
        if self.is_job() && self.ending.is_none() {
            self.ending = Some(Ending::Failed {
                slot,
                reason: reason.clone(),
                last_exit: self.children[slot].last_exit,
            });
        }
        ExitOutcome::Down(reason)
    }

    pub fn len(&self) -> usize {
        self.children.len()
    }

    pub fn is_empty(&self) -> bool {
        self.children.is_empty()
    }

    /// `simulator-1` and the like.
    pub fn name(&self, slot: Slot) -> String {
        let c = &self.children[slot];
        format!("{}-{}", kind_name(c.kind), c.instance)
    }

    pub fn kind(&self, slot: Slot) -> ProcessKind {
        self.children[slot].kind
    }

    pub fn instance(&self, slot: Slot) -> u32 {
        self.children[slot].instance
    }

    pub fn restarts(&self, slot: Slot) -> u32 {
        self.children[slot].restarts
    }

    /// The pid of the running incarnation.
    pub fn pid(&self, slot: Slot) -> Option<u32> {
        match self.children[slot].run {
            Run::Running { pid, .. } => Some(pid),
            _ => None,
        }
    }

    pub fn is_stopping(&self) -> bool {
        self.stopping
    }

    /// The child started as `pid`.
    pub fn spawned(&mut self, slot: Slot, pid: u32, now: Instant) {
        let c = &mut self.children[slot];
        c.run = Run::Running {
            pid,
            since: now,
            beat: None,
            killed_hung: false,
            terminated: false,
        };
        c.last_state = None;
    }

    /// The spawn failed (missing binary, no resources): a failure like a crash.
    pub fn spawn_failed(&mut self, slot: Slot, now: Instant) -> ExitOutcome {
        self.fail(slot, now)
    }

    fn fail(&mut self, slot: Slot, now: Instant) -> ExitOutcome {
        let c = &mut self.children[slot];
        if self.stopping {
            c.run = Run::Down(DownReason::Stopped);
            return ExitOutcome::Down(DownReason::Stopped);
        }
        match self.policy.on_failure(&mut c.failures, now) {
            Decision::Restart(delay) => {
                c.run = Run::Waiting { at: now + delay };
                ExitOutcome::Restart {
                    delay,
                    failures: c.failures.recent(self.policy.window, now),
                }
            }
            Decision::GiveUp { failures } => {
                c.run = Run::Down(DownReason::GaveUp { failures });
                self.down_for_good(slot, DownReason::GaveUp { failures })
            }
        }
    }

    /// A heartbeat from `pid`; returns the slot it belongs to, if any.
    pub fn beat(&mut self, pid: u32, state: ProcessState, now: Instant) -> Option<Slot> {
        let slot = self
            .children
            .iter()
            .position(|c| matches!(c.run, Run::Running { pid: p, .. } if p == pid))?;
        let c = &mut self.children[slot];
        if let Run::Running { beat, .. } = &mut c.run {
            *beat = Some(now);
        }
        c.last_beat = Some(now);
        c.last_state = Some(state);
        Some(slot)
    }

    /// The process `pid` of `slot` exited.
    pub fn exited(&mut self, slot: Slot, pid: u32, info: ExitInfo, now: Instant) -> ExitOutcome {
        let c = &mut self.children[slot];
        match c.run {
            Run::Running { pid: p, .. } if p == pid => {}
            _ => return ExitOutcome::Ignored,
        }
        c.last_exit_code = info.status_code();
        c.last_exit = Some(info);
        if self.stopping {
            c.run = Run::Down(DownReason::Stopped);
            return ExitOutcome::Down(DownReason::Stopped);
        }
        if c.finish && info == ExitInfo::Code(0) {
            c.run = Run::Down(DownReason::Finished);
            self.ending.get_or_insert(Ending::Finished { slot });
            return ExitOutcome::Down(DownReason::Finished);
        }
        if c.finish && info == ExitInfo::Code(gdgr_service::exit::STOPPED as i32) {
            c.run = Run::Down(DownReason::StoppedEarly);
            self.ending.get_or_insert(Ending::StoppedEarly { slot });
            return ExitOutcome::Down(DownReason::StoppedEarly);
        }
        if info == ExitInfo::Code(gdgr_service::exit::INPUT as i32) {
            c.run = Run::Down(DownReason::BadInput);
            return self.down_for_good(slot, DownReason::BadInput);
        }
        self.fail(slot, now)
    }

    /// What is due at `now`: spawns whose backoff ended, kills of silent children. Marks them
    /// (a kill is returned once; a spawn moves the child out of `Waiting` until
    /// [`ChildTable::spawned`]/[`ChildTable::spawn_failed`]).
    pub fn due(&mut self, now: Instant) -> Vec<Action> {
        let mut actions = Vec::new();
        if self.stopping {
            return actions;
        }
        let timeout = self.heartbeat_timeout;
        let grace_from = self.grace_from;
        for (slot, c) in self.children.iter_mut().enumerate() {
            match &mut c.run {
                Run::Waiting { at } if *at <= now => {
                    let restart = c.spawns;
                    c.spawns += 1;
                    if restart > 0 {
                        c.restarts += 1;
                    }
                    // Until the caller reports the spawn, the child is not due again.
                    *at = now + Duration::from_secs(86_400 * 365);
                    actions.push(Action::Spawn { slot, restart });
                }
                Run::Running {
                    pid,
                    since,
                    beat,
                    killed_hung,
                    ..
                } if !*killed_hung => {
                    let last = beat.unwrap_or(*since);
                    let last = grace_from.map_or(last, |g| last.max(g));
                    let silent = now.saturating_duration_since(last);
                    if silent > timeout {
                        *killed_hung = true;
                        actions.push(Action::KillHung {
                            slot,
                            pid: *pid,
                            silent,
                        });
                    }
                }
                _ => {}
            }
        }
        actions
    }

    /// The earliest time [`ChildTable::due`] may have something to do.
    pub fn next_deadline(&self) -> Option<Instant> {
        if self.stopping {
            return None;
        }
        self.children
            .iter()
            .filter_map(|c| match &c.run {
                Run::Waiting { at } => Some(*at),
                Run::Running {
                    since,
                    beat,
                    killed_hung: false,
                    ..
                } => Some(
                    self.alive_at(*since, *beat)
                        + self.heartbeat_timeout
                        + Duration::from_millis(1),
                ),
                _ => None,
            })
            .min()
    }

    /// Starts the stop: nothing is spawned or killed for silence any more; children waiting for a
    /// restart go down.
    pub fn begin_stop(&mut self) {
        self.stopping = true;
        for c in &mut self.children {
            if matches!(c.run, Run::Waiting { .. }) {
                c.run = Run::Down(DownReason::Stopped);
            }
        }
    }

    /// Running children of `kind` not yet sent SIGTERM; marks them as sent.
    pub fn terminate(&mut self, kind: ProcessKind) -> Vec<(Slot, u32)> {
        let mut out = Vec::new();
        for (slot, c) in self.children.iter_mut().enumerate() {
            if c.kind != kind {
                continue;
            }
            if let Run::Running {
                pid, terminated, ..
            } = &mut c.run
                && !*terminated
            {
                *terminated = true;
                out.push((slot, *pid));
            }
        }
        out
    }

    /// Running children of `kind` (slot, pid).
    pub fn running(&self, kind: Option<ProcessKind>) -> Vec<(Slot, u32)> {
        self.children
            .iter()
            .enumerate()
            .filter(|(_, c)| kind.is_none_or(|k| c.kind == k))
            .filter_map(|(slot, c)| match c.run {
                Run::Running { pid, .. } => Some((slot, pid)),
                _ => None,
            })
            .collect()
    }

    /// Every child's status at `now`, in table order.
    pub fn status(&self, now: Instant) -> Vec<ChildStatus> {
        self.children
            .iter()
            .map(|c| {
                let (pid, uptime, health) = match &c.run {
                    Run::Running {
                        pid,
                        since,
                        beat,
                        killed_hung,
                        ..
                    } => {
                        let last = self.alive_at(*since, *beat);
                        let health = if *killed_hung
                            || now.saturating_duration_since(last) > self.heartbeat_timeout
                        {
                            Health::Hung
                        } else if beat.is_none() {
                            Health::Starting
                        } else {
                            Health::Up
                        };
                        (*pid, now.saturating_duration_since(*since), health)
                    }
                    Run::Waiting { .. } if c.spawns == 0 => (0, Duration::ZERO, Health::Starting),
                    Run::Waiting { .. } => (0, Duration::ZERO, Health::Restarting),
                    Run::Down(_) => (0, Duration::ZERO, Health::Down),
                };
                ChildStatus {
                    uptime_millis: uptime.as_millis() as u64,
                    last_beat_age_millis: c.last_beat.map_or(u64::MAX, |b| {
                        now.saturating_duration_since(b).as_millis() as u64
                    }),
                    pid,
                    instance: c.instance,
                    restarts: c.restarts,
                    last_exit_code: c.last_exit_code,
                    kind: c.kind.code(),
                    state: c.last_state.map_or(0, |s| s.code()),
                    health: health.code(),
                    reserved: [0; 5],
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gdgr_msg::Validate;

    const HB: Duration = Duration::from_secs(2);

    fn table(t0: Instant) -> ChildTable {
        ChildTable::new(
            &[(ProcessKind::Adapter, 0), (ProcessKind::Simulator, 0)],
            RestartPolicy {
                initial: Duration::from_millis(100),
                max: Duration::from_secs(1),
                multiplier: 2.0,
                limit: 3,
                window: Duration::from_secs(60),
            },
            HB,
            t0,
        )
    }

    fn health(t: &ChildTable, slot: Slot, now: Instant) -> Health {
        t.status(now)[slot].health().unwrap()
    }

    /// The supervisor stopped (SIGSTOP) longer than the heartbeat timeout together with its
    /// children: on resume nobody is killed for the silence of the pause, and a child that
    /// stays silent for a timeout after the resume still is.
    #[test]
    fn a_pause_of_the_supervisor_itself_kills_nobody() {
        let t0 = Instant::now();
        let ms = |m| t0 + Duration::from_millis(m);
        let mut t = table(t0);
        t.due(t0);
        t.spawned(0, 100, t0);
        t.spawned(1, 101, t0);
        t.beat(100, ProcessState::Ready, ms(10));
        t.beat(101, ProcessState::Ready, ms(10));
        // without the resume, 10 s of silence kills both
        let mut unpaused = t.clone();
        assert_eq!(unpaused.due(ms(10_000)).len(), 2);
        t.resumed_after_pause(ms(10_000));
        assert!(
            t.due(ms(10_000)).is_empty(),
            "killed for the pause's silence"
        );
        assert_eq!(health(&t, 0, ms(10_000)), Health::Up);
        assert!(t.next_deadline().unwrap() > ms(10_000) + HB);
        t.beat(100, ProcessState::Ready, ms(10_500));
        // child 1 stays silent for a whole timeout after the resume: hung
        assert_eq!(
            t.due(ms(10_000) + HB + Duration::from_millis(1)),
            vec![Action::KillHung {
                slot: 1,
                pid: 101,
                silent: HB + Duration::from_millis(1)
            }]
        );
    }

    #[test]
    fn start_beat_crash_restart_give_up() {
        let t0 = Instant::now();
        let ms = |m| t0 + Duration::from_millis(m);
        let mut t = table(t0);
        assert_eq!(
            t.due(t0),
            vec![
                Action::Spawn {
                    slot: 0,
                    restart: 0
                },
                Action::Spawn {
                    slot: 1,
                    restart: 0
                }
            ]
        );
        assert!(t.due(t0).is_empty(), "a spawn is handed out once");
        t.spawned(0, 100, t0);
        t.spawned(1, 101, t0);
        assert_eq!(health(&t, 0, t0), Health::Starting);
        assert_eq!(t.beat(100, ProcessState::Ready, ms(10)), Some(0));
        assert_eq!(t.beat(999, ProcessState::Ready, ms(10)), None);
        assert_eq!(health(&t, 0, ms(20)), Health::Up);
        // A crash: restart after 100 ms, then 200 ms, then give up (limit 3).
        assert_eq!(
            t.exited(0, 100, ExitInfo::Signal(9), ms(50)),
            ExitOutcome::Restart {
                delay: Duration::from_millis(100),
                failures: 1
            }
        );
        assert_eq!(
            t.exited(0, 100, ExitInfo::Signal(9), ms(50)),
            ExitOutcome::Ignored
        );
        assert_eq!(health(&t, 0, ms(60)), Health::Restarting);
        assert!(t.next_deadline().unwrap() <= ms(150));
        assert!(t.due(ms(149)).is_empty());
        assert_eq!(
            t.due(ms(150)),
            vec![Action::Spawn {
                slot: 0,
                restart: 1
            }]
        );
        t.spawned(0, 102, ms(150));
        let st = t.status(ms(160));
        assert_eq!(
            (st[0].restarts, st[0].pid, st[0].last_exit_code),
            (1, 102, -2)
        );
        assert_eq!(
            st[0].state().unwrap(),
            None,
            "the new incarnation has not beaten"
        );
        assert!(matches!(
            t.exited(0, 102, ExitInfo::Code(1), ms(200)),
            ExitOutcome::Restart { delay, .. } if delay == Duration::from_millis(200)
        ));
        t.due(ms(400));
        t.spawned(0, 103, ms(400));
        assert_eq!(
            t.exited(0, 103, ExitInfo::Code(1), ms(500)),
            ExitOutcome::Down(DownReason::GaveUp { failures: 3 })
        );
        assert_eq!(health(&t, 0, ms(500)), Health::Down);
        for s in t.status(ms(500)) {
            s.validate().unwrap();
        }
    }

    #[test]
    fn silence_is_detected_once_and_bad_input_is_not_restarted() {
        let t0 = Instant::now();
        let s = |x| t0 + Duration::from_secs(x);
        let mut t = table(t0);
        t.due(t0);
        t.spawned(0, 100, t0);
        t.spawned(1, 101, t0);
        t.beat(100, ProcessState::Busy, s(1));
        // 101 never beats: hung 2 s after its start; 100 beat at 1 s: hung after 3 s.
        assert_eq!(t.next_deadline().unwrap(), s(2) + Duration::from_millis(1));
        let a = t.due(s(2) + Duration::from_millis(1));
        assert!(matches!(
            a[..],
            [Action::KillHung {
                slot: 1,
                pid: 101,
                ..
            }]
        ));
        assert!(
            t.due(s(2) + Duration::from_millis(2)).is_empty(),
            "killed once"
        );
        assert_eq!(health(&t, 1, s(2)), Health::Hung);
        assert_eq!(health(&t, 0, s(2)), Health::Up);
        assert_eq!(
            health(&t, 0, s(4)),
            Health::Hung,
            "silent beyond the timeout"
        );
        assert!(matches!(
            t.exited(1, 101, ExitInfo::Signal(9), s(3)),
            ExitOutcome::Restart { .. }
        ));
        assert_eq!(
            t.exited(0, 100, ExitInfo::Code(2), s(3)),
            ExitOutcome::Down(DownReason::BadInput)
        );
        assert_eq!(t.status(s(3))[0].last_exit_code, 2);
    }

    #[test]
    fn stopping_terminates_each_child_once_and_nothing_restarts() {
        let t0 = Instant::now();
        let mut t = table(t0);
        t.due(t0);
        t.spawned(0, 100, t0);
        t.spawned(1, 101, t0);
        t.exited(1, 101, ExitInfo::Signal(9), t0); // waiting for its restart
        t.begin_stop();
        assert!(t.due(t0 + Duration::from_secs(100)).is_empty());
        assert_eq!(t.next_deadline(), None);
        assert_eq!(health(&t, 1, t0), Health::Down);
        assert!(t.terminate(ProcessKind::Simulator).is_empty());
        assert_eq!(t.terminate(ProcessKind::Adapter), vec![(0, 100)]);
        assert!(t.terminate(ProcessKind::Adapter).is_empty());
        assert_eq!(t.running(None), vec![(0, 100)]);
        assert_eq!(
            t.exited(0, 100, ExitInfo::Code(0), t0),
            ExitOutcome::Down(DownReason::Stopped)
        );
        assert!(t.running(None).is_empty());
    }

    /// A job's table: a finishing learner and a simulator, restart limit 3.
    fn job(t0: Instant) -> ChildTable {
        ChildTable::new(
            &[(ProcessKind::Learner, 0), (ProcessKind::Simulator, 0)],
            table(t0).policy,
            HB,
            t0,
        )
        .finishing(ProcessKind::Learner)
    }

    #[test]
    fn a_finishing_child_exiting_0_ends_the_job_and_its_crash_is_restarted() {
        let t0 = Instant::now();
        let ms = |m| t0 + Duration::from_millis(m);
        let mut t = job(t0);
        assert!(t.is_job() && !table(t0).is_job());
        t.due(t0);
        t.spawned(0, 100, t0);
        t.spawned(1, 101, t0);
        // A crashed simulator is restarted; the job goes on.
        assert!(matches!(
            t.exited(1, 101, ExitInfo::Signal(9), ms(10)),
            ExitOutcome::Restart { .. }
        ));
        // A simulator exiting 0 is not the end either: only the finishing child's exit is.
        t.due(ms(200));
        t.spawned(1, 102, ms(200));
        assert!(matches!(
            t.exited(1, 102, ExitInfo::Code(0), ms(210)),
            ExitOutcome::Restart { .. }
        ));
        // The learner crashing is restarted too (it resumes from its checkpoint).
        assert!(matches!(
            t.exited(0, 100, ExitInfo::Code(1), ms(220)),
            ExitOutcome::Restart { .. }
        ));
        assert_eq!(t.ending(), None);
        t.due(ms(1000));
        t.spawned(0, 103, ms(1000));
        t.spawned(1, 104, ms(1000));
        assert_eq!(
            t.exited(0, 103, ExitInfo::Code(0), ms(1100)),
            ExitOutcome::Down(DownReason::Finished)
        );
        assert_eq!(t.ending(), Some(&Ending::Finished { slot: 0 }));
        assert_eq!(health(&t, 0, ms(1100)), Health::Down);
        assert_eq!(t.status(ms(1100))[0].last_exit_code, 0);
        // Then the caller stops the others: their exits are stops, the ending stays.
        t.begin_stop();
        assert_eq!(t.terminate(ProcessKind::Simulator), vec![(1, 104)]);
        assert_eq!(
            t.exited(1, 104, ExitInfo::Code(0), ms(1200)),
            ExitOutcome::Down(DownReason::Stopped)
        );
        assert_eq!(t.ending(), Some(&Ending::Finished { slot: 0 }));
    }

    #[test]
    fn a_job_fails_when_any_child_is_down_for_good_and_a_service_runs_on() {
        let t0 = Instant::now();
        let ms = |m| t0 + Duration::from_millis(m);
        // The finishing learner exits with bad input: the job fails, naming it and why.
        let mut t = job(t0);
        t.due(t0);
        t.spawned(0, 100, t0);
        t.spawned(1, 101, t0);
        assert_eq!(
            t.exited(0, 100, ExitInfo::Code(2), ms(10)),
            ExitOutcome::Down(DownReason::BadInput)
        );
        assert_eq!(
            t.ending(),
            Some(&Ending::Failed {
                slot: 0,
                reason: DownReason::BadInput,
                last_exit: Some(ExitInfo::Code(2))
            })
        );
        // A simulator failing past the restart limit (3) fails the job too.
        let mut t = job(t0);
        t.due(t0);
        t.spawned(0, 100, t0);
        let mut at = 0;
        for pid in 200..203 {
            t.due(ms(at));
            t.spawned(1, pid, ms(at));
            at += 10;
            t.exited(1, pid, ExitInfo::Signal(9), ms(at));
            at += 1000;
        }
        assert_eq!(
            t.ending(),
            Some(&Ending::Failed {
                slot: 1,
                reason: DownReason::GaveUp { failures: 3 },
                last_exit: Some(ExitInfo::Signal(9))
            })
        );
        assert_eq!(
            DownReason::GaveUp { failures: 3 }.to_string(),
            "failed 3 times within the restart window"
        );
        // A finishing child that never starts (its spawns fail) fails the job, without an exit.
        let mut t = job(t0);
        for i in 0..3 {
            t.due(ms(i * 1000));
            t.spawn_failed(0, ms(i * 1000));
        }
        assert!(matches!(
            t.ending(),
            Some(Ending::Failed {
                slot: 0,
                last_exit: None,
                ..
            })
        ));
        // In a service deployment nothing ends: an exit 0 is restarted, a bad input stays down.
        let mut t = table(t0);
        t.due(t0);
        t.spawned(0, 100, t0);
        t.spawned(1, 101, t0);
        assert!(matches!(
            t.exited(0, 100, ExitInfo::Code(0), ms(10)),
            ExitOutcome::Restart { .. }
        ));
        assert_eq!(
            t.exited(1, 101, ExitInfo::Code(2), ms(10)),
            ExitOutcome::Down(DownReason::BadInput)
        );
        assert_eq!(t.ending(), None);
    }

    #[test]
    fn a_stop_signal_before_the_finish_is_a_stop_not_an_ending() {
        let t0 = Instant::now();
        let mut t = job(t0);
        t.due(t0);
        t.spawned(0, 100, t0);
        t.spawned(1, 101, t0);
        t.begin_stop();
        t.terminate(ProcessKind::Simulator);
        t.terminate(ProcessKind::Learner);
        // The learner exits 0 after its SIGTERM (it checkpointed): stopped, not finished.
        assert_eq!(
            t.exited(0, 100, ExitInfo::Code(0), t0),
            ExitOutcome::Down(DownReason::Stopped)
        );
        assert_eq!(t.ending(), None);
    }

    #[test]
    fn a_finishing_child_stopped_from_outside_ends_the_job_unfinished() {
        use gdgr_service::exit::STOPPED;
        let t0 = Instant::now();
        let mut t = job(t0);
        t.due(t0);
        t.spawned(0, 100, t0);
        t.spawned(1, 101, t0);
        // Someone else SIGTERMs the learner: it checkpoints and exits 4, before its target.
        // Not finished, not a crash to restart: the job ends, unfinished.
        assert_eq!(
            t.exited(0, 100, ExitInfo::Code(STOPPED as i32), t0),
            ExitOutcome::Down(DownReason::StoppedEarly)
        );
        assert_eq!(t.ending(), Some(&Ending::StoppedEarly { slot: 0 }));
        // the learner is not started again
        assert!(
            !t.due(t0 + Duration::from_secs(100))
                .iter()
                .any(|a| matches!(a, Action::Spawn { slot: 0, .. }))
        );
        // A non-finishing child exiting 4 is restarted like any other exit of a service.
        assert!(matches!(
            t.exited(1, 101, ExitInfo::Code(STOPPED as i32), t0),
            ExitOutcome::Restart { .. }
        ));
        assert_eq!(t.ending(), Some(&Ending::StoppedEarly { slot: 0 }));
        // Exit 4 during the supervisor's own stop is that stop.
        let mut t = job(t0);
        t.due(t0);
        t.spawned(0, 100, t0);
        t.begin_stop();
        assert_eq!(
            t.exited(0, 100, ExitInfo::Code(STOPPED as i32), t0),
            ExitOutcome::Down(DownReason::Stopped)
        );
        assert_eq!(t.ending(), None);
    }
}
