"""The Gymnasium wrapper on the real MuJoCo PointMaze (gymnasium-robotics), against the
deployment the suite runs on (conftest.py).

What is checked:
- the frame: gymnasium-robotics' cell centres are gdgr's, and a MuJoCo episode's actions
  replayed in gdgr's simulator (``gdgr sim replay``) give the same states;
- the wrapper streams every step (each step's ``info`` holds the posterior of that very step,
  which the recognizer can only publish once it received it) and ends the task with the state
  after the last action;
- a scripted agent's goal is recognised: the final posterior's argmax is the true goal in most
  episodes (threshold below);
- close and an exception in the environment abort the task.
"""

from __future__ import annotations

import csv
import math
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium", reason="the example's dependencies: pip install gymnasium gymnasium-robotics mujoco")
pytest.importorskip("gymnasium_robotics")
pytest.importorskip("mujoco")

from gdgr_client.gym import (  # noqa: E402
    FOUR_ROOMS_ASCII,
    GdgrRecognition,
    MazeFrame,
    WaypointAgent,
    cell_center,
    free_cells,
    make_point_maze,
    reset_options,
)

#: Episodes of the recognition test and how many must end on the true goal. Measured on this
#: machine: see the report; the threshold leaves room for one miss in five.
EPISODES = 5
MIN_RIGHT = 4

#: Candidate goals of the recognition test: one per room, not symmetric under the map's own
#: symmetries (a mirrored or transposed frame would put the posterior on another goal).
GOAL_CELLS = [(2, 2), (8, 3), (1, 8), (7, 9)]
#: The observed agent these tasks are about: its own name, so that what the deployment learns
#: from these traces stays apart from the other tests' agent ("default").
AGENT = {"agent": "gym-test-waypoint"}


@pytest.fixture(scope="module")
def gdgr_bin() -> Path:
    """Where the gdgr binaries are (as conftest.py: GDGR_BIN_DIR, else target/release)."""
    return Path(os.environ.get("GDGR_BIN_DIR") or Path(__file__).resolve().parents[2] / "target" / "release")


@pytest.fixture(scope="module")
def env():
    e = make_point_maze(FOUR_ROOMS_ASCII)
    yield e
    e.close()


def test_frames_agree(env):
    maze = env.unwrapped.maze
    assert maze.maze_size_scaling == 1
    for x, y in free_cells(FOUR_ROOMS_ASCII):
        # gymnasium-robotics takes [row, column]; gdgr's cells are (column, row)
        assert tuple(maze.cell_rowcol_to_xy(np.array([y, x]))) == pytest.approx(cell_center(x, y))
    assert cell_center(1, 1) == (-4.0, 4.0) and cell_center(9, 9) == (4.0, -4.0)
    MazeFrame.of_env(env, FOUR_ROOMS_ASCII)  # the maps agree
    other = [r.replace("#.#####.#", "#########") for r in FOUR_ROOMS_ASCII]
    with pytest.raises(ValueError, match=r"cell \(column 2, row 5\)"):
        MazeFrame.of_env(env, other)


def scripted_episode(env_, start, goal, seed):
    """(states, actions) of the waypoint agent from ``start`` to ``goal`` in MuJoCo."""
    obs, _ = env_.reset(seed=seed, options=reset_options(start, goal))
    agent = WaypointAgent(obs["desired_goal"], FOUR_ROOMS_ASCII)
    frame = MazeFrame(1.0)
    states, actions = [frame.state(obs)], []
    while True:
        a = agent.act(obs)
        actions.append(frame.action(a))
        obs, _, terminated, truncated, info = env_.step(a)
        states.append(frame.state(obs))
        if terminated or truncated:
            return states, actions, info


def test_mujoco_states_replay_in_gdgrs_simulator(env, gdgr_bin, tmp_path):
    rows = []
    for seq, (start, goal) in enumerate([((1, 1), (9, 9)), ((8, 2), (2, 7)), ((4, 9), (7, 1))]):
        states, actions, info = scripted_episode(env, start, goal, seed=seq)
        assert info["success"], f"the scripted agent did not reach {goal} from {start}"
        for t, s in enumerate(states):
            a = actions[t] if t < len(actions) else [0.0, 0.0]
            rows.append([seq, t, *s, *a])
    inp, out = tmp_path / "mujoco.csv", tmp_path / "gdgr.csv"
    with inp.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["seq", "t", "x", "y", "vx", "vy", "ax", "ay"])
        w.writerows(rows)
    subprocess.run([str(gdgr_bin / "gdgr"), "sim", "replay", "--input", str(inp), "--output", str(out)],
                   check=True, capture_output=True)
    mj = np.loadtxt(inp, delimiter=",", skiprows=1)
    gd = np.loadtxt(out, delimiter=",", skiprows=1)
    assert mj.shape == gd.shape
    err = np.hypot(mj[:, 2] - gd[:, 2], mj[:, 3] - gd[:, 3])
    # gdgr's parity with MuJoCo is ~1e-5 m (docs/SIMULATOR.md); a wrong axis, sign or cell size
    # would be off by metres
    assert err.max() < 1e-3, f"largest position difference {err.max():.2e} m"


def test_wrapper_streams_every_step(env, client):
    goals = [cell_center(*c) for c in GOAL_CELLS]
    with GdgrRecognition(env, goals, client=client, ascii_map=FOUR_ROOMS_ASCII, task_options=AGENT) as w:
        obs, info = w.reset(seed=11, options=reset_options((3, 8), GOAL_CELLS[1]))
        assert isinstance(info["gdgr_task"], int)
        agent = WaypointAgent(obs["desired_goal"], FOUR_ROOMS_ASCII)
        steps = 0
        while True:
            obs, _, terminated, truncated, info = w.step(agent.act(obs))
            if terminated or truncated:
                break
            # the posterior of this very step: the recognizer received this observation
            assert info["gdgr_step"] == steps
            assert not info["gdgr_final"]
            post = info["gdgr_posterior"]
            assert list(post) == goals
            assert math.isclose(sum(post.values()), 1.0, abs_tol=1e-4)
            assert info["gdgr_goal"] == goals[int(np.argmax(info["gdgr_probs"]))]
            steps += 1
        steps += 1
        assert info["success"]
        # one observation per step plus the state after the last action, which ends the trace
        assert w.streamed == steps + 1
        assert info["gdgr_final"] and info["gdgr_step"] == steps
        assert w.task is None  # ended
        with pytest.raises(RuntimeError, match="before reset"):
            w.step(np.zeros(2))


def test_scripted_episodes_are_recognised(env, client):
    goals = [cell_center(*c) for c in GOAL_CELLS]
    rng = np.random.default_rng(5)
    starts = [c for c in free_cells(FOUR_ROOMS_ASCII) if c not in GOAL_CELLS]
    results = []
    with GdgrRecognition(env, goals, client=client, ascii_map=FOUR_ROOMS_ASCII, task_options=AGENT) as w:
        for ep in range(EPISODES):
            true = ep % len(GOAL_CELLS)
            start = starts[int(rng.integers(len(starts)))]
            obs, _ = w.reset(seed=100 + ep, options=reset_options(start, GOAL_CELLS[true]))
            agent = WaypointAgent(obs["desired_goal"], FOUR_ROOMS_ASCII)
            while True:
                obs, _, terminated, truncated, info = w.step(agent.act(obs))
                if terminated or truncated:
                    break
            assert info["success"] and info["gdgr_final"]
            results.append((start, true, info["gdgr_goal_index"], float(info["gdgr_probs"][true])))
    right = sum(t == g for _, t, g, _ in results)
    assert right >= MIN_RIGHT, f"true goal recognised in {right} of {EPISODES}: {results}"


class Boom(gym.Wrapper):
    def __init__(self, env, at):
        super().__init__(env)
        self.at, self.n = at, 0

    def step(self, action):
        self.n += 1
        if self.n == self.at:
            raise RuntimeError("boom")
        return self.env.step(action)


def test_close_and_exceptions_abort_the_task(env, client):
    goals = [cell_center(*c) for c in GOAL_CELLS]
    w = GdgrRecognition(make_point_maze(), goals, client=client, task_options=AGENT)
    w.reset(seed=1, options=reset_options((1, 1), GOAL_CELLS[3]))
    for _ in range(5):
        w.step(np.array([0.5, -0.5]))
    task = w.task
    w.close()
    assert task.aborted and w.task is None

    w = GdgrRecognition(Boom(env, at=4), goals, client=client, task_options=AGENT)
    w.reset(seed=2, options=reset_options((1, 1), GOAL_CELLS[3]))
    task = w.task
    with pytest.raises(RuntimeError, match="boom"):
        for _ in range(10):
            w.step(np.array([0.5, -0.5]))
    assert task.aborted and w.task is None

    # a new reset in the middle of an episode aborts the unfinished task
    w = GdgrRecognition(env, goals, client=client, task_options=AGENT)
    w.reset(seed=3, options=reset_options((1, 1), GOAL_CELLS[3]))
    w.step(np.array([0.5, -0.5]))
    first = w.task
    w.reset(seed=4, options=reset_options((1, 1), GOAL_CELLS[3]))
    assert first.aborted and w.task is not first and not w.task.aborted
    w.task.abort()


def test_bad_goals_and_observations():
    with pytest.raises(ValueError, match="at least 2"):
        GdgrRecognition(make_point_maze(), [cell_center(1, 1)], client=object())
    f = MazeFrame(2.0)
    assert f.state({"observation": np.array([2.0, -4.0, 1.0, 0.5])}) == [1.0, -2.0, 0.5, 0.25]
    with pytest.raises(ValueError, match="need x, y, vx, vy"):
        f.state(np.zeros(3))
    with pytest.raises(ValueError, match="'observation' entry"):
        f.state({"achieved_goal": np.zeros(2)})
    assert MazeFrame.action([3.0, -0.5]) == [1.0, -0.5]
