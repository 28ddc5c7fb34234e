//! The quality of service of every gdgr service, in one place.
//!
//! iceoryx2's defaults lose data silently (subscriber buffer 2, safe overflow on, at most 2
//! publishers / 8 subscribers / 20 nodes), so every service is sized here explicitly, and every
//! process opens services only through [`crate::ports`], which applies these settings. Both sides
//! of a service must open it with the same settings (iceoryx2 rejects an open that asks for more
//! than the creator configured), which is another reason to have exactly one table.
//!
//! | service            | pattern | max pub/srv | max sub/cli | nodes | buffer | history | delivery        |
//! |--------------------|---------|-------------|-------------|-------|--------|---------|-----------------|
//! | `feed/<task>`      | pub-sub | 2           | 4           | 8     | 256    | 0       | reliable, 5 s   |
//! | `transitions`      | pub-sub | 16          | 2           | 24    | 32     | 0       | reliable, 5 s   |
//! | `weights`          | pub-sub | 2           | 8           | 16    | 1      | 1       | latest wins     |
//! | `posterior/<task>` | pub-sub | 2           | 8           | 12    | 4      | 1       | latest wins     |
//! | `heartbeat`        | pub-sub | 64          | 4           | 72    | 4      | 0       | latest wins     |
//! | `adapt`            | req-res | 2           | 8           | 12    | 4 req / 4 resp | - | reliable, 5 s |
//! | `outcome`          | req-res | 2           | 8           | 12    | 16 req / 2 resp | - | reliable, 5 s |
//! | `demo`             | req-res | 2           | 8           | 12    | 4 req / 2 resp | - | reliable, 5 s |
//! | `recognize`        | req-res | 8           | 8           | 20    | 8 req / 2 resp | - | reliable, 5 s |
//! | `agent`            | req-res | 2           | 8           | 12    | 4 req / 2 resp | - | reliable, 5 s |
//! | `status`           | pub-sub | 2           | 8           | 12    | 2      | 1       | latest wins     |
//! | `store-summary`    | pub-sub | 2           | 8           | 12    | 2      | 1       | latest wins     |
//! | `domain-train`     | req-res | 2           | 4           | 8     | 4 req / 2 resp | - | reliable, 5 s |
//! | `domain-progress`  | pub-sub | 2           | 8           | 12    | 2      | 1       | latest wins     |
//!
//! *reliable*: safe overflow off, backpressure `RetryUntilDelivered`, bounded by a timeout after
//! which `send` fails (`IpcError::Iceoryx`, op `send`) instead of blocking forever on a dead or
//! stuck peer. Caveat (iceoryx2): a receiver that has not attached to a new publisher yet (no
//! receive since it appeared) gets at most `buffer` samples and the rest are dropped without
//! backpressure; `Sender::shortfalls` counts such sends, `Receiver::update_connections` attaches.
//! *latest wins*: safe overflow on (the oldest queued sample is overwritten), never blocks; the
//! receiver keeps the newest (`Receiver::latest`). `history` 1 hands a late subscriber the current
//! weights/posterior when the publisher next sends or updates its connections.
//!
//! The observation feed is reliable although gaps are allowed: the end-of-trace flag must arrive.
//! Every data service has an event service of the same name (sized by [`EventQos::for_pubsub`] /
//! [`EventQos::for_request_response`]); senders notify after sending, receivers block on it.

use core::time::Duration;

use iceoryx2::prelude::EventId;

/// How a service behaves when a receiver's buffer is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// No loss: overflow off, the sender retries until delivered, for at most `timeout` per
    /// receiver; then the send fails (`IpcError::Iceoryx` with op `send`).
    Reliable { timeout: Duration },
    /// Overflow on: a full buffer drops its oldest sample; the sender never blocks.
    LatestWins,
}

impl Delivery {
    pub const fn safe_overflow(&self) -> bool {
        matches!(self, Delivery::LatestWins)
    }
}

/// The timeout of reliable services.
pub const RELIABLE_TIMEOUT: Duration = Duration::from_secs(5);

/// How long a client polls for the answer to what it just sent before it sleeps on the answer's
/// event ([`crate::Receiver::recv_answer`]): a posterior comes about 30-70 us after its
/// observation on an idle machine, and sleeping instead costs the client's wake-up (about 45 us
/// on the 2-core VM). Bounded, and spent only while an answer is due.
pub const ANSWER_SPIN: Duration = Duration::from_micros(300);

/// A poll loop spins without a system call for this long after its last catch, then yields
/// the core between polls: an answer usually comes within it, and past it the producer may be
/// waiting for this very core (a busy machine, or the scheduler put both ends on one core).
/// 10 us, not 50: on the 2-vCPU VM the Python client's round-trip p99 fell from 199-229 to
/// 147-159 us and the Rust client's stayed at 77-90 us (`python/bench.py`, 5 runs each, 2026-12-17):
/// a client spinning 50 us kept a recognizer that woke on its core off the CPU that long.
pub const PURE_SPIN: Duration = Duration::from_micros(10);

/// The pause between two polls of a loop that has polled for `waited` since its last catch:
/// a spin-loop hint within [`PURE_SPIN`], the scheduler's yield after.
pub fn pause_while_polling(waited: Duration) {
    if waited < PURE_SPIN {
        std::hint::spin_loop();
    } else {
        std::thread::yield_now();
    }
}
const RELIABLE: Delivery = Delivery::Reliable {
    timeout: RELIABLE_TIMEOUT,
};

/// Settings of a publish-subscribe service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PubSubQos {
    pub max_publishers: usize,
    pub max_subscribers: usize,
    pub max_nodes: usize,
    /// Per publisher-subscriber connection; also the service's max buffer size.
    pub subscriber_buffer: usize,
    pub history: usize,
    /// Samples a subscriber may hold at once.
    pub max_borrowed: usize,
    pub delivery: Delivery,
}

/// Settings of a request-response service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RequestResponseQos {
    pub max_servers: usize,
    pub max_clients: usize,
    pub max_nodes: usize,
    /// Requests a client may have in flight (also the server's request buffer per client).
    pub max_active_requests_per_client: usize,
    /// Responses buffered per request.
    pub response_buffer: usize,
    pub delivery: Delivery,
}

/// Settings of the event service that accompanies a data service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EventQos {
    pub max_notifiers: usize,
    pub max_listeners: usize,
    pub max_nodes: usize,
}

impl EventQos {
    pub const fn for_pubsub(q: &PubSubQos) -> Self {
        Self {
            max_notifiers: q.max_publishers,
            max_listeners: q.max_subscribers,
            max_nodes: q.max_nodes,
        }
    }

    /// Clients and servers both notify (request sent / response sent) and both listen.
    pub const fn for_request_response(q: &RequestResponseQos) -> Self {
        Self {
            max_notifiers: q.max_clients + q.max_servers,
            max_listeners: q.max_clients + q.max_servers,
            max_nodes: q.max_nodes,
        }
    }
}

/// Event ids on the event services.
pub mod event {
    use super::EventId;

    /// A publisher sent a sample.
    pub const SAMPLE_SENT: EventId = EventId::new(1);
    /// A client sent a request.
    pub const REQUEST_SENT: EventId = EventId::new(2);
    /// A server sent a response, or finished (dropped) a request without one.
    pub const RESPONSE_SENT: EventId = EventId::new(3);
    /// The largest id in use (the event services are created with this as their maximum).
    pub const MAX_ID: usize = 3;
}

pub const FEED: PubSubQos = PubSubQos {
    max_publishers: 2,
    max_subscribers: 4,
    max_nodes: 8,
    subscriber_buffer: 256,
    history: 0,
    max_borrowed: 2,
    delivery: RELIABLE,
};

pub const TRANSITIONS: PubSubQos = PubSubQos {
    max_publishers: 16,
    max_subscribers: 2,
    max_nodes: 24,
    subscriber_buffer: 32,
    history: 0,
    max_borrowed: 2,
    delivery: RELIABLE,
};

pub const WEIGHTS: PubSubQos = PubSubQos {
    max_publishers: 2,
    max_subscribers: 8,
    max_nodes: 16,
    subscriber_buffer: 1,
    history: 1,
    // 2: `latest()` holds the newest while it looks for a newer one (two learners at a handover)
    max_borrowed: 2,
    delivery: Delivery::LatestWins,
};

/// Initial slice length of a weights publisher; it grows in powers of two on demand.
pub const WEIGHTS_INITIAL_MAX_SLICE_LEN: usize = 1 << 16;

pub const POSTERIOR: PubSubQos = PubSubQos {
    max_publishers: 2,
    max_subscribers: 8,
    max_nodes: 12,
    subscriber_buffer: 4,
    history: 1,
    max_borrowed: 2,
    delivery: Delivery::LatestWins,
};

pub const HEARTBEAT: PubSubQos = PubSubQos {
    max_publishers: 64,
    max_subscribers: 4,
    max_nodes: 72,
    subscriber_buffer: 4,
    history: 0,
    max_borrowed: 2,
    delivery: Delivery::LatestWins,
};

pub const ADAPT: RequestResponseQos = RequestResponseQos {
    max_servers: 2,
    max_clients: 8,
    max_nodes: 12,
    max_active_requests_per_client: 4,
    response_buffer: 4,
    delivery: RELIABLE,
};

pub const OUTCOME: RequestResponseQos = RequestResponseQos {
    max_servers: 2,
    max_clients: 8,
    max_nodes: 12,
    max_active_requests_per_client: 16,
    response_buffer: 2,
    delivery: RELIABLE,
};

/// A demonstration is 41 KB: few in flight (the recognizer sends one per ended task).
pub const DEMO: RequestResponseQos = RequestResponseQos {
    max_servers: 2,
    max_clients: 8,
    max_nodes: 12,
    max_active_requests_per_client: 4,
    response_buffer: 2,
    delivery: RELIABLE,
};

/// Most recognizer workers of one deployment: each is a server of `recognize`.
pub const MAX_RECOGNIZER_WORKERS: usize = 8;

/// A task id mixed (splitmix64's finalizer) before it is taken modulo the recognizer workers
/// of a host or the recognizer shards of a deployment: the ids of `gdgr run` are `base + index *
/// 16 + attempt` (`gdgr_lifelong::client::ATTEMPT_STRIDE`), which the plain id modulo 2, 4, 8 or
/// 16 would put all on one worker.
pub const fn spread_task(task_id: u64) -> u64 {
    let mut z = task_id.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The recognizer worker (of `workers`, numbered from 0) that serves task `task_id`: the mixed
/// task id ([`spread_task`]) modulo the number of workers. Every worker serves `recognize` and
/// receives every request (iceoryx2 hands a request to every server); the others drop it
/// unanswered, so a client never needs to know how many workers there are.
pub const fn recognizer_worker(task_id: u64, workers: u32) -> u32 {
    if workers <= 1 {
        0
    } else {
        (spread_task(task_id) % workers as u64) as u32
    }
}

// every worker and every client may be a node of its own
const _: () = assert!(RECOGNIZE.max_nodes >= RECOGNIZE.max_servers + RECOGNIZE.max_clients);

/// Every recognizer worker is a server (see [`recognizer_worker`]).
pub const RECOGNIZE: RequestResponseQos = RequestResponseQos {
    max_servers: MAX_RECOGNIZER_WORKERS,
    max_clients: 8,
    max_nodes: 20,
    max_active_requests_per_client: 8,
    response_buffer: 2,
    delivery: RELIABLE,
};

pub const AGENT: RequestResponseQos = RequestResponseQos {
    max_servers: 2,
    max_clients: 8,
    max_nodes: 12,
    max_active_requests_per_client: 4,
    response_buffer: 2,
    delivery: RELIABLE,
};

pub const STATUS: PubSubQos = PubSubQos {
    max_publishers: 2,
    max_subscribers: 8,
    max_nodes: 12,
    subscriber_buffer: 2,
    history: 1,
    max_borrowed: 2,
    delivery: Delivery::LatestWins,
};

/// Same settings as [`STATUS`]: one publisher (the store owner), a few readers.
pub const STORE_SUMMARY: PubSubQos = STATUS;

/// The adapter asks the learner (one server; a second learner of a handover may join); a
/// few clients (an adapter and its restart, a test).
pub const DOMAIN_TRAIN: RequestResponseQos = RequestResponseQos {
    max_servers: 2,
    max_clients: 4,
    max_nodes: 8,
    max_active_requests_per_client: 4,
    response_buffer: 2,
    delivery: RELIABLE,
};

/// Same settings as [`STATUS`]: one publisher (the store owner), a few readers.
pub const DOMAIN_PROGRESS: PubSubQos = STATUS;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn qos_is_consistent() {
        for q in [
            FEED,
            TRANSITIONS,
            WEIGHTS,
            POSTERIOR,
            HEARTBEAT,
            STATUS,
            STORE_SUMMARY,
            DOMAIN_PROGRESS,
        ] {
            assert!(q.history <= q.subscriber_buffer);
            assert!(q.max_nodes >= q.max_publishers.max(q.max_subscribers));
            assert!(q.max_borrowed >= 1 && q.subscriber_buffer >= 1);
        }
        // Loss matters for experience and the feed; only the newest matters for the rest.
        assert!(!FEED.delivery.safe_overflow());
        assert!(!TRANSITIONS.delivery.safe_overflow());
        assert!(!ADAPT.delivery.safe_overflow());
        assert!(!OUTCOME.delivery.safe_overflow());
        assert!(!DEMO.delivery.safe_overflow());
        assert!(!DOMAIN_TRAIN.delivery.safe_overflow());
        assert!(DOMAIN_PROGRESS.delivery.safe_overflow());
        assert!(WEIGHTS.delivery.safe_overflow());
        assert!(POSTERIOR.delivery.safe_overflow());
        assert!(HEARTBEAT.delivery.safe_overflow());
        let e = EventQos::for_request_response(&ADAPT);
        assert_eq!(e.max_listeners, 10);
    }

    #[test]
    fn tasks_spread_over_recognizer_workers() {
        assert_eq!(recognizer_worker(7, 0), 0);
        assert_eq!(recognizer_worker(7, 1), 0);
        // gdgr run's ids: a base that is a multiple of 16, then 16 apart
        for workers in [2u32, 3, 4, 8] {
            let mut hits = [0u32; MAX_RECOGNIZER_WORKERS];
            for i in 0..400u64 {
                hits[recognizer_worker(17_975_634_220_000 + 16 * i, workers) as usize] += 1;
            }
            let fair = 400 / workers;
            for (w, &h) in hits.iter().enumerate().take(workers as usize) {
                assert!(
                    h > fair / 2 && h < fair * 3 / 2,
                    "worker {w} of {workers} got {h} of 400 tasks (fair {fair}): {hits:?}"
                );
            }
            assert!(hits[workers as usize..].iter().all(|&h| h == 0));
        }
    }
}
