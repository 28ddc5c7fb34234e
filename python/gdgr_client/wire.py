"""The wire layout of the gdgr services a client uses, as ``ctypes`` structures.

Every structure mirrors a ``#[repr(C)]`` message of the Rust crate ``gdgr-msg`` byte for byte and
carries the same iceoryx2 type name (``type_name()``), so iceoryx2 lets this process open the
services the Rust processes created. ``docs/WIRE.md`` documents each layout; the Rust test
``shared/msg/tests/wire_doc.rs`` checks that document against the Rust types and
``python/tests/test_wire.py`` checks it against these structures, so neither side can drift.
"""

from __future__ import annotations

import ctypes
from typing import Dict

#: Widths of state ``[x, y, vx, vy]``, goal ``[x, y]`` and action ``[ax, ay]``.
OBS_DIM = 4
GOAL_DIM = 2
ACT_DIM = 2
#: Fewest and most candidate goals of one recognition task.
MIN_GOALS = 2
MAX_GOALS = 32
#: Two goals closer than this (metres) are the same goal, and a task listing both is refused.
SAME_GOAL_DISTANCE = 1e-3
#: Longest observed-agent name, in bytes (ASCII letters, digits, ``-``, ``_``, ``.``).
MAX_AGENT_NAME = 64
#: The agent name the recognizer uses when a task names none.
DEFAULT_AGENT = "default"
#: Longest instance prefix (``A-Z a-z 0-9 _ -``).
MAX_PREFIX_LEN = 64

#: The domain (dynamics) hash of each map a shipped policy was trained on, with the default
#: environment settings: ``gdgr_core::dynamics_hash(Maze::load(map), EnvConfig::default())``.
#: The recognizer refuses a task of another domain.  ``docs/WIRE.md`` lists the same values
#: and both test suites check them.
DOMAIN_HASHES: Dict[str, int] = {
    "four_rooms": 0x8F7A2E112A634D24,
}


class FeedObservation(ctypes.Structure):
    """One observed step, on ``gdgr/<prefix>/feed/<task>`` (48 bytes, align 8)."""

    _fields_ = [
        ("task_id", ctypes.c_uint64),
        ("step", ctypes.c_uint64),
        ("state", ctypes.c_float * OBS_DIM),
        ("action", ctypes.c_float * ACT_DIM),
        ("has_action", ctypes.c_uint8),
        ("flags", ctypes.c_uint8),
        ("reserved", ctypes.c_uint8 * 2),
        ("seq", ctypes.c_uint32),
    ]

    #: ``flags`` bit: the last observation of the trace.
    END_OF_TRACE = 1
    #: ``flags`` bit: the producer gave up on the trace (implies end of trace).
    ABORTED = 2

    @staticmethod
    def type_name() -> str:
        return "gdgr.FeedObservation.v2"


class Posterior(ctypes.Structure):
    """The belief over the goals, on ``gdgr/<prefix>/posterior/<task>`` (160 bytes, align 8)."""

    _fields_ = [
        ("task_id", ctypes.c_uint64),
        ("step", ctypes.c_uint64),
        ("n_goals", ctypes.c_uint32),
        ("argmax", ctypes.c_uint32),
        ("entropy", ctypes.c_float),
        ("flags", ctypes.c_uint32),
        ("probabilities", ctypes.c_float * MAX_GOALS),
    ]

    #: ``flags`` bit: the trace ended; this is the task's final belief.
    FINAL = 1

    @staticmethod
    def type_name() -> str:
        return "gdgr.Posterior.v2"


class RecognitionTask(ctypes.Structure):
    """Starts a task on the recognizer, on ``gdgr/<prefix>/recognize`` (624 bytes, align 8)."""

    _fields_ = [
        ("task_id", ctypes.c_uint64),
        ("domain_hash", ctypes.c_uint64),
        ("adaptation_micros", ctypes.c_uint64),
        ("policy_ids", ctypes.c_uint64 * MAX_GOALS),
        ("goals", (ctypes.c_float * GOAL_DIM) * MAX_GOALS),
        ("n_goals", ctypes.c_uint32),
        ("true_goal", ctypes.c_int32),
        ("flags", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32 * 3),
        ("agent", ctypes.c_uint8 * MAX_AGENT_NAME),
    ]

    #: ``flags`` bit: ignore observed actions, score by value progress between states.
    STATES_ONLY = 1

    @staticmethod
    def type_name() -> str:
        return "gdgr.RecognitionTask.v2"


class TaskAck(ctypes.Structure):
    """The recognizer's answer to a :class:`RecognitionTask` (24 bytes, align 8)."""

    _fields_ = [
        ("task_id", ctypes.c_uint64),
        ("n_steps", ctypes.c_uint64),
        ("status", ctypes.c_uint8),
        ("reason", ctypes.c_uint8),
        ("reserved", ctypes.c_uint8 * 6),
    ]

    @staticmethod
    def type_name() -> str:
        return "gdgr.TaskAck.v2"


#: ``TaskAck.status`` codes (``gdgr_msg::RequestStatus``).
STATUS_ACCEPTED = 1
STATUS_DUPLICATE = 2
STATUS_REJECTED = 3

#: ``TaskAck.reason`` codes (``gdgr_msg::TaskRejection``); 0 when not rejected.
REASON_NONE = 0
REASON_DOMAIN = 1
REASON_GOAL_NOT_FREE = 2
REASON_GOALS = 3
REASON_POLICY = 4

#: Event ids on the event service beside each data service (``gdgr_msg::qos::event``).
EVENT_SAMPLE_SENT = 1
EVENT_REQUEST_SENT = 2
EVENT_RESPONSE_SENT = 3
EVENT_MAX_ID = 3

#: Every structure of this module by its iceoryx2 type name.
STRUCTURES = {
    cls.type_name(): cls for cls in (FeedObservation, Posterior, RecognitionTask, TaskAck)
}
