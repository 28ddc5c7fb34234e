//! Watching the deployment a command works through: every command that starts or attaches to
//! services (`gdgr run`, `gdgr feed`, `gdgr watch`, `gdgr adapt` through the adapter) fails
//! within seconds, with the cause, when the deployment cannot serve it any more, instead of
//! waiting for a timeout:
//!
//! * the supervisor this command started exited (a bad configuration, a prefix or state dir
//!   held by another supervisor): its own error lines from its stderr;
//! * the supervisor of an attached deployment is gone (killed) or silent: no status for
//!   [`GONE_SILENT`] while its pid no longer exists, or for [`STATUS_SILENT`] in any case;
//! * a child the command needs is down for good (the supervisor gave up on it, or it exited
//!   with code 2, bad input): the last error lines of its log and the log's path.
//!
//! A [`Watch`] reads the supervisor's `status` service (latest wins) and learns the log folder
//! from the supervisor's prefix lock ([`crate::rundir::DeploymentInfo`]). It stays passive until
//! it has seen a supervisor, so a command talking to a bare service (a test's recognizer without
//! a supervisor) is never failed by it. [`crate::Runtime::watch`] attaches one to a process's
//! runtime; its [`crate::Runtime::keep_going`] and [`crate::Runtime::request`] then check it.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use gdgr_msg::iceoryx2::prelude::Node;
use gdgr_msg::{
    Endpoints, Health, Ipc, IpcError, ProcessKind, Receiver, ServiceNames, SupervisorStatus,
};

use crate::deployment::kind_name;
use crate::process::{ChildProcess, OutputTail};
use crate::rundir::DeploymentInfo;

/// How often [`Watch::check`] looks (it is called more often; cheaper calls return at once).
pub const CHECK_EVERY: Duration = Duration::from_millis(100);
/// No status for this long from a supervisor whose pid is gone: it is dead.
pub const GONE_SILENT: Duration = Duration::from_millis(2500);
/// No status for this long at all: the supervisor is dead or hung (it publishes every
/// `status_period_ms`, at most 2 s).
pub const STATUS_SILENT: Duration = Duration::from_secs(5);
/// How many error lines of a log an error quotes.
const QUOTE_LINES: usize = 4;

/// The deployment can no longer serve the command: what happened, what the failed process said,
/// and where its log is (only a log that exists is named).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{headline}{}{}", log.as_ref().map(|l| format!("; its log: {}", l.display())).unwrap_or_default(), quote(said))]
pub struct DeploymentDown {
    pub headline: String,
    /// The failed process's own last error lines.
    pub said: Vec<String>,
    pub log: Option<PathBuf>,
    /// The cause is the user's input (the supervisor or the child exited with code 2): a
    /// command reports it with exit code 2.
    pub input: bool,
}

fn quote(said: &[String]) -> String {
    if said.is_empty() {
        return String::new();
    }
    let mut s = String::from("; it said:");
    for l in said {
        s.push_str("\n    ");
        s.push_str(l.trim_end());
    }
    s
}

/// Why a wait stopped early.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Halt {
    /// SIGINT or SIGTERM.
    #[error("interrupted")]
    Interrupted,
    #[error(transparent)]
    Down(DeploymentDown),
}

/// The last `n` ERROR lines of a log file (none if it has none).
pub fn log_error_lines(path: &Path, n: usize) -> Vec<String> {
    use std::io::{Read, Seek, SeekFrom};
    let Ok(mut f) = std::fs::File::open(path) else {
        return Vec::new();
    };
    let len = f.metadata().map_or(0, |m| m.len());
    let from = len.saturating_sub(64 * 1024);
    let mut buf = Vec::new();
    if f.seek(SeekFrom::Start(from)).is_err() || f.read_to_end(&mut buf).is_err() {
        return Vec::new();
    }
    let text = String::from_utf8_lossy(&buf);
    let errors: Vec<&str> = text
        .lines()
        .filter(|l| l.contains(" ERROR ") || l.contains("\"level\":\"ERROR\""))
        .collect();
    // A restarted child says the same thing each time: quote each message once (its text
    // without the leading timestamp), the newest last.
    let mut out: Vec<String> = Vec::new();
    for l in errors.iter().rev() {
        let l = l.trim();
        let body = |s: &str| s.split_once(' ').map_or(s, |(_, b)| b).to_string();
        if !out.iter().any(|o| body(o) == body(l)) {
            out.push(l.to_string());
        }
        if out.len() == n {
            break;
        }
    }
    out.reverse();
    out
}

fn existing(p: Option<PathBuf>) -> Option<PathBuf> {
    p.filter(|p| p.is_file())
}

/// A supervisor this command started: its process and what it wrote on stderr.
#[derive(Debug, Clone)]
pub struct OwnSupervisor {
    pub child: Arc<Mutex<ChildProcess>>,
    pub stderr: OutputTail,
}

struct Seen {
    pid: u32,
    at: Instant,
    status: SupervisorStatus,
}

/// Watches one deployment for the command attached to it (see the module docs).
pub struct Watch {
    prefix: String,
    rx: Receiver<SupervisorStatus>,
    needed: Vec<ProcessKind>,
    own: Option<OwnSupervisor>,
    seen: Option<Seen>,
    info: Option<DeploymentInfo>,
    next_check: Instant,
    down: Option<DeploymentDown>,
}

impl Watch {
    /// Watches the deployment on `names`' prefix, needing instance 0 of each kind in `needed`.
    pub fn new(
        node: &Node<Ipc>,
        names: &ServiceNames,
        needed: &[ProcessKind],
    ) -> Result<Self, IpcError> {
        Ok(Self {
            prefix: names.prefix().to_string(),
            rx: Endpoints::new(node, names).status_receiver()?,
            needed: needed.to_vec(),
            own: None,
            seen: None,
            info: None,
            next_check: Instant::now(),
            down: None,
        })
    }

    /// The supervisor is this command's own child: its exit is noticed at once.
    pub fn with_supervisor(mut self, own: OwnSupervisor) -> Self {
        self.own = Some(own);
        self
    }

    /// What the supervisor wrote about itself (pid, state and log folders), once known.
    pub fn info(&mut self) -> Option<&DeploymentInfo> {
        if self.info.is_none() {
            self.info = DeploymentInfo::read(&self.prefix)
                .filter(|i| self.seen.as_ref().is_none_or(|s| s.pid == i.pid));
        }
        self.info.as_ref()
    }

    /// The newest status seen.
    pub fn last_status(&self) -> Option<&SupervisorStatus> {
        self.seen.as_ref().map(|s| &s.status)
    }

    /// Whether the deployment went down (sticky: once down, always down).
    pub fn down(&self) -> Option<&DeploymentDown> {
        self.down.as_ref()
    }

    /// Looks at the deployment (at most every [`CHECK_EVERY`]); `Err` once it cannot serve.
    pub fn check(&mut self) -> Result<(), DeploymentDown> {
        if let Some(d) = &self.down {
            return Err(d.clone());
        }
        let now = Instant::now();
        if now < self.next_check {
            return Ok(());
        }
        self.next_check = now + CHECK_EVERY;
        match self.look(now) {
            Ok(()) => Ok(()),
            Err(d) => {
                tracing::debug!(prefix = %self.prefix, error = %d, "the deployment is down");
                self.down = Some(d.clone());
                Err(d)
            }
        }
    }

    fn look(&mut self, now: Instant) -> Result<(), DeploymentDown> {
        if let Some(own) = &self.own {
            let exited = own
                .child
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .try_wait()
                .ok()
                .flatten();
            if let Some(st) = exited {
                // Let its stderr reader catch up with the last lines.
                std::thread::sleep(Duration::from_millis(50));
                let said = own.stderr.error_lines();
                let log = existing(self.info().map(|i| i.log_file.clone()));
                return Err(DeploymentDown {
                    headline: format!(
                        "the supervisor of prefix {:?} exited ({})",
                        self.prefix,
                        exit_text(st)
                    ),
                    said,
                    log,
                    input: st.code() == Some(crate::exit::INPUT as i32),
                });
            }
        }
        while let Ok(Some(s)) = self.rx.try_recv() {
            let status = *s.payload();
            if self.seen.as_ref().is_some_and(|p| p.pid != status.pid) {
                self.info = None;
            }
            self.seen = Some(Seen {
                pid: status.pid,
                at: now,
                status,
            });
        }
        let Some(seen) = &self.seen else {
            return Ok(());
        };
        let silent = now.saturating_duration_since(seen.at);
        let pid = seen.pid;
        let gone = silent > GONE_SILENT && !crate::process::alive(pid);
        if gone || silent > STATUS_SILENT {
            let log = existing(self.info().map(|i| i.log_file.clone()));
            let said = log
                .as_deref()
                .map(|l| log_error_lines(l, QUOTE_LINES))
                .unwrap_or_default();
            return Err(DeploymentDown {
                headline: format!(
                    "the supervisor of prefix {:?} (pid {pid}) {} {:.1} s ago",
                    self.prefix,
                    if gone {
                        "is gone (killed?): its last status came"
                    } else {
                        "is hung: its last status came"
                    },
                    silent.as_secs_f64()
                ),
                said,
                log,
                input: false,
            });
        }
        let status = seen.status;
        for &kind in &self.needed {
            let find = |k| {
                status
                    .children()
                    .iter()
                    .find(|c| c.kind().ok() == Some(k) && c.instance == 0)
                    .copied()
            };
            // a deployment without the kind whose gateway carries its services to another host
            // (an edge: `deploy/gdgr-up --role edge`) needs that gateway instead
            let (child, kind) = match find(kind) {
                None if find(ProcessKind::Gateway).is_some() => {
                    (find(ProcessKind::Gateway), ProcessKind::Gateway)
                }
                c => (c, kind),
            };
            let name = format!("{}-0", kind_name(kind));
            let Some(c) = child else {
                return Err(DeploymentDown {
                    headline: format!(
                        "the deployment on prefix {:?} runs no {name} (is it disabled in its \
                         configuration?), which this command needs",
                        self.prefix
                    ),
                    said: Vec::new(),
                    log: None,
                    input: false,
                });
            };
            if c.health().ok() != Some(Health::Down) {
                continue;
            }
            let (why, input) = match c.last_exit_code {
                0 => (
                    format!("{name} stopped (exit code 0): the deployment is being stopped"),
                    false,
                ),
                2 => (
                    format!(
                        "{name} exited with code 2 (bad input: its arguments, its configuration \
                         or its store), so the supervisor does not restart it"
                    ),
                    true,
                ),
                code => (
                    format!(
                        "the supervisor gave up on {name} after it failed {} times (last {})",
                        c.restarts + 1,
                        match code {
                            -2 => "killed by a signal".to_string(),
                            -1 => "it never started".to_string(),
                            c => format!("exit code {c}"),
                        }
                    ),
                    false,
                ),
            };
            let log = existing(self.info().map(|i| i.child_log(kind, 0)));
            let said = log
                .as_deref()
                .map(|l| log_error_lines(l, QUOTE_LINES))
                .unwrap_or_default();
            return Err(DeploymentDown {
                headline: format!("{why} (prefix {:?})", self.prefix),
                said,
                log,
                input,
            });
        }
        Ok(())
    }
}

fn exit_text(st: std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (st.code(), st.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "unknown status".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_log_quotes_its_last_error_lines() {
        let d = std::env::temp_dir().join(format!("gdgr-watch-test-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join("a.log");
        std::fs::write(
            &p,
            "2026 INFO a: one\n2026 ERROR a: first\n2026 INFO a: two\n2026 ERROR a: second\n\
             2027 ERROR a: second\n",
        )
        .unwrap();
        assert_eq!(
            log_error_lines(&p, 1),
            vec!["2027 ERROR a: second".to_string()]
        );
        assert_eq!(log_error_lines(&p, 5).len(), 2);
        std::fs::write(&p, "x INFO y\nz\n").unwrap();
        assert!(log_error_lines(&p, 2).is_empty());
        assert!(log_error_lines(&d.join("none"), 2).is_empty());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_down_deployment_names_what_it_said_and_its_log() {
        let d = DeploymentDown {
            headline: "the supervisor gave up on adapter-0".into(),
            said: vec!["ERROR opening the store".into()],
            log: Some("/s/logs/adapter-0.log".into()),
            input: false,
        };
        assert_eq!(
            d.to_string(),
            "the supervisor gave up on adapter-0; its log: /s/logs/adapter-0.log; it said:\n    \
             ERROR opening the store"
        );
    }
}
