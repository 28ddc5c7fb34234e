//! Child processes of a gdgr process, one way: found beside the running binary (or in
//! `$GDGR_BIN_DIR`), stopped by SIGTERM, a bounded wait, then SIGKILL, and always reaped.
//!
//! Used by `gdgr run` and `gdgr train` (the supervisor they start), `gdgr bench recognize` and
//! the system tests. The supervisor runs its children on tokio and
//! signals them through [`send_signal`].

use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

/// The environment variable naming the folder of the service binaries.
pub const BIN_DIR_ENV: &str = "GDGR_BIN_DIR";
/// How long a child may take to exit after SIGTERM when it is dropped (drain, flush the store).
pub const DEFAULT_STOP_GRACE: Duration = Duration::from_secs(20);
/// How often a stopping child is polled.
const POLL: Duration = Duration::from_millis(20);

/// What went wrong finding or starting a child.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    #[error("locating the running executable: {0}")]
    Locate(#[source] std::io::Error),
    #[error(
        "{name} not found in {dir}: build the services first (cargo build --release --workspace), \
         or point {BIN_DIR_ENV} at the folder that holds them"
    )]
    NotFound { name: String, dir: PathBuf },
    #[error("starting {name}: {source}")]
    Spawn {
        name: String,
        #[source]
        source: std::io::Error,
    },
}

/// Where the service binaries are: `$GDGR_BIN_DIR` when set and not empty, else the folder of
/// the running executable.
pub fn bin_dir() -> Result<PathBuf, ProcessError> {
    if let Some(d) = std::env::var_os(BIN_DIR_ENV).filter(|d| !d.is_empty()) {
        return Ok(d.into());
    }
    let exe = std::env::current_exe().map_err(ProcessError::Locate)?;
    exe.parent().map(|p| p.to_path_buf()).ok_or_else(|| {
        ProcessError::Locate(std::io::Error::other(format!(
            "{} has no folder",
            exe.display()
        )))
    })
}

/// The binary `name` in [`bin_dir`], or an error that says how to build it.
pub fn sibling_binary(name: &str) -> Result<PathBuf, ProcessError> {
    let dir = bin_dir()?;
    let path = dir.join(name);
    if path.is_file() {
        Ok(path)
    } else {
        Err(ProcessError::NotFound {
            name: name.to_string(),
            dir,
        })
    }
}

/// Sends signal `sig` to process `pid` (a child of ours, or a process a test started).
pub fn send_signal(pid: u32, sig: i32) -> std::io::Result<()> {
    let pid = libc::pid_t::try_from(pid)
        .map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidInput, format!("pid {pid}")))?;
    // SAFETY: kill(2) has no memory effects in this process.
    if unsafe { libc::kill(pid, sig) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Whether process `pid` exists (`kill(pid, 0)`; a process of another user counts as alive).
pub fn alive(pid: u32) -> bool {
    match send_signal(pid, 0) {
        Ok(()) => true,
        Err(e) => e.raw_os_error() == Some(libc::EPERM),
    }
}

/// The last lines a child wrote on a pipe (its stderr), kept by a reader thread: what the child
/// said before it exited, for the error message of whoever watches it.
#[derive(Debug, Clone, Default)]
pub struct OutputTail {
    lines: std::sync::Arc<std::sync::Mutex<std::collections::VecDeque<String>>>,
}

impl OutputTail {
    /// How many lines are kept.
    pub const KEEP: usize = 200;

    /// Reads `pipe` line by line on a thread until it closes, keeping the last [`Self::KEEP`].
    pub fn follow(pipe: impl std::io::Read + Send + 'static) -> Self {
        use std::io::BufRead;
        let tail = Self::default();
        let lines = tail.lines.clone();
        let spawned = std::thread::Builder::new()
            .name("stderr-tail".into())
            .spawn(move || {
                for line in std::io::BufReader::new(pipe).lines() {
                    let Ok(line) = line else { break };
                    let mut l = lines.lock().unwrap_or_else(|p| p.into_inner());
                    if l.len() == Self::KEEP {
                        l.pop_front();
                    }
                    l.push_back(line);
                }
            });
        if let Err(e) = spawned {
            tracing::warn!(error = %e, "cannot follow a child's output");
        }
        tail
    }

    /// Every kept line, oldest first.
    pub fn lines(&self) -> Vec<String> {
        self.lines
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .iter()
            .cloned()
            .collect()
    }

    /// What a gdgr binary said when it failed: its `<program>: error: ...` line and the
    /// `caused by` lines after it (see [`crate::exit::report_as`]); else its last 5 lines.
    pub fn error_lines(&self) -> Vec<String> {
        let lines = self.lines();
        match lines.iter().rposition(|l| l.contains(": error: ")) {
            Some(i) => lines[i..].to_vec(),
            None => lines[lines.len().saturating_sub(5)..].to_vec(),
        }
    }
}

/// How [`ChildProcess::stop`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stopped {
    /// It exited within the grace period (by itself or on SIGTERM).
    Exited(ExitStatus),
    /// It had to be killed (SIGKILL); the status once reaped.
    Killed(Option<ExitStatus>),
}

/// A child process that is stopped and reaped when dropped, so that no path (an error, a
/// panic in a test) leaves it behind.
#[derive(Debug)]
pub struct ChildProcess {
    name: String,
    child: Child,
    grace: Duration,
}

impl ChildProcess {
    /// Spawns `cmd`; `name` is how logs and errors call it.
    pub fn spawn(name: impl Into<String>, cmd: &mut Command) -> Result<Self, ProcessError> {
        let name = name.into();
        match cmd.spawn() {
            Ok(child) => Ok(Self {
                name,
                child,
                grace: DEFAULT_STOP_GRACE,
            }),
            Err(source) => Err(ProcessError::Spawn { name, source }),
        }
    }

    /// The grace period a drop gives it after SIGTERM (default [`DEFAULT_STOP_GRACE`]).
    pub fn with_stop_grace(mut self, grace: Duration) -> Self {
        self.grace = grace;
        self
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The process itself (its piped stdout and stderr).
    pub fn child_mut(&mut self) -> &mut Child {
        &mut self.child
    }

    /// Its exit status, if it has exited (reaping it).
    pub fn try_wait(&mut self) -> std::io::Result<Option<ExitStatus>> {
        self.child.try_wait()
    }

    /// Waits at most `timeout` for it to exit.
    pub fn wait_timeout(&mut self, timeout: Duration) -> std::io::Result<Option<ExitStatus>> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.child.try_wait()? {
                return Ok(Some(s));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            std::thread::sleep(left.min(POLL));
        }
    }

    /// Sends `sig` unless it has already exited (a reaped pid may belong to someone else).
    pub fn signal(&mut self, sig: i32) -> std::io::Result<()> {
        if self.child.try_wait()?.is_some() {
            return Ok(());
        }
        send_signal(self.child.id(), sig)
    }

    /// Sends SIGTERM (asks it to stop) unless it has already exited; does not wait.
    pub fn terminate(&mut self) -> std::io::Result<()> {
        self.signal(libc::SIGTERM)
    }

    /// SIGTERM, wait at most `grace` for it to exit (a service drains and flushes), then
    /// SIGKILL; reaped either way.
    pub fn stop(&mut self, grace: Duration) -> std::io::Result<Stopped> {
        if let Some(s) = self.child.try_wait()? {
            return Ok(Stopped::Exited(s));
        }
        self.signal(libc::SIGTERM)?;
        if let Some(s) = self.wait_timeout(grace)? {
            return Ok(Stopped::Exited(s));
        }
        tracing::warn!(child = %self.name, pid = self.pid(), ?grace, "did not stop in time: killing it");
        // Err only if it exited in between: it is reaped below either way.
        let _ = self.child.kill();
        Ok(Stopped::Killed(self.child.wait().ok()))
    }
}

impl Drop for ChildProcess {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            tracing::debug!(child = %self.name, "stopping child");
            let _ = self.stop(self.grace);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stop_sends_sigterm_first_and_kills_what_ignores_it() {
        // Exits on SIGTERM.
        let mut c = ChildProcess::spawn("sleep", Command::new("sleep").arg("30")).unwrap();
        let t = Instant::now();
        let st = c.stop(Duration::from_secs(5)).unwrap();
        assert!(t.elapsed() < Duration::from_secs(4), "{:?}", t.elapsed());
        match st {
            Stopped::Exited(s) => {
                use std::os::unix::process::ExitStatusExt;
                assert_eq!(s.signal(), Some(libc::SIGTERM), "{s:?}");
            }
            other => panic!("{other:?}"),
        }
        // Ignores SIGTERM: killed after the grace period.
        let mut c = ChildProcess::spawn(
            "stubborn",
            Command::new("sh").args(["-c", "trap '' TERM; sleep 30"]),
        )
        .unwrap();
        std::thread::sleep(Duration::from_millis(200)); // let the trap be set
        let t = Instant::now();
        let st = c.stop(Duration::from_millis(300)).unwrap();
        assert!(matches!(st, Stopped::Killed(Some(_))), "{st:?}");
        assert!(t.elapsed() < Duration::from_secs(5));
        // Stopping an exited child is fine and says how it exited.
        assert!(matches!(
            c.stop(Duration::ZERO).unwrap(),
            Stopped::Exited(_)
        ));
    }

    #[test]
    fn a_dropped_child_is_stopped_and_a_missing_binary_says_how_to_build_it() {
        let c = ChildProcess::spawn("sleep", Command::new("sleep").arg("30"))
            .unwrap()
            .with_stop_grace(Duration::from_secs(5));
        let pid = c.pid();
        drop(c);
        // Reaped: the pid no longer names our child (kill(pid, 0) fails or names a stranger).
        assert!(
            !std::path::Path::new(&format!("/proc/{pid}/stat")).exists()
                || std::fs::read_to_string(format!("/proc/{pid}/stat"))
                    .map(|s| !s.contains("(sleep)"))
                    .unwrap_or(true)
        );
        let e = sibling_binary("gdgr-no-such-binary")
            .unwrap_err()
            .to_string();
        assert!(e.contains("gdgr-no-such-binary not found in"), "{e}");
        assert!(e.contains("cargo build --release --workspace"), "{e}");
        let e = ChildProcess::spawn("nothing", &mut Command::new("/nonexistent/x"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("starting nothing:"), "{e}");
    }
}
