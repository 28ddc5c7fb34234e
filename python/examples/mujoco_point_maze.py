#!/usr/bin/env python3
"""Live goal recognition of a MuJoCo PointMaze agent by a running gdgr deployment.

The real gymnasium-robotics PointMaze (MuJoCo) on gdgr's four-rooms map; a scripted agent (the
shortest grid path through the doors, followed with pure pursuit) walks from a random start to
one of a few candidate goals. Every step's observation and action stream into the deployment's
feed through :class:`gdgr_client.gym.GdgrRecognition`; the posterior is printed as the ball moves,
and at the end the recognised goal beside the true one.

    deploy/gdgr-up --detach                       # a deployment, prefix "main"
    pip install ./python gymnasium gymnasium-robotics mujoco
    python python/examples/mujoco_point_maze.py   # --prefix main --goals 4 --seed 1

Exit code: 0 when the episode ran (whatever was recognised; with ``--check`` only when the true
goal was), 1 on an error (the message says what), 2 on a bad argument.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

import gdgr_client
from gdgr_client.gym import (
    FOUR_ROOMS_ASCII,
    GdgrRecognition,
    WaypointAgent,
    cell_center,
    free_cells,
    make_point_maze,
    reset_options,
)


def room(cell: tuple[int, int]) -> int | None:
    """Which of the four rooms a cell is in (0 top left, 1 top right, 2 bottom left, 3 bottom
    right), ``None`` for a doorway."""
    x, y = cell
    if x == 5 or y == 5:
        return None
    return (1 if x > 5 else 0) + (2 if y > 5 else 0)


def pick(rng: np.random.Generator, n_goals: int) -> tuple[list[tuple[int, int]], int, tuple[int, int]]:
    """``n_goals`` candidate goal cells spread over the rooms (round robin over the rooms in a
    random order, a random cell in each), the true goal's index, and a start cell in another
    room than the true goal's."""
    cells = [c for c in free_cells(FOUR_ROOMS_ASCII) if room(c) is not None]
    order = [int(r) for r in rng.permutation(4)]
    goals: list[tuple[int, int]] = []
    while len(goals) < n_goals:
        r = order[len(goals) % 4]
        left = [c for c in cells if room(c) == r and c not in goals]
        goals.append(left[int(rng.integers(len(left)))])
    true = int(rng.integers(n_goals))
    starts = [c for c in cells if room(c) != room(goals[true]) and c not in goals]
    return goals, true, starts[int(rng.integers(len(starts)))]


def bar(p: float, width: int = 10) -> str:
    k = int(round(p * width))
    return "#" * k + "." * (width - k)


def run_episode(w: GdgrRecognition, plan, seed: int, every: int) -> bool:
    """One episode of ``plan`` (goal cells, true goal, start cell); prints the posterior as the
    ball moves and returns whether the recognised goal is the true one."""
    cells, true, start = plan
    n_goals = len(cells)
    w.set_goals([cell_center(*c) for c in cells])
    obs, info = w.reset(seed=seed, options=reset_options(start, cells[true]))
    agent = WaypointAgent(obs["desired_goal"], FOUR_ROOMS_ASCII)
    print(
        f"task {info['gdgr_task']}: {n_goals} candidate goals (cells) "
        + " ".join(f"g{i}={c}" for i, c in enumerate(cells))
        + f"; start cell {start}, true goal g{true}"
    )
    t0 = time.perf_counter()
    steps = 0
    while True:
        obs, _, terminated, truncated, info = w.step(agent.act(obs))
        steps += 1
        if steps % every == 0 or terminated or truncated:
            x, y = obs["observation"][:2]
            probs = info["gdgr_probs"]
            print(
                f"  step {steps:4d}  ball ({x:+5.2f}, {y:+5.2f})  "
                + "  ".join(f"g{i} {bar(p)} {p:4.2f}" for i, p in enumerate(probs))
                + f"  -> g{info['gdgr_goal_index']}"
            )
        if terminated or truncated:
            break
    took = time.perf_counter() - t0
    got = info["gdgr_goal_index"]
    how = "reached its goal" if info.get("success") else "ran out of steps"
    verdict = "RIGHT" if got == true else "WRONG"
    print(
        f"  the agent {how} after {steps} steps ({w.streamed} observations streamed, {took:.2f} s);"
        f" gdgr recognised g{got} {cells[got]} with p={info['gdgr_probs'][got]:.2f}; true goal"
        f" g{true} {cells[true]}: {verdict}"
    )
    return got == true


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=(
            "Run a scripted agent in the real gymnasium-robotics PointMaze four-rooms (MuJoCo) and "
            "have a running gdgr deployment recognise its goal live."
        )
    )
    ap.add_argument(
        "--prefix",
        default=os.environ.get("GDGR_PREFIX", "main"),
        help="the deployment's instance prefix (default: $GDGR_PREFIX, else 'main', the prefix of "
        "config/default.toml that deploy/gdgr-up starts)",
    )
    ap.add_argument("--goals", type=int, default=4, help="candidate goals, 2 to 16 (default 4)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the goals, start and noise (default 1)")
    ap.add_argument("--episodes", type=int, default=1, help="episodes to run (default 1)")
    ap.add_argument("--every", type=int, default=25, help="print the posterior every N steps (default 25)")
    ap.add_argument(
        "--agent",
        default="mujoco-waypoint",
        help="the observed agent's name: the deployment learns this agent from its traces "
        "(default mujoco-waypoint)",
    )
    ap.add_argument(
        "--check", action="store_true", help="exit 1 unless every episode's true goal was recognised"
    )
    a = ap.parse_args(argv)
    if not 2 <= a.goals <= 16:
        ap.error(f"--goals {a.goals}: must be 2 to 16")
    if a.episodes < 1 or a.every < 1:
        ap.error("--episodes and --every must be at least 1")

    rng = np.random.default_rng(a.seed)
    plans = [pick(rng, a.goals) for _ in range(a.episodes)]
    right = 0
    try:
        with gdgr_client.connect(a.prefix) as client:
            env = make_point_maze(FOUR_ROOMS_ASCII)
            first = [cell_center(*c) for c in plans[0][0]]
            with GdgrRecognition(
                env, first, client=client, ascii_map=FOUR_ROOMS_ASCII, task_options={"agent": a.agent}
            ) as w:
                for ep, plan in enumerate(plans):
                    right += run_episode(w, plan, a.seed * 1000 + ep, a.every)
    except (gdgr_client.GdgrError, TimeoutError) as e:
        print(f"mujoco_point_maze: {e}", file=sys.stderr)
        return 1
    if a.episodes > 1:
        print(f"recognised the true goal in {right} of {a.episodes} episodes")
    return 0 if right == a.episodes or not a.check else 1


if __name__ == "__main__":
    sys.exit(main())
