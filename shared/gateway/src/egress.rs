//! Local to zenoh: the samples of local publishers put on zenoh, local clients' requests sent
//! as zenoh queries and the replies answered locally.
//!
//! Per-task services are found two ways: a request that starts a task (`recognize`, `agent`,
//! whichever side of the gateway it came from) opens that task's carried services at once, and
//! every `discovery_ms` a thread of its own reads iceoryx2's service list for the others. After a sample the loop
//! polls for `spin_micros`, then sleeps on the services' events (a WaitSet rebuilt when the set
//! of services changes), at most 10 ms so it notices new services and the stop flag.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use gdgr_msg::carry::{BytesReceiver, BytesServer, Carried, Pattern};
use gdgr_msg::iceoryx2::prelude::*;
use gdgr_msg::qos::Delivery;
use gdgr_msg::{Endpoints, Ipc, IpcError, ServiceNames, create_node, names::ROOT};
use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;
use zenoh::query::{ConsolidationMode, QueryTarget, Reply};

use crate::config::{Direction, GatewayConfig};
use crate::hops::{HopLog, Stage};
use crate::shard::Router;
use crate::{Counters, GatewayError, envelope, zerr};

/// The longest sleep between two looks at the stop flag, new services and pending queries.
const MAX_SLEEP: Duration = Duration::from_millis(10);

struct Carrying {
    rx: Box<dyn BytesReceiver>,
    publisher: Publisher<'static>,
    type_name: &'static str,
    last: Instant,
}

struct Forwarded {
    carried: Carried,
    id: u64,
    /// A `recognize` routed to a shard: its task.
    routed: Option<u64>,
    replies: FifoChannelHandler<Reply>,
    deadline: Instant,
}

fn ice<E: std::fmt::Debug>(op: &'static str) -> impl FnOnce(E) -> GatewayError {
    move |e| {
        GatewayError::Ipc(IpcError::Iceoryx {
            op,
            service: "gateway".into(),
            detail: format!("{e:?}"),
        })
    }
}

struct Egress<'a> {
    config: &'a GatewayConfig,
    session: &'a zenoh::Session,
    counters: &'a Counters,
    ep: Endpoints<'a>,
    pubsub: Vec<Carried>,
    carrying: HashMap<(Carried, u64), Carrying>,
    changed: bool,
    hops: HopLog,
}

impl Egress<'_> {
    fn open(&mut self, carried: Carried, task: u64) -> Result<(), GatewayError> {
        if self.carrying.contains_key(&(carried, task)) {
            return Ok(());
        }
        let rx = carried.open_receiver(&self.ep, task)?;
        let key = self.config.key(&carried.kind(task).path());
        // zenoh's links are reliable by default; a reliable service also blocks when congested
        let congestion = match carried.delivery() {
            Delivery::Reliable { .. } => CongestionControl::Block,
            Delivery::LatestWins => CongestionControl::Drop,
        };
        let publisher = self
            .session
            .declare_publisher(key.clone())
            .congestion_control(congestion)
            .express(self.config.express)
            .wait()
            .map_err(zerr(format!("declaring the publisher {key}")))?;
        tracing::debug!(service = rx.service(), key, "carrying out");
        self.counters.opened.fetch_add(1, Ordering::Relaxed);
        self.carrying.insert(
            (carried, task),
            Carrying {
                rx,
                publisher,
                type_name: carried.type_name(),
                last: Instant::now(),
            },
        );
        self.changed = true;
        Ok(())
    }

    /// Opens the carried per-task services of `task`.
    fn announce(&mut self, task: u64) -> Result<(), GatewayError> {
        for c in self.pubsub.clone() {
            if c.per_task() {
                self.open(c, task)?;
            }
        }
        Ok(())
    }

    /// Opens the carried services the discovery thread found that are not open yet.
    fn open_found(&mut self, found: &[(Carried, u64)]) -> Result<(), GatewayError> {
        for &(c, task) in found {
            if self.pubsub.contains(&c) {
                self.open(c, task)?;
            }
        }
        Ok(())
    }

    /// Forwards every queued sample; true if there was one.
    fn forward_samples(
        &mut self,
        env: &mut Vec<u8>,
        buf: &mut Vec<u8>,
        router: Option<&Router>,
    ) -> Result<bool, GatewayError> {
        let mut any = false;
        for (k, c) in self.carrying.iter_mut() {
            let mut n = 0u64;
            while c.rx.try_recv_bytes(buf)? {
                self.hops.mark(Stage::Taken, buf);
                envelope::seal(c.type_name, buf, env);
                n += 1;
                // a routing gateway keeps a task's feed for a take-over, and holds it during one
                if k.0 == Carried::Feed && router.is_some_and(|r| !r.feed(k.1, env)) {
                    continue;
                }
                if let Err(e) = c.publisher.put(env.clone()).wait() {
                    let f = self.counters.send_failures.fetch_add(1, Ordering::Relaxed) + 1;
                    if f.is_power_of_two() {
                        tracing::warn!(service = c.rx.service(), task = k.1, error = %e, "cannot put on zenoh");
                    }
                }
                self.hops.mark(Stage::Put, buf);
            }
            if n > 0 {
                c.last = Instant::now();
                self.counters.samples_out.fetch_add(n, Ordering::Relaxed);
                any = true;
            }
        }
        Ok(any)
    }
}

/// What the discovery thread sends: the carried pub-sub services of the prefix it found.
type Found = Result<Vec<(Carried, u64)>, GatewayError>;

/// The per-task services of `prefix` in iceoryx2's service list, read every `period` on a
/// thread of its own: reading the list costs 5-30 ms on the 2-core VM under load (each service's
/// static configuration is a file), and on the forwarding thread it held every sample back that
/// long every period (the cross-gateway p99 of 4-18 ms, `gdgr bench gateway --hops`: the first
/// hop's slowest 1% took 10-15 ms, the listing's median 12 ms, 2026-12-18).
fn spawn_discovery(prefix: &str, period: Duration) -> mpsc::Receiver<Found> {
    let head = format!("{ROOT}/{prefix}/");
    let (tx, rx) = mpsc::sync_channel::<Found>(4);
    // it ends when the egress thread drops `rx` (or on an error, which it hands over first)
    std::thread::Builder::new()
        .name("gw-discover".into())
        .spawn(move || {
            loop {
                let mut found = Vec::new();
                let r = ipc::Service::list(iceoryx2::config::Config::global_config(), |s| {
                    let d = &s.static_details;
                    if matches!(
                        d.messaging_pattern(),
                        iceoryx2::service::static_config::messaging_pattern::MessagingPattern::PublishSubscribe(_)
                    ) && let Some(path) = d.name().as_str().strip_prefix(&head)
                        && let Some((c, task)) = Carried::parse_path(path)
                    {
                        found.push((c, task));
                    }
                    CallbackProgression::Continue
                })
                .map(|()| found)
                .map_err(ice("list services"));
                let failed = r.is_err();
                if tx.send(r).is_err() || failed {
                    return;
                }
                std::thread::sleep(period);
            }
        })
        .expect("spawn the discovery thread");
    rx
}

/// A local request forwarded as a zenoh query on `key` (its sealed envelope `payload`): asked of
/// every queryable, replies unconsolidated, blocking when congested, for `query_timeout`.
pub(crate) fn query(
    session: &zenoh::Session,
    config: &GatewayConfig,
    key: &str,
    payload: Vec<u8>,
) -> Result<FifoChannelHandler<Reply>, GatewayError> {
    session
        .get(key)
        .payload(payload)
        .target(QueryTarget::All)
        .consolidation(ConsolidationMode::None)
        .congestion_control(CongestionControl::Block)
        .timeout(config.query_timeout)
        .wait()
        .map_err(zerr(format!("querying {key}")))
}

pub(crate) fn run(
    config: &GatewayConfig,
    names: &ServiceNames,
    session: &zenoh::Session,
    counters: &Arc<Counters>,
    announced: mpsc::Receiver<crate::ingress::Announce>,
    stop: &AtomicBool,
    mut router: Option<Router>,
) -> Result<(), GatewayError> {
    let node = create_node(&format!("gdgr-gateway-out-{}", std::process::id()))?;
    let mut g = Egress {
        config,
        session,
        counters,
        ep: Endpoints::new(&node, names),
        pubsub: config.routes_of(Pattern::PublishSubscribe, Direction::Out),
        carrying: HashMap::new(),
        changed: true,
        hops: HopLog::from_env("out"),
    };
    let mut servers: Vec<(Carried, Box<dyn BytesServer>, String)> = Vec::new();
    for c in config.routes_of(Pattern::RequestResponse, Direction::Out) {
        servers.push((c, c.open_server(&g.ep)?, config.key(c.config_name())));
    }
    for c in g.pubsub.clone() {
        if !c.per_task() {
            g.open(c, 0)?;
        }
    }
    let mut forwarded: Vec<Forwarded> = Vec::new();
    let (mut env, mut buf) = (Vec::new(), Vec::new());
    // only per-task services are discovered (the others are opened above): a gateway that
    // carries none out (rollout roles) lists nothing, which on a 2-core host is CPU the learner
    // keeps
    let found = if g.pubsub.iter().any(|c| c.per_task()) {
        spawn_discovery(names.prefix(), config.discovery_period)
    } else {
        mpsc::sync_channel(0).1
    };
    let mut last_sample = Instant::now() - config.spin;
    let mut last_sweep = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        while let Ok(list) = found.try_recv() {
            // (a disconnected channel, no discovery thread, ends the loop like an empty one)
            g.open_found(&list?)?;
        }
        while let Ok((task, done)) = announced.try_recv() {
            g.announce(task)?;
            let _ = done.send(());
        }
        let mut busy = g.forward_samples(&mut env, &mut buf, router.as_ref())?;
        if let Some(r) = router.as_mut() {
            busy |= r.tick(config, session, counters)?;
        }
        // local requests out as zenoh queries
        for (c, server, key) in servers.iter_mut() {
            while let Some((id, bytes)) = server.try_receive_bytes()? {
                busy = true;
                let announced = c.announced_task(&bytes);
                if let Some(task) = announced {
                    g.announce(task)?;
                }
                envelope::seal(c.type_name(), &bytes, &mut env);
                // sharded recognizers: the task's shard, or none alive (refused, reported)
                let routed = announced.filter(|_| *c == Carried::Recognize && router.is_some());
                let shard_key = match (routed, router.as_ref()) {
                    (Some(task), Some(r)) => match r.route(config, task, &env, counters) {
                        Some(k) => Some(k),
                        None => {
                            let _ = server.refuse(id);
                            continue;
                        }
                    },
                    _ => None,
                };
                let key = shard_key.as_ref().unwrap_or(key);
                let replies = query(session, config, key, env.clone())?;
                counters.requests_out.fetch_add(1, Ordering::Relaxed);
                forwarded.push(Forwarded {
                    carried: *c,
                    id,
                    routed,
                    replies,
                    deadline: Instant::now() + config.query_timeout,
                });
            }
        }
        // their replies
        let mut i = 0;
        while i < forwarded.len() {
            let f = &forwarded[i];
            let server = &mut servers
                .iter_mut()
                .find(|(c, _, _)| *c == f.carried)
                .expect("a server per out route")
                .1;
            let done = match f.replies.try_recv() {
                Ok(Some(reply)) => match reply.result() {
                    Ok(sample) => {
                        let bytes = sample.payload().to_bytes();
                        let name = f.carried.response_type_name().expect("a response type");
                        let opened = envelope::open(&bytes, name);
                        if let (Some(task), Some(r)) = (f.routed, router.as_ref()) {
                            r.answered(task, opened.as_ref().ok().copied());
                        }
                        match opened {
                            Ok(p) => match server.respond_bytes(f.id, p) {
                                Ok(()) => {
                                    counters.responses_out.fetch_add(1, Ordering::Relaxed);
                                }
                                Err(e) => counters.refuse(sample.key_expr().as_str(), &e),
                            },
                            Err(e) => {
                                counters.refuse(sample.key_expr().as_str(), &e);
                                let _ = server.refuse(f.id);
                            }
                        }
                        true
                    }
                    Err(e) => {
                        tracing::warn!(service = f.carried.config_name(), error = ?e.payload().try_to_string(), "a remote server replied with an error");
                        false
                    }
                },
                Ok(None) if Instant::now() < f.deadline => false,
                // the query ended (every replier done, or its timeout) without a reply
                Ok(None) | Err(_) => {
                    if let (Some(task), Some(r)) = (f.routed, router.as_ref()) {
                        r.answered(task, None);
                    }
                    counters.unanswered.fetch_add(1, Ordering::Relaxed);
                    let _ = server.refuse(f.id);
                    true
                }
            };
            if done {
                forwarded.swap_remove(i);
            } else {
                i += 1;
            }
        }
        if last_sweep.elapsed() >= Duration::from_secs(1) {
            last_sweep = Instant::now();
            let idle = config.idle_close;
            let before = g.carrying.len();
            g.carrying
                .retain(|(c, _), k| !c.per_task() || k.last.elapsed() < idle);
            g.changed |= g.carrying.len() != before;
        }
        if busy {
            last_sample = Instant::now();
            continue;
        }
        let waited = last_sample.elapsed();
        if waited < config.spin {
            gdgr_msg::qos::pause_while_polling(waited);
            continue;
        }
        // sleep on every carried service's and server's events
        let timeout = if forwarded.is_empty() && !router.as_ref().is_some_and(Router::pending) {
            MAX_SLEEP
        } else {
            Duration::from_micros(500)
        };
        if g.carrying.is_empty() && servers.is_empty() {
            std::thread::sleep(timeout);
            continue;
        }
        let ws = WaitSetBuilder::new()
            .create::<Ipc>()
            .map_err(ice("create waitset"))?;
        let mut guards = Vec::new();
        for c in g.carrying.values() {
            guards.push(
                ws.attach_notification(c.rx.listener())
                    .map_err(ice("attach"))?,
            );
        }
        for (_, s, _) in &servers {
            guards.push(
                ws.attach_notification(s.listener())
                    .map_err(ice("attach"))?,
            );
        }
        g.changed = false;
        ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
            .map_err(ice("wait"))?;
        drop(guards);
        for c in g.carrying.values() {
            c.rx.drain_events()?;
        }
        for (_, s, _) in &servers {
            s.drain_events()?;
        }
    }
    Ok(())
}
