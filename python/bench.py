#!/usr/bin/env python3
"""The Python client's round trip beside the Rust client's, against the same recognizer.

Round trip: one observation published on ``feed/<task>`` to its posterior received from
``posterior/<task>``, one observation in flight at a time, for a task of ``--goals`` (10) goals.
Each run measures the Python client (this process, ``gdgr_client``) and then the Rust client
(``gdgr bench recognize --prefix P --goal-cells C --feed F``, the same measurement in Rust on
the same task and the very same observations: its "end to end" line) against the recognizer of
one deployment; ``--runs`` (3) runs alternate the two and the table
quotes the median of the runs' p50 and p99, and the ratio Python / Rust (the issue's target:
Python p99 within 2x of Rust's).

The observations: expert traces (``gdgr sim demo --noise 0.1 --trace``, the expert controller of
``gdgr bench recognize``'s feed) from random free cells to the task's goals, concatenated with a
gap between traces, as the Rust bench builds its feed. Both clients wait as they do by default:
they poll for the posterior for 300 us (Python ``gdgr_client.ANSWER_SPIN``, Rust
``gdgr_msg::qos::ANSWER_SPIN``), then sleep on its event. Tasks end as aborted, so the
deployment learns nothing from them.

    python python/bench.py                  # starts a private deployment, stops it at the end
    python python/bench.py --prefix main    # against a running deployment

Run it with the machine as idle as you can (and everything else niced): on two busy cores the
recognizer's default adaptive waiting (it polls the feeds for 2 ms after each observation)
competes with the client for a core, which costs the Python client (more CPU per round trip)
much more than the Rust one; a deployment whose recognizer runs with ``--spin-micros 0`` shows
the clients' own cost. Writes
``--csv`` (default out/python_bench.csv): one row per run and client, then the
medians. Exit code 0 when measured (whether or not the target is met), 1 on a failure, 2 on a bad
argument.
"""

from __future__ import annotations

import argparse
import csv
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))  # run from a checkout without install

import gdgr_client  # noqa: E402
from gdgr_client.maps import free_cells  # noqa: E402

#: Observations not timed at the start of each measurement (as the Rust bench's WARMUP).
WARMUP = 50
#: The issue's target: Python p99 at most this many times Rust's.
TARGET_RATIO = 2.0


def quantile(sorted_values: list[float], q: float) -> float:
    """Nearest rank, as ``gdgr_core::stats::quantile_sorted`` (so both columns agree)."""
    i = int(round((len(sorted_values) - 1) * q))
    return sorted_values[i]


def summary(values: list[float]) -> dict[str, float]:
    v = sorted(values)
    return {"n": len(v), "p50": quantile(v, 0.5), "p99": quantile(v, 0.99), "max": v[-1]}


def gdgr_binary(given: str | None) -> Path:
    for p in ([Path(given)] if given else []) + [
        Path(os.environ.get("GDGR_BIN_DIR", REPO / "target" / "release")) / "gdgr"
    ]:
        if p.is_file():
            return p
    raise SystemExit(
        f"bench.py: no gdgr binary at {given or REPO / 'target/release/gdgr'}: build it "
        "(cargo build --release) or give --gdgr / GDGR_BIN_DIR"
    )


def expert_feed(gdgr: Path, goals_cells: list[tuple[int, int]], n: int, seed: int, tmp: Path):
    """``n`` observations ``(step, state, action)`` of expert traces toward the goals."""
    import random

    rng = random.Random(seed)
    free = free_cells()
    out: list[tuple[int, list[float], list[float] | None]] = []
    step = 0
    k = 0
    while len(out) < n:
        start = rng.choice(free)
        goal = rng.choice(goals_cells)
        if start == goal:
            continue
        f = tmp / f"trace-{seed}-{k}.csv"
        k += 1
        subprocess.run(
            [str(gdgr), "sim", "demo", "--start-cell", f"{start[0]}x{start[1]}",
             "--goal-cell", f"{goal[0]}x{goal[1]}", "--noise", "0.1", "--seed", str(rng.randrange(2**32)),
             "--out", str(tmp / "svg"), "--trace", str(f)],
            check=True, stdout=subprocess.DEVNULL,
        )
        with f.open() as fh:
            for row in csv.DictReader(fh):
                if len(out) == n:
                    break
                state = [float(row[c]) for c in ("x", "y", "vx", "vy")]
                act = [float(row["ax"]), float(row["ay"])] if row.get("ax") not in (None, "") else None
                out.append((step, state, act))
                step += 1
        step += 1  # a gap between traces
    return out


def python_run(prefix: str, goals_cells: list[tuple[int, int]], feed) -> list[float]:
    """Microseconds from each publish to its posterior, after the warm-up."""
    goals = [(x + 0.5 - 5.5, 5.5 - y - 0.5) for x, y in goals_cells]
    lat: list[float] = []
    with gdgr_client.connect(prefix) as client:
        task = client.start_task(goals, "four_rooms", agent="gdgr-bench")
        try:
            for step, state, action in feed:
                t = time.perf_counter_ns()
                task.observe(state, action, step)
                while True:
                    p = task.wait_posterior(5.0)
                    if p.step >= step:
                        break
                lat.append((time.perf_counter_ns() - t) / 1e3)
        finally:
            task.abort()
    return lat[WARMUP:]


END_TO_END = re.compile(
    r"end to end \(feed -> posterior\)\s+n\s+(\d+)\s+p50\s+([\d.]+) us\s+p99\s+([\d.]+) us\s+max\s+([\d.]+) us"
)


def write_feed(feed, path: Path) -> None:
    """The observations as ``gdgr recognize --observations`` reads them (for the Rust client)."""
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "x", "y", "vx", "vy", "ax", "ay"])
        for step, state, action in feed:
            w.writerow([step, *(repr(v) for v in state), *([repr(v) for v in action] if action else ["", ""])])


def rust_run(gdgr: Path, prefix: str, cells: list[tuple[int, int]], feed_csv: Path) -> dict[str, float]:
    """The Rust client on the same task (goals) and the same observations."""
    cmd = [str(gdgr), "bench", "recognize", "--prefix", prefix,
           "--goal-cells", ",".join(f"{x}x{y}" for x, y in cells), "--feed", str(feed_csv)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed (exit {r.returncode}):\n{r.stdout}{r.stderr}")
    m = END_TO_END.search(r.stdout)
    if not m:
        raise RuntimeError(f"{' '.join(cmd)}: no 'end to end' line in its output:\n{r.stdout}")
    return {"n": int(m[1]), "p50": float(m[2]), "p99": float(m[3]), "max": float(m[4])}


def start_deployment(prefix: str, state: Path, bin_dir: Path) -> None:
    cmd = [str(REPO / "deploy" / "gdgr-up"), "--detach", "-p", prefix, "-s", str(state), "-b", str(bin_dir)]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while True:
        try:
            gdgr_client.connect(prefix).close()
            return
        except gdgr_client.NotRunningError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


def stop_deployment(prefix: str, bin_dir: Path) -> None:
    subprocess.run([str(REPO / "deploy" / "gdgr-up"), "--stop", "-p", prefix], check=False,
                   stdout=subprocess.DEVNULL)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--prefix", help="a running deployment's prefix (default: start a private one)")
    ap.add_argument("--goals", type=int, default=10, help="candidate goals of the task (default 10)")
    ap.add_argument("--observations", type=int, default=3000, help="timed observations per run (default 3000)")
    ap.add_argument("--runs", type=int, default=3, help="runs of each client (default 3)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the goals and traces (default 1)")
    ap.add_argument("--gdgr", help="the gdgr binary (default: $GDGR_BIN_DIR/gdgr, else target/release/gdgr)")
    ap.add_argument("--csv", default=str(REPO / "out" / "python_bench.csv"),
                    help="CSV written (default out/python_bench.csv)")
    a = ap.parse_args(argv)
    if not 2 <= a.goals <= 32:
        ap.error(f"--goals {a.goals}: must be 2 to 32")
    if a.observations < 10 or a.runs < 1:
        ap.error("--observations must be at least 10 and --runs at least 1")
    gdgr = gdgr_binary(a.gdgr)

    own = a.prefix is None
    prefix = a.prefix or f"pybench-{os.getpid()}"
    tmp = Path(tempfile.mkdtemp(prefix="gdgr-pybench-"))
    rows: list[dict] = []
    try:
        if own:
            print(f"starting a deployment on prefix {prefix} (state {tmp / 'state'})", flush=True)
            start_deployment(prefix, tmp / "state", gdgr.parent)
        import random

        free = free_cells()
        for run in range(1, a.runs + 1):
            rng = random.Random(a.seed * 1000 + run)
            cells = rng.sample(free, a.goals)
            feed = expert_feed(gdgr, cells, a.observations + WARMUP, a.seed * 1000 + run, tmp)
            py = summary(python_run(prefix, cells, feed))
            rows.append({"run": run, "client": "python", **py})
            print(f"run {run}: python  n {py['n']}  p50 {py['p50']:8.1f} us  p99 {py['p99']:8.1f} us  max {py['max']:8.1f} us", flush=True)
            feed_csv = tmp / f"feed-{run}.csv"
            write_feed(feed, feed_csv)
            rs = rust_run(gdgr, prefix, cells, feed_csv)
            rows.append({"run": run, "client": "rust", **rs})
            print(f"run {run}: rust    n {rs['n']}  p50 {rs['p50']:8.1f} us  p99 {rs['p99']:8.1f} us  max {rs['max']:8.1f} us", flush=True)
    except (gdgr_client.GdgrError, RuntimeError, subprocess.CalledProcessError) as e:
        print(f"bench.py: {e}", file=sys.stderr)
        return 1
    finally:
        if own:
            stop_deployment(prefix, gdgr.parent)
        shutil.rmtree(tmp, ignore_errors=True)

    med = {
        c: {k: statistics.median(r[k] for r in rows if r["client"] == c) for k in ("p50", "p99", "max")}
        for c in ("python", "rust")
    }
    ratio = {k: med["python"][k] / med["rust"][k] for k in ("p50", "p99")}
    print()
    print(f"round trip (observation published -> posterior received), {a.goals} goals, one in flight,"
          f" {a.observations} timed observations per run, median of {a.runs} runs, prefix {prefix}")
    print("| client | p50 (us) | p99 (us) | runs' p99 (us) |")
    print("|---|---:|---:|---|")
    for c, name in (("python", "Python (gdgr_client)"), ("rust", "Rust (gdgr bench recognize --prefix)")):
        runs = ", ".join(f"{r['p99']:.0f}" for r in rows if r["client"] == c)
        print(f"| {name} | {med[c]['p50']:.1f} | {med[c]['p99']:.1f} | {runs} |")
    print(f"| Python / Rust | {ratio['p50']:.2f}x | {ratio['p99']:.2f}x | |")
    print(f"target: Python p99 within {TARGET_RATIO:g}x of Rust's: "
          + ("met" if ratio["p99"] <= TARGET_RATIO else "NOT met"))

    out = Path(a.csv)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["run", "client", "n", "p50", "p99", "max"])
        w.writeheader()
        w.writerows(rows)
        for c in ("python", "rust"):
            w.writerow({"run": "median", "client": c, "n": "", **{k: f"{v:.1f}" for k, v in med[c].items()}})
        w.writerow({"run": "ratio", "client": "python/rust", "n": "", "p50": f"{ratio['p50']:.3f}",
                    "p99": f"{ratio['p99']:.3f}", "max": ""})
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
