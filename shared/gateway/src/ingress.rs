//! zenoh to local: samples from zenoh published on local services, zenoh queries sent to the
//! local servers and their responses replied.
//!
//! zenoh's callbacks hand what arrives to this thread through a bounded channel; a callback
//! blocks while it is full, so a local service that pushes back (a reliable feed whose
//! recognizer is behind) slows the zenoh peer down instead of losing samples.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::time::{Duration, Instant};

use gdgr_msg::carry::{Answer, BytesClient, BytesSender, Carried, CarryError, Pattern};
use gdgr_msg::{Endpoints, ServiceNames, create_node};
use zenoh::Wait;
use zenoh::pubsub::Subscriber;
use zenoh::query::{Query, Queryable};

use crate::config::{Direction, GatewayConfig};
use crate::hops::{HopLog, Stage};
use crate::shard::{self, Settler, ShardSide};
use crate::{Counters, GatewayError, envelope, zerr};

/// Messages queued between zenoh's callbacks and the thread.
const INBOX: usize = 8192;

/// A task whose per-task services the egress thread opens; it answers on the channel once they
/// are open.
pub(crate) type Announce = (u64, mpsc::SyncSender<()>);

/// How long a request that starts a task waits for the egress thread to open the task's
/// services before it goes to the local server (the egress thread sleeps at most 10 ms).
const ANNOUNCE_WAIT: Duration = Duration::from_millis(200);

/// The local senders opened so far, with when each last sent.
type Senders = HashMap<(Carried, u64), (Box<dyn BytesSender>, Instant)>;

pub(crate) enum Inbound {
    Sample {
        key: String,
        carried: Carried,
        task: u64,
        bytes: Vec<u8>,
        /// When zenoh's callback got it (`hops::now_ns`; 0 when hop rows are off).
        arrived: u64,
    },
    Query {
        carried: Carried,
        query: Query,
    },
}

/// The sharded-recognizer parts of an ingress ([`crate::shard`]): a shard's accepted tasks, a
/// routing gateway's settling of tasks.
#[derive(Default)]
pub(crate) struct Sharding {
    pub(crate) side: Option<ShardSide>,
    pub(crate) settler: Option<Settler>,
}

pub(crate) struct Ingress {
    sharding: Sharding,
    config: GatewayConfig,
    names: ServiceNames,
    counters: Arc<Counters>,
    rx: mpsc::Receiver<Inbound>,
    announce: mpsc::Sender<Announce>,
    _subscribers: Vec<Subscriber<()>>,
    _queryables: Vec<Queryable<()>>,
}

struct Asked {
    query: Query,
    carried: Carried,
    id: u64,
    deadline: Instant,
}

/// The task and service of a zenoh key under `key_prefix`.
pub(crate) fn parse_key(config: &GatewayConfig, key: &str) -> Option<(Carried, u64)> {
    let path = key.strip_prefix(&config.key_prefix)?.strip_prefix('/')?;
    Carried::parse_path(path)
}

impl Ingress {
    /// Declares the zenoh subscribers and queryables of the `in` routes.
    pub(crate) fn declare(
        config: &GatewayConfig,
        names: &ServiceNames,
        session: &zenoh::Session,
        counters: &Arc<Counters>,
        announce: mpsc::Sender<Announce>,
        sharding: Sharding,
    ) -> Result<Self, GatewayError> {
        let (tx, rx) = mpsc::sync_channel(INBOX);
        let hops_on = crate::hops::enabled();
        let mut subscribers = Vec::new();
        for c in config.routes_of(Pattern::PublishSubscribe, Direction::In) {
            let key = config.key(c.config_name());
            let (tx, cfg, counters) = (tx.clone(), config.clone(), counters.clone());
            let side = sharding.side.clone().filter(|_| c == Carried::Feed);
            let sub = session
                .declare_subscriber(&key)
                .callback(move |sample| {
                    let arrived = if hops_on { crate::hops::now_ns() } else { 0 };
                    let key = sample.key_expr().as_str();
                    let Some((carried, task)) = parse_key(&cfg, key).filter(|(k, _)| *k == c)
                    else {
                        counters.refuse(key, &"a key that names no carried service");
                        return;
                    };
                    // a shard carries in only the feeds of the tasks it was asked for
                    if side.as_ref().is_some_and(|s| !s.serves(task)) {
                        return;
                    }
                    let _ = tx.send(Inbound::Sample {
                        key: key.to_string(),
                        carried,
                        task,
                        bytes: sample.payload().to_bytes().into_owned(),
                        arrived,
                    });
                })
                .wait()
                .map_err(zerr(format!("subscribing to {key}")))?;
            subscribers.push(sub);
        }
        let mut queryables = Vec::new();
        for c in config.routes_of(Pattern::RequestResponse, Direction::In) {
            let key = match &sharding.side {
                Some(s) if c == Carried::Recognize => shard::recognize_key(config, s.spec.index),
                _ => config.key(c.config_name()),
            };
            let tx = tx.clone();
            let q = session
                .declare_queryable(&key)
                .callback(move |query| {
                    let _ = tx.send(Inbound::Query { carried: c, query });
                })
                .wait()
                .map_err(zerr(format!("declaring the queryable {key}")))?;
            queryables.push(q);
        }
        Ok(Self {
            sharding,
            config: config.clone(),
            names: names.clone(),
            counters: counters.clone(),
            rx,
            announce,
            _subscribers: subscribers,
            _queryables: queryables,
        })
    }

    pub(crate) fn run(self, stop: &AtomicBool) -> Result<(), GatewayError> {
        let node = create_node(&format!("gdgr-gateway-in-{}", std::process::id()))?;
        let ep = Endpoints::new(&node, &self.names);
        let mut clients: HashMap<Carried, Box<dyn BytesClient>> = HashMap::new();
        for c in self
            .config
            .routes_of(Pattern::RequestResponse, Direction::In)
        {
            clients.insert(c, c.open_client(&ep)?);
        }
        let mut senders: HashMap<(Carried, u64), (Box<dyn BytesSender>, Instant)> = HashMap::new();
        let mut asked: Vec<Asked> = Vec::new();
        let mut last_sweep = Instant::now();
        let mut env = Vec::new();
        let mut hops = HopLog::from_env("in");
        while !stop.load(Ordering::Relaxed) {
            let timeout = if asked.is_empty() {
                Duration::from_millis(100)
            } else {
                Duration::from_micros(200)
            };
            let first = match self.rx.recv_timeout(timeout) {
                Ok(m) => Some(m),
                Err(RecvTimeoutError::Timeout) => None,
                Err(RecvTimeoutError::Disconnected) => return Ok(()),
            };
            let mut next = first;
            while let Some(m) = next {
                match m {
                    Inbound::Sample {
                        key,
                        carried,
                        task,
                        bytes,
                        arrived,
                    } => self.sample(
                        &ep,
                        &mut senders,
                        &mut hops,
                        (&key, carried, task),
                        &bytes,
                        arrived,
                    )?,
                    Inbound::Query { carried, query } => {
                        if let Some(a) = self.query(&mut clients, carried, query) {
                            asked.push(a);
                        }
                    }
                }
                next = self.rx.try_recv().ok();
            }
            // the local servers' answers
            let now = Instant::now();
            let mut i = 0;
            while i < asked.len() {
                let a = &asked[i];
                let client = clients.get_mut(&a.carried).expect("a client per in route");
                let answer = match client.poll(a.id) {
                    Ok(x) => x,
                    Err(e) => {
                        tracing::warn!(service = a.carried.config_name(), error = %e, "a forwarded request failed");
                        Answer::NoResponse
                    }
                };
                let done = match answer {
                    Answer::Waiting if now < a.deadline => false,
                    Answer::Waiting => {
                        client.forget(a.id);
                        self.counters.unanswered.fetch_add(1, Ordering::Relaxed);
                        true
                    }
                    Answer::NoResponse => {
                        self.counters.unanswered.fetch_add(1, Ordering::Relaxed);
                        true
                    }
                    Answer::Response(bytes) => {
                        if let Some(s) = &self.sharding.settler {
                            s.response(a.carried, &bytes, &self.counters);
                        }
                        let name = a
                            .carried
                            .response_type_name()
                            .expect("request-response has a response type");
                        envelope::seal(name, &bytes, &mut env);
                        match a
                            .query
                            .reply(a.query.key_expr().clone(), env.clone())
                            .wait()
                        {
                            Ok(()) => {
                                self.counters.responses_in.fetch_add(1, Ordering::Relaxed);
                            }
                            Err(e) => {
                                tracing::warn!(service = a.carried.config_name(), error = %e, "cannot reply to a zenoh query")
                            }
                        }
                        true
                    }
                };
                if done {
                    // dropping the query finishes it: the asking gateway sees the end of replies
                    asked.swap_remove(i);
                } else {
                    i += 1;
                }
            }
            if last_sweep.elapsed() >= Duration::from_secs(1) {
                last_sweep = Instant::now();
                let idle = self.config.idle_close;
                senders.retain(|(c, t), (s, last)| {
                    let keep = !c.per_task() || last.elapsed() < idle;
                    if !keep {
                        tracing::debug!(
                            service = s.service(),
                            task = t,
                            "closing an idle carried service"
                        );
                    }
                    keep
                });
            }
        }
        Ok(())
    }

    fn sample(
        &self,
        ep: &Endpoints,
        senders: &mut Senders,
        hops: &mut HopLog,
        (key, carried, task): (&str, Carried, u64),
        bytes: &[u8],
        arrived: u64,
    ) -> Result<(), GatewayError> {
        let payload = match envelope::open(bytes, carried.type_name()) {
            Ok(p) => p,
            Err(e) => {
                self.counters.refuse(key, &e);
                return Ok(());
            }
        };
        if hops.on() {
            hops.mark_at(Stage::Arrived, payload, arrived);
            hops.mark(Stage::Dequeued, payload);
        }
        let entry = match senders.entry((carried, task)) {
            std::collections::hash_map::Entry::Occupied(o) => o.into_mut(),
            std::collections::hash_map::Entry::Vacant(v) => {
                let s = carried.open_sender(ep, task)?;
                self.counters.opened.fetch_add(1, Ordering::Relaxed);
                tracing::debug!(service = s.service(), "carrying in");
                v.insert((s, Instant::now()))
            }
        };
        entry.1 = Instant::now();
        match entry.0.send_bytes(payload) {
            Ok(_) => {
                hops.mark(Stage::Published, payload);
                self.counters.samples_in.fetch_add(1, Ordering::Relaxed);
            }
            Err(e @ (CarryError::Size { .. } | CarryError::Invalid { .. })) => {
                self.counters.refuse(key, &e)
            }
            Err(e) => {
                let n = self.counters.send_failures.fetch_add(1, Ordering::Relaxed) + 1;
                if n.is_power_of_two() {
                    tracing::warn!(key, failures = n, error = %e, "cannot send on the local service");
                }
            }
        }
        Ok(())
    }

    fn query(
        &self,
        clients: &mut HashMap<Carried, Box<dyn BytesClient>>,
        carried: Carried,
        query: Query,
    ) -> Option<Asked> {
        let key = query.key_expr().as_str().to_string();
        let bytes = query
            .payload()
            .map(|p| p.to_bytes().into_owned())
            .unwrap_or_default();
        let payload = match envelope::open(&bytes, carried.type_name()) {
            Ok(p) => p,
            Err(e) => {
                self.counters.refuse(&key, &e);
                return None;
            }
        };
        self.counters.requests_in.fetch_add(1, Ordering::Relaxed);
        if let Some(task) = carried.announced_task(payload) {
            if let Some(s) = self
                .sharding
                .side
                .as_ref()
                .filter(|_| carried == Carried::Recognize)
            {
                s.accept(task);
            }
            // the task's posteriors must find our receiver when the server starts it: a
            // latest-wins service hands a late subscriber nothing until its next sample
            let (done, opened) = mpsc::sync_channel(1);
            if self.announce.send((task, done)).is_ok()
                && opened.recv_timeout(ANNOUNCE_WAIT).is_err()
            {
                tracing::warn!(
                    task,
                    "the task's services were not open in time; its first samples may be missed"
                );
            }
        }
        let client = clients.get_mut(&carried).expect("a client per in route");
        match client.send_bytes(payload) {
            Ok(id) => Some(Asked {
                query,
                carried,
                id,
                deadline: Instant::now() + self.config.query_timeout,
            }),
            Err(e @ (CarryError::Size { .. } | CarryError::Invalid { .. })) => {
                self.counters.refuse(&key, &e);
                None
            }
            Err(e) => {
                tracing::warn!(key, error = %e, "cannot send a forwarded request");
                self.counters.unanswered.fetch_add(1, Ordering::Relaxed);
                None
            }
        }
    }
}
