//! Bringing the system up for the job: attach to a running supervisor on the prefix, or start
//! one (through `gdgr-supervisor`) and stop it again at the end.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use gdgr_msg::{Health, ProcessKind, SupervisorStatus};
use std::sync::{Arc, Mutex};

use gdgr_service::Runtime;
use gdgr_service::process::{
    ChildProcess, DEFAULT_STOP_GRACE, OutputTail, Stopped, sibling_binary,
};
use gdgr_service::watch::{Halt, OwnSupervisor};

/// How long the job listens for a supervisor's status before deciding none runs.
pub const STATUS_PROBE: Duration = Duration::from_millis(1500);

/// The newest supervisor status on this prefix, waiting at most `wait`.
pub fn latest_status(rt: &Runtime, wait: Duration) -> anyhow::Result<Option<SupervisorStatus>> {
    let rx = rt.endpoints().status_receiver()?;
    let deadline = Instant::now() + wait;
    let mut newest = None;
    loop {
        while let Some(s) = rx.try_recv()? {
            newest = Some(*s.payload());
        }
        if newest.is_some() || Instant::now() >= deadline {
            return Ok(newest);
        }
        if let Some(s) = rx.recv_timeout(Duration::from_millis(100))? {
            newest = Some(*s.payload());
        }
    }
}

/// True when every kind in `needed` has a child that is Up. A kind the deployment does not run
/// while it runs a gateway is served through that gateway on another host (an edge, the routing
/// host of sharded recognizers: `deploy/gdgr-up --role`), so the gateway stands in for it, as in
/// `gdgr_service::watch`.
pub fn all_up(status: &SupervisorStatus, needed: &[ProcessKind]) -> bool {
    let runs = |k: ProcessKind| status.children().iter().any(|c| c.kind().ok() == Some(k));
    needed.iter().all(|&k| {
        let k = if !runs(k) && runs(ProcessKind::Gateway) {
            ProcessKind::Gateway
        } else {
            k
        };
        status
            .children()
            .iter()
            .any(|c| c.kind().ok() == Some(k) && c.health().ok() == Some(Health::Up))
    })
}

/// Waits until the supervisor reports every kind in `needed` Up; fails at once, with the cause,
/// when the runtime's watch ([`Runtime::watch`]) sees the deployment go down.
pub fn wait_ready(
    rt: &mut Runtime,
    needed: &[ProcessKind],
    timeout: Duration,
) -> anyhow::Result<SupervisorStatus> {
    let rx = rt.endpoints().status_receiver()?;
    let deadline = Instant::now() + timeout;
    let mut last: Option<SupervisorStatus> = None;
    while Instant::now() < deadline {
        match rt.keep_going(gdgr_msg::ProcessState::Starting) {
            Ok(()) => {}
            Err(Halt::Interrupted) => anyhow::bail!("interrupted while the services started"),
            Err(Halt::Down(d)) => {
                return Err(anyhow::Error::new(d).context("the services did not start"));
            }
        }
        let got = match rx.recv_timeout(Duration::from_millis(100)) {
            // iceoryx2's wait fails on the stop signal itself
            Err(_) if rt.stop_requested() => {
                anyhow::bail!("interrupted while the services started")
            }
            r => r?,
        };
        if let Some(s) = got {
            let s = *s.payload();
            if all_up(&s, needed) {
                return Ok(s);
            }
            last = Some(s);
        }
    }
    let seen = last.map_or("no status at all".to_string(), |s| {
        s.children()
            .iter()
            .map(|c| format!("{:?} {:?}", c.kind().ok(), c.health().ok()))
            .collect::<Vec<_>>()
            .join(", ")
    });
    anyhow::bail!(
        "the services were not all up within {:.0} s (needed {needed:?}; saw {seen})",
        timeout.as_secs_f64()
    )
}

/// A supervisor this job started; stopped with SIGTERM (and waited for) on drop.
pub struct SupervisorHandle {
    child: Arc<Mutex<ChildProcess>>,
    stderr: OutputTail,
    pid: u32,
}

impl SupervisorHandle {
    pub fn pid(&self) -> u32 {
        self.pid
    }

    /// What a [`gdgr_service::watch::Watch`] needs to notice its exit and quote its stderr.
    pub fn own(&self) -> OwnSupervisor {
        OwnSupervisor {
            child: self.child.clone(),
            stderr: self.stderr.clone(),
        }
    }

    /// SIGTERM, then wait up to `grace` for a clean exit (children drained, store flushed),
    /// then SIGKILL. Returns the exit status if it exited by itself.
    pub fn stop(&mut self, grace: Duration) -> anyhow::Result<Option<std::process::ExitStatus>> {
        let mut child = self.child.lock().unwrap_or_else(|p| p.into_inner());
        Ok(match child.stop(grace)? {
            Stopped::Exited(s) => Some(s),
            Stopped::Killed(_) => None,
        })
    }
}

/// Starts `gdgr-supervisor` with `config` (else its embedded defaults) on `prefix` and `state`;
/// it logs under `<state>/logs/`, its stderr is kept ([`OutputTail`]) for the error message of a
/// supervisor that exits. Stopped with [`DEFAULT_STOP_GRACE`] when dropped.
pub fn spawn_supervisor(
    config: Option<&Path>,
    prefix: &str,
    state: &Path,
) -> anyhow::Result<SupervisorHandle> {
    let exe = sibling_binary("gdgr-supervisor")?;
    let mut cmd = Command::new(&exe);
    if let Some(c) = config {
        cmd.arg("--config").arg(c);
    }
    cmd.arg("--prefix")
        .arg(prefix)
        .arg("--state")
        .arg(state)
        .env(
            "GDGR_LOG",
            std::env::var("GDGR_LOG").unwrap_or_else(|_| "info".into()),
        )
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut child =
        ChildProcess::spawn("gdgr-supervisor", &mut cmd)?.with_stop_grace(DEFAULT_STOP_GRACE);
    let stderr = match child.child_mut().stderr.take() {
        Some(pipe) => OutputTail::follow(pipe),
        None => OutputTail::default(),
    };
    Ok(SupervisorHandle {
        pid: child.pid(),
        child: Arc::new(Mutex::new(child)),
        stderr,
    })
}
