"""Gymnasium side of gdgr: live goal recognition of any Gymnasium agent.

:class:`GdgrRecognition` wraps a Gymnasium environment whose observation holds a Point Maze ball
(``[x, y, vx, vy]``, as gymnasium-robotics' ``PointMaze`` dict observation or a plain array).
On every ``reset`` it starts a recognition task on a running gdgr deployment, on every ``step``
it streams the observation and the action into the task's feed and puts the posterior in
``info``; at the end of the episode it ends the task, and on ``close`` (or an exception in the
wrapped environment) it aborts it::

    import gymnasium as gym, gymnasium_robotics
    from gdgr_client.gym import GdgrRecognition, make_point_maze, cell_center

    env = make_point_maze()                       # gymnasium-robotics PointMaze, four rooms
    goals = [cell_center(1, 1), cell_center(9, 9), cell_center(9, 1)]
    with GdgrRecognition(env, goals, prefix="main") as env:
        obs, info = env.reset(options={"goal_cell": ..., "reset_cell": ...})
        ...
        obs, r, terminated, truncated, info = env.step(action)
        info["gdgr_posterior"]   # {goal (x, y): probability}
        info["gdgr_goal"]        # the most probable goal

The frames. gymnasium-robotics places the centre of maze cell (row ``i``, column ``j``) of an
``H`` x ``W`` map at ``x = (j + 0.5) s - W s / 2``, ``y = H s / 2 - (i + 0.5) s`` with ``s`` its
``maze_size_scaling``; gdgr places cell (column ``x``, row ``y``) at ``(x + 0.5) - W / 2``,
``H / 2 - (y + 0.5)`` metres (``gdgr_core::Maze::cell_center``, 1 m cells, ``y`` up, the map
centred on the origin). With the default scaling 1 the two frames are the same and positions,
velocities and goals pass unchanged; with another scaling they are divided by it (gdgr's
policy knows 1 m cells only, so such an environment is recognised in gdgr's units). Actions
are ``[ax, ay]`` in ``[-1, 1]`` in both. Cells in this module are always ``(column, row)``, as
gdgr and gr_envs number them; gymnasium-robotics' own ``reset`` options take ``[row, column]``
(:func:`reset_options` converts).

This module also has what the example and the tests need to drive the real MuJoCo PointMaze
four-rooms: :data:`FOUR_ROOMS_ASCII` (gdgr's map), :func:`maze_map_from_ascii`,
:func:`make_point_maze` and a scripted :class:`WaypointAgent`.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Callable

import gymnasium as gym
import numpy as np

from .maps import FOUR_ROOMS_ASCII, Cell, free_cells, rows

__all__ = [
    "FOUR_ROOMS_ASCII",
    "GdgrRecognition",
    "MazeFrame",
    "WaypointAgent",
    "cell_center",
    "free_cells",
    "make_point_maze",
    "maze_map_from_ascii",
    "reset_options",
]

Point = tuple[float, float]


def maze_map_from_ascii(ascii_map: str | Sequence[str] = FOUR_ROOMS_ASCII) -> list[list[int]]:
    """gymnasium-robotics' ``maze_map`` (1 wall, 0 free, row 0 at the top) of an ASCII map."""
    return [[1 if c == "#" else 0 for c in r] for r in rows(ascii_map)]


def cell_center(
    col: int, row: int, width: int = 11, height: int = 11, scaling: float = 1.0
) -> Point:
    """World coordinates (metres) of the centre of cell ``(col, row)`` of a ``width`` x ``height``
    map, in gymnasium-robotics' frame with ``maze_size_scaling`` = ``scaling`` (gdgr's frame
    when ``scaling`` is 1)."""
    return ((col + 0.5 - width / 2) * scaling, (height / 2 - row - 0.5) * scaling)


def reset_options(start: Cell | None = None, goal: Cell | None = None) -> dict[str, np.ndarray]:
    """gymnasium-robotics' ``reset(options=...)`` for a start and a goal cell ``(column, row)``
    (it takes ``[row, column]``)."""
    opts: dict[str, np.ndarray] = {}
    if start is not None:
        opts["reset_cell"] = np.array([start[1], start[0]])
    if goal is not None:
        opts["goal_cell"] = np.array([goal[1], goal[0]])
    return opts


def make_point_maze(
    ascii_map: str | Sequence[str] = FOUR_ROOMS_ASCII,
    max_episode_steps: int = 1000,
    **kwargs: Any,
) -> gym.Env:
    """The real gymnasium-robotics PointMaze (MuJoCo) on ``ascii_map`` (default gdgr's four
    rooms), ending an episode when the ball reaches its goal (``continuing_task=False``) or after
    ``max_episode_steps`` (1000, the paper's). ``kwargs`` go to ``gymnasium.make``."""
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    kwargs.setdefault("continuing_task", False)
    return gym.make(
        "PointMaze_UMaze-v3",
        maze_map=maze_map_from_ascii(ascii_map),
        max_episode_steps=max_episode_steps,
        **kwargs,
    )


class MazeFrame:
    """The map from an environment's world frame to gdgr's (see the module's docstring).

    ``scaling`` is the environment's cell side in metres (gymnasium-robotics'
    ``maze_size_scaling``); gdgr's frame has 1 m cells centred the same way, so a point maps by
    a division.
    """

    def __init__(self, scaling: float = 1.0) -> None:
        if not (math.isfinite(scaling) and scaling > 0):
            raise ValueError(f"maze scaling {scaling!r}: must be a positive number of metres")
        self.scaling = float(scaling)

    @classmethod
    def of_env(cls, env: gym.Env, ascii_map: str | Sequence[str] | None = None) -> MazeFrame:
        """The frame of ``env``; for a gymnasium-robotics maze env, also checks that its map is
        ``ascii_map`` (when given) and names the first cell that differs."""
        maze = getattr(env.unwrapped, "maze", None)
        if maze is None:
            return cls(1.0)
        if ascii_map is not None:
            want = maze_map_from_ascii(ascii_map)
            have = [[1 if c == 1 else 0 for c in row] for row in maze.maze_map]
            if len(have) != len(want) or any(len(a) != len(b) for a, b in zip(have, want)):
                raise ValueError(
                    f"the environment's maze is {len(have)} x {len(have[0]) if have else 0} cells,"
                    f" gdgr's map {len(want)} x {len(want[0])}"
                )
            for y, (a, b) in enumerate(zip(have, want)):
                for x, (u, v) in enumerate(zip(a, b)):
                    if u != v:
                        raise ValueError(
                            f"the environment's maze differs from gdgr's map at cell (column {x},"
                            f" row {y}): {'wall' if u else 'free'} there, {'wall' if v else 'free'}"
                            " in gdgr's"
                        )
        return cls(float(maze.maze_size_scaling))

    def state(self, observation: Any) -> list[float]:
        """gdgr's ``[x, y, vx, vy]`` of an observation: a gymnasium-robotics dict (its
        ``observation`` entry) or an array whose first four values are x, y, vx, vy."""
        if isinstance(observation, Mapping):
            if "observation" not in observation:
                raise ValueError(
                    f"observation dict without an 'observation' entry (keys: {sorted(observation)})"
                )
            observation = observation["observation"]
        v = np.asarray(observation, dtype=np.float64).ravel()
        if v.size < 4:
            raise ValueError(f"observation of {v.size} values: need x, y, vx, vy")
        s = v[:4] / self.scaling
        if not np.all(np.isfinite(s)):
            raise ValueError(f"observation {v[:4].tolist()}: not finite")
        return [float(c) for c in s]

    def point(self, p: Sequence[float]) -> list[float]:
        """gdgr's ``[x, y]`` of a point in the environment's frame."""
        if len(p) != 2:
            raise ValueError(f"goal {list(p)!r}: need [x, y]")
        return [float(p[0]) / self.scaling, float(p[1]) / self.scaling]

    @staticmethod
    def action(action: Any) -> list[float] | None:
        """gdgr's ``[ax, ay]`` of an action, clipped to ``[-1, 1]`` as PointMaze applies it
        (``None`` stays ``None``)."""
        if action is None:
            return None
        a = np.asarray(action, dtype=np.float64).ravel()
        if a.size != 2:
            raise ValueError(f"action of {a.size} values: need ax, ay")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action {a.tolist()}: not finite")
        return [float(c) for c in np.clip(a, -1.0, 1.0)]


def _connect(prefix: str) -> Any:
    import gdgr_client

    return gdgr_client.connect(prefix)


class GdgrRecognition(gym.Wrapper):
    """Recognises the goal of the agent acting in ``env`` live, on a running gdgr deployment.

    Args:
        env: the environment; its observation holds ``[x, y, vx, vy]`` first (gymnasium-robotics
            PointMaze's dict, or an array).
        goals: the candidate goals ``[x, y]`` in the environment's world frame (metres), at least
            two; every episode's until :meth:`set_goals` changes them.
        client: a connected ``gdgr_client`` client; or ``prefix`` to connect to one.
        prefix: the deployment's instance prefix (``config/default.toml``: ``main``), used when
            ``client`` is not given.
        map: gdgr's map of the environment (``four_rooms``), passed to ``start_task``.
        ascii_map: when given, the environment's maze must be this map (checked at once).
        wait: after each step, wait for the posterior of that step (default); ``False`` reads
            the latest posterior without waiting (it may be some steps behind).
        timeout: seconds to wait for a posterior before raising.
        task_options: more keyword arguments for the client's ``start_task``.

    ``info`` after ``reset``: ``gdgr_task`` (the task). After each ``step``: ``gdgr_posterior``
    (``{goal: probability}``, goals as tuples in the environment's frame, in the order given),
    ``gdgr_probs`` (the same as an array), ``gdgr_goal`` and ``gdgr_goal_index`` (the most
    probable goal), ``gdgr_step`` (the step the posterior is about), ``gdgr_final``. At the end
    of the episode (terminated or truncated) the state after the last action ends the trace and
    the last step's ``info`` holds the final posterior (``gdgr_final`` true): the recognised goal.
    With ``wait=False`` a step may have no posterior yet (none of these keys).

    Errors: the client's (``gdgr_client.GdgrError`` subclasses: a refused task, a recognizer
    that is not running, ``PosteriorTimeout``) and ``ValueError`` for an observation or goal
    that is not a Point Maze one. An exception in the wrapped environment aborts the task, as
    do ``close`` and a ``reset`` before the episode ended.
    """

    def __init__(
        self,
        env: gym.Env,
        goals: Iterable[Sequence[float]],
        *,
        client: Any = None,
        prefix: str | None = None,
        map: str = "four_rooms",
        ascii_map: str | Sequence[str] | None = None,
        wait: bool = True,
        timeout: float = 5.0,
        task_options: Mapping[str, Any] | None = None,
        connect: Callable[[str], Any] = _connect,
    ) -> None:
        super().__init__(env)
        self.goals: list[Point] = []
        self.set_goals(goals)
        self.frame = MazeFrame.of_env(env, ascii_map)
        if client is None:
            if prefix is None:
                raise ValueError("GdgrRecognition needs a connected client or a prefix")
            client = connect(prefix)
            self._own_client = True
        else:
            self._own_client = False
        self.client = client
        self.map = map
        self.wait = wait
        self.timeout = timeout
        self.task_options = dict(task_options or {})
        self.task: Any = None
        self._task_goals: list[Point] = []
        self._state: list[float] | None = None
        self._step = 0
        #: observations streamed in the current episode (the last one is the end of the trace)
        self.streamed = 0

    def set_goals(self, goals: Iterable[Sequence[float]]) -> None:
        """The candidate goals ``[x, y]`` (environment frame) of the tasks of the next episodes
        (from the next ``reset``)."""
        g = [(float(p[0]), float(p[1])) for p in goals]
        if len(g) < 2:
            raise ValueError(f"GdgrRecognition needs at least 2 candidate goals, got {len(g)}")
        self.goals = g

    # -- the task -----------------------------------------------------------------------------

    def _abort(self) -> None:
        task, self.task = self.task, None
        if task is not None:
            try:
                task.abort()
            except Exception:  # noqa: BLE001 - aborting is best effort; the first error wins
                pass

    def _start(self) -> None:
        goals = [self.frame.point(g) for g in self.goals]
        self.task = self.client.start_task(goals, self.map, **self.task_options)
        self._task_goals = list(self.goals)

    def _posterior_info(self, posterior: Any) -> dict[str, Any]:
        if posterior is None:
            return {}
        goals = self._task_goals
        probs = np.asarray(posterior.probabilities[: len(goals)], dtype=np.float64)
        best = int(posterior.argmax)
        return {
            "gdgr_posterior": {g: float(p) for g, p in zip(goals, probs)},
            "gdgr_probs": probs,
            "gdgr_goal": goals[best],
            "gdgr_goal_index": best,
            "gdgr_step": int(posterior.step),
            "gdgr_final": bool(posterior.final),
        }

    def _wait_for(self, step: int) -> Any:
        """The posterior of observation ``step`` (or a later one); with ``wait=False`` the
        newest there is, without waiting."""
        p = self.task.posterior()
        if not self.wait:
            return p
        deadline = time.monotonic() + self.timeout
        while p is None or p.step < step:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(
                    f"gdgr task {self.task.task_id}: no posterior for step {step} within"
                    f" {self.timeout} s (is the deployment's recognizer running? gdgr status)"
                )
            p = self.task.wait_posterior(left)
        return p

    # -- gymnasium ----------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self._abort()  # an episode left unfinished
        obs, info = self.env.reset(seed=seed, options=options)
        self._state = self.frame.state(obs)
        self._step = 0
        self.streamed = 0
        self._start()
        info = dict(info)
        info["gdgr_task"] = self.task.task_id
        return obs, info

    def step(self, action: Any):
        if self.task is None:
            raise RuntimeError("GdgrRecognition.step before reset (or after the episode ended)")
        try:
            step = self._step
            # the state before the action with the action taken from it, as gdgr's feed has it;
            # published before the environment steps, so the recognizer works meanwhile
            self.task.observe(self._state, self.frame.action(action), step=step)
            self.streamed += 1
            obs, reward, terminated, truncated, info = self.env.step(action)
            self._state = self.frame.state(obs)
            self._step += 1
            info = dict(info)
            if terminated or truncated:
                # the state after the last action ends the trace (gdgr's arrival evidence)
                self.task.end(self._state, None, step=self._step)
                self.streamed += 1
                task, self.task = self.task, None
                info.update(self._posterior_info(task.wait_final(self.timeout)))
            else:
                info.update(self._posterior_info(self._wait_for(step)))
        except BaseException:
            self._abort()
            raise
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        self._abort()
        try:
            super().close()
        finally:
            if self._own_client and hasattr(self.client, "close"):
                self.client.close()

    def __enter__(self) -> GdgrRecognition:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class WaypointAgent:
    """A scripted Point Maze agent: the shortest 8-connected grid path to its goal (no corner
    cutting past a wall), followed with pure pursuit and a velocity controller.

    ``act(observation)`` takes the observation (gymnasium-robotics dict or ``[x, y, vx, vy]``)
    in the frame of a map with ``scaling`` metres per cell and returns the action in
    ``[-1, 1]^2``.
    """

    def __init__(
        self,
        goal: Sequence[float],
        ascii_map: str | Sequence[str] = FOUR_ROOMS_ASCII,
        *,
        scaling: float = 1.0,
        speed: float = 1.5,
        lookahead: float = 0.5,
        gain: float = 0.6,
    ) -> None:
        self.rows = rows(ascii_map)
        self.h, self.w = len(self.rows), len(self.rows[0])
        self.s = scaling
        self.goal = np.asarray(goal, dtype=np.float64)[:2]
        self.speed, self.lookahead, self.gain = speed, lookahead, gain
        self.path: list[np.ndarray] | None = None

    def _cell(self, p: np.ndarray) -> Cell:
        x = int(math.floor(p[0] / self.s + self.w / 2))
        y = int(math.floor(self.h / 2 - p[1] / self.s))
        return (min(max(x, 0), self.w - 1), min(max(y, 0), self.h - 1))

    def _free(self, x: int, y: int) -> bool:
        return 0 <= x < self.w and 0 <= y < self.h and self.rows[y][x] == "."

    def _plan(self, start: np.ndarray) -> list[np.ndarray]:
        a, b = self._cell(start), self._cell(self.goal)
        prev: dict[Cell, Cell | None] = {a: None}
        dist = {a: 0.0}
        # Dijkstra over 8 neighbours (diagonal only when both side cells are free)
        frontier: list[tuple[float, Cell]] = [(0.0, a)]
        import heapq

        while frontier:
            d, c = heapq.heappop(frontier)
            if c == b:
                break
            if d > dist[c]:
                continue
            for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)):
                n = (c[0] + dx, c[1] + dy)
                if not self._free(*n):
                    continue
                if dx and dy and not (self._free(c[0] + dx, c[1]) and self._free(c[0], c[1] + dy)):
                    continue
                nd = d + math.hypot(dx, dy)
                if nd < dist.get(n, math.inf):
                    dist[n], prev[n] = nd, c
                    heapq.heappush(frontier, (nd, n))
        if b not in prev:
            raise ValueError(f"no path from cell {a} to the goal's cell {b}")
        cells: deque[Cell] = deque()
        c: Cell | None = b
        while c is not None:
            cells.appendleft(c)
            c = prev[c]
        pts = [np.array(cell_center(x, y, self.w, self.h, self.s)) for x, y in list(cells)[1:-1]]
        return [np.asarray(start, dtype=np.float64)] + pts + [self.goal.copy()]

    def act(self, observation: Any) -> np.ndarray:
        if isinstance(observation, Mapping):
            observation = observation["observation"]
        o = np.asarray(observation, dtype=np.float64)
        p, v = o[:2], o[2:4]
        if self.path is None:
            self.path = self._plan(p)
        # drop the legs already passed: the ball is nearer the next leg's end than this one's
        while len(self.path) > 2 and np.linalg.norm(p - self.path[1]) < self.lookahead * self.s:
            self.path.pop(0)
        target = self.path[1] if len(self.path) > 1 else self.goal
        to = target - p
        d = float(np.linalg.norm(to))
        remaining = d + sum(
            float(np.linalg.norm(self.path[i + 1] - self.path[i])) for i in range(1, len(self.path) - 1)
        )
        speed = min(self.speed, 2.0 * remaining)
        want = to / d * speed if d > 1e-9 else np.zeros(2)
        return np.clip(self.gain * (want - v) * 4.0, -1.0, 1.0)
