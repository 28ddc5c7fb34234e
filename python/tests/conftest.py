"""Fixtures: a live deployment, the gdgr binaries, an example trace.

The suite runs against a deployment of the prefix in ``GDGR_TEST_PREFIX`` (``.ci/run`` starts one
with ``deploy/gdgr-up --detach -c python/tests/deploy.toml`` and stops it afterwards). Without that
variable the session starts its own the same way, with a unique prefix and state dir, and stops it
at the end. ``GDGR_BIN_DIR`` (default ``target/release``) is where the binaries are.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Iterator, List, Tuple

import pytest

import gdgr_client

REPO = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("GDGR_BIN_DIR") or REPO / "target" / "release")
GDGR = BIN / "gdgr"

#: Goal cells of the example task (gr_envs cells "column x row"), and their world centres
#: ((x - 5, 5 - y) in the 11x11 maps).
GOAL_CELLS = ["4x4", "7x3", "3x7"]
GOALS: List[Tuple[float, float]] = [(c - 5.0, 5.0 - r) for c, r in ((4, 4), (7, 3), (3, 7))]
TRUE_GOAL = 1


def _wait_for_recognizer(prefix: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    last: Exception = RuntimeError("not tried")
    while time.monotonic() < deadline:
        try:
            with gdgr_client.connect(prefix, timeout=2.0) as c:
                if c.recognizer_servers() > 0:
                    return
        except gdgr_client.NotRunningError as e:
            last = e
        time.sleep(0.2)
    raise RuntimeError(f"no recognizer came up under prefix {prefix!r} within {timeout} s: {last}")


@pytest.fixture(scope="session")
def prefix() -> Iterator[str]:
    """The prefix of a running deployment (started here unless GDGR_TEST_PREFIX is set)."""
    given = os.environ.get("GDGR_TEST_PREFIX")
    if given:
        _wait_for_recognizer(given, 60.0)
        yield given
        return
    p = f"pytest-py-{os.getpid()}"
    state = tempfile.mkdtemp(prefix="gdgr-pytest-state-")
    run = tempfile.mkdtemp(prefix="gdgr-pytest-run-")
    env = dict(os.environ, GDGR_RUN_DIR=run, GDGR_BIN_DIR=str(BIN))
    up = REPO / "deploy" / "gdgr-up"
    subprocess.run(
        [str(up), "--detach", "-c", str(REPO / "python/tests/deploy.toml"), "-p", p, "-s", state],
        check=True,
        env=env,
        cwd=REPO,  # the services find the shipped policy under policies/, relative to the repo
    )
    try:
        _wait_for_recognizer(p, 60.0)
        yield p
    finally:
        subprocess.run([str(up), "--stop", "-p", p], env=env, check=False)


@pytest.fixture(scope="session")
def client(prefix: str) -> Iterator[gdgr_client.Client]:
    with gdgr_client.connect(prefix, timeout=10.0) as c:
        yield c


@pytest.fixture(scope="session")
def trace_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An expert trace to goal cell 7x3 (``gdgr sim demo``), in the CSV of ``gdgr recognize``."""
    out = tmp_path_factory.mktemp("trace") / "trace.csv"
    subprocess.run(
        [str(GDGR), "sim", "demo", "--goal-cell", GOAL_CELLS[TRUE_GOAL], "--noise", "0.1",
         "--trace", str(out)],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    return out


def read_trace(path: Path) -> List[dict]:
    """Rows of a trace CSV as dicts of floats (``t`` as int when present)."""
    lines = path.read_text().strip().splitlines()
    header = [h.strip() for h in lines[0].split(",")]
    rows = []
    for line in lines[1:]:
        vals = dict(zip(header, (v.strip() for v in line.split(","))))
        rows.append(vals)
    return rows


def state_action(row: dict) -> Tuple[List[float], List[float], int]:
    state = [float(row[k]) for k in ("x", "y", "vx", "vy")]
    action = [float(row[k]) for k in ("ax", "ay")]
    step = int(float(row["t"])) if row.get("t", "") != "" else -1
    return state, action, step


def offline_posterior(trace: Path, extra: List[str] = ()) -> dict:
    """``gdgr recognize --json`` on the trace with the example goals (no store: no observer)."""
    out = subprocess.run(
        [str(GDGR), "recognize", "--goal-cells", ",".join(GOAL_CELLS), "--observations",
         str(trace), "--json", *extra],
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(out.stdout)


PYTHON = sys.executable
