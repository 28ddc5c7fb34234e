#!/usr/bin/env python3
# Record observed-agent traces in the REAL MuJoCo PointMaze environment
# (gymnasium-robotics PointMazeEnv, headless: no rendering, no GL needed).
#
# Set-up (once; Python 3.11):
#   python3 -m venv /tmp/zoo-venv
#   /tmp/zoo-venv/bin/pip install gymnasium-robotics==1.4.2 mujoco==4.0.1 numpy
#   (this pulls gymnasium 1.4.0; numpy 2.4.6 was used for tests/data/zoo)
#
# Run (from the repository root):
#   /tmp/zoo-venv/bin/python shared/zoo/scripts/record_mujoco.py --map four_rooms --out tests/data/zoo
#   /tmp/zoo-venv/bin/python shared/zoo/scripts/record_mujoco.py --map obstacles --out tests/data/zoo
#
# Output, for map M: <out>/M/mujoco-pd.csv (header `trace,t,x,y,vx,vy,ax,ay`, one row per env
# step: the observation before the action and the clipped action taken in it; the state reached
# after the last action is not written) and <out>/M/mujoco-pd.json (format "gdgr-zoo/1": one
# object per trace with its candidate goals in world metres, the true goal's index, etc.).
#
# The observed agent ("mujoco-pd"): breadth-first shortest path over free cells (4-connected),
# waypoints = the path's cell centres (start cell dropped) then the exact goal point; a PD law
# a = clip(kp*(wp - pos) - kd*vel + N(0, noise^2), -1, 1); next waypoint when within 0.35 m.
#
# Coordinates: our cell (x, y) = (column, row), centre at world (x - 5, 5 - y) on 11x11 maps.
# gymnasium-robotics indexes maze_map and the goal_cell/reset_cell options as [row][col] = [y][x];
# the script checks this frame at start-up (asserts) before recording anything.

import argparse
import json
import os
import shlex
import sys
from collections import deque

import numpy as np
import gymnasium as gym
import gymnasium_robotics
import mujoco

gym.register_envs(gymnasium_robotics)

STYLE = "mujoco-pd"
MAX_STEPS = 1000
ADVANCE_RADIUS = 0.35

MAPS = {
    "four_rooms": [
        "###########",
        "#....#....#",
        "#.........#",
        "#....#....#",
        "#....#....#",
        "##.#####.##",
        "#....#....#",
        "#....#....#",
        "#.........#",
        "#....#....#",
        "###########",
    ],
    "obstacles": [
        "###########",
        "#.........#",
        "#.###.....#",
        "#.###.....#",
        "#.###.....#",
        "#.........#",
        "#.........#",
        "#.........#",
        "#.........#",
        "#.........#",
        "###########",
    ],
}


def cumulative(base, adds):
    out, cur = [], list(base)
    out.append(list(cur))
    for a in adds:
        cur = cur + a
        out.append(list(cur))
    return out


_FR = cumulative([(4, 4), (7, 3), (3, 7)], [[(8, 2)], [(2, 8)], [(3, 4)], [(4, 3)]])
_OB_L2 = [(5, 5), (3, 6), (7, 4)]
# gr_libs tasks: name -> (start cell, goal cells); cells are our (x, y).
GR_TASKS = {
    "four_rooms": [(f"L{i + 1}", (1, 1), g) for i, g in enumerate(_FR)],
    "obstacles": [
        ("L1", (1, 1), [(5, 5), (7, 4), (4, 7)]),
        ("L2", (1, 1), _OB_L2),
        ("L3", (1, 1), _OB_L2 + [(4, 7)]),
        ("L4", (1, 1), [(3, 6), (6, 3), (7, 4), (4, 7), (8, 8)]),
        ("L5", (1, 1), [(5, 5), (3, 6), (6, 3), (7, 4), (4, 7), (8, 8)]),
    ],
}
# (gr_libs traces, random-task traces) per noise level
PER_NOISE = {"four_rooms": (5, 15), "obstacles": (4, 6)}


def free_cells(rows):
    return [(x, y) for y, r in enumerate(rows) for x, c in enumerate(r) if c == "."]


def cell_centre(rows, cell):
    h, w = len(rows), len(rows[0])
    x, y = cell
    return np.array([(x + 0.5) - w / 2.0, h / 2.0 - (y + 0.5)])


def bfs_path(rows, start, goal):
    """Shortest 4-connected path of our (x, y) cells from start to goal, both included."""
    prev = {start: None}
    q = deque([start])
    while q:
        c = q.popleft()
        if c == goal:
            break
        x, y = c
        for n in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)):
            if n not in prev and rows[n[1]][n[0]] == ".":
                prev[n] = c
                q.append(n)
    assert goal in prev, f"no path {start} -> {goal}"
    path, c = [], goal
    while c is not None:
        path.append(c)
        c = prev[c]
    return path[::-1]


def make_env(rows):
    maze_map = [[1 if c == "#" else 0 for c in r] for r in rows]  # [row][col] = [y][x]
    return gym.make(
        "PointMaze_UMaze-v3",
        maze_map=maze_map,
        continuing_task=False,
        max_episode_steps=MAX_STEPS,
    )


def rc(cell):
    """Our (x, y) cell -> gymnasium-robotics (row, col)."""
    return np.array([cell[1], cell[0]])


def check_frame(env, rows):
    """Assert our cell convention matches the env's, with a symmetric and an asymmetric cell."""
    tol = 0.25 + 1e-9
    checks = [((1, 1), (1, 1)), ((3, 1), (1, 3))]  # (reset cell, goal cell), our (x, y)
    report = []
    for k, (rcell, gcell) in enumerate(checks):
        obs, _ = env.reset(seed=1000 + k, options={"reset_cell": rc(rcell), "goal_cell": rc(gcell)})
        pos, goal = obs["observation"][:2], obs["desired_goal"]
        want_p, want_g = cell_centre(rows, rcell), cell_centre(rows, gcell)
        assert np.all(np.abs(pos - want_p) <= tol), f"frame: reset {rcell} gave {pos}, want ~{want_p}"
        assert np.all(np.abs(goal - want_g) <= tol), f"frame: goal {gcell} gave {goal}, want ~{want_g}"
        report.append(f"reset_cell {rcell} -> pos ({pos[0]:.3f}, {pos[1]:.3f}), centre "
                      f"({want_p[0]:g}, {want_p[1]:g}); goal_cell {gcell} -> desired_goal "
                      f"({goal[0]:.3f}, {goal[1]:.3f}), centre ({want_g[0]:g}, {want_g[1]:g})")
    return report


def run_episode(env, rows, start_cell, goal_cell, noise, seed, kp, kd):
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed, options={"reset_cell": rc(start_cell), "goal_cell": rc(goal_cell)})
    goal = obs["desired_goal"].copy()
    wps = [cell_centre(rows, c) for c in bfs_path(rows, start_cell, goal_cell)[1:]] + [goal]
    wi = 0
    rows_out, success = [], bool(info["success"])
    while not success and len(rows_out) < MAX_STEPS:
        o = obs["observation"]
        pos, vel = o[:2], o[2:4]
        while wi < len(wps) - 1 and np.linalg.norm(wps[wi] - pos) < ADVANCE_RADIUS:
            wi += 1
        a = kp * (wps[wi] - pos) - kd * vel
        if noise > 0:
            a = a + rng.normal(0.0, noise, size=2)
        a = np.clip(a, -1.0, 1.0)
        rows_out.append((o[0], o[1], o[2], o[3], a[0], a[1]))
        obs, _, terminated, truncated, info = env.step(a)
        success = bool(info["success"])
        if terminated or truncated:
            break
    return goal, rows_out, success


def fmt(v):
    s = f"{v:.5f}"
    return "0.00000" if s == "-0.00000" else s


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--map", required=True, choices=sorted(MAPS))
    ap.add_argument("--out", required=True, help="output root; files go to <out>/<map>/")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--noise", default="0,0.1,0.3", help="comma-separated action noise std devs")
    ap.add_argument("--kp", type=float, default=2.0)
    ap.add_argument("--kd", type=float, default=0.5)
    args = ap.parse_args()

    rows = MAPS[args.map]
    free = free_cells(rows)
    noises = [float(s) for s in args.noise.split(",")]
    n_gr, n_rand = PER_NOISE[args.map]
    tasks = GR_TASKS[args.map]
    rng = np.random.default_rng(args.seed)

    env = make_env(rows)
    for line in check_frame(env, rows):
        print("frame check ok:", line, file=sys.stderr)

    traces, csv_lines = [], ["trace,t,x,y,vx,vy,ax,ay"]
    gr_counter = 0
    for noise in noises:
        plan = []
        for _ in range(n_gr):
            name, start, goals = tasks[gr_counter % len(tasks)]
            gr_counter += 1
            plan.append((name, start, list(goals), int(rng.integers(len(goals)))))
        for _ in range(n_rand):
            k = int(rng.integers(3, 9))
            idx = rng.choice(len(free), size=k + 1, replace=False)
            cells = [free[i] for i in idx]
            plan.append(("random", cells[k], cells[:k], int(rng.integers(k))))
        for name, start, goals, truth in plan:
            seed = int(rng.integers(0, 2**31 - 1))
            goal, steps, success = run_episode(env, rows, start, goals[truth], noise, seed, args.kp, args.kd)
            tid = len(traces)
            for t, r in enumerate(steps):
                csv_lines.append(f"{tid},{t}," + ",".join(fmt(v) for v in r))
            gpts = [[round(float(v), 5) for v in (goal if i == truth else cell_centre(rows, c))]
                    for i, c in enumerate(goals)]
            traces.append({
                "id": tid, "noise": noise, "task": name, "goals": gpts,
                "goal_cells": [list(c) for c in goals], "truth": truth,
                "start": [round(float(steps[0][0]), 5), round(float(steps[0][1]), 5)],
                "success": success, "steps": len(steps), "seed": seed,
            })
            print(f"trace {tid} noise {noise} {name} truth {goals[truth]} start {start}: "
                  f"{'ok' if success else 'FAIL'} in {len(steps)} steps", file=sys.stderr)
    env.close()

    out_dir = os.path.join(args.out, args.map)
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, f"{STYLE}.csv"), "w") as f:
        f.write("\n".join(csv_lines) + "\n")
    meta = {
        "format": "gdgr-zoo/1",
        "map": args.map,
        "style": STYLE,
        "description": "Waypoint-following PD controller (BFS cell path, then the exact goal) "
                       f"with Gaussian action noise, kp={args.kp}, kd={args.kd}, recorded in the "
                       "real MuJoCo PointMaze env.",
        "generator": shlex.join([sys.executable] + sys.argv),
        "simulator": f"mujoco {mujoco.__version__}, gymnasium-robotics {gymnasium_robotics.__version__}",
    }
    head = json.dumps(meta, indent=1)[:-2]  # drop the closing "\n}"
    body = ",\n".join("  " + json.dumps(t, separators=(", ", ": ")) for t in traces)
    with open(os.path.join(out_dir, f"{STYLE}.json"), "w") as f:
        f.write(head + ',\n "traces": [\n' + body + "\n ]\n}\n")
    for noise in noises:
        sel = [t for t in traces if t["noise"] == noise]
        print(f"{args.map} noise {noise}: success {sum(t['success'] for t in sel)}/{len(sel)}",
              file=sys.stderr)


if __name__ == "__main__":
    main()
