//! What every gdgr process shares: the common command-line arguments ([`ServiceArgs`]), logging,
//! exit codes, and the [`Runtime`] that owns the process's iceoryx2 node, publishes its
//! [`Heartbeat`] and reports SIGINT/SIGTERM. Also how processes are run and talk: child processes
//! ([`process`]), the deployment file the supervisor runs ([`deployment`], with its [`restart`]
//! policy), and the request loop with a deadline ([`request`]).
//!
//! A service binary is a loop over its inputs:
//!
//! ```no_run
//! # use gdgr_service::{Runtime, ServiceArgs};
//! # use gdgr_msg::{ProcessKind, ProcessState};
//! # fn serve(args: &ServiceArgs) -> anyhow::Result<()> {
//! let mut rt = Runtime::start(ProcessKind::Recognizer, args)?;
//! let endpoints = rt.endpoints();
//! // ... open ports through `endpoints` ...
//! rt.beat_now(ProcessState::Ready);
//! while !rt.stop_requested() {
//!     // wait on an input with a timeout of at most HEARTBEAT_PERIOD, handle it, then:
//!     rt.beat(ProcessState::Ready);
//! }
//! rt.beat_now(ProcessState::Stopping);
//! # Ok(()) }
//! ```
//!
//! **Architecture invariant:** knows processes, not the domain: no simulation, learning,
//! recognition or store logic lives here.

pub mod deployment;
pub mod exit;
pub mod logging;
pub mod process;
pub mod request;
pub mod restart;
pub mod rundir;
pub mod watch;

use std::path::PathBuf;
use std::sync::Once;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use clap::Args;
use gdgr_msg::iceoryx2::prelude::{LogLevel, Node};
use gdgr_msg::{
    Endpoints, Heartbeat, Ipc, IpcError, ProcessKind, ProcessState, Sender, ServiceNames,
    create_node, set_iceoryx_log_level,
};

/// How often a process beats: the longest a service loop may block between two [`Runtime::beat`]s.
pub const HEARTBEAT_PERIOD: Duration = Duration::from_millis(250);
/// A process silent for this long is considered hung (the supervisor restarts it).
pub const HEARTBEAT_TIMEOUT: Duration = Duration::from_secs(10);
/// The instance prefix when none is given: one deployment per machine.
pub const DEFAULT_PREFIX: &str = "main";

/// Arguments every service binary takes (flatten into its clap parser).
#[derive(Args, Debug, Clone)]
pub struct ServiceArgs {
    #[command(flatten)]
    pub log: logging::LogArgs,
    /// Instance prefix: every service is `gdgr/<prefix>/...`, so deployments on one machine stay
    /// apart (also the GDGR_PREFIX environment variable).
    #[arg(long, env = "GDGR_PREFIX", default_value = DEFAULT_PREFIX)]
    pub prefix: String,
    /// Index among processes of the same kind (the rollout worker number; 0 for singletons).
    #[arg(long, default_value_t = 0)]
    pub instance: u32,
    /// The information-state store (also GDGR_STATE; default ./gdgr-state).
    #[arg(long, value_name = "DIR")]
    pub state: Option<PathBuf>,
    /// TOML configuration file (default: config/default.toml if present, else the embedded
    /// defaults).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// The process's node, its service names and its heartbeat.
pub struct Runtime {
    node: Node<Ipc>,
    names: ServiceNames,
    heartbeat: Sender<Heartbeat>,
    kind: ProcessKind,
    instance: u32,
    pid: u32,
    seq: u64,
    last_beat: Option<Instant>,
    watch: Option<watch::Watch>,
}

impl Runtime {
    /// Creates the node `gdgr-<kind>-<instance>-<pid>`, opens the heartbeat and beats
    /// [`ProcessState::Starting`].
    /// The state dir, when given, is made private (0700).
    pub fn start(kind: ProcessKind, args: &ServiceArgs) -> Result<Self, IpcError> {
        if let Some(s) = &args.state
            && let Err(e) = rundir::private_dir(s)
        {
            tracing::warn!(state = %s.display(), error = %e, "cannot make the state dir private");
        }
        Self::start_with(kind, &args.prefix, args.instance)
    }

    /// [`Runtime::start`] without clap arguments (tests, the CLI).
    /// Sets the private umask ([`rundir::private_umask`]).
    pub fn start_with(kind: ProcessKind, prefix: &str, instance: u32) -> Result<Self, IpcError> {
        rundir::private_umask();
        set_iceoryx_log_level(LogLevel::Error);
        let names = ServiceNames::new(prefix)?;
        let pid = std::process::id();
        let node = create_node(&format!(
            "gdgr-{}-{instance}-{pid}",
            format!("{kind:?}").to_lowercase()
        ))?;
        let heartbeat = Endpoints::new(&node, &names).heartbeat_sender()?;
        let mut rt = Self {
            node,
            names,
            heartbeat,
            kind,
            instance,
            pid,
            seq: 0,
            last_beat: None,
            watch: None,
        };
        // iceoryx2 installs its SIGINT/SIGTERM handler on first use (it wakes `node.wait`); ours
        // goes on top, chaining to it, and makes the request sticky (iceoryx2 forgets a signal
        // once it has been read).
        let _ = rt.node.wait(Duration::ZERO);
        install_stop_handler();
        rt.beat_now(ProcessState::Starting);
        Ok(rt)
    }

    pub fn node(&self) -> &Node<Ipc> {
        &self.node
    }

    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// Opens this instance's services.
    pub fn endpoints(&self) -> Endpoints<'_> {
        Endpoints::new(&self.node, &self.names)
    }

    pub fn kind(&self) -> ProcessKind {
        self.kind
    }

    pub fn instance(&self) -> u32 {
        self.instance
    }

    /// Beats if [`HEARTBEAT_PERIOD`] has passed since the last beat. Cheap; call every loop.
    pub fn beat(&mut self, state: ProcessState) {
        if self
            .last_beat
            .is_none_or(|t| t.elapsed() >= HEARTBEAT_PERIOD)
        {
            self.beat_now(state);
        }
    }

    /// Beats now (state changes). A failed send is logged, never fatal: nobody may be listening.
    pub fn beat_now(&mut self, state: ProcessState) {
        let micros = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() as u64);
        match Heartbeat::new(self.kind, self.instance, self.pid, self.seq, micros, state) {
            Ok(hb) => {
                if let Err(e) = self.heartbeat.send(&hb) {
                    tracing::debug!(error = %e, "heartbeat not sent");
                }
            }
            Err(e) => tracing::error!(error = %e, "heartbeat invalid"),
        }
        self.seq += 1;
        self.last_beat = Some(Instant::now());
    }

    /// Watches the deployment on this runtime's prefix from now on ([`watch`]): instance 0 of
    /// each kind in `needed` must stay up. `own`: the supervisor this process started.
    pub fn watch(
        &mut self,
        needed: &[ProcessKind],
        own: Option<watch::OwnSupervisor>,
    ) -> Result<(), IpcError> {
        let mut w = watch::Watch::new(&self.node, &self.names, needed)?;
        if let Some(o) = own {
            w = w.with_supervisor(o);
        }
        self.watch = Some(w);
        Ok(())
    }

    /// The watch attached by [`Runtime::watch`].
    pub fn watcher(&mut self) -> Option<&mut watch::Watch> {
        self.watch.as_mut()
    }

    /// Why the watched deployment can no longer serve this process, once it cannot.
    pub fn deployment_down(&self) -> Option<&watch::DeploymentDown> {
        self.watch.as_ref().and_then(|w| w.down())
    }

    /// Between two waits of a loop: beats `state`, and says whether to go on (no stop signal,
    /// the watched deployment still up).
    pub fn keep_going(&mut self, state: ProcessState) -> Result<(), watch::Halt> {
        self.beat(state);
        if self.stop_requested() {
            return Err(watch::Halt::Interrupted);
        }
        match self.watch.as_mut().map(|w| w.check()) {
            Some(Err(d)) => Err(watch::Halt::Down(d)),
            _ => Ok(()),
        }
    }

    /// [`request::request`] from this process: beats (Busy) while it waits, gives up when a
    /// stop is requested, and when the watched deployment goes down ([`RequestError::Down`]).
    ///
    /// [`RequestError::Down`]: request::RequestError::Down
    pub fn request<Req: gdgr_msg::Message, Resp: gdgr_msg::Message>(
        &mut self,
        client: &gdgr_msg::Client<Req, Resp>,
        req: &Req,
        ask: &request::Ask<'_>,
    ) -> Result<Resp, request::RequestError> {
        let mut halted = None;
        let r = request::request(
            client,
            req,
            ask,
            &mut || match self.keep_going(ProcessState::Busy) {
                Ok(()) => true,
                Err(h) => {
                    halted = Some(h);
                    false
                }
            },
        );
        match (r, halted) {
            (Err(request::RequestError::Interrupted { what }), Some(watch::Halt::Down(d))) => {
                Err(request::RequestError::Down { what, source: d })
            }
            (r, _) => r,
        }
    }

    /// True once SIGINT or SIGTERM arrived, and from then on.
    pub fn stop_requested(&self) -> bool {
        if STOP.load(Ordering::SeqCst) {
            return true;
        }
        if self.node.wait(Duration::ZERO).is_err() {
            STOP.store(true, Ordering::SeqCst);
            return true;
        }
        false
    }
}

static STOP: AtomicBool = AtomicBool::new(false);
static INSTALL: Once = Once::new();

/// True once this process received SIGINT or SIGTERM (after a [`Runtime`] started, or
/// [`catch_stop_signals`]).
pub fn stop_signalled() -> bool {
    STOP.load(Ordering::SeqCst)
}

/// From now on SIGINT and SIGTERM no longer end this process but make [`stop_signalled`] true:
/// for a process without a [`Runtime`] that must stop its children before it exits (`gdgr
/// train` stopping its supervisor).
pub fn catch_stop_signals() {
    install_stop_handler();
}

fn install_stop_handler() {
    INSTALL.call_once(|| {
        gdgr_msg::ports::set_stop_check(stop_signalled);
        for signal in [libc::SIGINT, libc::SIGTERM] {
            // SAFETY: the action only stores to an atomic, which is async-signal-safe.
            let r = unsafe {
                signal_hook_registry::register(signal, || STOP.store(true, Ordering::SeqCst))
            };
            if let Err(e) = r {
                tracing::error!(signal, error = %e, "cannot install the stop handler");
            }
        }
    });
}

/// Microseconds since the Unix epoch (message timestamps).
pub fn now_micros() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}
