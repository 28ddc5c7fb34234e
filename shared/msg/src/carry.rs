//! The services a gateway may carry between hosts, and their ports as bytes.
//!
//! A gateway (`gdgr-gateway`) forwards the samples of named services and the requests and
//! responses of request-response services across a network without knowing their types: it
//! moves payload bytes. This module is the one place that knows, for each service it may carry,
//! the message type, its iceoryx2 type name (which carries the layout version, `gdgr.<Type>.vN`)
//! and its size, and opens its ports with the service's QoS ([`crate::qos`]). Bytes become a
//! message only here ([`from_bytes`]): the length must be the type's size and the value must
//! pass [`Validate`], so a peer's bytes are never misread.
//!
//! | config name | service | pattern | type (request -> response) |
//! |---|---|---|---|
//! | `feed/*` | `feed/<task>` | pub-sub | `gdgr.FeedObservation.v2` |
//! | `posterior/*` | `posterior/<task>` | pub-sub | `gdgr.Posterior.v2` |
//! | `transitions` | `transitions` | pub-sub | `gdgr.TransitionChunk.v1` |
//! | `weights` | `weights` | pub-sub | `gdgr.PolicyWeightsHeader.v1` + `[f32]` (the header's 32 bytes, then the weights) |
//! | `recognize` | `recognize` | req-res | `gdgr.RecognitionTask.v2` -> `gdgr.TaskAck.v2` |
//! | `agent` | `agent` | req-res | `gdgr.AgentRequest.v2` -> `gdgr.TaskAck.v2` |
//! | `adapt` | `adapt` | req-res | `gdgr.GrTask.v2` -> `gdgr.AdaptationReply.v3` |
//! | `outcome` | `outcome` | req-res | `gdgr.TaskOutcome.v2` -> `gdgr.OutcomeAck.v1` |
//! | `demo` | `demo` | req-res | `gdgr.DemoRequest.v1` -> `gdgr.OutcomeAck.v1` |
//!
//! Not carried: `heartbeat`, `status`
//! and `store-summary` (each host's supervisor watches its own processes).

use core::mem::size_of;
use std::collections::HashMap;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::ZeroCopySend;

use crate::error::{IpcError, ValidationError};
use crate::names::ServiceKind;
use crate::ports::{
    Client, Endpoints, Ipc, Message, Pending, Receiver, Request, Sender, Server, WeightsReceiver,
    WeightsSender,
};
use crate::qos::{self, Delivery};
use crate::{
    AdaptationReply, AgentRequest, DemoRequest, FeedObservation, GrTask, OutcomeAck,
    PolicyWeightsHeader, Posterior, RecognitionTask, TaskAck, TaskOutcome, TransitionChunk,
};

/// How a carried service talks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Pattern {
    PublishSubscribe,
    RequestResponse,
}

/// A service a gateway may carry (see the module's table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Carried {
    Feed,
    Posterior,
    Transitions,
    Weights,
    Recognize,
    Agent,
    Adapt,
    Outcome,
    Demo,
}

/// Bytes that are not a message of the expected type.
#[derive(Debug, thiserror::Error)]
pub enum CarryError {
    #[error("{type_name}: {got} bytes, the type has {expected}")]
    Size {
        type_name: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("{type_name}: {source}")]
    Invalid {
        type_name: &'static str,
        source: ValidationError,
    },
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("{service} is not {not}")]
    Pattern {
        service: &'static str,
        not: &'static str,
    },
    #[error("{service}: no request {id} is pending")]
    UnknownRequest { service: String, id: u64 },
}

fn type_name_of<T: ZeroCopySend>() -> &'static str {
    // SAFETY: `type_name` is unsafe only because a wrong name would let two processes share a
    // service with different layouts; we only read it.
    unsafe { <T as ZeroCopySend>::type_name() }
}

/// The bytes of a message, as they sit in shared memory.
pub fn to_bytes<T: Message>(value: &T) -> &[u8] {
    // SAFETY: every message of this crate is `#[repr(C)]` plain data without implicit padding
    // (explicit reserved bytes; `layout_tests` fixes the sizes), so all `size_of::<T>()` bytes
    // behind the reference are initialized, and they stay borrowed as long as `value`.
    unsafe { core::slice::from_raw_parts((value as *const T).cast::<u8>(), size_of::<T>()) }
}

/// A 64-bit FNV-1a hash of a message's bytes: the id that joins one sample's timestamps across
/// processes (`gdgr bench gateway --hops`); not for security.
pub fn fingerprint(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// A message from the bytes a peer sent: exactly the type's size, then [`Validate`].
pub fn from_bytes<T: Message>(bytes: &[u8]) -> Result<T, CarryError> {
    let type_name = type_name_of::<T>();
    if bytes.len() != size_of::<T>() {
        return Err(CarryError::Size {
            type_name,
            expected: size_of::<T>(),
            got: bytes.len(),
        });
    }
    // SAFETY: the length is the type's size, `read_unaligned` has no alignment need, and every
    // bit pattern is a valid value of every message type (integers, floats and arrays of them;
    // flags and enums are raw `u8` codes, never `bool` or Rust enums: the crate's invariant).
    let value: T = unsafe { core::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) };
    value
        .validate()
        .map_err(|source| CarryError::Invalid { type_name, source })?;
    Ok(value)
}

impl Carried {
    pub const ALL: [Carried; 9] = [
        Carried::Feed,
        Carried::Posterior,
        Carried::Transitions,
        Carried::Weights,
        Carried::Recognize,
        Carried::Agent,
        Carried::Adapt,
        Carried::Outcome,
        Carried::Demo,
    ];

    /// The name in a gateway's configuration: the service path, `/*` for one service per task.
    pub const fn config_name(self) -> &'static str {
        match self {
            Carried::Feed => "feed/*",
            Carried::Posterior => "posterior/*",
            Carried::Transitions => "transitions",
            Carried::Weights => "weights",
            Carried::Recognize => "recognize",
            Carried::Agent => "agent",
            Carried::Adapt => "adapt",
            Carried::Outcome => "outcome",
            Carried::Demo => "demo",
        }
    }

    /// The service named in a configuration, if any.
    pub fn from_config_name(name: &str) -> Option<Carried> {
        Self::ALL.into_iter().find(|c| c.config_name() == name)
    }

    /// One service per task (`feed/<task>`)?
    pub const fn per_task(self) -> bool {
        matches!(self, Carried::Feed | Carried::Posterior)
    }

    pub const fn pattern(self) -> Pattern {
        match self {
            Carried::Feed | Carried::Posterior | Carried::Transitions | Carried::Weights => {
                Pattern::PublishSubscribe
            }
            _ => Pattern::RequestResponse,
        }
    }

    /// How the service delivers (its row of [`crate::qos`]): a gateway carries a reliable
    /// service with backpressure and a latest-wins one without.
    pub const fn delivery(self) -> Delivery {
        match self {
            Carried::Feed => qos::FEED.delivery,
            Carried::Posterior => qos::POSTERIOR.delivery,
            Carried::Transitions => qos::TRANSITIONS.delivery,
            Carried::Weights => qos::WEIGHTS.delivery,
            Carried::Recognize => qos::RECOGNIZE.delivery,
            Carried::Agent => qos::AGENT.delivery,
            Carried::Adapt => qos::ADAPT.delivery,
            Carried::Outcome => qos::OUTCOME.delivery,
            Carried::Demo => qos::DEMO.delivery,
        }
    }

    /// The service of this kind (`task` for the per-task ones, ignored by the others).
    pub fn kind(self, task: u64) -> ServiceKind {
        match self {
            Carried::Feed => ServiceKind::Feed { task_id: task },
            Carried::Posterior => ServiceKind::Posterior { task_id: task },
            Carried::Transitions => ServiceKind::Transitions,
            Carried::Weights => ServiceKind::Weights,
            Carried::Recognize => ServiceKind::Recognize,
            Carried::Agent => ServiceKind::Agent,
            Carried::Adapt => ServiceKind::Adapt,
            Carried::Outcome => ServiceKind::Outcome,
            Carried::Demo => ServiceKind::Demo,
        }
    }

    /// The carried service and task of a service path (`feed/17` -> `(Feed, 17)`).
    pub fn parse_path(path: &str) -> Option<(Carried, u64)> {
        if let Some((head, task)) = path.split_once('/') {
            let c = match head {
                "feed" => Carried::Feed,
                "posterior" => Carried::Posterior,
                _ => return None,
            };
            // the decimal form ServiceKind::path writes, nothing else ("+1", "01" are not it)
            let id: u64 = task.parse().ok()?;
            return (id.to_string() == task).then_some((c, id));
        }
        let c = Self::ALL
            .into_iter()
            .find(|c| !c.per_task() && c.config_name() == path)?;
        Some((c, 0))
    }

    /// The type name of the payload (publish-subscribe) or of the request.
    pub fn type_name(self) -> &'static str {
        match self {
            Carried::Feed => type_name_of::<FeedObservation>(),
            Carried::Posterior => type_name_of::<Posterior>(),
            Carried::Transitions => type_name_of::<TransitionChunk>(),
            Carried::Weights => type_name_of::<PolicyWeightsHeader>(),
            Carried::Recognize => type_name_of::<RecognitionTask>(),
            Carried::Agent => type_name_of::<AgentRequest>(),
            Carried::Adapt => type_name_of::<GrTask>(),
            Carried::Outcome => type_name_of::<TaskOutcome>(),
            Carried::Demo => type_name_of::<DemoRequest>(),
        }
    }

    /// The type name of the response (request-response only).
    pub fn response_type_name(self) -> Option<&'static str> {
        Some(match self {
            Carried::Recognize | Carried::Agent => type_name_of::<TaskAck>(),
            Carried::Adapt => type_name_of::<AdaptationReply>(),
            Carried::Outcome | Carried::Demo => type_name_of::<OutcomeAck>(),
            _ => return None,
        })
    }

    /// Checks bytes a peer sent as this service's payload (or request), or, with `response`,
    /// as its response: exactly what a gateway's local sender, server or client would accept
    /// ([`from_bytes`]; a weights sample's header against its `[f32]` payload). A
    /// publish-subscribe service has no response: `response` is then an error.
    pub fn check_arrival(self, bytes: &[u8], response: bool) -> Result<(), CarryError> {
        fn check<T: Message>(bytes: &[u8]) -> Result<(), CarryError> {
            from_bytes::<T>(bytes).map(|_| ())
        }
        match (self, response) {
            (Carried::Feed, false) => check::<FeedObservation>(bytes),
            (Carried::Posterior, false) => check::<Posterior>(bytes),
            (Carried::Transitions, false) => check::<TransitionChunk>(bytes),
            (Carried::Weights, false) => weights_from_bytes(bytes).map(|_| ()),
            (Carried::Recognize, false) => check::<RecognitionTask>(bytes),
            (Carried::Agent, false) => check::<AgentRequest>(bytes),
            (Carried::Adapt, false) => check::<GrTask>(bytes),
            (Carried::Outcome, false) => check::<TaskOutcome>(bytes),
            (Carried::Demo, false) => check::<DemoRequest>(bytes),
            (Carried::Recognize | Carried::Agent, true) => check::<TaskAck>(bytes),
            (Carried::Adapt, true) => check::<AdaptationReply>(bytes),
            (Carried::Outcome | Carried::Demo, true) => check::<OutcomeAck>(bytes),
            (c, true) => Err(not_request_response(c)),
        }
    }

    /// The task whose per-task services a request starts (`recognize`, `agent`): a gateway
    /// opens that task's `feed/<task>` and `posterior/<task>` before forwarding it, so the
    /// task's first samples never wait for service discovery.
    pub fn announced_task(self, request: &[u8]) -> Option<u64> {
        match self {
            Carried::Recognize => from_bytes::<RecognitionTask>(request)
                .ok()
                .map(|t| t.task_id),
            Carried::Agent => from_bytes::<AgentRequest>(request).ok().map(|t| t.task_id),
            _ => None,
        }
    }

    /// The task a response acknowledges and whether it accepted it: a `TaskAck` of `recognize`
    /// or `agent` (accepted: [`crate::RequestStatus::Accepted`]), an `OutcomeAck` of `outcome`
    /// or `demo` (any valid status: the sender stops resending it). `None` for other services
    /// and for bytes that are not a valid response (the sharded `recognize` routing of a gateway
    /// follows its tasks with it).
    pub fn acknowledged_task(self, response: &[u8]) -> Option<(u64, bool)> {
        match self {
            Carried::Recognize | Carried::Agent => from_bytes::<TaskAck>(response)
                .ok()
                .map(|a| (a.task_id, a.status() == Ok(crate::RequestStatus::Accepted))),
            Carried::Outcome | Carried::Demo => from_bytes::<OutcomeAck>(response)
                .ok()
                .map(|a| (a.task_id, true)),
            _ => None,
        }
    }

    /// A local receiver of a publish-subscribe service, as bytes.
    pub fn open_receiver(
        self,
        ep: &Endpoints,
        task: u64,
    ) -> Result<Box<dyn BytesReceiver>, CarryError> {
        let r: Box<dyn BytesReceiver> = match self {
            Carried::Feed => Box::new(ep.feed_receiver(task)?),
            Carried::Posterior => Box::new(ep.posterior_receiver(task)?),
            Carried::Transitions => Box::new(ep.transitions_receiver()?),
            Carried::Weights => Box::new(ep.weights_receiver()?),
            _ => return Err(not_pubsub(self)),
        };
        // attach to the publishers there are now, not at the first receive
        r.connect()?;
        Ok(r)
    }

    /// A local sender of a publish-subscribe service, as bytes.
    pub fn open_sender(
        self,
        ep: &Endpoints,
        task: u64,
    ) -> Result<Box<dyn BytesSender>, CarryError> {
        let s: Box<dyn BytesSender> = match self {
            Carried::Feed => Box::new(ep.feed_sender(task)?),
            Carried::Posterior => Box::new(ep.posterior_sender(task)?),
            Carried::Transitions => Box::new(ep.transitions_sender()?),
            Carried::Weights => Box::new(ep.weights_sender()?),
            _ => return Err(not_pubsub(self)),
        };
        // connect to the subscribers there are now: the first sample must reach them
        s.connect()?;
        Ok(s)
    }

    /// A local server of a request-response service (the gateway stands in for remote servers).
    pub fn open_server(self, ep: &Endpoints) -> Result<Box<dyn BytesServer>, CarryError> {
        Ok(match self {
            Carried::Recognize => Box::new(ServerBytes::new(ep.recognize_server()?)),
            Carried::Agent => Box::new(ServerBytes::new(ep.agent_server()?)),
            Carried::Adapt => Box::new(ServerBytes::new(ep.adapt_server()?)),
            Carried::Outcome => Box::new(ServerBytes::new(ep.outcome_server()?)),
            Carried::Demo => Box::new(ServerBytes::new(ep.demo_server()?)),
            _ => return Err(not_request_response(self)),
        })
    }

    /// A local client of a request-response service (the gateway stands in for remote clients).
    pub fn open_client(self, ep: &Endpoints) -> Result<Box<dyn BytesClient>, CarryError> {
        Ok(match self {
            Carried::Recognize => Box::new(ClientBytes::new(ep.recognize_client()?)),
            Carried::Agent => Box::new(ClientBytes::new(ep.agent_client()?)),
            Carried::Adapt => Box::new(ClientBytes::new(ep.adapt_client()?)),
            Carried::Outcome => Box::new(ClientBytes::new(ep.outcome_client()?)),
            Carried::Demo => Box::new(ClientBytes::new(ep.demo_client()?)),
            _ => return Err(not_request_response(self)),
        })
    }
}

fn not_pubsub(c: Carried) -> CarryError {
    CarryError::Pattern {
        service: c.config_name(),
        not: "publish-subscribe",
    }
}

fn not_request_response(c: Carried) -> CarryError {
    CarryError::Pattern {
        service: c.config_name(),
        not: "request-response",
    }
}

/// A local publish-subscribe receiver whose samples a gateway reads as bytes.
pub trait BytesReceiver {
    /// The next valid sample's bytes appended to `out` (cleared first); false when none is
    /// queued. Invalid samples are skipped and counted, as by every receiver.
    fn try_recv_bytes(&self, out: &mut Vec<u8>) -> Result<bool, IpcError>;
    fn listener(&self) -> &Listener<Ipc>;
    fn drain_events(&self) -> Result<(), IpcError>;
    /// Samples skipped because they failed validation.
    fn rejected(&self) -> u64;
    fn service(&self) -> &str;
    /// Connects to the service's publishers now.
    fn connect(&self) -> Result<(), IpcError>;
}

impl<T: Message> BytesReceiver for Receiver<T> {
    fn try_recv_bytes(&self, out: &mut Vec<u8>) -> Result<bool, IpcError> {
        out.clear();
        match self.try_recv()? {
            Some(s) => {
                out.extend_from_slice(to_bytes(s.payload()));
                Ok(true)
            }
            None => Ok(false),
        }
    }
    fn listener(&self) -> &Listener<Ipc> {
        Receiver::listener(self)
    }
    fn drain_events(&self) -> Result<(), IpcError> {
        Receiver::drain_events(self)
    }
    fn rejected(&self) -> u64 {
        self.rejections().count
    }
    fn service(&self) -> &str {
        Receiver::service(self)
    }
    fn connect(&self) -> Result<(), IpcError> {
        self.update_connections()
    }
}

/// A local publish-subscribe sender a gateway feeds with bytes.
pub trait BytesSender {
    /// Sends the message the bytes hold ([`from_bytes`]: size and validity checked); returns
    /// how many receivers got it.
    fn send_bytes(&self, bytes: &[u8]) -> Result<usize, CarryError>;
    fn service(&self) -> &str;
    /// Connects to the service's subscribers now.
    fn connect(&self) -> Result<(), IpcError>;
}

impl<T: Message> BytesSender for Sender<T> {
    fn send_bytes(&self, bytes: &[u8]) -> Result<usize, CarryError> {
        let value: T = from_bytes(bytes)?;
        Ok(self.send(&value)?)
    }
    fn service(&self) -> &str {
        Sender::service(self)
    }
    fn connect(&self) -> Result<(), IpcError> {
        self.update_connections()
    }
}

const WEIGHTS_HEADER: usize = size_of::<PolicyWeightsHeader>();

/// The header of a weights sample from a peer's bytes (the envelope's first 32 bytes).
fn weights_header(bytes: &[u8]) -> Result<PolicyWeightsHeader, CarryError> {
    let type_name = type_name_of::<PolicyWeightsHeader>();
    let extra = bytes.len().checked_sub(WEIGHTS_HEADER);
    if extra.is_none_or(|n| n % 4 != 0) {
        return Err(CarryError::Size {
            type_name,
            expected: WEIGHTS_HEADER,
            got: bytes.len(),
        });
    }
    // SAFETY: at least 32 bytes, read unaligned; the header is plain integers (any bit pattern
    // is a value), checked against the payload by `validate_payload` before anything uses it.
    Ok(unsafe { core::ptr::read_unaligned(bytes.as_ptr().cast::<PolicyWeightsHeader>()) })
}

impl BytesReceiver for WeightsReceiver {
    fn try_recv_bytes(&self, out: &mut Vec<u8>) -> Result<bool, IpcError> {
        out.clear();
        match self.try_recv()? {
            Some(s) => {
                let h = *s.user_header();
                // SAFETY: as in `to_bytes`: the header is repr(C) integers without padding.
                let hb = unsafe {
                    core::slice::from_raw_parts(
                        (&h as *const PolicyWeightsHeader).cast::<u8>(),
                        WEIGHTS_HEADER,
                    )
                };
                out.extend_from_slice(hb);
                out.reserve(4 * s.payload().len());
                for w in s.payload() {
                    out.extend_from_slice(&w.to_le_bytes());
                }
                Ok(true)
            }
            None => Ok(false),
        }
    }
    fn listener(&self) -> &Listener<Ipc> {
        WeightsReceiver::listener(self)
    }
    fn drain_events(&self) -> Result<(), IpcError> {
        WeightsReceiver::drain_events(self)
    }
    fn rejected(&self) -> u64 {
        self.rejections().count
    }
    fn service(&self) -> &str {
        "weights"
    }
    fn connect(&self) -> Result<(), IpcError> {
        self.update_connections()
    }
}

/// A weights sample from a peer's bytes: the header, then its `[f32]` payload, checked
/// against each other.
fn weights_from_bytes(bytes: &[u8]) -> Result<(PolicyWeightsHeader, Vec<f32>), CarryError> {
    let header = weights_header(bytes)?;
    let weights: Vec<f32> = bytes[WEIGHTS_HEADER..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    header
        .validate_payload(&weights)
        .map_err(|source| CarryError::Invalid {
            type_name: type_name_of::<PolicyWeightsHeader>(),
            source,
        })?;
    Ok((header, weights))
}

impl BytesSender for WeightsSender {
    fn send_bytes(&self, bytes: &[u8]) -> Result<usize, CarryError> {
        let (header, weights) = weights_from_bytes(bytes)?;
        Ok(self.send(&header, &weights)?)
    }
    fn service(&self) -> &str {
        "weights"
    }
    fn connect(&self) -> Result<(), IpcError> {
        self.update_connections()
    }
}

/// A local request-response server a gateway answers for remote servers. Requests are held
/// under an id until answered ([`BytesServer::respond`]) or given up ([`BytesServer::refuse`]).
pub trait BytesServer {
    /// The next valid request: its id and bytes.
    fn try_receive_bytes(&mut self) -> Result<Option<(u64, Vec<u8>)>, IpcError>;
    /// Answers request `id` with the response the bytes hold (size and validity checked) and
    /// finishes it.
    fn respond_bytes(&mut self, id: u64, response: &[u8]) -> Result<(), CarryError>;
    /// Finishes request `id` without a response (its client sees no response).
    fn refuse(&mut self, id: u64) -> Result<(), CarryError>;
    fn listener(&self) -> &Listener<Ipc>;
    fn drain_events(&self) -> Result<(), IpcError>;
    fn pending(&self) -> usize;
}

struct ServerBytes<Req: Message, Resp: Message> {
    server: Server<Req, Resp>,
    held: HashMap<u64, Request<Req, Resp>>,
    next: u64,
    service: String,
}

impl<Req: Message, Resp: Message> ServerBytes<Req, Resp> {
    fn new(server: Server<Req, Resp>) -> Self {
        let service = format!("{:?}", type_name_of::<Req>());
        Self {
            server,
            held: HashMap::new(),
            next: 1,
            service,
        }
    }
    fn take(&mut self, id: u64) -> Result<Request<Req, Resp>, CarryError> {
        self.held.remove(&id).ok_or(CarryError::UnknownRequest {
            service: self.service.clone(),
            id,
        })
    }
}

impl<Req: Message, Resp: Message> BytesServer for ServerBytes<Req, Resp> {
    fn try_receive_bytes(&mut self) -> Result<Option<(u64, Vec<u8>)>, IpcError> {
        let Some(r) = self.server.try_receive()? else {
            return Ok(None);
        };
        let bytes = to_bytes(r.payload()).to_vec();
        let id = self.next;
        self.next += 1;
        self.held.insert(id, r);
        Ok(Some((id, bytes)))
    }
    fn respond_bytes(&mut self, id: u64, response: &[u8]) -> Result<(), CarryError> {
        let value: Resp = match from_bytes(response) {
            Ok(v) => v,
            Err(e) => {
                // a response we cannot pass on finishes the request without one
                let r = self.take(id)?;
                self.server.refuse(r)?;
                return Err(e);
            }
        };
        let r = self.take(id)?;
        Ok(self.server.respond(r, &value)?)
    }
    fn refuse(&mut self, id: u64) -> Result<(), CarryError> {
        let r = self.take(id)?;
        Ok(self.server.refuse(r)?)
    }
    fn listener(&self) -> &Listener<Ipc> {
        self.server.listener()
    }
    fn drain_events(&self) -> Result<(), IpcError> {
        self.server.drain_events()
    }
    fn pending(&self) -> usize {
        self.held.len()
    }
}

/// What became of a request a gateway sent on for a remote client.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Answer {
    /// Nothing yet.
    Waiting,
    /// The response's bytes; the request is finished.
    Response(Vec<u8>),
    /// Every server finished the request without a response.
    NoResponse,
}

/// A local request-response client a gateway sends remote clients' requests through.
pub trait BytesClient {
    /// Sends the request the bytes hold (size and validity checked); returns its id.
    fn send_bytes(&mut self, request: &[u8]) -> Result<u64, CarryError>;
    /// Polls request `id`; a `Response` or `NoResponse` forgets it.
    fn poll(&mut self, id: u64) -> Result<Answer, CarryError>;
    /// Gives request `id` up (a timeout).
    fn forget(&mut self, id: u64);
    fn pending(&self) -> usize;
}

struct ClientBytes<Req: Message, Resp: Message> {
    client: Client<Req, Resp>,
    held: HashMap<u64, Pending<Req, Resp>>,
    next: u64,
}

impl<Req: Message, Resp: Message> ClientBytes<Req, Resp> {
    fn new(client: Client<Req, Resp>) -> Self {
        Self {
            client,
            held: HashMap::new(),
            next: 1,
        }
    }
}

impl<Req: Message, Resp: Message> BytesClient for ClientBytes<Req, Resp> {
    fn send_bytes(&mut self, request: &[u8]) -> Result<u64, CarryError> {
        let value: Req = from_bytes(request)?;
        let pending = self.client.send(&value)?;
        let id = self.next;
        self.next += 1;
        self.held.insert(id, pending);
        Ok(id)
    }
    fn poll(&mut self, id: u64) -> Result<Answer, CarryError> {
        let Some(p) = self.held.get(&id) else {
            return Err(CarryError::UnknownRequest {
                service: type_name_of::<Req>().to_string(),
                id,
            });
        };
        match self.client.try_response(p) {
            Ok(None) => Ok(Answer::Waiting),
            Ok(Some(resp)) => {
                self.held.remove(&id);
                Ok(Answer::Response(to_bytes(&resp).to_vec()))
            }
            Err(IpcError::NoResponse { .. }) => {
                self.held.remove(&id);
                Ok(Answer::NoResponse)
            }
            Err(e) => {
                self.held.remove(&id);
                Err(e.into())
            }
        }
    }
    fn forget(&mut self, id: u64) {
        self.held.remove(&id);
    }
    fn pending(&self) -> usize {
        self.held.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs() -> FeedObservation {
        FeedObservation::new(7, 3, [1.0, 2.0, 0.1, 0.2], Some([0.5, -0.5]), 0).unwrap()
    }

    #[test]
    fn bytes_round_trip_and_are_checked() {
        let o = obs();
        let b = to_bytes(&o).to_vec();
        assert_eq!(b.len(), 48);
        let back: FeedObservation = from_bytes(&b).unwrap();
        assert_eq!(to_bytes(&back), &b[..]);
        // a short or long buffer is refused by size, never read
        assert!(matches!(
            from_bytes::<FeedObservation>(&b[..47]),
            Err(CarryError::Size {
                expected: 48,
                got: 47,
                ..
            })
        ));
        // the bytes of another type are refused by size
        let p = Posterior::new(7, 3, &[0.5, 0.5]).unwrap();
        assert!(matches!(
            from_bytes::<FeedObservation>(to_bytes(&p)),
            Err(CarryError::Size { .. })
        ));
        // a bad value (NaN state) is refused by validation
        let mut bad = b.clone();
        bad[16..20].copy_from_slice(&f32::NAN.to_le_bytes());
        assert!(matches!(
            from_bytes::<FeedObservation>(&bad),
            Err(CarryError::Invalid { .. })
        ));
    }

    #[test]
    fn every_carried_service_is_named_once() {
        for c in Carried::ALL {
            assert_eq!(Carried::from_config_name(c.config_name()), Some(c));
            assert!(c.type_name().starts_with("gdgr."), "{c:?}");
            assert_eq!(
                c.response_type_name().is_some(),
                c.pattern() == Pattern::RequestResponse
            );
            let path = c.kind(17).path();
            assert_eq!(
                Carried::parse_path(&path),
                Some((c, if c.per_task() { 17 } else { 0 }))
            );
        }
        assert_eq!(Carried::Feed.type_name(), "gdgr.FeedObservation.v2");
        assert_eq!(Carried::parse_path("feed/017"), None);
        assert_eq!(Carried::parse_path("feed/x"), None);
        assert_eq!(Carried::parse_path("weights"), Some((Carried::Weights, 0)));
        assert_eq!(Carried::parse_path("heartbeat"), None);
    }

    #[test]
    fn requests_announce_their_task() {
        let t =
            RecognitionTask::new(42, 1, &[[1.0, 1.0], [2.0, 2.0]], &[0, 0], None, 0, 0).unwrap();
        assert_eq!(Carried::Recognize.announced_task(to_bytes(&t)), Some(42));
        assert_eq!(Carried::Recognize.announced_task(&[0; 3]), None);
        assert_eq!(Carried::Outcome.announced_task(to_bytes(&t)), None);
        let ack = TaskAck::new(42, crate::RequestStatus::Accepted, 0);
        assert_eq!(
            Carried::Recognize.acknowledged_task(to_bytes(&ack)),
            Some((42, true))
        );
        let no = TaskAck::rejected(43, crate::TaskRejection::Domain);
        assert_eq!(
            Carried::Recognize.acknowledged_task(to_bytes(&no)),
            Some((43, false))
        );
        let stored = OutcomeAck::new(44, crate::AckStatus::Stored);
        assert_eq!(
            Carried::Outcome.acknowledged_task(to_bytes(&stored)),
            Some((44, true))
        );
        assert_eq!(Carried::Outcome.acknowledged_task(&[0; 3]), None);
        assert_eq!(Carried::Feed.acknowledged_task(to_bytes(&ack)), None);
    }
}
