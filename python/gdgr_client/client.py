"""The gdgr client: start a recognition task, stream its observations, read its posterior.

Everything travels over the iceoryx2 services of a running deployment (``docs/WIRE.md``), opened
with the same settings the Rust processes use (``gdgr_msg::qos``)::

    import gdgr_client
    with gdgr_client.connect("lab") as client:
        with client.start_task([(1.5, 1.5), (8.5, 8.5), (8.5, 1.5)]) as task:
            for state, action in trajectory:
                task.observe(state, action)
                print(task.posterior())
            task.end()
            print(task.wait_final(10.0))
"""

from __future__ import annotations

import atexit
import ctypes
import math
import os
import secrets
import struct
import threading
import time
import weakref
from dataclasses import dataclass
from typing import Iterable, List, NamedTuple, Optional, Sequence, Tuple

import iceoryx2 as iox

from . import errors
from . import wire
from .wire import FeedObservation, Posterior as WirePosterior, RecognitionTask, TaskAck

#: The instance prefix of ``config/default.toml`` (``gdgr_service::DEFAULT_PREFIX``).
DEFAULT_PREFIX = "main"
#: How long :func:`connect` and :meth:`Client.start_task` wait for the recognizer by default.
DEFAULT_TIMEOUT = 5.0
#: How long :meth:`Client.wait_posterior` polls before it sleeps on the posterior's event, seconds
#: (the Rust side's ``gdgr_msg::qos::ANSWER_SPIN``).
ANSWER_SPIN = 300e-6
#: Within this (seconds) of the wait's start the poll loop does not yield the core
#: (``gdgr_msg::qos::PURE_SPIN``).
PURE_SPIN = 10e-6
#: How long the first observation waits for the recognizer's first posterior before the rest
#: stream on (the recognizer attaches to a new publisher at its first receive; until then only a
#: buffer's worth of samples would queue). Same as ``gdgr feed``'s handshake.
HANDSHAKE = 2.0
#: How long an observation no receiver has room for is retried before :meth:`Task.observe`
#: raises, seconds (``gdgr_msg::qos::RELIABLE_TIMEOUT``).
FEED_SEND_TIMEOUT = 5.0
#: The pause between two such retries, seconds.
FEED_RETRY_PAUSE = 200e-6

Point = Sequence[float]
_NO_ACTION = (0.0,) * wire.ACT_DIM
_NO_STATE = (0.0,) * wire.OBS_DIM


# ---------------------------------------------------------------------------------------------
# settings of the services a client opens: gdgr_msg::qos (docs/WIRE.md, "QoS")


@dataclass(frozen=True)
class _PubSubQos:
    max_publishers: int
    max_subscribers: int
    max_nodes: int
    buffer: int
    history: int
    max_borrowed: int
    safe_overflow: bool


@dataclass(frozen=True)
class _ReqResQos:
    max_servers: int
    max_clients: int
    max_nodes: int
    max_active_requests_per_client: int
    response_buffer: int
    safe_overflow: bool


FEED_QOS = _PubSubQos(2, 4, 8, 256, 0, 2, False)
POSTERIOR_QOS = _PubSubQos(2, 8, 12, 4, 1, 2, True)
RECOGNIZE_QOS = _ReqResQos(8, 8, 20, 8, 2, False)


def _service_name(prefix: str, path: str) -> "iox.ServiceName":
    return iox.ServiceName.new(f"gdgr/{prefix}/{path}")


def _check_prefix(prefix: str) -> None:
    if not isinstance(prefix, str) or not prefix:
        raise ValueError("prefix: must be a non-empty string")
    if len(prefix) > wire.MAX_PREFIX_LEN:
        raise ValueError(f"prefix {prefix!r}: {len(prefix)} characters, at most {wire.MAX_PREFIX_LEN}")
    bad = [c for c in prefix if not (c.isascii() and (c.isalnum() or c in "_-"))]
    if bad:
        raise ValueError(f"prefix {prefix!r}: character {bad[0]!r} is not one of A-Z a-z 0-9 _ -")


def _event_service(node: "iox.Node", name: "iox.ServiceName", notifiers: int, listeners: int, nodes: int):
    return (
        node.service_builder(name)
        .event()
        .max_notifiers(notifiers)
        .max_listeners(listeners)
        .max_nodes(nodes)
        .event_id_max_value(wire.EVENT_MAX_ID)
        .open_or_create()
    )


def _pubsub_service(node: "iox.Node", name: "iox.ServiceName", payload: type, q: _PubSubQos):
    return (
        node.service_builder(name)
        .publish_subscribe(payload)
        .max_publishers(q.max_publishers)
        .max_subscribers(q.max_subscribers)
        .max_nodes(q.max_nodes)
        .subscriber_max_buffer_size(q.buffer)
        .history_size(q.history)
        .subscriber_max_borrowed_samples(q.max_borrowed)
        .enable_safe_overflow(q.safe_overflow)
        .open_or_create()
    )


def _wait(listener: "iox.Listener", seconds: float) -> None:
    if seconds > 0:
        listener.timed_wait(iox.Duration.from_secs_f64(seconds))


# ---------------------------------------------------------------------------------------------
# values handed to the user


#: ``wire.Posterior`` as one ``struct`` layout (little-endian, as every platform gdgr runs on):
#: task_id, step, n_goals, argmax, entropy, flags, then the probabilities. Decoding a sample with
#: one unpack costs a fraction of reading the ctypes fields one by one (a round trip's budget is
#: tens of microseconds).
_POSTERIOR = struct.Struct(f"<QQIIfI{wire.MAX_GOALS}f")
#: ``wire.FeedObservation``: task_id, step, state, action, has_action, flags, reserved, seq.
_FEED = struct.Struct(f"<QQ{wire.OBS_DIM}f{wire.ACT_DIM}fBB2xI")
assert _POSTERIOR.size == ctypes.sizeof(WirePosterior) and _FEED.size == ctypes.sizeof(FeedObservation)
_POSTERIOR_BYTES = ctypes.c_char * _POSTERIOR.size
_FEED_BYTES = ctypes.c_char * _FEED.size
#: The largest finite 32-bit float: the wire carries f32, a larger double would become infinite.
_F32_MAX = 3.4028234663852886e38


class Posterior(NamedTuple):
    """The recognizer's belief over the task's goals after observation ``step``.

    ``probabilities[i]`` is the probability of goal ``i`` (in the order given to
    :meth:`Client.start_task`); ``argmax`` the most probable goal (the first one on ties);
    ``entropy`` in nats; ``final`` is true for the belief after the end of the trace (the task's
    outcome). Immutable (a named tuple)."""

    task_id: int
    step: int
    probabilities: Tuple[float, ...]
    argmax: int
    entropy: float
    final: bool

    @property
    def goal(self) -> int:
        """The recognised goal's index (same as ``argmax``)."""
        return self.argmax

    @classmethod
    def from_wire(cls, p: WirePosterior) -> "Posterior":
        """The posterior of a wire sample (raises ``ValueError`` for a malformed one)."""
        return cls.from_bytes(ctypes.string_at(ctypes.addressof(p), _POSTERIOR.size))

    @classmethod
    def from_bytes(cls, raw) -> "Posterior":
        """The posterior of the ``wire.Posterior`` bytes in ``raw`` (any buffer of 160 bytes)."""
        v = _POSTERIOR.unpack_from(raw)
        n = v[2]
        if not 1 <= n <= wire.MAX_GOALS:
            raise ValueError(f"Posterior.n_goals: {n} is not in 1..={wire.MAX_GOALS}")
        return tuple.__new__(cls, (v[0], v[1], v[6 : 6 + n], v[3], v[4], bool(v[5] & WirePosterior.FINAL)))


def _point(value: object, width: int, what: str, task_id: Optional[int] = None) -> Tuple[float, ...]:
    try:
        seq = tuple(map(float, value))  # type: ignore[call-overload]
    except TypeError:
        raise errors.BadDimensions(
            f"{what} = {value!r}: expected {width} numbers, got a {type(value).__name__}", task_id
        ) from None
    except ValueError as e:
        raise errors.BadDimensions(f"{what} = {value!r}: expected {width} numbers ({e})", task_id) from None
    if len(seq) != width:
        raise errors.BadDimensions(f"{what} = {value!r}: expected {width} values, got {len(seq)}", task_id)
    # one pass over the values in C on the common path (a round trip costs tens of microseconds)
    if not (all(map(math.isfinite, seq)) and max(map(abs, seq)) <= _F32_MAX):
        for i, v in enumerate(seq):
            if not math.isfinite(v):
                raise errors.NotFinite(f"{what}[{i}] = {v}: not a finite number", task_id)
            if abs(v) > _F32_MAX:
                raise errors.NotFinite(f"{what}[{i}] = {v}: beyond the 32-bit floats the wire carries", task_id)
    return seq


def check_goals(goals: Iterable[Point]) -> List[Tuple[float, ...]]:
    """The goals as ``(x, y)`` tuples, checked as the recognizer checks a task's goals.

    Raises :class:`~gdgr_client.errors.BadDimensions`, :class:`~gdgr_client.errors.NotFinite`,
    :class:`~gdgr_client.errors.TooFewGoals`, :class:`~gdgr_client.errors.TooManyGoals` or
    :class:`~gdgr_client.errors.DuplicateGoals`, naming the goal at fault."""
    try:
        listed = list(goals)
    except TypeError:
        raise errors.BadDimensions(f"goals = {goals!r}: expected a list of [x, y] points") from None
    g = [_point(p, wire.GOAL_DIM, f"goals[{i}]") for i, p in enumerate(listed)]
    if len(g) < wire.MIN_GOALS:
        raise errors.TooFewGoals(
            f"{len(g)} goal(s) given: a task needs at least {wire.MIN_GOALS} candidate goals"
        )
    if len(g) > wire.MAX_GOALS:
        raise errors.TooManyGoals(f"{len(g)} goals given: a task takes at most {wire.MAX_GOALS}")
    for j in range(1, len(g)):
        for i in range(j):
            if math.hypot(g[i][0] - g[j][0], g[i][1] - g[j][1]) < wire.SAME_GOAL_DISTANCE:
                raise errors.DuplicateGoals(i, j, tuple(g[j]))
    return g


def _check_agent(agent: str) -> bytes:
    ok = (
        isinstance(agent, str)
        and 1 <= len(agent) <= wire.MAX_AGENT_NAME
        and all(c.isascii() and (c.isalnum() or c in "-_.") for c in agent)
    )
    if not ok:
        raise errors.BadAgentName(
            f"agent {agent!r}: must be 1 to {wire.MAX_AGENT_NAME} ASCII letters, digits, '-', '_' or '.'"
        )
    return agent.encode("ascii")


def domain_hash(map: str) -> int:
    """The domain hash the recognizer expects for a task on ``map`` (see ``wire.DOMAIN_HASHES``).

    Raises :class:`~gdgr_client.errors.UnknownMap` for a map no shipped policy was trained on."""
    try:
        return wire.DOMAIN_HASHES[map]
    except KeyError:
        known = ", ".join(sorted(wire.DOMAIN_HASHES))
        raise errors.UnknownMap(
            f"map {map!r}: no policy of a gdgr deployment is trained on it (known: {known})"
        ) from None


# ---------------------------------------------------------------------------------------------
# client and task


class Client:
    """A connection to the deployment of one instance prefix (see :func:`connect`).

    Holds one iceoryx2 node and the client port of ``gdgr/<prefix>/recognize``. Use it as a
    context manager, or call :meth:`close`: unfinished tasks are then ended as aborted."""

    def __init__(self, prefix: str, timeout: float = DEFAULT_TIMEOUT) -> None:
        _check_prefix(prefix)
        self.prefix = prefix
        self.timeout = float(timeout)
        # unfinished tasks, held until they end (close() and exit abort them)
        self._tasks: "set[Task]" = set()
        self._lock = threading.Lock()
        iox.set_log_level_from_env_or(iox.LogLevel.Error)
        self._node = (
            iox.NodeBuilder.new()
            .name(iox.NodeName.new(f"gdgr-py-{os.getpid()}-{secrets.token_hex(3)}"))
            # Python keeps its own SIGINT/SIGTERM handling (KeyboardInterrupt ends tasks as aborted)
            .signal_handling_mode(iox.SignalHandlingMode.Disabled)
            .create(iox.ServiceType.Ipc)
        )
        # a killed client leaves its node behind, holding a client slot of `recognize` (8) and
        # node slots of the services it had open: free the dead ones' before taking ours
        try:
            self._node.try_cleanup_dead_nodes()
        except Exception:
            pass
        name = _service_name(prefix, "recognize")
        q = RECOGNIZE_QOS
        try:
            service = (
                self._node.service_builder(name)
                .request_response(RecognitionTask, TaskAck)
                .max_servers(q.max_servers)
                .max_clients(q.max_clients)
                .max_nodes(q.max_nodes)
                .max_active_requests_per_client(q.max_active_requests_per_client)
                .max_response_buffer_size(q.response_buffer)
                .enable_safe_overflow_for_requests(q.safe_overflow)
                .enable_safe_overflow_for_responses(q.safe_overflow)
                .open()
            )
        except iox.RequestResponseOpenError as e:
            raise errors.NotRunningError(prefix, None, f"open gdgr/{prefix}/recognize: {e!r}") from e
        self._recognize = service
        self._client = (
            service.client_builder()
            .backpressure_strategy(iox.BackpressureStrategy.DiscardData)
            .max_active_requests(q.max_active_requests_per_client)
            .create()
        )
        n = q.max_clients + q.max_servers
        events = _event_service(self._node, name, n, n, q.max_nodes)
        self._notifier = events.notifier_builder().create()
        self._listener = events.listener_builder().create()
        self._closed = False
        _live_clients.add(self)

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    def close(self) -> None:
        """Ends every unfinished task of this client as aborted and releases the ports."""
        if self._closed:
            return
        for t in list(self._tasks):
            t.abort()
        self._closed = True
        for port in ("_listener", "_notifier", "_client"):
            p = getattr(self, port, None)
            if p is not None:
                p.delete()

    def recognizer_servers(self) -> int:
        """How many recognizer workers serve ``recognize`` now (0: none is running)."""
        return int(self._recognize.dynamic_config.number_of_servers)

    def start_task(
        self,
        goals: Iterable[Point],
        map: str = "four_rooms",
        *,
        agent: str = wire.DEFAULT_AGENT,
        states_only: bool = False,
        true_goal: Optional[int] = None,
        task_id: Optional[int] = None,
        timeout: Optional[float] = None,
    ) -> "Task":
        """Starts a recognition task with candidate ``goals`` (world metres ``[x, y]``) on ``map``.

        ``agent`` names the observed agent (the recognizer scores with what it learned of that
        agent, and learns from this trace); ``states_only`` ignores observed actions;
        ``true_goal`` (evaluation only) is carried into the task's outcome; ``task_id`` (default:
        a fresh random id) names the task's services ``feed/<id>`` and ``posterior/<id>``.

        Waits at most ``timeout`` seconds (default: the client's) for the recognizer's answer.
        Raises a :class:`~gdgr_client.errors.TaskRefused` subclass naming the goal, map or id at
        fault, or :class:`~gdgr_client.errors.NotRunningError` when no recognizer answers."""
        if self._closed:
            raise errors.GdgrError("start_task: the client is closed")
        g = check_goals(goals)
        hash_ = domain_hash(map)
        name = _check_agent(agent)
        if true_goal is not None and not (isinstance(true_goal, int) and 0 <= true_goal < len(g)):
            raise errors.TaskRefused(f"true_goal = {true_goal!r}: not a goal index 0..{len(g) - 1}")
        wait = self.timeout if timeout is None else float(timeout)
        if not (math.isfinite(wait) and wait > 0):
            raise ValueError(f"timeout = {timeout!r}: must be a positive number of seconds")
        explicit = task_id is not None
        for _ in range(1 if explicit else 4):
            tid = int(task_id) if explicit else secrets.randbits(62) + 1
            if not 0 <= tid < 2**64:
                raise ValueError(f"task_id = {task_id!r}: must be in 0..2**64")
            t = RecognitionTask()
            t.task_id = tid
            t.domain_hash = hash_
            t.n_goals = len(g)
            t.true_goal = -1 if true_goal is None else true_goal
            t.flags = RecognitionTask.STATES_ONLY if states_only else 0
            for i, (x, y) in enumerate(g):
                t.goals[i][0] = x
                t.goals[i][1] = y
                t.policy_ids[i] = 0
            ctypes.memmove(t.agent, name, len(name))
            ack = self._request(t, wait)
            if ack.status == wire.STATUS_ACCEPTED:
                task = Task(self, tid, g, states_only)
                self._tasks.add(task)
                return task
            if ack.status == wire.STATUS_DUPLICATE:
                if explicit:
                    raise errors.DuplicateTask(
                        "the recognizer already runs or ran this task id; choose another task_id", tid
                    )
                continue
            raise _refusal(ack, tid, g, map)
        raise errors.DuplicateTask("four fresh random task ids were all taken; this should not happen")

    def _request(self, t: RecognitionTask, timeout: float) -> TaskAck:
        with self._lock:
            if self.recognizer_servers() == 0:
                raise errors.NotRunningError(self.prefix, timeout, "no recognizer serves the service")
            pending = self._client.send_copy(t)
            self._notifier.notify_with_custom_event_id(iox.EventId.new(wire.EVENT_REQUEST_SENT))
            deadline = time.monotonic() + timeout
            while True:
                connected = pending.is_connected
                response = pending.receive()
                if response is not None:
                    ack = TaskAck.from_buffer_copy(
                        ctypes.string_at(response.payload_ptr, ctypes.sizeof(TaskAck))
                    )
                    response.delete()
                    pending.delete()
                    return ack
                if not connected:
                    pending.delete()
                    # every server let go of the request without answering: it failed their
                    # validation (the checks above mirror it), or no worker serves this task id
                    raise errors.TaskRefused(
                        "the recognizer dropped the request without an answer (it failed the "
                        "recognizer's validation; its log says why)",
                        t.task_id,
                    )
                left = deadline - time.monotonic()
                if left <= 0:
                    pending.delete()
                    raise errors.NotRunningError(self.prefix, timeout, "no answer in time")
                _wait(self._listener, min(left, 0.05))


def _refusal(ack: TaskAck, tid: int, goals: List[Tuple[float, ...]], map: str) -> errors.TaskRefused:
    r = ack.reason
    if r == wire.REASON_DOMAIN:
        return errors.WrongDomain(
            f"the recognizer's policies were trained for another domain than map {map!r} "
            "with the default dynamics (run a deployment whose policy is trained on this map)",
            tid,
        )
    if r == wire.REASON_GOAL_NOT_FREE:
        return errors.GoalInWall(
            f"a goal is not in a free cell of map {map!r} (in a wall or outside the map): "
            f"goals {goals}; the recognizer's log names the goal",
            tid,
        )
    if r == wire.REASON_POLICY:
        return errors.UnknownPolicy("a policy id of the task is not exported in the store", tid)
    if r == wire.REASON_GOALS:
        return errors.TaskRefused(f"the recognizer refused the goals {goals} (its log says why)", tid)
    return errors.TaskRefused(f"the recognizer rejected the task (status {ack.status}, reason {r})", tid)


class Task:
    """One running recognition task: stream observations with :meth:`observe`, end the trace
    with :meth:`end`, read the belief with :meth:`posterior` / :meth:`wait_posterior`.

    As a context manager, leaving the block by an exception ends the task as aborted (the
    recognizer discards its trace), and leaving it normally ends the trace if :meth:`end` was not
    called. A process that dies without either leaves the task to the recognizer's idle timeout
    (30 s by default), after which it ends with what it had."""

    def __init__(self, client: Client, task_id: int, goals: List[Tuple[float, ...]], states_only: bool):
        self.client = client
        self.task_id = task_id
        self.goals: Tuple[Tuple[float, float], ...] = tuple((g[0], g[1]) for g in goals)
        self.states_only = states_only
        self.ended = False
        self.aborted = False
        self._last_step: Optional[int] = None
        # the last observation sent (step, state, action, has_action): an end marker repeats it
        self._last_obs: Optional[tuple] = None
        self._seq = 0
        self._latest: Optional[Posterior] = None
        self._final: Optional[Posterior] = None
        self._fresh = False
        node, prefix = client._node, client.prefix
        feed = _service_name(prefix, f"feed/{task_id}")
        q = FEED_QOS
        self._feed = _pubsub_service(node, feed, FeedObservation, q)
        # Discard, then retry here for at most `send_timeout`: the Python binding has no bounded
        # retry (the Rust side's backpressure handler), and RetryUntilDelivered would block this
        # thread for good behind a stopped recognizer whose queue is full.
        self._publisher = (
            self._feed.publisher_builder()
            .backpressure_strategy(iox.BackpressureStrategy.DiscardData)
            .create()
        )
        self._feed_config = self._feed.dynamic_config
        #: How long :meth:`observe` retries an observation no receiver had room for before it
        #: raises :class:`~gdgr_client.errors.FeedError` (``gdgr_msg::qos::RELIABLE_TIMEOUT``).
        self.send_timeout = FEED_SEND_TIMEOUT
        #: Observations that reached no receiver because none was subscribed, or only some of
        #: them (the recognizer counts its own losses by ``seq``).
        self.undelivered = 0
        # iceoryx2's Python `send_copy` wraps the native loan, copy and send in several layers of
        # checks (about 7 us of a 12 us round trip on the 2-core VM): with the native loan the
        # observation is packed straight into the loaned sample. The layout checks `send_copy`
        # makes per call hold by construction (`_FEED` is asserted against `FeedObservation`,
        # the service was opened with that type). Falls back to `send_copy` on an iceoryx2
        # without the native method.
        self._loan = getattr(self._publisher, "__loan_uninit", None)
        self._feed_notifier = (
            _event_service(node, feed, q.max_publishers, q.max_subscribers, q.max_nodes)
            .notifier_builder()
            .create()
        )
        self._sent_event = iox.EventId.new(wire.EVENT_SAMPLE_SENT)
        post = _service_name(prefix, f"posterior/{task_id}")
        p = POSTERIOR_QOS
        self._post = _pubsub_service(node, post, WirePosterior, p)
        self._subscriber = self._post.subscriber_builder().buffer_size(p.buffer).create()
        self._post_listener = (
            _event_service(node, post, p.max_publishers, p.max_subscribers, p.max_nodes)
            .listener_builder()
            .create()
        )

    # -- context manager ------------------------------------------------------------------------

    def __enter__(self) -> "Task":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self.ended:
            return
        if exc_type is None:
            self.end()
        else:
            self.abort()

    def __repr__(self) -> str:
        state = "aborted" if self.aborted else "ended" if self.ended else "running"
        return f"Task(id={self.task_id}, goals={len(self.goals)}, {state})"

    # -- feed -----------------------------------------------------------------------------------

    def observe(
        self,
        state: Point,
        action: Optional[Point] = None,
        step: Optional[int] = None,
        *,
        last: bool = False,
    ) -> None:
        """Publishes one observed step: ``state`` ``[x, y, vx, vy]`` (metres, metres/second),
        optionally the ``action`` ``[ax, ay]`` in [-1, 1] taken there, at ``step`` (default: the
        previous step + 1, from 0; steps must increase, gaps are allowed). ``last=True`` makes it
        the last observation of the trace (same as :meth:`end` with this observation).

        Raises :class:`~gdgr_client.errors.BadDimensions`,
        :class:`~gdgr_client.errors.NotFinite` or :class:`~gdgr_client.errors.BadObservation`
        for an observation the recognizer would skip, and
        :class:`~gdgr_client.errors.UnknownTask` once the task has ended."""
        if self.ended:
            raise errors.UnknownTask(f"task {self.task_id}: observe after the trace ended")
        s = _point(state, wire.OBS_DIM, "state", self.task_id)
        a = None if action is None else _point(action, wire.ACT_DIM, "action", self.task_id)
        if a is not None and not (-1.0 <= min(a) and max(a) <= 1.0):
            i, v = next((i, v) for i, v in enumerate(a) if not -1.0 <= v <= 1.0)
            raise errors.BadObservation(f"task {self.task_id}: action[{i}] = {v} is outside [-1, 1]")
        if step is None:
            st = 0 if self._last_step is None else self._last_step + 1
        else:
            st = int(step)
            if st < 0 or (self._last_step is not None and st <= self._last_step):
                raise errors.BadObservation(
                    f"task {self.task_id}: step {st} does not come after step {self._last_step}: "
                    "step indices must increase"
                )
        if a is None or self.states_only:
            obs = (st, s, _NO_ACTION, 0)
        else:
            obs = (st, s, a, 1)
        first = self._seq == 0
        self._send(obs, FeedObservation.END_OF_TRACE if last else 0)
        self._last_step = st
        self._last_obs = obs
        if last:
            self._ended()
        if first and not last:
            # the recognizer attaches to this publisher at its first receive: wait for its first
            # answer before the rest come, so a burst cannot overflow a not yet attached queue
            # (the posterior stays unread: the user's wait_posterior still returns it)
            deadline = time.monotonic() + HANDSHAKE
            while not self._drain() and time.monotonic() < deadline:
                _wait(self._post_listener, deadline - time.monotonic())

    def _send(self, obs: tuple, flags: int) -> None:
        """Publishes ``obs`` = (step, state, action, has_action) with ``flags`` and wakes the
        recognizer."""
        self._seq += 1
        step, st, a, has = obs
        fields = (self.task_id, step, *st, *a, has, flags, self._seq & 0xFFFFFFFF or 1)
        deadline = None
        try:
            while True:
                if self._loan is not None:
                    sample = self._loan()
                    _FEED.pack_into(_FEED_BYTES.from_address(sample.payload_ptr), 0, *fields)
                    reached = getattr(sample, "__assume_init")().send()
                else:
                    reached = self._publisher.send_copy(FeedObservation.from_buffer_copy(_FEED.pack(*fields)))
                self._feed_notifier.notify_with_custom_event_id(self._sent_event)
                subscribed = self._feed_config.number_of_subscribers
                if reached >= subscribed:
                    return
                if reached > 0 or subscribed == 0:
                    # nobody subscribed (yet, or any more), or some got it: a resend would reach
                    # those twice
                    self.undelivered += 1
                    return
                # every receiver's queue is full: wait for the recognizer to take some
                now = time.monotonic()
                if deadline is None:
                    deadline = now + self.send_timeout
                elif now >= deadline:
                    break
                time.sleep(FEED_RETRY_PAUSE)
        except Exception as e:  # iceoryx2 raises its own exception types
            raise errors.FeedError(f"task {self.task_id}: sending on feed/{self.task_id} failed: {e!r}") from e
        self._seq -= 1  # not sent: the next observation takes its number
        raise errors.FeedError(
            f"task {self.task_id}: feed/{self.task_id}: no receiver took an observation for "
            f"{self.send_timeout:g} s, its queue of {FEED_QOS.buffer} is full (is the recognizer "
            "stopped or hung? gdgr status)"
        )

    def end(
        self, state: Optional[Point] = None, action: Optional[Point] = None, step: Optional[int] = None
    ) -> None:
        """Ends the trace. With ``state``, that observation is the last one (as
        ``observe(..., last=True)``); without, the trace ends after the last observation sent
        (an end marker repeating its step, which the recognizer does not count again). The
        recognizer then publishes the final posterior (:meth:`wait_final`) and reports the
        task's outcome."""
        if self.ended:
            return
        if state is not None:
            self.observe(state, action, step, last=True)
            return
        self._marker(FeedObservation.END_OF_TRACE)
        self._ended()

    def abort(self) -> None:
        """Ends the task as aborted: the recognizer stops it and discards its trace (it learns
        nothing from it). Does nothing once the task has ended."""
        if self.ended:
            return
        try:
            self._marker(FeedObservation.END_OF_TRACE | FeedObservation.ABORTED)
        finally:
            self.aborted = True
            self._ended()

    def _ended(self) -> None:
        self.ended = True
        self.client._tasks.discard(self)

    def _marker(self, flags: int) -> None:
        self._send(self._last_obs or (0, _NO_STATE, _NO_ACTION, 0), flags)

    # -- posterior ------------------------------------------------------------------------------

    def _drain(self) -> bool:
        got = False
        while True:
            sample = self._subscriber.receive()
            if sample is None:
                return got
            # decoded in place with one unpack, released once the fields are copied out
            try:
                p = Posterior.from_bytes(_POSTERIOR_BYTES.from_address(sample.payload_ptr))
            except ValueError:
                p = None
            finally:
                sample.delete()
            if p is None or p.task_id != self.task_id:
                continue
            self._latest = p
            self._fresh = True
            got = True
            if p.final:
                self._final = p

    def posterior(self) -> Optional[Posterior]:
        """The newest posterior the recognizer published, without waiting; ``None`` before the
        first one."""
        self._drain()
        self._fresh = False
        return self._latest

    def wait_posterior(self, timeout: float = DEFAULT_TIMEOUT, spin: float = ANSWER_SPIN) -> Posterior:
        """Blocks until a posterior newer than the last one returned arrives (at most ``timeout``
        seconds) and returns the newest. Raises :class:`~gdgr_client.errors.PosteriorTimeout`.

        As the Rust client's ``Receiver::recv_answer``: it first polls for ``spin`` seconds (the
        posterior of an observation just sent usually comes sooner, and sleeping costs a thread
        wake-up), yielding the core after :data:`PURE_SPIN`, then sleeps on the posterior's
        event. ``spin=0`` sleeps at once."""
        start = time.monotonic()
        deadline = start + float(timeout)
        spin = min(max(float(spin), 0.0), float(timeout))
        while True:
            self._drain()
            if self._fresh and self._latest is not None:
                self._fresh = False
                return self._latest
            now = time.monotonic()
            waited = now - start
            if waited < spin:
                if waited >= PURE_SPIN:
                    os.sched_yield()
                continue
            left = deadline - now
            if left <= 0:
                raise errors.PosteriorTimeout(
                    f"task {self.task_id}: no new posterior on posterior/{self.task_id} within {timeout:g} s "
                    "(is the recognizer running? gdgr status)"
                )
            _wait(self._post_listener, left)

    def wait_final(self, timeout: float = DEFAULT_TIMEOUT) -> Posterior:
        """Blocks until the final posterior (after :meth:`end`) arrives and returns it: the
        recognised goal is its ``argmax``. Raises :class:`~gdgr_client.errors.PosteriorTimeout`."""
        deadline = time.monotonic() + float(timeout)
        while self._final is None:
            self._drain()
            if self._final is not None:
                break
            left = deadline - time.monotonic()
            if left <= 0:
                hint = "" if self.ended else " (the trace has not ended: call end() first)"
                raise errors.PosteriorTimeout(
                    f"task {self.task_id}: no final posterior within {timeout:g} s{hint}"
                )
            _wait(self._post_listener, left)
        self._fresh = False
        return self._final


_live_clients: "weakref.WeakSet[Client]" = weakref.WeakSet()


@atexit.register
def _abort_at_exit() -> None:
    # an unhandled exception outside any `with` still ends the tasks as aborted
    for c in list(_live_clients):
        try:
            c.close()
        except Exception:
            pass


def connect(prefix: Optional[str] = None, timeout: float = DEFAULT_TIMEOUT) -> Client:
    """Connects to the running deployment of instance ``prefix`` (``deploy/gdgr-up -p PREFIX``;
    default: the ``GDGR_PREFIX`` environment variable, else ``main``, the prefix of
    ``config/default.toml``, as for the ``gdgr`` commands).

    ``timeout`` is how long requests wait for the recognizer. Raises
    :class:`~gdgr_client.errors.NotRunningError` when no deployment serves ``recognize`` under
    this prefix, and ``ValueError`` for a malformed prefix."""
    if prefix is None:
        prefix = os.environ.get("GDGR_PREFIX") or DEFAULT_PREFIX
    return Client(prefix, timeout)
