"""docs/WIRE.md against the ctypes structures and the QoS of gdgr_client (no deployment needed).

The Rust test shared/msg/tests/wire_doc.rs checks the same document against the Rust types, so
the two sides agree through it."""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Dict, List, Tuple

import iceoryx2
import pytest

from gdgr_client import client, wire

DOC = (Path(__file__).resolve().parents[2] / "docs" / "WIRE.md").read_text()


def cells(line: str) -> List[str]:
    return [c.strip().strip("`") for c in line.strip().strip("|").split("|")]


def table_after(anchor: str) -> Tuple[str, List[List[str]]]:
    lines = DOC.splitlines()
    i = next(n for n, l in enumerate(lines) if l.startswith(anchor)) + 1
    prose = []
    while not lines[i].lstrip().startswith("|"):
        prose.append(lines[i])
        i += 1
    rows = []
    while i < len(lines) and lines[i].lstrip().startswith("|"):
        if not lines[i].lstrip().startswith("|---"):
            rows.append(cells(lines[i]))
        i += 1
    return " ".join(prose), rows[1:]


def ctype_name(t) -> str:
    if hasattr(t, "_length_"):
        return f"[{ctype_name(t._type_)}; {t._length_}]"
    return {
        ctypes.c_uint8: "u8",
        ctypes.c_uint32: "u32",
        ctypes.c_uint64: "u64",
        ctypes.c_int32: "i32",
        ctypes.c_float: "f32",
    }[t]


STRUCTS = {
    "RecognitionTask": wire.RecognitionTask,
    "TaskAck": wire.TaskAck,
    "FeedObservation": wire.FeedObservation,
    "Posterior": wire.Posterior,
}


@pytest.mark.parametrize("name", sorted(STRUCTS))
def test_structures_match_the_document(name: str) -> None:
    cls = STRUCTS[name]
    prose, rows = table_after(f"### {name}")
    want = f"Type name `{cls.type_name()}`, size {ctypes.sizeof(cls)}, alignment {ctypes.alignment(cls)}."
    assert want in prose
    # iceoryx2 compares exactly this name, size and alignment when Python opens a Rust service
    assert iceoryx2.get_type_name(cls) == cls.type_name()
    doc = [(r[0], r[1], int(r[2]), int(r[3])) for r in rows]
    real = []
    for f, t in cls._fields_:
        shown = "AgentName" if (name, f) == ("RecognitionTask", "agent") else ctype_name(t)
        real.append((f, shown, getattr(cls, f).offset, getattr(cls, f).size))
    assert doc == real


def test_qos_matches_the_document() -> None:
    _, rows = table_after("## QoS a client must open with")
    doc: Dict[str, List[str]] = {r[0]: r[1:] for r in rows}

    def pubsub(q) -> List[str]:
        return [str(v) for v in (q.max_publishers, q.max_subscribers, q.max_nodes, q.buffer, q.history, q.max_borrowed)] + [
            "yes" if q.safe_overflow else "no"
        ]

    r = client.RECOGNIZE_QOS
    assert doc["recognize"] == [
        str(v) for v in (r.max_servers, r.max_clients, r.max_nodes, r.max_active_requests_per_client, r.response_buffer)
    ] + ["-", "yes" if r.safe_overflow else "no"]
    assert doc["feed/<task>"] == pubsub(client.FEED_QOS)
    assert doc["posterior/<task>"] == pubsub(client.POSTERIOR_QOS)


def test_codes_and_hashes_match_the_document() -> None:
    _, rows = table_after("## Codes")
    codes = {r[0].replace("`", ""): int(r[1]) for r in rows}
    assert codes["TaskAck.status Accepted"] == wire.STATUS_ACCEPTED
    assert codes["TaskAck.status Duplicate"] == wire.STATUS_DUPLICATE
    assert codes["TaskAck.status Rejected"] == wire.STATUS_REJECTED
    assert codes["TaskAck.reason Domain"] == wire.REASON_DOMAIN
    assert codes["TaskAck.reason GoalNotFree"] == wire.REASON_GOAL_NOT_FREE
    assert codes["TaskAck.reason Goals"] == wire.REASON_GOALS
    assert codes["TaskAck.reason Policy"] == wire.REASON_POLICY
    assert codes["FeedObservation.flags END_OF_TRACE"] == wire.FeedObservation.END_OF_TRACE
    assert codes["FeedObservation.flags ABORTED"] == wire.FeedObservation.ABORTED
    assert codes["RecognitionTask.flags STATES_ONLY"] == wire.RecognitionTask.STATES_ONLY
    assert codes["Posterior.flags FINAL"] == wire.Posterior.FINAL
    _, rows = table_after("## Domain hashes")
    assert {r[0]: int(r[1], 16) for r in rows} == wire.DOMAIN_HASHES
    _, rows = table_after("Event ids")
    assert {r[0]: int(r[1]) for r in rows} == {
        "SAMPLE_SENT": wire.EVENT_SAMPLE_SENT,
        "REQUEST_SENT": wire.EVENT_REQUEST_SENT,
        "RESPONSE_SENT": wire.EVENT_RESPONSE_SENT,
    }
    assert f"`event_id_max_value` {wire.EVENT_MAX_ID}" in DOC


def test_a_wrong_layout_would_be_caught() -> None:
    class Shifted(ctypes.Structure):
        _fields_ = [(f, t) for f, t in wire.TaskAck._fields_ if f != "reason"] + [("reason", ctypes.c_uint8)]

    assert Shifted.reason.offset != wire.TaskAck.reason.offset
    _, rows = table_after("### TaskAck")
    assert int(rows[3][2]) == wire.TaskAck.reason.offset != Shifted.reason.offset


def test_posterior_decoding_reads_every_field() -> None:
    # the client decodes samples with one struct unpack: it must agree with the ctypes layout
    p = wire.Posterior()
    p.task_id, p.step, p.n_goals, p.argmax, p.entropy = 2**63 + 5, 77, 3, 2, 0.75
    p.flags = wire.Posterior.FINAL
    for i, v in enumerate((0.125, 0.25, 0.625, 0.5)):  # the fourth is past n_goals
        p.probabilities[i] = v
    got = client.Posterior.from_wire(p)
    assert got == (2**63 + 5, 77, (0.125, 0.25, 0.625), 2, 0.75, True)
    assert (got.goal, got.final, got.step) == (2, True, 77)
    p.flags = 0
    assert not client.Posterior.from_wire(p).final
    p.n_goals = 0
    with pytest.raises(ValueError, match="n_goals: 0"):
        client.Posterior.from_wire(p)


def test_feed_packing_matches_the_structure() -> None:
    # observations are packed with one struct call into the loaned sample: same bytes as ctypes
    o = wire.FeedObservation()
    o.task_id, o.step, o.has_action, o.flags, o.seq = 9, 12, 1, wire.FeedObservation.END_OF_TRACE, 4
    for i, v in enumerate((1.5, -2.5, 0.25, 0.0)):
        o.state[i] = v
    o.action[0], o.action[1] = 0.5, -1.0
    packed = client._FEED.pack(9, 12, 1.5, -2.5, 0.25, 0.0, 0.5, -1.0, 1, wire.FeedObservation.END_OF_TRACE, 4)
    assert packed == bytes(o)
