"""Against a live deployment: a whole task from Python, the same posterior as offline, refusals,
and a client killed mid-task."""

from __future__ import annotations

import math
import os
import secrets
import signal
import subprocess
import textwrap
import time
from pathlib import Path

import pytest

import gdgr_client
from gdgr_client import errors

from conftest import GDGR, GOALS, PYTHON, TRUE_GOAL, offline_posterior, read_trace, state_action

#: Live and offline run the same f64 computation; the wire carries the probabilities as f32
#: (relative rounding 2^-24 = 6e-8) while `gdgr recognize --json` prints the f64 values in full,
#: so the two differ by the f32 rounding alone (measured: 2.8e-9 on the 172-step test trace).
#: 1e-6 is 16 times the rounding of a probability near 1; a different computation (another
#: policy, an observer model, a missed end of trace) moves the final posterior by far more
#: (an observer model learned from three traces of an agent moved it by 1.6e-4 on this trace).
TOLERANCE = 1e-6


def unique_agent(tag: str) -> str:
    # an agent no store has demonstrations of: the recognizer scores it without an observer
    # model, as `gdgr recognize` without --state does
    return f"pytest-{tag}-{os.getpid()}-{time.monotonic_ns() % 10**9}"


def stream(task: gdgr_client.Task, rows, wait: bool = True):
    seen = []
    for i, row in enumerate(rows):
        state, action, step = state_action(row)
        last = i + 1 == len(rows)
        task.observe(state, action, step if step >= 0 else None, last=last)
        if wait and not last:
            seen.append(task.wait_posterior(10.0))
    return seen


def test_a_whole_task_from_python(client: gdgr_client.Client, trace_csv: Path) -> None:
    rows = read_trace(trace_csv)
    assert len(rows) > 5
    with client.start_task(GOALS, agent=unique_agent("e2e"), true_goal=TRUE_GOAL) as task:
        assert task.posterior() is None or not task.posterior().final
        seen = stream(task, rows)
        final = task.wait_final(20.0)
    assert task.ended and not task.aborted
    # a posterior per observation, for this task, over the three goals, summing to one
    assert len(seen) == len(rows) - 1
    for p in seen + [final]:
        assert p.task_id == task.task_id
        assert len(p.probabilities) == 3
        assert abs(sum(p.probabilities) - 1.0) < 1e-3
        assert 0.0 <= p.entropy <= math.log(3) + 1e-3
        assert p.argmax == max(range(3), key=lambda i: p.probabilities[i])
    steps = [p.step for p in seen]
    assert steps == sorted(steps)
    assert final.final
    # the expert went to goal 7x3: recognised
    assert final.goal == TRUE_GOAL, final
    assert final.probabilities[TRUE_GOAL] > 0.5, final


def test_live_posterior_equals_offline_recognize(client: gdgr_client.Client, trace_csv: Path) -> None:
    rows = read_trace(trace_csv)
    offline = offline_posterior(trace_csv)
    with client.start_task(GOALS, agent=unique_agent("eq")) as task:
        stream(task, rows, wait=False)
        final = task.wait_final(20.0)
    want = offline["posterior"]
    assert offline["goal_index"] == final.goal
    assert len(want) == len(final.probabilities)
    diff = max(abs(a - b) for a, b in zip(final.probabilities, want))
    assert diff <= TOLERANCE, f"live {final.probabilities} vs offline {want}: {diff:.3g}"


def test_end_marker_gives_the_same_final_posterior(client: gdgr_client.Client, trace_csv: Path) -> None:
    """end() without a state ends the trace after the last observation sent, as if that one had
    carried the end flag (the marker is not counted again)."""
    rows = read_trace(trace_csv)
    offline = offline_posterior(trace_csv)
    with client.start_task(GOALS, agent=unique_agent("marker")) as task:
        for row in rows:
            state, action, step = state_action(row)
            task.observe(state, action, step if step >= 0 else None)
        task.end()
        final = task.wait_final(20.0)
    diff = max(abs(a - b) for a, b in zip(final.probabilities, offline["posterior"]))
    assert diff <= TOLERANCE, (final.probabilities, offline["posterior"])


def test_states_only_equals_offline_without_actions(client: gdgr_client.Client, trace_csv: Path, tmp_path: Path) -> None:
    rows = read_trace(trace_csv)
    # the same trace without its action columns: `gdgr recognize` then scores states only
    lines = trace_csv.read_text().strip().splitlines()
    header = lines[0].split(",")
    keep = [i for i, h in enumerate(header) if h.strip() not in ("ax", "ay")]
    no_actions = tmp_path / "states.csv"
    no_actions.write_text(
        "\n".join(",".join(line.split(",")[i] for i in keep) for line in lines) + "\n"
    )
    offline = offline_posterior(no_actions)
    with client.start_task(GOALS, agent=unique_agent("states"), states_only=True) as task:
        stream(task, rows, wait=False)
        final = task.wait_final(20.0)
    diff = max(abs(a - b) for a, b in zip(final.probabilities, offline["posterior"]))
    assert diff <= TOLERANCE, (final.probabilities, offline["posterior"])


# ---------------------------------------------------------------------------------------------
# refusals


def test_refusals_checked_before_sending(client: gdgr_client.Client) -> None:
    with pytest.raises(errors.TooFewGoals, match="at least 2"):
        client.start_task([(1.0, 1.0)])
    with pytest.raises(errors.TooManyGoals, match="at most 32"):
        client.start_task([(0.1 * i, 0.0) for i in range(33)])
    with pytest.raises(errors.DuplicateGoals, match=r"goals\[2\].*repeats goals\[0\]"):
        client.start_task([GOALS[0], GOALS[1], GOALS[0]])
    with pytest.raises(errors.BadDimensions, match=r"goals\[1\].*expected 2 values, got 3"):
        client.start_task([GOALS[0], (1.0, 2.0, 3.0)])
    with pytest.raises(errors.NotFinite, match=r"goals\[0\]\[1\]"):
        client.start_task([(1.0, float("nan")), GOALS[1]])
    with pytest.raises(errors.UnknownMap, match="nowhere"):
        client.start_task(GOALS, map="nowhere")
    with pytest.raises(errors.BadAgentName):
        client.start_task(GOALS, agent="no spaces")
    # every refusal is a TaskRefused, and the value errors are ValueErrors too
    assert issubclass(errors.DuplicateGoals, errors.TaskRefused)
    assert issubclass(errors.BadDimensions, ValueError)


def test_goal_in_a_wall_is_refused_by_the_recognizer(client: gdgr_client.Client) -> None:
    # (0, 0): the centre cell of four_rooms, a wall; only the recognizer knows the map
    with pytest.raises(errors.GoalInWall, match="not in a free cell") as e:
        client.start_task([GOALS[0], (0.0, 0.0)])
    assert e.value.task_id is not None


def test_duplicate_task_id_is_refused(client: gdgr_client.Client) -> None:
    tid = 10**12 + os.getpid()
    with client.start_task(GOALS, task_id=tid, agent=unique_agent("dup")) as t:
        with pytest.raises(errors.DuplicateTask, match=f"task {tid}"):
            client.start_task(GOALS, task_id=tid)
        t.abort()


def test_observation_refusals(client: gdgr_client.Client) -> None:
    with client.start_task(GOALS, agent=unique_agent("obs")) as task:
        with pytest.raises(errors.BadDimensions, match="state.*expected 4 values, got 3"):
            task.observe([0.0, 0.0, 0.0])
        with pytest.raises(errors.BadDimensions, match="action.*expected 2 values, got 1"):
            task.observe([-1.0, 1.0, 0.0, 0.0], [0.5])
        with pytest.raises(errors.NotFinite, match=r"state\[2\]"):
            task.observe([-1.0, 1.0, float("inf"), 0.0])
        with pytest.raises(errors.NotFinite, match=r"state\[1\] = 1e\+39: beyond the 32-bit floats"):
            task.observe([-1.0, 1e39, 0.0, 0.0])
        with pytest.raises(errors.BadDimensions, match=r"state.*expected 4 numbers \(could not convert"):
            task.observe([-1.0, "north", 0.0, 0.0])
        with pytest.raises(errors.BadObservation, match=r"action\[1\] = -1.5 is outside \[-1, 1\]"):
            task.observe([-1.0, 1.0, 0.0, 0.0], [0.5, -1.5])
        with pytest.raises(errors.BadObservation, match=r"outside \[-1, 1\]"):
            task.observe([-1.0, 1.0, 0.0, 0.0], [2.0, 0.0])
        task.observe([-1.0, 1.0, 0.0, 0.0], step=5)
        with pytest.raises(errors.BadObservation, match="step 5 does not come after step 5"):
            task.observe([-1.0, 1.0, 0.0, 0.0], step=5)
        task.end()
        with pytest.raises(errors.UnknownTask, match="after the trace ended"):
            task.observe([-1.0, 1.0, 0.0, 0.0])
        assert task.wait_final(20.0).final


def test_no_deployment_raises_not_running() -> None:
    with pytest.raises(errors.NotRunningError, match="gdgr/nobody-here-py/recognize"):
        gdgr_client.connect("nobody-here-py")
    with pytest.raises(ValueError, match="character '/'"):
        gdgr_client.connect("a/b")


def test_an_exception_in_the_block_aborts_the_task(client: gdgr_client.Client, trace_csv: Path) -> None:
    rows = read_trace(trace_csv)
    with pytest.raises(ZeroDivisionError):
        with client.start_task(GOALS, agent=unique_agent("abort")) as task:
            state, action, _ = state_action(rows[0])
            task.observe(state, action)
            1 / 0
    assert task.ended and task.aborted
    # the recognizer ended it: its final posterior comes
    assert task.wait_final(20.0).final


# ---------------------------------------------------------------------------------------------
# a client killed mid-task


KILLED = textwrap.dedent(
    """
    import sys, time, gdgr_client
    prefix, goals = sys.argv[1], [(-1.0, 1.0), (2.0, 2.0), (-2.0, -2.0)]
    c = gdgr_client.connect(prefix, timeout=10.0)
    t = c.start_task(goals, agent="pytest-killed")
    for i in range(5):
        t.observe([-3.5 + 0.1 * i, 3.5, 0.5, 0.0], [0.5, 0.0])
    t.wait_posterior(10.0)
    print(t.task_id, flush=True)
    time.sleep(600)
    """
)


def recognizer_status(prefix: str) -> dict:
    import json

    out = subprocess.run(
        [str(GDGR), "status", "--prefix", prefix, "--json"], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_a_killed_client_leaves_the_recognizer_healthy(prefix: str, trace_csv: Path) -> None:
    before = recognizer_status(prefix)
    for _ in range(3):
        p = subprocess.Popen([PYTHON, "-c", KILLED, prefix], stdout=subprocess.PIPE, text=True)
        try:
            line = p.stdout.readline()
            assert line.strip().isdigit(), f"the client did not start its task: {line!r}"
        finally:
            p.send_signal(signal.SIGKILL)
            p.wait(10)
        assert p.returncode == -signal.SIGKILL
    # the next task from a fresh client works end to end
    rows = read_trace(trace_csv)
    with gdgr_client.connect(prefix, timeout=10.0) as c:
        with c.start_task(GOALS, agent=unique_agent("after-kill")) as task:
            stream(task, rows, wait=False)
            final = task.wait_final(20.0)
    assert final.goal == TRUE_GOAL
    after = recognizer_status(prefix)
    r0, r1 = _recognizer(before), _recognizer(after)
    assert (r1["pid"], r1["restarts"], r1["health"]) == (r0["pid"], r0["restarts"], "up"), after


def _recognizer(status: dict) -> dict:
    for child in status["supervisor"]["children"]:
        if child["kind"] == "recognizer":
            return child
    raise AssertionError(f"no recognizer in {status}")


def test_a_recognizer_that_takes_no_more_observations_is_an_error_not_a_hang(client: gdgr_client.Client) -> None:
    # A task's services with a subscriber that never reads stand for a stopped (SIGSTOPped, hung)
    # recognizer: once its queue is full, observe() retries for send_timeout, then raises.
    from gdgr_client import client as C

    task = C.Task(client, secrets.randbits(62) + 1, [(-3.5, 3.5), (3.5, -3.5)], False)
    task.send_timeout = 0.3
    stuck = task._feed.subscriber_builder().buffer_size(C.FEED_QOS.buffer).create()
    t0 = time.monotonic()
    with pytest.raises(errors.FeedError, match=r"no receiver took an observation for 0.3 s"):
        for k in range(C.FEED_QOS.buffer + 1):
            task.observe([-1.0, 1.0, 0.0, 0.0], step=k)
    assert time.monotonic() - t0 < C.HANDSHAKE + 3.0
    assert task._seq == C.FEED_QOS.buffer  # the refused one took no sequence number
    stuck.delete()
    task.abort()
