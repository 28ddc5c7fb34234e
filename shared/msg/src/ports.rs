//! Thin helpers that open each gdgr service with its [`crate::qos`] settings and pair every data
//! port with the event port used for blocking wake-ups.
//!
//! * Senders validate, send, then notify the service's event service.
//! * Receivers validate every sample a peer sent and skip (and count) bad ones; they block on the
//!   event listener with a timeout instead of spinning. Their [`Listener`] can also be attached to a
//!   [`WaitSet`] to wait on several services at once (call `drain_events` after a wake-up).
//!
//! ```no_run
//! use core::time::Duration;
//! use gdgr_msg::{Endpoints, FeedObservation, ServiceNames, create_node};
//! # fn main() -> Result<(), gdgr_msg::IpcError> {
//! let node = create_node("recognizer")?;
//! let names = ServiceNames::new("lab")?;
//! let ep = Endpoints::new(&node, &names);
//! let feed = ep.feed_receiver(7)?;
//! while let Some(obs) = feed.recv_timeout(Duration::from_secs(1))? {
//!     let obs: &FeedObservation = obs.payload();
//!     if obs.is_end_of_trace() { break; }
//! }
//! # Ok(()) }
//! ```

use core::cell::{Cell, RefCell};
use core::fmt::Debug;
use core::time::Duration;
use std::time::Instant;

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;

use crate::error::{IpcError, ValidationError, ice};
use crate::names::{ServiceKind, ServiceNames};
use crate::qos::{self, Delivery, EventQos, PubSubQos, RequestResponseQos, event};
use crate::{
    AdaptationReply, AgentRequest, DemoRequest, DomainProgress, DomainTrainRequest,
    DomainTrainStatus, FeedObservation, GrTask, Heartbeat, OutcomeAck, PolicyWeightsHeader,
    Posterior, RecognitionTask, StoreSummary, SupervisorStatus, TaskAck, TaskOutcome,
    TransitionChunk, Validate,
};

/// The iceoryx2 service variant of every gdgr port: inter-process shared memory.
pub type Ipc = ipc::Service;

/// What a fixed-size message type needs to travel.
pub trait Message: ZeroCopySend + Debug + Copy + Validate + 'static {}
impl<T: ZeroCopySend + Debug + Copy + Validate + 'static> Message for T {}

/// A received, validated sample (zero-copy: it borrows shared memory until dropped).
pub type Received<T> = Sample<Ipc, T, ()>;
/// A received, validated weights sample: `user_header()` is the header, `payload()` the weights.
pub type WeightsSample = Sample<Ipc, [f32], PolicyWeightsHeader>;
/// A request in flight on the client side.
pub type Pending<Req, Resp> = PendingResponse<Ipc, Req, (), Resp, ()>;
/// A received, validated request on the server side; answer with [`Server::respond`].
pub type Request<Req, Resp> = ActiveRequest<Ipc, Req, (), Resp, ()>;

/// Quietens iceoryx2 (it warns once when no config file exists): the `IOX2_LOG_LEVEL`
/// environment variable if set, `level` otherwise. Call before creating the node.
pub fn set_iceoryx_log_level(level: LogLevel) {
    set_log_level_from_env_or(level);
}

/// A node for this process. Termination signals are handled by iceoryx2 (SIGINT/SIGTERM make
/// `node.wait()` and `WaitSet` loops return) so ports are released cleanly.
pub fn create_node(name: &str) -> Result<Node<Ipc>, IpcError> {
    let node_name = NodeName::new(name).map_err(ice("node name", name))?;
    NodeBuilder::new()
        .name(&node_name)
        .create::<Ipc>()
        .map_err(ice("create node", name))
}

/// Samples a receiver skipped because they failed validation.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Rejections {
    pub count: u64,
    pub last: Option<ValidationError>,
}

impl Rejections {
    fn record(&mut self, service: &str, e: ValidationError) {
        self.count += 1;
        tracing::warn!(service, rejected = self.count, error = %e, "skipping invalid message");
        self.last = Some(e);
    }
}

/// Retry for at most `timeout` per receiver, then drop the data for that receiver and fail.
fn bounded_retry(
    timeout: Duration,
) -> impl Fn(&BackpressureInfo) -> BackpressureAction + Send + 'static {
    move |info| {
        if info.elapsed_time < timeout {
            BackpressureAction::Retry
        } else {
            BackpressureAction::DiscardDataAndFail
        }
    }
}

fn strategy(delivery: Delivery) -> BackpressureStrategy {
    match delivery {
        Delivery::Reliable { .. } => BackpressureStrategy::RetryUntilDelivered,
        Delivery::LatestWins => BackpressureStrategy::DiscardData,
    }
}

/// Opens (or creates) the event service that accompanies the data service `name`.
pub fn open_event(
    node: &Node<Ipc>,
    name: &ServiceName,
    q: &EventQos,
) -> Result<EventFactory<Ipc>, IpcError> {
    node.service_builder(name)
        .event()
        .max_notifiers(q.max_notifiers)
        .max_listeners(q.max_listeners)
        .max_nodes(q.max_nodes)
        .event_id_max_value(event::MAX_ID)
        .open_or_create()
        .map_err(ice("open event service", name.as_str()))
}

fn event_notifier(
    node: &Node<Ipc>,
    name: &ServiceName,
    q: &EventQos,
) -> Result<Notifier<Ipc>, IpcError> {
    open_event(node, name, q)?
        .notifier_builder()
        .create()
        .map_err(ice("create notifier", name.as_str()))
}

fn event_listener(
    node: &Node<Ipc>,
    name: &ServiceName,
    q: &EventQos,
) -> Result<Listener<Ipc>, IpcError> {
    open_event(node, name, q)?
        .listener_builder()
        .create()
        .map_err(ice("create listener", name.as_str()))
}

fn event_ports(
    node: &Node<Ipc>,
    name: &ServiceName,
    q: &EventQos,
) -> Result<(Notifier<Ipc>, Listener<Ipc>), IpcError> {
    Ok((
        event_notifier(node, name, q)?,
        event_listener(node, name, q)?,
    ))
}

fn notify(notifier: &Notifier<Ipc>, id: EventId, service: &str) -> Result<(), IpcError> {
    notifier
        .notify_with_custom_event_id(id)
        .map(|_| ())
        .map_err(ice("notify", service))
}

/// Blocks on `listener` until `poll` yields something or `timeout` passes.
///
/// `poll` runs first, so samples that arrived before the wait are never missed; a notification
/// that arrives between `poll` and the wait stays pending on the listener, so none is lost either.
fn wait_for<R>(
    listener: &Listener<Ipc>,
    timeout: Duration,
    service: &str,
    mut poll: impl FnMut() -> Result<Option<R>, IpcError>,
) -> Result<Option<R>, IpcError> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(r) = poll()? {
            return Ok(Some(r));
        }
        let now = Instant::now();
        if now >= deadline {
            return Ok(None);
        }
        match listener.timed_wait(|_| {}, deadline - now) {
            Ok(_) => {}
            // Any signal interrupts the wait, SIGCONT after a SIGSTOP included: that is no
            // reason to fail. A requested stop ends the wait early (the caller checks it).
            Err(ListenerWaitError::InterruptSignal) => {
                if STOP_CHECK.get().is_some_and(|stop| stop()) {
                    return Ok(None);
                }
            }
            Err(e) => return Err(ice("wait", service)(e)),
        }
    }
}

/// Says whether this process was asked to stop; set once by the process's runtime
/// (`gdgr-service` registers its sticky SIGINT/SIGTERM flag), read when a signal interrupts a
/// wait. Unset, an interrupted wait goes on until its deadline.
static STOP_CHECK: std::sync::OnceLock<fn() -> bool> = std::sync::OnceLock::new();

/// Registers the check an interrupted wait consults (the first registration stays).
pub fn set_stop_check(stop_requested: fn() -> bool) {
    let _ = STOP_CHECK.set(stop_requested);
}

fn drain(listener: &Listener<Ipc>, service: &str) -> Result<(), IpcError> {
    listener
        .try_wait(|_| {})
        .map(|_| ())
        .map_err(ice("drain events", service))
}

macro_rules! pubsub_settings {
    ($builder:expr, $q:expr) => {
        $builder
            .max_publishers($q.max_publishers)
            .max_subscribers($q.max_subscribers)
            .max_nodes($q.max_nodes)
            .subscriber_max_buffer_size($q.subscriber_buffer)
            .history_size($q.history)
            .subscriber_max_borrowed_samples($q.max_borrowed)
            .enable_safe_overflow($q.delivery.safe_overflow())
    };
}

macro_rules! sender_settings {
    ($builder:expr, $delivery:expr) => {{
        let b = $builder.backpressure_strategy(strategy($delivery));
        match $delivery {
            Delivery::Reliable { timeout } => b.set_backpressure_handler(bounded_retry(timeout)),
            Delivery::LatestWins => b,
        }
    }};
}

// ---------------------------------------------------------------------------------------------
// publish-subscribe, fixed-size messages

/// Publishing end of a fixed-size message service.
#[derive(Debug)]
pub struct Sender<T: Message> {
    publisher: iceoryx2::port::publisher::Publisher<Ipc, T, ()>,
    factory: iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>,
    notifier: Notifier<Ipc>,
    service: String,
    reliable: bool,
    shortfalls: Cell<u64>,
}

impl<T: Message> Sender<T> {
    pub fn open(node: &Node<Ipc>, name: &ServiceName, q: &PubSubQos) -> Result<Self, IpcError> {
        let service = pubsub_settings!(node.service_builder(name).publish_subscribe::<T>(), q)
            .open_or_create()
            .map_err(ice("open publish-subscribe", name.as_str()))?;
        let publisher = sender_settings!(service.publisher_builder(), q.delivery)
            .create()
            .map_err(ice("create publisher", name.as_str()))?;
        let notifier = event_notifier(node, name, &EventQos::for_pubsub(q))?;
        Ok(Self {
            publisher,
            factory: service,
            notifier,
            service: name.to_string(),
            reliable: !q.delivery.safe_overflow(),
            shortfalls: Cell::new(0),
        })
    }

    /// On a reliable service, a sample that reached fewer receivers than are registered was lost
    /// for some (iceoryx2 does not block on a receiver that has not attached yet or is leaving);
    /// count it and say so instead of losing it silently.
    fn check_delivery(&self, delivered: usize) {
        if !self.reliable {
            return;
        }
        let registered = self.factory.dynamic_config().number_of_subscribers();
        if delivered < registered {
            self.shortfalls.set(self.shortfalls.get() + 1);
            tracing::warn!(service = %self.service, delivered, registered, "sample did not reach every receiver");
        }
    }

    /// Sends on a reliable service that reached fewer receivers than were registered (see
    /// [`Receiver::update_connections`] for the usual cause).
    pub fn shortfalls(&self) -> u64 {
        self.shortfalls.get()
    }

    /// Receivers currently registered on the service.
    pub fn receivers(&self) -> usize {
        self.factory.dynamic_config().number_of_subscribers()
    }

    /// Validates, sends a copy, wakes the receivers; returns the number of receivers reached.
    pub fn send(&self, value: &T) -> Result<usize, IpcError> {
        value.validate()?;
        self.send_unchecked(value)
    }

    /// [`Sender::send`] without validation: only for fault-injection tests.
    pub fn send_unchecked(&self, value: &T) -> Result<usize, IpcError> {
        let n = self
            .publisher
            .send_copy(*value)
            .map_err(ice("send", &self.service))?;
        self.check_delivery(n);
        notify(&self.notifier, event::SAMPLE_SENT, &self.service)?;
        Ok(n)
    }

    /// A sample in shared memory, initialised with `T::default()`, to fill in place (for large
    /// messages such as [`TransitionChunk`]); send it with [`Sender::send_loaned`].
    pub fn loan(&self) -> Result<SampleMut<Ipc, T, ()>, IpcError>
    where
        T: Default,
    {
        self.publisher.loan().map_err(ice("loan", &self.service))
    }

    pub fn send_loaned(&self, sample: SampleMut<Ipc, T, ()>) -> Result<usize, IpcError> {
        sample.payload().validate()?;
        let n = sample.send().map_err(ice("send", &self.service))?;
        self.check_delivery(n);
        notify(&self.notifier, event::SAMPLE_SENT, &self.service)?;
        Ok(n)
    }

    /// Connects to new subscribers now (hands them the history) instead of at the next send.
    pub fn update_connections(&self) -> Result<(), IpcError> {
        self.publisher
            .update_connections()
            .map_err(ice("update connections", &self.service))
    }

    pub fn service(&self) -> &str {
        &self.service
    }
}

/// Subscribing end of a fixed-size message service; skips and counts invalid samples.
///
/// A receiver attaches to the publishers that exist when it is created, and to later ones at its
/// next receive (or [`Receiver::update_connections`]). Until then a new publisher's samples queue
/// up to the buffer size; past that, even a reliable service drops them (the sender sees it in
/// [`Sender::shortfalls`]). Receivers that wait with `recv_timeout` or on a [`WaitSet`] receive
/// after every wake-up, so this only bites a receiver that stops polling while a new publisher
/// bursts more than `subscriber_buffer` samples.
#[derive(Debug)]
pub struct Receiver<T: Message> {
    subscriber: iceoryx2::port::subscriber::Subscriber<Ipc, T, ()>,
    listener: Listener<Ipc>,
    service: String,
    rejections: RefCell<Rejections>,
}

impl<T: Message> Receiver<T> {
    pub fn open(node: &Node<Ipc>, name: &ServiceName, q: &PubSubQos) -> Result<Self, IpcError> {
        let service = pubsub_settings!(node.service_builder(name).publish_subscribe::<T>(), q)
            .open_or_create()
            .map_err(ice("open publish-subscribe", name.as_str()))?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(q.subscriber_buffer)
            .create()
            .map_err(ice("create subscriber", name.as_str()))?;
        let listener = event_listener(node, name, &EventQos::for_pubsub(q))?;
        Ok(Self {
            subscriber,
            listener,
            service: name.to_string(),
            rejections: RefCell::default(),
        })
    }

    fn poll(
        subscriber: &iceoryx2::port::subscriber::Subscriber<Ipc, T, ()>,
        rejections: &RefCell<Rejections>,
        service: &str,
    ) -> Result<Option<Received<T>>, IpcError> {
        while let Some(sample) = subscriber.receive().map_err(ice("receive", service))? {
            match sample.payload().validate() {
                Ok(()) => return Ok(Some(sample)),
                Err(e) => rejections.borrow_mut().record(service, e),
            }
        }
        Ok(None)
    }

    /// The next valid sample, if one is queued.
    pub fn try_recv(&self) -> Result<Option<Received<T>>, IpcError> {
        Self::poll(&self.subscriber, &self.rejections, &self.service)
    }

    /// The next valid sample, waiting at most `timeout`; `None` on timeout.
    pub fn recv_timeout(&self, timeout: Duration) -> Result<Option<Received<T>>, IpcError> {
        let (sub, rej, service) = (&self.subscriber, &self.rejections, self.service.as_str());
        wait_for(&self.listener, timeout, service, || {
            Self::poll(sub, rej, service)
        })
    }

    /// The answer to something this process just sent (a posterior after its observation):
    /// polls for at most `spin` (no wake-up to pay when it comes that soon), then drains the
    /// events that arrived meanwhile and sleeps on them until `timeout` (from the call). Spends a
    /// core only while an answer is due; [`crate::qos::ANSWER_SPIN`] is the default window.
    pub fn recv_answer(
        &self,
        spin: Duration,
        timeout: Duration,
    ) -> Result<Option<Received<T>>, IpcError> {
        let start = Instant::now();
        let spin = spin.min(timeout);
        loop {
            if let Some(r) = self.try_recv()? {
                return Ok(Some(r));
            }
            let waited = start.elapsed();
            if waited >= spin {
                break;
            }
            crate::qos::pause_while_polling(waited);
        }
        if !spin.is_zero() {
            // the notifications of what was polled: not waited for
            drain(&self.listener, &self.service)?;
        }
        self.recv_timeout(timeout.saturating_sub(start.elapsed()))
    }

    /// Drains the queue and returns the newest valid sample (for latest-wins services). Holds two
    /// samples at a time while draining, so hold no other sample of this receiver meanwhile.
    pub fn latest(&self) -> Result<Option<Received<T>>, IpcError> {
        let mut newest = None;
        while let Some(s) = self.try_recv()? {
            newest = Some(s);
        }
        Ok(newest)
    }

    /// Connects to publishers that appeared since the last receive, now. A subscriber otherwise
    /// connects lazily at its next receive, and if that publisher's process has exited by then,
    /// its samples are gone: call this once a peer announced itself (e.g. after its heartbeat).
    pub fn update_connections(&self) -> Result<(), IpcError> {
        self.subscriber
            .update_connections()
            .map_err(ice("update connections", &self.service))
    }

    /// Samples skipped so far because they failed validation.
    pub fn rejections(&self) -> Rejections {
        self.rejections.borrow().clone()
    }

    /// For attaching to a [`WaitSet`].
    pub fn listener(&self) -> &Listener<Ipc> {
        &self.listener
    }

    /// Consumes pending wake-ups (after a [`WaitSet`] reported this listener).
    pub fn drain_events(&self) -> Result<(), IpcError> {
        drain(&self.listener, &self.service)
    }

    pub fn service(&self) -> &str {
        &self.service
    }
}

// ---------------------------------------------------------------------------------------------
// publish-subscribe, policy weights ([f32] slice with a user header)

/// Learner side of `weights`: one sample per policy version, sized to the weights.
#[derive(Debug)]
pub struct WeightsSender {
    publisher: iceoryx2::port::publisher::Publisher<Ipc, [f32], PolicyWeightsHeader>,
    notifier: Notifier<Ipc>,
    service: String,
}

fn open_weights_service(
    node: &Node<Ipc>,
    name: &ServiceName,
    q: &PubSubQos,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<
        Ipc,
        [f32],
        PolicyWeightsHeader,
    >,
    IpcError,
> {
    pubsub_settings!(
        node.service_builder(name)
            .publish_subscribe::<[f32]>()
            .user_header::<PolicyWeightsHeader>(),
        q
    )
    .open_or_create()
    .map_err(ice("open publish-subscribe", name.as_str()))
}

impl WeightsSender {
    pub fn open(node: &Node<Ipc>, name: &ServiceName, q: &PubSubQos) -> Result<Self, IpcError> {
        let service = open_weights_service(node, name, q)?;
        let publisher = sender_settings!(service.publisher_builder(), q.delivery)
            .initial_max_slice_len(qos::WEIGHTS_INITIAL_MAX_SLICE_LEN)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(ice("create publisher", name.as_str()))?;
        let notifier = event_notifier(node, name, &EventQos::for_pubsub(q))?;
        Ok(Self {
            publisher,
            notifier,
            service: name.to_string(),
        })
    }

    /// Computes the header (checksum) and publishes `weights` as `version`.
    pub fn publish(
        &self,
        version: u64,
        layout_id: u32,
        weights: &[f32],
    ) -> Result<PolicyWeightsHeader, IpcError> {
        let header = PolicyWeightsHeader::for_weights(version, layout_id, weights)?;
        self.send_unchecked(&header, weights)?;
        Ok(header)
    }

    /// Validates header against payload, sends, wakes the receivers.
    pub fn send(&self, header: &PolicyWeightsHeader, weights: &[f32]) -> Result<usize, IpcError> {
        header.validate_payload(weights)?;
        self.send_unchecked(header, weights)
    }

    /// [`WeightsSender::send`] without validation: only for fault-injection tests.
    pub fn send_unchecked(
        &self,
        header: &PolicyWeightsHeader,
        weights: &[f32],
    ) -> Result<usize, IpcError> {
        let mut sample = self
            .publisher
            .loan_slice_uninit(weights.len())
            .map_err(ice("loan slice", &self.service))?;
        *sample.user_header_mut() = *header;
        let n = sample
            .write_from_slice(weights)
            .send()
            .map_err(ice("send", &self.service))?;
        notify(&self.notifier, event::SAMPLE_SENT, &self.service)?;
        Ok(n)
    }

    pub fn update_connections(&self) -> Result<(), IpcError> {
        self.publisher
            .update_connections()
            .map_err(ice("update connections", &self.service))
    }
}

/// Simulator side of `weights`; skips samples whose payload does not match their header.
#[derive(Debug)]
pub struct WeightsReceiver {
    subscriber: iceoryx2::port::subscriber::Subscriber<Ipc, [f32], PolicyWeightsHeader>,
    listener: Listener<Ipc>,
    service: String,
    rejections: RefCell<Rejections>,
}

impl WeightsReceiver {
    pub fn open(node: &Node<Ipc>, name: &ServiceName, q: &PubSubQos) -> Result<Self, IpcError> {
        let service = open_weights_service(node, name, q)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(q.subscriber_buffer)
            .create()
            .map_err(ice("create subscriber", name.as_str()))?;
        let listener = event_listener(node, name, &EventQos::for_pubsub(q))?;
        Ok(Self {
            subscriber,
            listener,
            service: name.to_string(),
            rejections: RefCell::default(),
        })
    }

    fn poll(
        subscriber: &iceoryx2::port::subscriber::Subscriber<Ipc, [f32], PolicyWeightsHeader>,
        rejections: &RefCell<Rejections>,
        service: &str,
    ) -> Result<Option<WeightsSample>, IpcError> {
        while let Some(sample) = subscriber.receive().map_err(ice("receive", service))? {
            match sample.user_header().validate_payload(sample.payload()) {
                Ok(()) => return Ok(Some(sample)),
                Err(e) => rejections.borrow_mut().record(service, e),
            }
        }
        Ok(None)
    }

    pub fn try_recv(&self) -> Result<Option<WeightsSample>, IpcError> {
        Self::poll(&self.subscriber, &self.rejections, &self.service)
    }

    pub fn recv_timeout(&self, timeout: Duration) -> Result<Option<WeightsSample>, IpcError> {
        let (sub, rej, service) = (&self.subscriber, &self.rejections, self.service.as_str());
        wait_for(&self.listener, timeout, service, || {
            Self::poll(sub, rej, service)
        })
    }

    /// The newest valid weights, dropping older queued ones (holds two samples while draining).
    pub fn latest(&self) -> Result<Option<WeightsSample>, IpcError> {
        let mut newest = None;
        while let Some(s) = self.try_recv()? {
            newest = Some(s);
        }
        Ok(newest)
    }

    /// Connects to publishers that appeared since the last receive, now. A subscriber otherwise
    /// connects lazily at its next receive, and if that publisher's process has exited by then,
    /// its samples are gone: call this once a peer announced itself (e.g. after its heartbeat).
    pub fn update_connections(&self) -> Result<(), IpcError> {
        self.subscriber
            .update_connections()
            .map_err(ice("update connections", &self.service))
    }

    /// Samples skipped so far because they failed validation.
    pub fn rejections(&self) -> Rejections {
        self.rejections.borrow().clone()
    }

    pub fn listener(&self) -> &Listener<Ipc> {
        &self.listener
    }

    pub fn drain_events(&self) -> Result<(), IpcError> {
        drain(&self.listener, &self.service)
    }
}

// ---------------------------------------------------------------------------------------------
// request-response

fn open_request_response<Req: Message, Resp: Message>(
    node: &Node<Ipc>,
    name: &ServiceName,
    q: &RequestResponseQos,
) -> Result<
    iceoryx2::service::port_factory::request_response::PortFactory<Ipc, Req, (), Resp, ()>,
    IpcError,
> {
    let reliable = !q.delivery.safe_overflow();
    node.service_builder(name)
        .request_response::<Req, Resp>()
        .max_servers(q.max_servers)
        .max_clients(q.max_clients)
        .max_nodes(q.max_nodes)
        .max_active_requests_per_client(q.max_active_requests_per_client)
        .max_response_buffer_size(q.response_buffer)
        .enable_safe_overflow_for_requests(!reliable)
        .enable_safe_overflow_for_responses(!reliable)
        .open_or_create()
        .map_err(ice("open request-response", name.as_str()))
}

/// Client end of a request-response service; skips and counts invalid responses.
#[derive(Debug)]
pub struct Client<Req: Message, Resp: Message> {
    client: iceoryx2::port::client::Client<Ipc, Req, (), Resp, ()>,
    notifier: Notifier<Ipc>,
    listener: Listener<Ipc>,
    service: String,
    rejections: RefCell<Rejections>,
}

impl<Req: Message, Resp: Message> Client<Req, Resp> {
    pub fn open(
        node: &Node<Ipc>,
        name: &ServiceName,
        q: &RequestResponseQos,
    ) -> Result<Self, IpcError> {
        let service = open_request_response::<Req, Resp>(node, name, q)?;
        let client = sender_settings!(service.client_builder(), q.delivery)
            .max_active_requests(q.max_active_requests_per_client)
            .create()
            .map_err(ice("create client", name.as_str()))?;
        let (notifier, listener) = event_ports(node, name, &EventQos::for_request_response(q))?;
        Ok(Self {
            client,
            notifier,
            listener,
            service: name.to_string(),
            rejections: RefCell::default(),
        })
    }

    /// Validates and sends a request, wakes the servers.
    pub fn send(&self, request: &Req) -> Result<Pending<Req, Resp>, IpcError> {
        request.validate()?;
        self.send_unchecked(request)
    }

    /// [`Client::send`] without validation: only for fault-injection tests.
    pub fn send_unchecked(&self, request: &Req) -> Result<Pending<Req, Resp>, IpcError> {
        let pending = self
            .client
            .send_copy(*request)
            .map_err(ice("send request", &self.service))?;
        notify(&self.notifier, event::REQUEST_SENT, &self.service)?;
        Ok(pending)
    }

    fn poll(
        pending: &Pending<Req, Resp>,
        rejections: &RefCell<Rejections>,
        service: &str,
    ) -> Result<Option<Resp>, IpcError> {
        // Read the connection state first: a server sends its response before it lets go of the
        // request, so a disconnect seen here means every response is already queued.
        let connected = pending.is_connected();
        while let Some(response) = pending
            .receive()
            .map_err(ice("receive response", service))?
        {
            match response.payload().validate() {
                Ok(()) => return Ok(Some(*response.payload())),
                Err(e) => rejections.borrow_mut().record(service, e),
            }
        }
        if connected {
            Ok(None)
        } else {
            Err(IpcError::NoResponse {
                service: service.to_owned(),
            })
        }
    }

    /// A valid response if one arrived; [`IpcError::NoResponse`] if the server dropped the request.
    pub fn try_response(&self, pending: &Pending<Req, Resp>) -> Result<Option<Resp>, IpcError> {
        Self::poll(pending, &self.rejections, &self.service)
    }

    /// Waits at most `timeout` for a valid response; `None` on timeout.
    pub fn wait_response(
        &self,
        pending: &Pending<Req, Resp>,
        timeout: Duration,
    ) -> Result<Option<Resp>, IpcError> {
        let (rej, service) = (&self.rejections, self.service.as_str());
        wait_for(&self.listener, timeout, service, || {
            Self::poll(pending, rej, service)
        })
    }

    /// Samples skipped so far because they failed validation.
    pub fn rejections(&self) -> Rejections {
        self.rejections.borrow().clone()
    }

    pub fn listener(&self) -> &Listener<Ipc> {
        &self.listener
    }

    pub fn drain_events(&self) -> Result<(), IpcError> {
        drain(&self.listener, &self.service)
    }
}

/// Server end of a request-response service; invalid requests are counted and dropped (their
/// client sees [`IpcError::NoResponse`]).
#[derive(Debug)]
pub struct Server<Req: Message, Resp: Message> {
    server: iceoryx2::port::server::Server<Ipc, Req, (), Resp, ()>,
    notifier: Notifier<Ipc>,
    listener: Listener<Ipc>,
    service: String,
    rejections: RefCell<Rejections>,
}

impl<Req: Message, Resp: Message> Server<Req, Resp> {
    pub fn open(
        node: &Node<Ipc>,
        name: &ServiceName,
        q: &RequestResponseQos,
    ) -> Result<Self, IpcError> {
        let service = open_request_response::<Req, Resp>(node, name, q)?;
        let server = sender_settings!(service.server_builder(), q.delivery)
            .create()
            .map_err(ice("create server", name.as_str()))?;
        let (notifier, listener) = event_ports(node, name, &EventQos::for_request_response(q))?;
        Ok(Self {
            server,
            notifier,
            listener,
            service: name.to_string(),
            rejections: RefCell::default(),
        })
    }

    fn poll(
        server: &iceoryx2::port::server::Server<Ipc, Req, (), Resp, ()>,
        notifier: &Notifier<Ipc>,
        rejections: &RefCell<Rejections>,
        service: &str,
    ) -> Result<Option<Request<Req, Resp>>, IpcError> {
        while let Some(request) = server.receive().map_err(ice("receive request", service))? {
            match request.payload().validate() {
                Ok(()) => return Ok(Some(request)),
                Err(e) => {
                    rejections.borrow_mut().record(service, e);
                    drop(request);
                    notify(notifier, event::RESPONSE_SENT, service)?;
                }
            }
        }
        Ok(None)
    }

    /// The next valid request, if one is queued.
    pub fn try_receive(&self) -> Result<Option<Request<Req, Resp>>, IpcError> {
        Self::poll(
            &self.server,
            &self.notifier,
            &self.rejections,
            &self.service,
        )
    }

    /// Waits at most `timeout` for a valid request; `None` on timeout.
    pub fn wait_request(&self, timeout: Duration) -> Result<Option<Request<Req, Resp>>, IpcError> {
        let (server, notifier, rej, service) = (
            &self.server,
            &self.notifier,
            &self.rejections,
            self.service.as_str(),
        );
        wait_for(&self.listener, timeout, service, || {
            Self::poll(server, notifier, rej, service)
        })
    }

    /// Validates and sends the one response to `request`, finishes it and wakes the client.
    pub fn respond(&self, request: Request<Req, Resp>, response: &Resp) -> Result<(), IpcError> {
        response.validate()?;
        self.respond_unchecked(request, response)
    }

    /// [`Server::respond`] without validation: only for fault-injection tests.
    pub fn respond_unchecked(
        &self,
        request: Request<Req, Resp>,
        response: &Resp,
    ) -> Result<(), IpcError> {
        request
            .send_copy(*response)
            .map_err(ice("send response", &self.service))?;
        drop(request);
        notify(&self.notifier, event::RESPONSE_SENT, &self.service)
    }

    /// Finishes `request` without a response (its client sees [`IpcError::NoResponse`]).
    pub fn refuse(&self, request: Request<Req, Resp>) -> Result<(), IpcError> {
        drop(request);
        notify(&self.notifier, event::RESPONSE_SENT, &self.service)
    }

    /// Samples skipped so far because they failed validation.
    pub fn rejections(&self) -> Rejections {
        self.rejections.borrow().clone()
    }

    pub fn listener(&self) -> &Listener<Ipc> {
        &self.listener
    }

    pub fn drain_events(&self) -> Result<(), IpcError> {
        drain(&self.listener, &self.service)
    }
}

// ---------------------------------------------------------------------------------------------
// one constructor per service

/// Opens the gdgr services of one instance prefix on one node, each with its QoS.
#[derive(Debug, Clone, Copy)]
pub struct Endpoints<'a> {
    node: &'a Node<Ipc>,
    names: &'a ServiceNames,
}

impl<'a> Endpoints<'a> {
    pub fn new(node: &'a Node<Ipc>, names: &'a ServiceNames) -> Self {
        Self { node, names }
    }

    pub fn names(&self) -> &ServiceNames {
        self.names
    }

    fn name(&self, kind: ServiceKind) -> Result<ServiceName, IpcError> {
        Ok(self.names.service_name(kind)?)
    }

    pub fn feed_sender(&self, task_id: u64) -> Result<Sender<FeedObservation>, IpcError> {
        Sender::open(
            self.node,
            &self.name(ServiceKind::Feed { task_id })?,
            &qos::FEED,
        )
    }

    pub fn feed_receiver(&self, task_id: u64) -> Result<Receiver<FeedObservation>, IpcError> {
        Receiver::open(
            self.node,
            &self.name(ServiceKind::Feed { task_id })?,
            &qos::FEED,
        )
    }

    pub fn posterior_sender(&self, task_id: u64) -> Result<Sender<Posterior>, IpcError> {
        Sender::open(
            self.node,
            &self.name(ServiceKind::Posterior { task_id })?,
            &qos::POSTERIOR,
        )
    }

    pub fn posterior_receiver(&self, task_id: u64) -> Result<Receiver<Posterior>, IpcError> {
        Receiver::open(
            self.node,
            &self.name(ServiceKind::Posterior { task_id })?,
            &qos::POSTERIOR,
        )
    }

    pub fn transitions_sender(&self) -> Result<Sender<TransitionChunk>, IpcError> {
        Sender::open(
            self.node,
            &self.name(ServiceKind::Transitions)?,
            &qos::TRANSITIONS,
        )
    }

    pub fn transitions_receiver(&self) -> Result<Receiver<TransitionChunk>, IpcError> {
        Receiver::open(
            self.node,
            &self.name(ServiceKind::Transitions)?,
            &qos::TRANSITIONS,
        )
    }

    pub fn weights_sender(&self) -> Result<WeightsSender, IpcError> {
        WeightsSender::open(self.node, &self.name(ServiceKind::Weights)?, &qos::WEIGHTS)
    }

    pub fn weights_receiver(&self) -> Result<WeightsReceiver, IpcError> {
        WeightsReceiver::open(self.node, &self.name(ServiceKind::Weights)?, &qos::WEIGHTS)
    }

    pub fn heartbeat_sender(&self) -> Result<Sender<Heartbeat>, IpcError> {
        Sender::open(
            self.node,
            &self.name(ServiceKind::Heartbeat)?,
            &qos::HEARTBEAT,
        )
    }

    pub fn heartbeat_receiver(&self) -> Result<Receiver<Heartbeat>, IpcError> {
        Receiver::open(
            self.node,
            &self.name(ServiceKind::Heartbeat)?,
            &qos::HEARTBEAT,
        )
    }

    pub fn adapt_client(&self) -> Result<Client<GrTask, AdaptationReply>, IpcError> {
        Client::open(self.node, &self.name(ServiceKind::Adapt)?, &qos::ADAPT)
    }

    pub fn adapt_server(&self) -> Result<Server<GrTask, AdaptationReply>, IpcError> {
        Server::open(self.node, &self.name(ServiceKind::Adapt)?, &qos::ADAPT)
    }

    pub fn outcome_client(&self) -> Result<Client<TaskOutcome, OutcomeAck>, IpcError> {
        Client::open(self.node, &self.name(ServiceKind::Outcome)?, &qos::OUTCOME)
    }

    pub fn outcome_server(&self) -> Result<Server<TaskOutcome, OutcomeAck>, IpcError> {
        Server::open(self.node, &self.name(ServiceKind::Outcome)?, &qos::OUTCOME)
    }

    pub fn demo_client(&self) -> Result<Client<DemoRequest, OutcomeAck>, IpcError> {
        Client::open(self.node, &self.name(ServiceKind::Demo)?, &qos::DEMO)
    }

    pub fn demo_server(&self) -> Result<Server<DemoRequest, OutcomeAck>, IpcError> {
        Server::open(self.node, &self.name(ServiceKind::Demo)?, &qos::DEMO)
    }

    pub fn recognize_client(&self) -> Result<Client<RecognitionTask, TaskAck>, IpcError> {
        Client::open(
            self.node,
            &self.name(ServiceKind::Recognize)?,
            &qos::RECOGNIZE,
        )
    }

    pub fn recognize_server(&self) -> Result<Server<RecognitionTask, TaskAck>, IpcError> {
        Server::open(
            self.node,
            &self.name(ServiceKind::Recognize)?,
            &qos::RECOGNIZE,
        )
    }

    pub fn agent_client(&self) -> Result<Client<AgentRequest, TaskAck>, IpcError> {
        Client::open(self.node, &self.name(ServiceKind::Agent)?, &qos::AGENT)
    }

    pub fn agent_server(&self) -> Result<Server<AgentRequest, TaskAck>, IpcError> {
        Server::open(self.node, &self.name(ServiceKind::Agent)?, &qos::AGENT)
    }

    pub fn status_sender(&self) -> Result<Sender<SupervisorStatus>, IpcError> {
        Sender::open(self.node, &self.name(ServiceKind::Status)?, &qos::STATUS)
    }

    pub fn status_receiver(&self) -> Result<Receiver<SupervisorStatus>, IpcError> {
        Receiver::open(self.node, &self.name(ServiceKind::Status)?, &qos::STATUS)
    }

    pub fn store_summary_sender(&self) -> Result<Sender<StoreSummary>, IpcError> {
        Sender::open(
            self.node,
            &self.name(ServiceKind::StoreSummary)?,
            &qos::STORE_SUMMARY,
        )
    }

    pub fn store_summary_receiver(&self) -> Result<Receiver<StoreSummary>, IpcError> {
        Receiver::open(
            self.node,
            &self.name(ServiceKind::StoreSummary)?,
            &qos::STORE_SUMMARY,
        )
    }

    pub fn domain_train_client(
        &self,
    ) -> Result<Client<DomainTrainRequest, DomainTrainStatus>, IpcError> {
        Client::open(
            self.node,
            &self.name(ServiceKind::DomainTrain)?,
            &qos::DOMAIN_TRAIN,
        )
    }

    pub fn domain_train_server(
        &self,
    ) -> Result<Server<DomainTrainRequest, DomainTrainStatus>, IpcError> {
        Server::open(
            self.node,
            &self.name(ServiceKind::DomainTrain)?,
            &qos::DOMAIN_TRAIN,
        )
    }

    pub fn domain_progress_sender(&self) -> Result<Sender<DomainProgress>, IpcError> {
        Sender::open(
            self.node,
            &self.name(ServiceKind::DomainProgress)?,
            &qos::DOMAIN_PROGRESS,
        )
    }

    pub fn domain_progress_receiver(&self) -> Result<Receiver<DomainProgress>, IpcError> {
        Receiver::open(
            self.node,
            &self.name(ServiceKind::DomainProgress)?,
            &qos::DOMAIN_PROGRESS,
        )
    }
}
