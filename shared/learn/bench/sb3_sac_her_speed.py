#!/usr/bin/env python3
"""stable-baselines3 SAC + HER gradient updates per second at the paper's sizes (the peer figure
for gdgr-learn's `cargo run --release -p gdgr-learn --example bench`).

Paper sizes: actor and critics 256x256, batch 256, buffer 1e6, HER `future` with k = 4, one
gradient step per env step. The env is a tiny gymnasium GoalEnv stand-in with PointMaze's
dimensions (observation 4, achieved/desired goal 2, action 2, sparse -1/0 reward, 1000-step
episodes); only the update cost matters here and it depends on these dimensions alone.

The buffer is filled with `--fill` random transitions first, then `model.train()` is timed in
chunks of `--chunk` gradient steps (sampling with HER relabelling included, env stepping not);
the median over `--chunks` chunks is printed, as updates/s wall and per process CPU-second.

Set-up (CPU torch is enough):
    python3 -m venv /tmp/sb3venv/env
    /tmp/sb3venv/env/bin/pip install stable-baselines3 gymnasium
    /tmp/sb3venv/env/bin/python shared/learn/bench/sb3_sac_her_speed.py [--threads 1]
"""

import argparse
import json
import statistics
import time

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import SAC, HerReplayBuffer


class PointGoalEnv(gym.Env):
    """A point mass in a 10 m box: PointMaze's dimensions and reward, no walls."""

    metadata = {"render_modes": []}

    def __init__(self, max_steps=1000):
        box = lambda n, lim: spaces.Box(-lim, lim, shape=(n,), dtype=np.float32)
        self.observation_space = spaces.Dict(
            {
                "observation": box(4, np.inf),
                "achieved_goal": box(2, np.inf),
                "desired_goal": box(2, np.inf),
            }
        )
        self.action_space = box(2, 1.0)
        self.max_steps = max_steps
        self.rng = np.random.default_rng(0)

    def _obs(self):
        return {
            "observation": self.s.astype(np.float32),
            "achieved_goal": self.s[:2].astype(np.float32),
            "desired_goal": self.g.astype(np.float32),
        }

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.s = np.concatenate([self.rng.uniform(-5, 5, 2), np.zeros(2)])
        self.g = self.rng.uniform(-5, 5, 2)
        self.t = 0
        return self._obs(), {}

    def step(self, a):
        self.s[2:] = np.clip(self.s[2:] + 0.1 * np.asarray(a), -5, 5)
        self.s[:2] = np.clip(self.s[:2] + 0.01 * self.s[2:], -5, 5)
        self.t += 1
        r = float(self.compute_reward(self.s[:2], self.g, {}))
        return self._obs(), r, r == 0.0, self.t >= self.max_steps, {}

    def compute_reward(self, achieved, desired, info):
        d = np.linalg.norm(np.asarray(achieved) - np.asarray(desired), axis=-1)
        return -(d > 0.45).astype(np.float32)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--fill", type=int, default=5000, help="random transitions stored first")
    ap.add_argument("--chunk", type=int, default=200, help="gradient steps per timed chunk")
    ap.add_argument("--chunks", type=int, default=5, help="timed chunks (median reported)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    a = ap.parse_args()
    if a.threads > 0:
        torch.set_num_threads(a.threads)
    env = PointGoalEnv()
    model = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"),
        learning_starts=a.fill,
        buffer_size=1_000_000,
        batch_size=256,
        learning_rate=3e-4,
        tau=0.005,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        policy_kwargs=dict(net_arch=[256, 256]),
        device="cpu",
        seed=1,
        verbose=0,
    )
    # fill the buffer with random steps (learning_starts = fill: no updates during this)
    model.learn(total_timesteps=a.fill)
    model.train(gradient_steps=20, batch_size=256)  # warm-up
    wall, cpu = [], []
    for _ in range(a.chunks):
        t0, c0 = time.perf_counter(), time.process_time()
        model.train(gradient_steps=a.chunk, batch_size=256)
        wall.append(a.chunk / (time.perf_counter() - t0))
        cpu.append(a.chunk / (time.process_time() - c0))
    r = {
        "updates_per_sec": statistics.median(wall),
        "updates_per_cpu_sec": statistics.median(cpu),
        "chunks_updates_per_sec": wall,
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
    }
    if a.json:
        print(json.dumps(r))
    else:
        print(
            f"sb3 SAC+HER: {r['updates_per_sec']:.1f} updates/s wall (median of {a.chunks} chunks "
            f"of {a.chunk}), {r['updates_per_cpu_sec']:.1f} updates per CPU-second, "
            f"torch {r['torch']} threads {r['threads']}"
        )


if __name__ == "__main__":
    main()
