//! Bringing the system up for the job: attach to a running supervisor on the prefix, or start
//! one (through `gdgr-supervisor`) and stop it again at the end.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use gdgr_msg::{Health, ProcessKind, SupervisorStatus};
use gdgr_service::Runtime;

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

/// True when every kind in `needed` has a child that is Up.
pub fn all_up(status: &SupervisorStatus, needed: &[ProcessKind]) -> bool {
    needed.iter().all(|k| {
        status
            .children()
            .iter()
            .any(|c| c.kind().ok() == Some(*k) && c.health().ok() == Some(Health::Up))
    })
}

/// Waits until the supervisor reports every kind in `needed` Up.
pub fn wait_ready(
    rt: &mut Runtime,
    needed: &[ProcessKind],
    timeout: Duration,
) -> anyhow::Result<SupervisorStatus> {
    let rx = rt.endpoints().status_receiver()?;
    let deadline = Instant::now() + timeout;
    let mut last: Option<SupervisorStatus> = None;
    while Instant::now() < deadline {
        rt.beat(gdgr_msg::ProcessState::Starting);
        anyhow::ensure!(
            !rt.stop_requested(),
            "interrupted while the services started"
        );
        if let Some(s) = rx.recv_timeout(Duration::from_millis(100))? {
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
    child: Child,
}

impl SupervisorHandle {
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// SIGTERM, then wait up to `grace` for a clean exit (children drained, store flushed),
    /// then SIGKILL. Returns the exit status if it exited by itself.
    pub fn stop(&mut self, grace: Duration) -> anyhow::Result<Option<std::process::ExitStatus>> {
        if let Some(st) = self.child.try_wait()? {
            return Ok(Some(st));
        }
        // SAFETY: kill(2) on our own child's pid has no memory effects.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM);
        }
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline {
            if let Some(st) = self.child.try_wait()? {
                return Ok(Some(st));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        tracing::warn!(
            pid = self.child.id(),
            "supervisor did not stop in time; killing it"
        );
        self.child.kill().ok();
        self.child.wait().ok();
        Ok(None)
    }
}

impl Drop for SupervisorHandle {
    fn drop(&mut self) {
        let _ = self.stop(Duration::from_secs(20));
    }
}

/// Where the service binaries are: `$GDGR_BIN_DIR`, else next to the running executable.
pub fn bin_dir() -> anyhow::Result<PathBuf> {
    if let Some(d) = std::env::var_os("GDGR_BIN_DIR").filter(|d| !d.is_empty()) {
        return Ok(d.into());
    }
    let exe = std::env::current_exe().context("locating the running executable")?;
    Ok(exe
        .parent()
        .context("the running executable has no folder")?
        .to_path_buf())
}

/// Starts `gdgr-supervisor` with `config` (else its embedded defaults) on `prefix` and `state`;
/// it logs under `<state>/logs/`.
pub fn spawn_supervisor(
    config: Option<&Path>,
    prefix: &str,
    state: &Path,
) -> anyhow::Result<SupervisorHandle> {
    let exe = bin_dir()?.join("gdgr-supervisor");
    anyhow::ensure!(
        exe.exists(),
        "{} not found: build the services first (cargo build --release --workspace)",
        exe.display()
    );
    let mut cmd = Command::new(&exe);
    if let Some(c) = config {
        cmd.arg("--config").arg(c);
    }
    let child = cmd
        .arg("--prefix")
        .arg(prefix)
        .arg("--state")
        .arg(state)
        .env(
            "GDGR_LOG",
            std::env::var("GDGR_LOG").unwrap_or_else(|_| "info".into()),
        )
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .with_context(|| format!("starting {}", exe.display()))?;
    Ok(SupervisorHandle { child })
}
