//! Recognizers sharded by task id across hosts.
//!
//! A *shard* gateway (role key `shard = "i/n"`, on a recognizer host) answers `recognize` under
//! its own key `<key_prefix>/shard/<i>/recognize`, carries in only the feeds of the tasks it
//! was asked to recognize, and holds a zenoh liveliness token `<key_prefix>/shards/<n>/<i>`
//! while it runs: zenoh withdraws the token when the gateway's session ends (a stop, a kill, the
//! host gone), so the routing side learns of a lost shard from zenoh itself.
//!
//! The *routing* gateway (role key `shards = n`, on the host where the tasks start: `gdgr run`,
//! `gdgr feed`, the adapter) sends each task's `recognize` to shard `spread(task) % n` (the task
//! id mixed, so that `gdgr run`'s ids, 16 apart, spread over the shards), or, while that shard
//! has no token, to a live one (`spread(task)` modulo the live shards). It follows every task
//! it routed until the task's outcome is acknowledged by the store owner (the `OutcomeAck`
//! passing back through it, `outcome` being carried in): that is when the recognizer forgets the outcome, and until then a task's whole
//! work can be redone. It keeps each followed task's request and its feed so far (at most
//! `replay_limit` observations). When a shard's token goes away, every task it had not settled
//! is *taken over*: its `recognize` is sent to a live shard, the feed is held meanwhile, and
//! once the new shard accepts, the whole feed so far is sent again in order, then the live feed
//! goes on; the new shard's recognizer scores the whole trace and delivers the outcome. A task
//! that cannot be taken over (no shard lives, the new shard refuses, its feed was longer than
//! `replay_limit`) is *lost*, and said so: an error line naming the task, the lost shard and
//! why, and the counter `lost`; a new task with no live shard is refused at once (its client
//! sees no recognizer answer). No task disappears without a line.
//!
//! [`Routing`] is the decision, without zenoh or iceoryx2 (unit-tested); [`Router`] and
//! [`ShardSide`] are the gateway's glue.

use std::collections::{BTreeMap, BTreeSet, HashSet, VecDeque};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex, mpsc};
use std::time::Instant;

use gdgr_msg::carry::Carried;
use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::qos::CongestionControl;
use zenoh::query::Reply;
use zenoh::sample::SampleKind;

use crate::config::GatewayConfig;
use crate::{Counters, GatewayError, envelope, zerr};

/// The most shards a routing gateway splits tasks over.
pub const MAX_SHARDS: u32 = 64;

/// One shard of `count`: this recognizer host serves the tasks with
/// `spread(task) % count == index` (and those taken over from a lost shard).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShardSpec {
    pub index: u32,
    pub count: u32,
}

impl ShardSpec {
    /// Parses `"i/n"` (`0 <= i < n <= MAX_SHARDS`).
    pub fn parse(s: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "{s:?} is not a shard: write \"<index>/<count>\" with 0 <= index < count <= {MAX_SHARDS}, e.g. \"0/2\""
            )
        };
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: u32 = i.trim().parse().map_err(|_| bad())?;
        let count: u32 = n.trim().parse().map_err(|_| bad())?;
        if count == 0 || count > MAX_SHARDS || index >= count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }
}

impl std::fmt::Display for ShardSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// The zenoh key a shard answers `recognize` on.
pub fn recognize_key(config: &GatewayConfig, shard: u32) -> String {
    config.key(&format!("shard/{shard}/recognize"))
}

/// The liveliness token of shard `index` of `count`.
pub fn token_key(config: &GatewayConfig, index: u32, count: u32) -> String {
    config.key(&format!("shards/{count}/{index}"))
}

/// The task id mixed before it is taken modulo the shards (the one rule of recognizer workers
/// and shards, [`gdgr_msg::qos::spread_task`]).
pub use gdgr_msg::qos::spread_task as spread;

/// Why a task could not be taken over.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LostWhy {
    /// No shard holds a token.
    NoLiveShard,
    /// Its feed was longer than the replay buffer (`replay_limit` observations).
    ReplayOverflow { limit: usize },
    /// The shard it was sent to refused it or did not answer.
    Refused { by: u32 },
}

impl std::fmt::Display for LostWhy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LostWhy::NoLiveShard => write!(f, "no recognizer shard is alive to take it over"),
            LostWhy::ReplayOverflow { limit } => write!(
                f,
                "its feed was longer than the {limit} observations kept for a take-over (replay_limit)"
            ),
            LostWhy::Refused { by } => write!(
                f,
                "shard {by}, asked to take it over, refused it or did not answer"
            ),
        }
    }
}

/// What happens to a followed task when its shard leaves.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Move {
    /// Send `request` (the sealed `recognize` envelope) to shard `to`; `attempt` tells its
    /// answer from an older one.
    TakeOver {
        task: u64,
        from: u32,
        to: u32,
        attempt: u32,
        request: Vec<u8>,
    },
    /// The task is lost; say so.
    Lost { task: u64, from: u32, why: LostWhy },
}

#[derive(Debug)]
struct Flight {
    shard: u32,
    request: Vec<u8>,
    feed: Vec<Vec<u8>>,
    /// A take-over is under way: the live feed is held (kept, not sent).
    moving: bool,
    attempt: u32,
    overflow: bool,
}

/// Which shard serves which task, and what a take-over needs. No I/O.
#[derive(Debug)]
pub struct Routing {
    count: u32,
    live: BTreeSet<u32>,
    flights: BTreeMap<u64, Flight>,
    replay_limit: usize,
}

impl Routing {
    pub fn new(count: u32, replay_limit: usize) -> Self {
        Self {
            count: count.max(1),
            live: BTreeSet::new(),
            flights: BTreeMap::new(),
            replay_limit,
        }
    }

    pub fn count(&self) -> u32 {
        self.count
    }

    /// The shards holding a token now.
    pub fn live(&self) -> Vec<u32> {
        self.live.iter().copied().collect()
    }

    /// The shard that owns `task` when every shard lives: [`spread`] of the task id modulo the
    /// shards.
    pub fn owner(&self, task: u64) -> u32 {
        (spread(task) % u64::from(self.count)) as u32
    }

    /// Where `task` goes now: its owner if alive, otherwise a live shard (the task id modulo
    /// the live shards, so the tasks of a lost shard spread over the others); `None` when no
    /// shard lives.
    pub fn pick(&self, task: u64) -> Option<u32> {
        let owner = self.owner(task);
        if self.live.contains(&owner) {
            return Some(owner);
        }
        let n = self.live.len() as u64;
        if n == 0 {
            return None;
        }
        self.live.iter().nth((spread(task) % n) as usize).copied()
    }

    /// Shard `shard` holds a token now; false if it already did (or is not one of `count`).
    pub fn joined(&mut self, shard: u32) -> bool {
        shard < self.count && self.live.insert(shard)
    }

    /// Shard `shard`'s token went away: what becomes of each task it had not settled.
    pub fn left(&mut self, shard: u32) -> Vec<Move> {
        if !self.live.remove(&shard) {
            return Vec::new();
        }
        let on: Vec<u64> = self
            .flights
            .iter()
            .filter(|(_, f)| f.shard == shard)
            .map(|(t, _)| *t)
            .collect();
        let mut moves = Vec::new();
        for task in on {
            let to = self.pick(task);
            let f = self.flights.get_mut(&task).expect("a followed task");
            let why = match to {
                _ if f.overflow => Some(LostWhy::ReplayOverflow {
                    limit: self.replay_limit,
                }),
                None => Some(LostWhy::NoLiveShard),
                Some(_) => None,
            };
            if let Some(why) = why {
                self.flights.remove(&task);
                moves.push(Move::Lost {
                    task,
                    from: shard,
                    why,
                });
                continue;
            }
            let to = to.expect("a live shard");
            f.shard = to;
            f.moving = true;
            f.attempt += 1;
            moves.push(Move::TakeOver {
                task,
                from: shard,
                to,
                attempt: f.attempt,
                request: f.request.clone(),
            });
        }
        moves
    }

    /// A new `recognize` for `task` (its sealed envelope): the shard it goes to, now followed;
    /// `None` when no shard lives (nothing followed).
    pub fn start(&mut self, task: u64, request: &[u8]) -> Option<u32> {
        let shard = self.pick(task)?;
        self.flights.insert(
            task,
            Flight {
                shard,
                request: request.to_vec(),
                feed: Vec::new(),
                moving: false,
                attempt: 0,
                overflow: false,
            },
        );
        Some(shard)
    }

    /// The shard's answer to a task's first `recognize`: not accepted (refused, no answer),
    /// the task is no longer followed.
    pub fn started(&mut self, task: u64, accepted: bool) {
        if !accepted && self.flights.get(&task).is_some_and(|f| f.attempt == 0) {
            self.flights.remove(&task);
        }
    }

    /// A feed sample (sealed) of `task`: kept for a take-over; true if it is to be sent now
    /// (false while the task is being taken over: it is sent with the replay).
    pub fn feed(&mut self, task: u64, sample: &[u8]) -> bool {
        let Some(f) = self.flights.get_mut(&task) else {
            return true;
        };
        if f.feed.len() < self.replay_limit {
            f.feed.push(sample.to_vec());
        } else {
            f.overflow = true;
        }
        !f.moving
    }

    /// The new shard's answer to take-over `attempt` of `task`: accepted, the feed to send
    /// again (in order; the live feed goes on after it); otherwise why it is lost. `None`: an
    /// answer to an older attempt, or a task no longer followed.
    pub fn taken_over(
        &mut self,
        task: u64,
        attempt: u32,
        accepted: bool,
    ) -> Option<Result<Vec<Vec<u8>>, LostWhy>> {
        let f = self.flights.get_mut(&task)?;
        if f.attempt != attempt || !f.moving {
            return None;
        }
        if accepted && !f.overflow {
            f.moving = false;
            return Some(Ok(f.feed.clone()));
        }
        let why = if f.overflow {
            LostWhy::ReplayOverflow {
                limit: self.replay_limit,
            }
        } else {
            LostWhy::Refused { by: f.shard }
        };
        self.flights.remove(&task);
        Some(Err(why))
    }

    /// The task's outcome was acknowledged by the store owner: no longer followed. True if it
    /// was.
    pub fn settled(&mut self, task: u64) -> bool {
        self.flights.remove(&task).is_some()
    }

    /// The shard serving `task` now, if followed.
    pub fn shard_of(&self, task: u64) -> Option<u32> {
        self.flights.get(&task).map(|f| f.shard)
    }

    /// Tasks followed (routed, outcome not yet acknowledged).
    pub fn followed(&self) -> usize {
        self.flights.len()
    }
}

/// A shard's change of liveliness, from zenoh's callback.
enum Liveliness {
    Joined(u32),
    Left(u32),
}

struct Moving {
    task: u64,
    from: u32,
    to: u32,
    attempt: u32,
    replies: FifoChannelHandler<Reply>,
    deadline: Instant,
}

/// The routing side's glue: the shared [`Routing`] (the egress thread routes and takes over;
/// the ingress thread settles), the liveliness subscriber, the take-overs under way.
pub struct Router {
    routing: Arc<Mutex<Routing>>,
    events: mpsc::Receiver<Liveliness>,
    moving: Vec<Moving>,
    _liveliness: zenoh::pubsub::Subscriber<()>,
}

/// What the ingress thread needs of the router: settle tasks.
#[derive(Clone)]
pub struct Settler(Arc<Mutex<Routing>>);

impl Settler {
    /// A response passed back to a shard: if it is the acknowledged outcome of a followed
    /// task, the task is settled.
    pub fn response(&self, carried: Carried, response: &[u8], counters: &Counters) {
        if carried != Carried::Outcome {
            return;
        }
        if let Some((task, true)) = carried.acknowledged_task(response)
            && lock(&self.0).settled(task)
        {
            counters.settled.fetch_add(1, Ordering::Relaxed);
            tracing::debug!(task, "outcome acknowledged: the task is settled");
        }
    }
}

fn lock(m: &Mutex<Routing>) -> std::sync::MutexGuard<'_, Routing> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Router {
    pub fn declare(
        config: &GatewayConfig,
        count: u32,
        session: &zenoh::Session,
    ) -> Result<Self, GatewayError> {
        let routing = Arc::new(Mutex::new(Routing::new(count, config.replay_limit)));
        let (tx, events) = mpsc::channel();
        let head = config.key("shards/");
        let key = config.key("shards/**");
        let sub = session
            .liveliness()
            .declare_subscriber(&key)
            .history(true)
            .callback(move |s| {
                let k = s.key_expr().as_str();
                let Some((n, i)) = k
                    .strip_prefix(&head)
                    .and_then(|r| r.split_once('/'))
                    .and_then(|(n, i)| Some((n.parse::<u32>().ok()?, i.parse::<u32>().ok()?)))
                else {
                    tracing::warn!(key = k, "a liveliness token that names no shard; ignored");
                    return;
                };
                if n != count {
                    tracing::warn!(
                        key = k,
                        "shard {i}/{n} announced, but this gateway splits tasks over {count} shards (its `shards`); ignored"
                    );
                    return;
                }
                let _ = tx.send(match s.kind() {
                    SampleKind::Put => Liveliness::Joined(i),
                    SampleKind::Delete => Liveliness::Left(i),
                });
            })
            .wait()
            .map_err(zerr(format!("subscribing to the liveliness of {key}")))?;
        Ok(Self {
            routing,
            events,
            moving: Vec::new(),
            _liveliness: sub,
        })
    }

    pub fn settler(&self) -> Settler {
        Settler(self.routing.clone())
    }

    /// The key a new `recognize` of `task` (sealed `request`) goes to; `None` when no shard
    /// lives (the request is refused; logged).
    pub fn route(
        &self,
        config: &GatewayConfig,
        task: u64,
        request: &[u8],
        counters: &Counters,
    ) -> Option<String> {
        let mut r = lock(&self.routing);
        match r.start(task, request) {
            Some(s) => Some(recognize_key(config, s)),
            None => {
                counters.lost.fetch_add(1, Ordering::Relaxed);
                tracing::error!(
                    task,
                    shards = r.count(),
                    "task {task} refused: no recognizer shard is alive (shard {} owns it); its client sees no recognizer answer",
                    r.owner(task)
                );
                counters.report(format!(
                    "task {task} refused: no recognizer shard is alive (shard {} owns it)",
                    r.owner(task)
                ));
                None
            }
        }
    }

    /// The answer (or none) to a routed task's first `recognize`.
    pub fn answered(&self, task: u64, response: Option<&[u8]>) {
        let accepted = response
            .and_then(|b| Carried::Recognize.acknowledged_task(b))
            .is_some_and(|(t, ok)| ok && t == task);
        lock(&self.routing).started(task, accepted);
    }

    /// A feed sample of `task` (sealed): true if it is to be put on zenoh now.
    pub fn feed(&self, task: u64, sample: &[u8]) -> bool {
        lock(&self.routing).feed(task, sample)
    }

    /// Shards joined and left since the last call, take-overs sent, their answers, replays.
    /// True if anything happened.
    pub fn tick(
        &mut self,
        config: &GatewayConfig,
        session: &zenoh::Session,
        counters: &Counters,
    ) -> Result<bool, GatewayError> {
        let mut busy = false;
        while let Ok(e) = self.events.try_recv() {
            busy = true;
            let moves = {
                let mut r = lock(&self.routing);
                match e {
                    Liveliness::Joined(i) => {
                        if r.joined(i) {
                            tracing::info!(shard = i, count = r.count(), live = ?r.live(), "recognizer shard {i}/{} alive", r.count());
                            counters.report(format!("shard {i}/{} alive", r.count()));
                        }
                        Vec::new()
                    }
                    Liveliness::Left(i) => {
                        let moves = r.left(i);
                        tracing::warn!(
                            shard = i,
                            live = ?r.live(),
                            followed = moves.len(),
                            "recognizer shard {i}/{} lost (its liveliness token went away); {} unsettled task(s) to take over or report",
                            r.count(),
                            moves.len()
                        );
                        counters.report(format!(
                            "shard {i}/{} lost (its liveliness token went away): {} unsettled task(s)",
                            r.count(),
                            moves.len()
                        ));
                        moves
                    }
                }
            };
            for m in moves {
                match m {
                    Move::Lost { task, from, why } => report_lost(task, from, &why, counters),
                    Move::TakeOver {
                        task,
                        from,
                        to,
                        attempt,
                        request,
                    } => {
                        let key = recognize_key(config, to);
                        let replies = crate::egress::query(session, config, &key, request)?;
                        self.moving.push(Moving {
                            task,
                            from,
                            to,
                            attempt,
                            replies,
                            deadline: Instant::now() + config.query_timeout,
                        });
                    }
                }
            }
        }
        let mut i = 0;
        while i < self.moving.len() {
            let m = &self.moving[i];
            let answer = match m.replies.try_recv() {
                Ok(Some(reply)) => match reply.result() {
                    Ok(sample) => {
                        let bytes = sample.payload().to_bytes();
                        let ok = envelope::open(
                            &bytes,
                            Carried::Recognize.response_type_name().expect("a response"),
                        )
                        .ok()
                        .and_then(|p| Carried::Recognize.acknowledged_task(p))
                        .is_some_and(|(t, ok)| ok && t == m.task);
                        Some(ok)
                    }
                    Err(_) => Some(false),
                },
                Ok(None) if Instant::now() < m.deadline => None,
                Ok(None) | Err(_) => Some(false),
            };
            let Some(accepted) = answer else {
                i += 1;
                continue;
            };
            busy = true;
            let m = self.moving.swap_remove(i);
            let outcome = lock(&self.routing).taken_over(m.task, m.attempt, accepted);
            match outcome {
                Some(Ok(replay)) => {
                    let key = config.key(&Carried::Feed.kind(m.task).path());
                    for s in &replay {
                        session
                            .put(key.as_str(), s.clone())
                            .congestion_control(CongestionControl::Block)
                            .wait()
                            .map_err(zerr(format!("replaying the feed on {key}")))?;
                    }
                    counters.taken_over.fetch_add(1, Ordering::Relaxed);
                    tracing::warn!(
                        task = m.task,
                        from = m.from,
                        to = m.to,
                        replayed = replay.len(),
                        "task {} of lost shard {} taken over by shard {}: its feed so far ({} observations) sent again",
                        m.task,
                        m.from,
                        m.to,
                        replay.len()
                    );
                    counters.report(format!(
                        "task {} taken over by shard {} from lost shard {} ({} observations sent again)",
                        m.task,
                        m.to,
                        m.from,
                        replay.len()
                    ));
                }
                Some(Err(why)) => report_lost(m.task, m.from, &why, counters),
                None => {}
            }
        }
        Ok(busy)
    }

    /// Take-overs under way (the egress thread polls quickly while there are some).
    pub fn pending(&self) -> bool {
        !self.moving.is_empty()
    }
}

fn report_lost(task: u64, from: u32, why: &LostWhy, counters: &Counters) {
    counters.lost.fetch_add(1, Ordering::Relaxed);
    tracing::error!(
        task,
        shard = from,
        "task {task} lost with recognizer shard {from}: {why}; its client sees no final posterior, and its outcome is not stored"
    );
    counters.report(format!("task {task} lost with shard {from}: {why}"));
}

/// How many accepted task ids a shard remembers (the oldest forgotten first).
const ACCEPTED_MEMORY: usize = 65_536;

/// The shard side's glue: the tasks this shard was asked to recognize (only their feeds are
/// carried in).
#[derive(Clone)]
pub struct ShardSide {
    pub spec: ShardSpec,
    accepted: Arc<Mutex<(HashSet<u64>, VecDeque<u64>)>>,
}

impl ShardSide {
    pub fn new(spec: ShardSpec) -> Self {
        Self {
            spec,
            accepted: Arc::default(),
        }
    }

    /// A `recognize` for `task` came to this shard.
    pub fn accept(&self, task: u64) {
        let mut a = self.accepted.lock().unwrap_or_else(|p| p.into_inner());
        if a.0.insert(task) {
            a.1.push_back(task);
            if a.1.len() > ACCEPTED_MEMORY
                && let Some(old) = a.1.pop_front()
            {
                a.0.remove(&old);
            }
        }
    }

    /// Whether this shard carries in the feed of `task`.
    pub fn serves(&self, task: u64) -> bool {
        self.accepted
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .0
            .contains(&task)
    }

    /// Declares the shard's liveliness token (withdrawn by zenoh when the session ends).
    pub fn declare_token(
        &self,
        config: &GatewayConfig,
        session: &zenoh::Session,
    ) -> Result<zenoh::liveliness::LivelinessToken, GatewayError> {
        let key = token_key(config, self.spec.index, self.spec.count);
        session
            .liveliness()
            .declare_token(&key)
            .wait()
            .map_err(zerr(format!("declaring the liveliness token {key}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_specs_parse_or_say_why() {
        assert_eq!(
            ShardSpec::parse("1/2"),
            Ok(ShardSpec { index: 1, count: 2 })
        );
        assert_eq!(ShardSpec::parse("0/1").unwrap().to_string(), "0/1");
        for bad in ["2/2", "0/0", "1", "a/2", "0/65", ""] {
            let e = ShardSpec::parse(bad).unwrap_err();
            assert!(e.contains("is not a shard") && e.contains("\"0/2\""), "{e}");
        }
    }

    /// The first task ids `shard` owns.
    fn owned(r: &Routing, shard: u32) -> Vec<u64> {
        (0..).filter(|&t| r.owner(t) == shard).take(4).collect()
    }

    #[test]
    fn tasks_go_to_the_shard_owning_their_id_and_to_a_live_one_without_it() {
        let mut r = Routing::new(2, 100);
        assert_eq!(r.pick(4), None, "no shard alive yet");
        assert!(r.joined(0) && r.joined(1));
        assert!(!r.joined(1), "a token seen twice");
        assert!(!r.joined(2), "not one of 2 shards");
        for task in 0..10u64 {
            assert_eq!(r.pick(task), Some((spread(task) % 2) as u32));
        }
        // gdgr run's ids (16 apart) spread over both shards, about evenly
        let on0 = (0..64u64)
            .filter(|i| r.owner(1_000_000 + 16 * i) == 0)
            .count();
        assert!((20..=44).contains(&on0), "{on0} of 64 on shard 0");
        assert!(r.left(1).is_empty(), "nothing followed");
        for task in 0..10 {
            assert_eq!(r.pick(task), Some(0), "shard 1 is gone: all to 0");
        }
        // three shards, one gone: its tasks spread over the other two
        let mut r = Routing::new(3, 100);
        for s in 0..3 {
            r.joined(s);
        }
        r.left(2);
        let of2: Vec<u64> = (0..100).filter(|&t| r.owner(t) == 2).collect();
        let picks: BTreeSet<u32> = of2.iter().map(|&t| r.pick(t).unwrap()).collect();
        assert_eq!(picks, BTreeSet::from([0, 1]));
        let of1 = owned(&r, 1)[0];
        assert_eq!(r.pick(of1), Some(1), "a live owner keeps its tasks");
    }

    #[test]
    fn a_lost_shards_unsettled_tasks_are_taken_over_with_their_whole_feed() {
        let mut r = Routing::new(2, 100);
        r.joined(0);
        r.joined(1);
        let (t0, t1, u1) = (owned(&r, 0)[0], owned(&r, 1)[0], owned(&r, 1)[1]);
        assert_eq!(r.start(t0, b"req0"), Some(0));
        assert_eq!(r.start(t1, b"req1"), Some(1));
        assert_eq!(r.start(u1, b"req2"), Some(1));
        r.started(t0, true);
        r.started(t1, true);
        r.started(u1, true);
        for i in 0..3u8 {
            assert!(r.feed(t1, &[i]));
            assert!(r.feed(t0, &[i]));
        }
        // u1's outcome was acknowledged: nothing to take over
        assert!(r.settled(u1));
        assert!(!r.settled(u1));
        let moves = r.left(1);
        assert_eq!(
            moves,
            [Move::TakeOver {
                task: t1,
                from: 1,
                to: 0,
                attempt: 1,
                request: b"req1".to_vec()
            }]
        );
        assert_eq!(r.shard_of(t1), Some(0));
        // while it moves its live feed is held, and kept
        assert!(!r.feed(t1, &[3]));
        assert!(r.feed(t0, &[3]), "shard 0's own task goes on");
        assert_eq!(r.taken_over(t1, 0, true), None, "an older attempt's answer");
        let replay = r.taken_over(t1, 1, true).unwrap().unwrap();
        assert_eq!(replay, [vec![0], vec![1], vec![2], vec![3]]);
        assert!(r.feed(t1, &[4]), "sent live again");
        assert_eq!(r.taken_over(t1, 1, true), None, "answered once");
        assert_eq!(r.followed(), 2);
        assert!(r.settled(t1) && r.settled(t0));
        assert_eq!(r.followed(), 0);
    }

    #[test]
    fn a_task_that_cannot_be_taken_over_is_reported_lost_with_its_shard() {
        let mut r = Routing::new(2, 2);
        r.joined(0);
        r.joined(1);
        let (t0, t1, u1) = (owned(&r, 0)[0], owned(&r, 1)[0], owned(&r, 1)[1]);
        r.start(t1, b"a");
        r.start(u1, b"b");
        r.start(t0, b"c");
        for i in 0..3u8 {
            r.feed(u1, &[i]); // over the replay limit of 2
        }
        let moves = r.left(1);
        assert_eq!(moves.len(), 2);
        assert!(moves.contains(&Move::Lost {
            task: u1,
            from: 1,
            why: LostWhy::ReplayOverflow { limit: 2 }
        }));
        assert!(matches!(
            moves
                .iter()
                .find(|m| matches!(m, Move::TakeOver { task, .. } if *task == t1)),
            Some(Move::TakeOver { to: 0, .. })
        ));
        // the taking shard refuses: lost, naming it
        assert_eq!(
            r.taken_over(t1, 1, false),
            Some(Err(LostWhy::Refused { by: 0 }))
        );
        // the last shard goes: its tasks have nowhere to go
        assert_eq!(
            r.left(0),
            [Move::Lost {
                task: t0,
                from: 0,
                why: LostWhy::NoLiveShard
            }]
        );
        assert_eq!(r.followed(), 0);
        assert_eq!(r.start(5, b"d"), None, "no shard: refused, not followed");
        assert_eq!(r.followed(), 0);
        assert!(
            LostWhy::NoLiveShard
                .to_string()
                .contains("no recognizer shard is alive")
        );
    }

    #[test]
    fn a_refused_first_request_is_not_followed_and_a_shard_coming_back_serves_again() {
        let mut r = Routing::new(2, 10);
        let t = owned(&r, 0)[0];
        r.joined(1);
        assert_eq!(r.start(t, b"x"), Some(1), "owner 0 absent: to 1");
        r.started(t, false);
        assert_eq!(r.followed(), 0);
        assert!(r.feed(t, b"s"), "an unfollowed task's feed passes");
        r.joined(0);
        assert_eq!(r.start(t, b"x"), Some(0), "its owner is back");
    }

    #[test]
    fn a_shard_carries_in_only_the_feeds_of_its_tasks() {
        let s = ShardSide::new(ShardSpec::parse("0/2").unwrap());
        assert!(!s.serves(4));
        s.accept(4);
        s.accept(4);
        assert!(s.serves(4) && !s.serves(5));
    }
}
