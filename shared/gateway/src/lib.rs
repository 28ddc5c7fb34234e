//! The gateway between one host's iceoryx2 services and zenoh.
//!
//! iceoryx2 ends at the machine's shared memory; zenoh carries pub/sub and queries over the
//! network. A gateway forwards, per its [`GatewayConfig`], the samples of named
//! publish-subscribe services (per-task ones such as `feed/*` found by reading iceoryx2's
//! service list) and maps request-response services onto zenoh queries and queryables. It is
//! generic over payload bytes: the message types, their type names and QoS come from
//! `gdgr_msg::carry`; every payload crosses in an [`envelope`] naming its type, checked on
//! arrival (a peer with another layout is refused, logged and counted, never misread), and
//! becomes a message again only through `gdgr_msg::carry::from_bytes` (size and validation),
//! then is sent on with the local service's own validating sender.
//!
//! Two threads, each with its own iceoryx2 node (iceoryx2 ports stay on their thread):
//! [`egress`] (local to zenoh: local receivers and servers) and [`ingress`] (zenoh to local:
//! local senders and clients, fed by zenoh's callbacks through a bounded channel, so a full
//! local service pushes back on zenoh instead of dropping). zenoh's session reconnects to its
//! `connect` endpoints by itself when a peer comes back.
//!
//! The remote-agent deployment: the hub carries `feed/*` and `recognize` in and `posterior/*`
//! out; the edge the reverse (`config/gateway.toml`, `[roles.hub]` and `[roles.edge]`).

#![forbid(unsafe_code)]

pub mod config;
mod egress;
pub mod envelope;
pub mod hops;
mod ingress;
pub mod shard;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;

pub use config::{ConfigError, DEFAULT_CONFIG_PATH, Direction, GatewayConfig, Route};
use gdgr_msg::carry::CarryError;
use gdgr_msg::{IpcError, NameError, ServiceNames};
use zenoh::Wait;

/// What stops a gateway.
#[derive(Debug, thiserror::Error)]
pub enum GatewayError {
    #[error("zenoh: {what}: {detail}")]
    Zenoh { what: String, detail: String },
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Carry(#[from] CarryError),
    #[error(transparent)]
    Name(#[from] NameError),
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("the {0} thread of the gateway panicked")]
    Panicked(&'static str),
}

pub(crate) fn zerr(what: impl Into<String>) -> impl FnOnce(zenoh::Error) -> GatewayError {
    let what = what.into();
    move |e| GatewayError::Zenoh {
        what,
        detail: e.to_string(),
    }
}

/// The gateway's counters (shared by its threads; read with [`Gateway::stats`]).
#[derive(Debug, Default)]
pub struct Counters {
    /// Samples put on zenoh from local services.
    pub samples_out: AtomicU64,
    /// Samples from zenoh sent on local services.
    pub samples_in: AtomicU64,
    /// Local requests sent as zenoh queries / answered.
    pub requests_out: AtomicU64,
    pub responses_out: AtomicU64,
    /// zenoh queries sent to local servers / replied.
    pub requests_in: AtomicU64,
    pub responses_in: AtomicU64,
    /// Envelopes refused: another type (layout version), another envelope version, not an
    /// envelope, or bytes that are not a valid message of the carried type.
    pub refused: AtomicU64,
    /// Local sends that failed (a reliable receiver full for 5 s, a local service gone).
    pub send_failures: AtomicU64,
    /// Requests that got no response (no remote server, dropped, timed out).
    pub unanswered: AtomicU64,
    /// Per-task services opened so far (both directions).
    pub opened: AtomicU64,
    /// Routing gateway: routed tasks whose outcome the store owner acknowledged.
    pub settled: AtomicU64,
    /// Routing gateway: tasks of a lost shard taken over by another.
    pub taken_over: AtomicU64,
    /// Routing gateway: tasks lost (refused with no shard alive, or not taken over), each
    /// reported in an error line naming it and the shard.
    pub lost: AtomicU64,
    /// What a routing gateway tells its user of its shards (shard alive, shard lost, task taken
    /// over, task lost), oldest first, until taken ([`Gateway::take_reports`]).
    reports: std::sync::Mutex<std::collections::VecDeque<String>>,
}

/// The report lines a gateway keeps until they are taken.
pub const MAX_REPORTS: usize = 1024;

/// A copy of the counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stats {
    pub samples_out: u64,
    pub samples_in: u64,
    pub requests_out: u64,
    pub responses_out: u64,
    pub requests_in: u64,
    pub responses_in: u64,
    pub refused: u64,
    pub send_failures: u64,
    pub unanswered: u64,
    pub opened: u64,
    pub settled: u64,
    pub taken_over: u64,
    pub lost: u64,
}

impl Counters {
    pub fn snapshot(&self) -> Stats {
        let l = |a: &AtomicU64| a.load(Ordering::Relaxed);
        Stats {
            samples_out: l(&self.samples_out),
            samples_in: l(&self.samples_in),
            requests_out: l(&self.requests_out),
            responses_out: l(&self.responses_out),
            requests_in: l(&self.requests_in),
            responses_in: l(&self.responses_in),
            refused: l(&self.refused),
            send_failures: l(&self.send_failures),
            unanswered: l(&self.unanswered),
            opened: l(&self.opened),
            settled: l(&self.settled),
            taken_over: l(&self.taken_over),
            lost: l(&self.lost),
        }
    }

    /// Queues a report line for the user (at most [`MAX_REPORTS`] kept, the oldest dropped).
    pub(crate) fn report(&self, line: String) {
        let mut r = self.reports.lock().unwrap_or_else(|p| p.into_inner());
        if r.len() >= MAX_REPORTS {
            r.pop_front();
        }
        r.push_back(line);
    }

    /// Counts a refused envelope and logs it: the first, then at every power of two (a
    /// mismatched peer sending thousands a second must not flood the log).
    pub(crate) fn refuse(&self, key: &str, why: &dyn std::fmt::Display) {
        let n = self.refused.fetch_add(1, Ordering::Relaxed) + 1;
        if n.is_power_of_two() {
            tracing::warn!(key, refused = n, "refusing what a peer sent: {why}");
        }
    }
}

impl std::fmt::Display for Stats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "samples_out={} samples_in={} requests_out={} responses_out={} requests_in={} responses_in={} refused={} send_failures={} unanswered={} opened={} settled={} taken_over={} lost={}",
            self.samples_out,
            self.samples_in,
            self.requests_out,
            self.responses_out,
            self.requests_in,
            self.responses_in,
            self.refused,
            self.send_failures,
            self.unanswered,
            self.opened,
            self.settled,
            self.taken_over,
            self.lost
        )
    }
}

/// The zenoh configuration of a gateway: its file if any, then mode, endpoints, and multicast
/// scouting off (a gateway reaches only the peers it is told).
pub fn zenoh_config(c: &GatewayConfig) -> Result<zenoh::Config, GatewayError> {
    let mut z = match &c.zenoh_config {
        Some(p) => zenoh::Config::from_file(p).map_err(zerr(format!(
            "reading the zenoh configuration {}",
            p.display()
        )))?,
        None => zenoh::Config::default(),
    };
    let list = |v: &[String]| {
        let items: Vec<String> = v.iter().map(|e| format!("{e:?}")).collect();
        format!("[{}]", items.join(","))
    };
    for (key, value) in [
        ("mode", format!("{:?}", c.mode)),
        ("listen/endpoints", list(&c.listen)),
        ("connect/endpoints", list(&c.connect)),
        ("scouting/multicast/enabled", "false".into()),
    ] {
        z.insert_json5(key, &value)
            .map_err(zerr(format!("setting {key} = {value}")))?;
    }
    Ok(z)
}

/// A running gateway: its zenoh session and its two threads.
pub struct Gateway {
    session: zenoh::Session,
    counters: Arc<Counters>,
    stop: Arc<AtomicBool>,
    threads: Vec<(&'static str, JoinHandle<Result<(), GatewayError>>)>,
    /// A recognizer shard's liveliness token, held while the gateway runs.
    _token: Option<zenoh::liveliness::LivelinessToken>,
}

impl Gateway {
    /// Opens the zenoh session and starts carrying the local services of instance prefix
    /// `prefix` as `config` says.
    pub fn start(config: &GatewayConfig, prefix: &str) -> Result<Self, GatewayError> {
        config.validate()?;
        let names = ServiceNames::new(prefix)?;
        let session = zenoh::open(zenoh_config(config)?)
            .wait()
            .map_err(zerr("opening the session"))?;
        let counters = Arc::new(Counters::default());
        let stop = Arc::new(AtomicBool::new(false));
        let (announce_tx, announce_rx) = std::sync::mpsc::channel();
        let mut threads = Vec::new();
        let shard_side = config.shard.map(shard::ShardSide::new);
        let router = match config.shards {
            Some(n) => Some(shard::Router::declare(config, n, &session)?),
            None => None,
        };
        let ingress = ingress::Ingress::declare(
            config,
            &names,
            &session,
            &counters,
            announce_tx,
            ingress::Sharding {
                side: shard_side.clone(),
                settler: router.as_ref().map(|r| r.settler()),
            },
        )?;
        {
            let stop = stop.clone();
            threads.push((
                "ingress",
                std::thread::Builder::new()
                    .name("gw-ingress".into())
                    .spawn(move || ingress.run(&stop))
                    .expect("spawn the ingress thread"),
            ));
        }
        {
            let (config, names, session, counters, stop) = (
                config.clone(),
                names.clone(),
                session.clone(),
                counters.clone(),
                stop.clone(),
            );
            threads.push((
                "egress",
                std::thread::Builder::new()
                    .name("gw-egress".into())
                    .spawn(move || {
                        egress::run(
                            &config,
                            &names,
                            &session,
                            &counters,
                            announce_rx,
                            &stop,
                            router,
                        )
                    })
                    .expect("spawn the egress thread"),
            ));
        }
        tracing::info!(
            prefix,
            key_prefix = %config.key_prefix,
            listen = ?config.listen,
            connect = ?config.connect,
            out = ?config.routes.iter().filter(|r| r.direction == Direction::Out).map(|r| r.carried.config_name()).collect::<Vec<_>>(),
            r#in = ?config.routes.iter().filter(|r| r.direction == Direction::In).map(|r| r.carried.config_name()).collect::<Vec<_>>(),
            zid = %session.zid(),
            shard = ?config.shard.map(|s| s.to_string()),
            shards = ?config.shards,
            "gateway carrying"
        );
        // a shard announces itself once its queryable is declared
        let token = match &shard_side {
            Some(s) => Some(s.declare_token(config, &session)?),
            None => None,
        };
        Ok(Self {
            session,
            counters,
            stop,
            threads,
            _token: token,
        })
    }

    pub fn stats(&self) -> Stats {
        self.counters.snapshot()
    }

    /// The report lines of a routing gateway since the last call (shards alive and lost, tasks
    /// taken over or lost), oldest first; `gdgr-gateway` prints each on stdout as `shards: ...`.
    pub fn take_reports(&self) -> Vec<String> {
        let mut r = self
            .counters
            .reports
            .lock()
            .unwrap_or_else(|p| p.into_inner());
        r.drain(..).collect()
    }

    /// The zenoh peers this gateway is connected to now.
    pub fn peers(&self) -> usize {
        self.session.info().peers_zid().wait().count()
    }

    /// An error if a thread ended (it only ends on an error, or panics).
    pub fn check(&mut self) -> Result<(), GatewayError> {
        if let Some(i) = self.threads.iter().position(|(_, t)| t.is_finished()) {
            let (name, t) = self.threads.swap_remove(i);
            self.stop.store(true, Ordering::SeqCst);
            return match t.join() {
                Ok(Ok(())) => Err(GatewayError::Panicked(name)),
                Ok(Err(e)) => Err(e),
                Err(_) => Err(GatewayError::Panicked(name)),
            };
        }
        Ok(())
    }

    /// Stops both threads and closes the session; the final counters.
    pub fn stop(mut self) -> Result<Stats, GatewayError> {
        self.stop.store(true, Ordering::SeqCst);
        let mut first = Ok(());
        for (name, t) in self.threads.drain(..) {
            let r = t.join().unwrap_or(Err(GatewayError::Panicked(name)));
            if first.is_ok() {
                first = r;
            }
        }
        let _ = self.session.close().wait();
        first.map(|()| self.counters.snapshot())
    }
}

impl Drop for Gateway {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        for (_, t) in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// The zenoh this gateway is built with (tests and tools open their own sessions with it).
pub use zenoh;
