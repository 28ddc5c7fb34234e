#!/usr/bin/env python3
"""Times the MuJoCo PointMaze env (Gymnasium-Robotics) on four_rooms with random actions.

Used by `gdgr bench sim --peer-script shared/sim/bench/mujoco_env_speed.py` for a same-run ratio.
Needs `pip install mujoco gymnasium-robotics` (not part of CI). Prints "N steps/s" (median of 5).
"""
import statistics
import sys
import time

import gymnasium as gym
import gymnasium_robotics  # noqa: F401  (registers the PointMaze envs)
import numpy as np

FOUR_ROOMS = [
    [1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1],
    [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1],
    [1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1],
    [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1],
    [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1],
    [1, 1, 0, 1, 1, 1, 1, 1, 0, 1, 1],
    [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1],
    [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1],
    [1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1],
    [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1],
    [1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1],
]


def main() -> None:
    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 20000
    gym.register_envs(gymnasium_robotics)
    env = gym.make("PointMaze_UMaze-v3", maze_map=FOUR_ROOMS, max_episode_steps=1000, continuing_task=True)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, size=(steps, 2)).astype(np.float32)
    rates = []
    for _ in range(5):
        t = time.perf_counter()
        for i in range(steps):
            _, _, term, trunc, _ = env.step(actions[i])
            if term or trunc:
                env.reset()
        rates.append(steps / (time.perf_counter() - t))
    print(f"mujoco PointMaze four_rooms: {statistics.median(rates):.0f} steps/s")


if __name__ == "__main__":
    main()
