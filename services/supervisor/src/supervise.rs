//! The supervisor proper: a current-thread tokio runtime that spawns the children, reaps them
//! (`Child::wait`), kills the silent ones, restarts with the [`ChildTable`]'s backoff, publishes
//! the status, and stops everything in order on SIGINT/SIGTERM, or when a job deployment ends
//! (its finishing child exited 0, or a child is down for good: [`Ending`]).
//!
//! iceoryx2 lives on one blocking thread (its ports are not `Send`): it owns the supervisor's
//! [`Runtime`] (its own heartbeat), receives the children's heartbeats and forwards them into a
//! tokio channel, and publishes the [`SupervisorStatus`] snapshots the tokio side hands it.
//! Neither side spins: the IPC thread blocks on the heartbeat listener (at most 100 ms, so a
//! status snapshot goes out within that), the tokio side sleeps until the next deadline of the
//! table (a restart due, a heartbeat timeout) or the next periodic status.

use std::collections::HashMap;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::sync::mpsc as std_mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
use gdgr_msg::{ChildStatus, Health, ProcessKind, ProcessState, SupervisorStatus};
use gdgr_service::deployment::{Deployment, START_ORDER, kind_name};
use gdgr_service::{Runtime, now_micros};
use tokio::signal::unix::{SignalKind, signal};

/// The supervisor's loop woke this much later than it asked to (or half the heartbeat timeout,
/// if less): it was not running (SIGSTOP, a suspended machine or VM), and its children's
/// silence meanwhile is not theirs.
const SELF_PAUSE_LATENESS: Duration = Duration::from_secs(2);
use tokio::sync::mpsc;

use crate::table::{Action, ChildTable, DownReason, Ending, ExitInfo, ExitOutcome, Slot};

/// Longest the IPC thread blocks on the heartbeat listener (bounds the status latency).
const IPC_POLL: Duration = Duration::from_millis(100);
/// How long a SIGKILLed straggler may take to be reaped before the supervisor moves on.
const REAP_TIMEOUT: Duration = Duration::from_secs(2);

/// One child to run: kind, instance, the binary's path and its extra arguments.
#[derive(Debug, Clone)]
pub struct ChildPlan {
    pub kind: ProcessKind,
    pub instance: u32,
    pub binary: PathBuf,
    pub args: Vec<String>,
    pub log_file: PathBuf,
    /// Its exit with code 0 ends the deployment.
    pub finish: bool,
}

/// Resolves every child's binary in `bin_dir` (a `binary` with a `/` is a path of its own) and
/// log file; fails (bad input) listing every missing binary.
pub fn plan(config: &Deployment, bin_dir: &Path) -> Result<Vec<ChildPlan>> {
    let mut plans = Vec::new();
    let mut missing = Vec::new();
    let log_dir = config.log_dir_path();
    for spec in config.child_specs() {
        let kind = spec.kind;
        let instance = spec.instance;
        let path = if spec.binary.contains('/') {
            PathBuf::from(&spec.binary)
        } else {
            bin_dir.join(&spec.binary)
        };
        if !path.is_file() {
            missing.push(format!(
                "children.{}.binary: {} not found",
                kind_name(kind),
                path.display()
            ));
        }
        plans.push(ChildPlan {
            kind,
            instance,
            log_file: log_dir.join(format!("{}-{instance}.log", kind_name(kind))),
            binary: path,
            args: spec.args,
            finish: spec.finish,
        });
    }
    missing.dedup();
    if !missing.is_empty() {
        return Err(gdgr_service::exit::input(format!(
            "{} (build it with `cargo build --release`, point bin_dir/--bin-dir at it, or set \
             enabled = false for that kind)",
            missing.join("; ")
        )));
    }
    Ok(plans)
}

enum Event {
    Beat {
        pid: u32,
        state: ProcessState,
    },
    Exited {
        slot: Slot,
        pid: u32,
        info: ExitInfo,
    },
    /// iceoryx2's own signal handler saw SIGINT/SIGTERM (a second path next to tokio's).
    TerminationRequested,
    IpcFailed(String),
}

enum ToIpc {
    Status(Vec<ChildStatus>),
    Stop,
}

/// Runs the supervisor until SIGINT/SIGTERM or the end of a job deployment; returns once every
/// child is gone: `Ok` for a stop or a finished job, an error naming the child for a failed job
/// (bad input when that child exited with code 2).
pub fn run(config: Deployment, plans: Vec<ChildPlan>) -> Result<()> {
    let started_micros = now_micros();
    let (ev_tx, ev_rx) = mpsc::unbounded_channel();
    let (ipc_tx, ipc_rx) = std_mpsc::channel();
    let (ready_tx, ready_rx) = std_mpsc::channel();
    let prefix = config.prefix.clone();
    let ipc_events = ev_tx.clone();
    let ipc = std::thread::Builder::new()
        .name("ipc".into())
        .spawn(move || ipc_thread(&prefix, started_micros, ipc_events, ipc_rx, ready_tx))
        .context("starting the IPC thread")?;
    match ready_rx.recv() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => return Err(anyhow!("iceoryx2 on prefix {:?}: {e}", config.prefix)),
        Err(_) => return Err(anyhow!("the IPC thread ended while starting")),
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("building the tokio runtime")?;
    let result = rt.block_on(async {
        let mut sup = Supervisor::new(&config, plans, ev_tx, ev_rx, ipc_tx.clone());
        sup.serve().await
    });
    let _ = ipc_tx.send(ToIpc::Stop);
    if ipc.join().is_err() {
        tracing::error!("the IPC thread panicked");
    }
    result
}

fn ipc_thread(
    prefix: &str,
    started_micros: u64,
    events: mpsc::UnboundedSender<Event>,
    cmds: std_mpsc::Receiver<ToIpc>,
    ready: std_mpsc::Sender<Result<(), String>>,
) {
    let opened = (|| {
        let rt = Runtime::start_with(ProcessKind::Supervisor, prefix, 0)?;
        let ep = rt.endpoints();
        let beats = ep.heartbeat_receiver()?;
        let status = ep.status_sender()?;
        Ok::<_, gdgr_msg::IpcError>((rt, beats, status))
    })();
    let (mut rt, beats, status) = match opened {
        Ok(x) => x,
        Err(e) => {
            let _ = ready.send(Err(e.to_string()));
            return;
        }
    };
    // Installs iceoryx2's SIGINT/SIGTERM handler now, before tokio registers its own (which then
    // chains to it), so both see the signal.
    let _ = rt.stop_requested();
    let _ = ready.send(Ok(()));
    let pid = std::process::id();
    let mut state = ProcessState::Ready;
    let mut told_termination = false;
    loop {
        match beats.recv_timeout(IPC_POLL) {
            Ok(first) => {
                let mut next = first;
                while let Some(s) = next {
                    let hb = *s.payload();
                    drop(s);
                    if hb.pid != pid
                        && let Ok(st) = hb.state()
                    {
                        let _ = events.send(Event::Beat {
                            pid: hb.pid,
                            state: st,
                        });
                    }
                    next = beats.try_recv().unwrap_or(None);
                }
            }
            Err(e) => {
                let _ = events.send(Event::IpcFailed(e.to_string()));
                std::thread::sleep(IPC_POLL);
            }
        }
        let mut stop = false;
        let mut newest = None;
        loop {
            match cmds.try_recv() {
                Ok(ToIpc::Status(s)) => newest = Some(s),
                Ok(ToIpc::Stop) | Err(std_mpsc::TryRecvError::Disconnected) => {
                    stop = true;
                    break;
                }
                Err(std_mpsc::TryRecvError::Empty) => break,
            }
        }
        if let Some(children) = newest {
            match SupervisorStatus::new(now_micros(), started_micros, pid, &children) {
                Ok(msg) => {
                    if let Err(e) = status.send(&msg) {
                        tracing::warn!(error = %e, "status not published");
                    }
                }
                Err(e) => tracing::error!(error = %e, "status invalid"),
            }
        }
        if stop {
            rt.beat_now(ProcessState::Stopping);
            return;
        }
        rt.beat(state);
        if !told_termination && rt.stop_requested() {
            told_termination = true;
            state = ProcessState::Draining;
            let _ = events.send(Event::TerminationRequested);
        }
    }
}

struct Supervisor {
    table: ChildTable,
    plans: Vec<ChildPlan>,
    config: Deployment,
    events_tx: mpsc::UnboundedSender<Event>,
    events: mpsc::UnboundedReceiver<Event>,
    ipc: std_mpsc::Sender<ToIpc>,
    /// Per running child: where to send a signal (its wait task sends it only while unreaped).
    signals: HashMap<Slot, mpsc::UnboundedSender<i32>>,
    next_status: Instant,
}

impl Supervisor {
    fn new(
        config: &Deployment,
        plans: Vec<ChildPlan>,
        events_tx: mpsc::UnboundedSender<Event>,
        events: mpsc::UnboundedReceiver<Event>,
        ipc: std_mpsc::Sender<ToIpc>,
    ) -> Self {
        let ids: Vec<_> = plans.iter().map(|p| (p.kind, p.instance)).collect();
        let now = Instant::now();
        let mut table =
            ChildTable::new(&ids, config.restart.clone(), config.heartbeat_timeout, now);
        for p in plans.iter().filter(|p| p.finish) {
            table = table.finishing(p.kind);
        }
        Self {
            table,
            plans,
            config: config.clone(),
            events_tx,
            events,
            ipc,
            signals: HashMap::new(),
            next_status: now,
        }
    }

    fn publish(&mut self) {
        let now = Instant::now();
        let _ = self.ipc.send(ToIpc::Status(self.table.status(now)));
        self.next_status = now + self.config.status_period;
    }

    fn health_of(&self, slot: Slot) -> (u8, u8) {
        let s = self.table.status(Instant::now());
        (s[slot].health, s[slot].state)
    }

    async fn serve(&mut self) -> Result<()> {
        let mut sigterm = signal(SignalKind::terminate()).context("installing SIGTERM handler")?;
        let mut sigint = signal(SignalKind::interrupt()).context("installing SIGINT handler")?;
        tracing::info!(
            prefix = %self.config.prefix,
            children = self.plans.len(),
            pid = std::process::id(),
            "supervisor started"
        );
        let mut expected_wake = Instant::now();
        let paused_after = SELF_PAUSE_LATENESS.min(self.config.heartbeat_timeout / 2);
        loop {
            let now = Instant::now();
            let late = now.saturating_duration_since(expected_wake);
            if late > paused_after {
                tracing::warn!(
                    late_ms = late.as_millis() as u64,
                    "the supervisor did not run for a while (stopped with SIGSTOP, or the \
                     machine slept): heartbeat deadlines start again from now"
                );
                self.table.resumed_after_pause(now);
            }
            let mut changed = false;
            for action in self.table.due(now) {
                changed = true;
                match action {
                    Action::Spawn { slot, restart } => self.spawn(slot, restart),
                    Action::KillHung { slot, pid, silent } => {
                        tracing::warn!(
                            child = %self.table.name(slot),
                            pid,
                            silent_ms = silent.as_millis() as u64,
                            "child hung (no heartbeat within the timeout): sending SIGKILL"
                        );
                        self.signal(slot, libc::SIGKILL);
                    }
                }
            }
            if changed || now >= self.next_status {
                self.publish();
            }
            if self.table.ending().is_some() {
                // a child whose spawns failed up to the restart limit
                tracing::info!("the job deployment ended: stopping the other children");
                break;
            }
            let wake = self
                .table
                .next_deadline()
                .map_or(self.next_status, |d| d.min(self.next_status));
            expected_wake = wake.max(now);
            tokio::select! {
                ev = self.events.recv() => {
                    let Some(ev) = ev else { return Err(anyhow!("event channel closed")) };
                    if let Event::TerminationRequested = ev {
                        tracing::info!("termination requested: stopping");
                        break;
                    }
                    if self.handle(ev) {
                        self.publish();
                    }
                    if self.table.ending().is_some() {
                        tracing::info!("the job deployment ended: stopping the other children");
                        break;
                    }
                }
                _ = sigterm.recv() => {
                    tracing::info!("SIGTERM: stopping");
                    break;
                }
                _ = sigint.recv() => {
                    tracing::info!("SIGINT: stopping");
                    break;
                }
                _ = tokio::time::sleep_until(wake.into()) => {}
            }
        }
        self.drain().await;
        self.outcome()
    }

    /// What `run` returns once every child is gone.
    fn outcome(&self) -> Result<()> {
        match self.table.ending() {
            None => Ok(()),
            Some(Ending::Finished { slot }) => {
                tracing::info!(child = %self.table.name(*slot), "the job is done");
                Ok(())
            }
            Some(Ending::StoppedEarly { slot }) => Err(gdgr_service::exit::with_code(
                gdgr_service::exit::STOPPED,
                format!(
                    "{} {}: the job ended unfinished (resumable); the other children were \
                     stopped (its log: {})",
                    self.table.name(*slot),
                    DownReason::StoppedEarly,
                    self.plans[*slot].log_file.display()
                ),
            )),
            Some(Ending::Failed {
                slot,
                reason,
                last_exit,
            }) => {
                let last =
                    last_exit.map_or("it never started".to_string(), |e| format!("last {e}"));
                let msg = format!(
                    "{} {reason} ({last}), so the job cannot finish; the other children were \
                     stopped (its log: {})",
                    self.table.name(*slot),
                    self.plans[*slot].log_file.display()
                );
                if *reason == DownReason::BadInput {
                    Err(gdgr_service::exit::input(msg))
                } else {
                    Err(anyhow!(msg))
                }
            }
        }
    }

    /// Applies one event; true if the status changed.
    fn handle(&mut self, ev: Event) -> bool {
        match ev {
            Event::Beat { pid, state } => {
                let Some(slot) = self
                    .table
                    .running(None)
                    .into_iter()
                    .find(|(_, p)| *p == pid)
                    .map(|(s, _)| s)
                else {
                    return false;
                };
                let before = self.health_of(slot);
                self.table.beat(pid, state, Instant::now());
                let after = self.health_of(slot);
                if before.0 != after.0 && after.0 == Health::Up.code() {
                    tracing::info!(child = %self.table.name(slot), pid, "child up (first heartbeat)");
                }
                before != after
            }
            Event::Exited { slot, pid, info } => {
                self.signals.remove(&slot);
                let name = self.table.name(slot);
                let outcome = self.table.exited(slot, pid, info, Instant::now());
                match outcome {
                    ExitOutcome::Ignored => return false,
                    ExitOutcome::Down(DownReason::Stopped) => {
                        tracing::info!(child = %name, pid, status = %info, "child exited")
                    }
                    ExitOutcome::Down(DownReason::Finished) => tracing::info!(
                        child = %name,
                        pid,
                        status = %info,
                        "child finished: it ends the deployment"
                    ),
                    ExitOutcome::Down(DownReason::StoppedEarly) => tracing::warn!(
                        child = %name,
                        pid,
                        status = %info,
                        "child stopped by a signal from outside before it finished: it ends the \
                         deployment unfinished"
                    ),
                    ExitOutcome::Restart { delay, failures } => {
                        tracing::warn!(child = %name, pid, status = %info, "child exited unexpectedly");
                        tracing::warn!(
                            child = %name,
                            delay_ms = delay.as_millis() as u64,
                            failures_in_window = failures,
                            "restarting child after backoff"
                        );
                    }
                    ExitOutcome::Down(DownReason::BadInput) => tracing::error!(
                        child = %name,
                        pid,
                        status = %info,
                        "child exited with code 2 (bad input: its arguments or configuration); \
                         not restarting it"
                    ),
                    ExitOutcome::Down(DownReason::GaveUp { failures }) => tracing::error!(
                        child = %name,
                        pid,
                        status = %info,
                        failures,
                        "child failed too often within the restart window; giving up on it"
                    ),
                }
                true
            }
            Event::IpcFailed(e) => {
                tracing::error!(error = %e, "receiving heartbeats failed");
                false
            }
            Event::TerminationRequested => false,
        }
    }

    fn spawn(&mut self, slot: Slot, restart: u32) {
        let plan = &self.plans[slot];
        let name = self.table.name(slot);
        let mut cmd = tokio::process::Command::new(&plan.binary);
        cmd.arg("--prefix")
            .arg(&self.config.prefix)
            .arg("--instance")
            .arg(plan.instance.to_string())
            .arg("--state")
            .arg(&self.config.state_dir)
            .arg("--log-file")
            .arg(&plan.log_file)
            .arg("--log")
            .arg(&self.config.log_level)
            .args(&plan.args)
            .stdin(std::process::Stdio::null())
            .kill_on_drop(false)
            // Own process group: a Ctrl-C in the terminal reaches the supervisor only, which then
            // stops the children in order.
            .process_group(0);
        let parent = std::process::id() as libc::pid_t;
        // SAFETY: only async-signal-safe calls (prctl, getppid) between fork and exec.
        unsafe {
            cmd.pre_exec(move || {
                // If the supervisor dies without stopping us, we get SIGTERM rather than linger.
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                if libc::getppid() != parent {
                    return Err(std::io::Error::other(
                        "the supervisor exited during the spawn",
                    ));
                }
                Ok(())
            });
        }
        match cmd.spawn() {
            Ok(mut child) => {
                let pid = child.id().unwrap_or(0);
                let now = Instant::now();
                self.table.spawned(slot, pid, now);
                tracing::info!(
                    child = %name,
                    pid,
                    restart,
                    binary = %plan.binary.display(),
                    log_file = %plan.log_file.display(),
                    "child started"
                );
                let (sig_tx, mut sig_rx) = mpsc::unbounded_channel::<i32>();
                self.signals.insert(slot, sig_tx);
                let events = self.events_tx.clone();
                tokio::spawn(async move {
                    loop {
                        tokio::select! {
                            biased;
                            status = child.wait() => {
                                let info = match status {
                                    Ok(s) => match (s.code(), s.signal()) {
                                        (Some(c), _) => ExitInfo::Code(c),
                                        (None, Some(sig)) => ExitInfo::Signal(sig),
                                        (None, None) => ExitInfo::Unknown,
                                    },
                                    Err(_) => ExitInfo::Unknown,
                                };
                                let _ = events.send(Event::Exited { slot, pid, info });
                                return;
                            }
                            Some(sig) = sig_rx.recv() => {
                                // Only while not reaped: the pid is still ours.
                                if let Some(p) = child.id() {
                                    let _ = gdgr_service::process::send_signal(p, sig);
                                }
                            }
                        }
                    }
                });
            }
            Err(e) => {
                tracing::error!(child = %name, binary = %plan.binary.display(), error = %e, "spawning the child failed");
                match self.table.spawn_failed(slot, Instant::now()) {
                    ExitOutcome::Restart { delay, .. } => tracing::warn!(
                        child = %name,
                        delay_ms = delay.as_millis() as u64,
                        "restarting child after backoff"
                    ),
                    ExitOutcome::Down(_) => {
                        tracing::error!(child = %name, "giving up on the child")
                    }
                    ExitOutcome::Ignored => {}
                }
            }
        }
    }

    fn signal(&self, slot: Slot, sig: i32) {
        if let Some(tx) = self.signals.get(&slot) {
            let _ = tx.send(sig);
        }
    }

    /// Handles events until `done` holds or `deadline` passes; true if `done`.
    async fn wait_until(&mut self, deadline: Instant, done: impl Fn(&ChildTable) -> bool) -> bool {
        loop {
            if done(&self.table) {
                return true;
            }
            let wake = deadline.min(self.next_status);
            match tokio::time::timeout_at(wake.into(), self.events.recv()).await {
                Ok(Some(Event::TerminationRequested)) => {}
                Ok(Some(ev)) => {
                    if self.handle(ev) {
                        self.publish();
                    }
                }
                Ok(None) => return done(&self.table),
                Err(_) => {
                    if Instant::now() >= deadline {
                        return done(&self.table);
                    }
                    self.publish();
                }
            }
        }
    }

    /// Stops the children in stages (recognizer, simulators, learner, adapter): SIGTERM, wait,
    /// SIGKILL the stragglers of the stage when its share of the drain timeout is used up.
    async fn drain(&mut self) {
        let start = Instant::now();
        let deadline = start + self.config.drain_timeout;
        self.table.begin_stop();
        self.publish();
        let stages: Vec<ProcessKind> = START_ORDER.iter().rev().copied().collect();
        for (i, &kind) in stages.iter().enumerate() {
            let targets = self.table.terminate(kind);
            if targets.is_empty() {
                continue;
            }
            for &(slot, pid) in &targets {
                tracing::info!(child = %self.table.name(slot), pid, "sending SIGTERM");
                self.signal(slot, libc::SIGTERM);
            }
            let to_go = stages[i..]
                .iter()
                .filter(|k| !self.table.running(Some(**k)).is_empty())
                .count()
                .max(1) as u32;
            let now = Instant::now();
            let stage_deadline = now + deadline.saturating_duration_since(now) / to_go;
            let exited = self
                .wait_until(stage_deadline, |t| t.running(Some(kind)).is_empty())
                .await;
            if !exited {
                for (slot, pid) in self.table.running(Some(kind)) {
                    tracing::warn!(
                        child = %self.table.name(slot),
                        pid,
                        "child did not exit within its share of the drain timeout: sending SIGKILL"
                    );
                    self.signal(slot, libc::SIGKILL);
                }
                let reap = Instant::now() + REAP_TIMEOUT;
                if !self
                    .wait_until(reap, |t| t.running(Some(kind)).is_empty())
                    .await
                {
                    tracing::error!(kind = kind_name(kind), "children not reaped after SIGKILL");
                }
            }
        }
        // Anything still running (a kind outside the stages cannot exist, but be sure).
        for (slot, _) in self.table.running(None) {
            self.signal(slot, libc::SIGKILL);
        }
        let reap = Instant::now() + REAP_TIMEOUT;
        self.wait_until(reap, |t| t.running(None).is_empty()).await;
        self.publish();
        tracing::info!(
            drain_ms = start.elapsed().as_millis() as u64,
            "every child stopped; supervisor exiting"
        );
    }
}
