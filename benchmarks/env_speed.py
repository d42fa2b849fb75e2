"""Steps per second of the PyBullet envs: TurtleBot3 single and vectorised, and the kart circuit.

Usage::

    .venv/bin/python benchmarks/env_speed.py [--steps 20000] [--layout stage2]

Times ``env.step`` only (policy time excluded), lidar and contact queries included, both as wall
time and as this process's CPU time (``time.process_time``): on a shared machine the CPU-time
rate is what one free core would give, the wall-time rate what this run got. Actions come
from a small goal-seeking / obstacle-avoiding rule so that episodes last (random actions crash
within a few seconds and would mostly time resets). A finished robot of the vec env stops
counting; the batch is reset when all of its robots have finished.
The kart circuit is driven by a line-following rule with 30 % random actions (so it also
slides, leaves the road and hits walls), episodes reset as they end.
Target: >= 5,000 single-env steps/s on one core, for each env.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from backends.pybullet import make_env, make_kart_env, make_vec_env


def heuristic(obs: np.ndarray) -> np.ndarray:
    """Turn away from a near obstacle ahead, else steer towards the goal (batch of obs)."""
    obs = np.atleast_2d(obs)
    ranges, heading = obs[:, :24], obs[:, 25]
    act = np.where(heading > 0.3, 1, np.where(heading < -0.3, 3, 2))
    blocked = ranges[:, 8:16].min(axis=1) < 0.45
    left_free = ranges[:, 12:].mean(axis=1) > ranges[:, :12].mean(axis=1)
    return np.where(blocked, np.where(left_free, 0, 4), act)


class Clock:
    """Accumulates wall and CPU time of the timed sections."""

    def __init__(self) -> None:
        self.wall = self.cpu = 0.0

    def __enter__(self) -> None:
        self._w, self._c = time.perf_counter(), time.process_time()

    def __exit__(self, *exc: object) -> None:
        self.wall += time.perf_counter() - self._w
        self.cpu += time.process_time() - self._c


def _run_single(
    env: Any, steps: int, choose: Callable[[np.ndarray], int]
) -> tuple[float, float, int]:
    """Steps/s (wall, CPU) of ``env.step`` alone, and the number of episodes run."""
    obs, _ = env.reset(seed=0)
    episodes, seed, clock = 1, 0, Clock()
    for _ in range(steps):
        action = choose(obs)
        with clock:
            obs, _, term, trunc, _ = env.step(action)
        if term or trunc:
            seed += 1
            episodes += 1
            obs, _ = env.reset(seed=seed)
    env.close()
    return steps / clock.wall, steps / clock.cpu, episodes


def bench_single(steps: int, layout: str) -> tuple[float, float, int]:
    """Steps/s (wall, CPU) of one TurtleBot3 env, and the number of episodes run."""
    return _run_single(make_env({"layout": layout}), steps, lambda obs: int(heuristic(obs)[0]))


def kart_driver(obs: np.ndarray, rng: np.random.Generator) -> int:
    """Aim 10 m down the centre line, slow for bends; a random action 30 % of the time."""
    if rng.random() < 0.3:
        return int(rng.integers(9))
    ahead10, ahead25, lateral, speed = obs[16], obs[17], obs[10], 40.0 * obs[9]
    target = 0.8 * ahead10 - 0.3 * lateral
    steer = 0 if target > 0.03 else (2 if target < -0.03 else 1)
    limit = 30.0 if abs(ahead25) < 0.2 else (18.0 if abs(ahead25) < 0.6 else 11.0)
    throttle = 0 if speed < limit - 1 else (1 if speed < limit + 2 else 2)
    return 3 * throttle + steer


def bench_kart(steps: int) -> tuple[float, float, int]:
    """Steps/s (wall, CPU) of one kart circuit env, and the number of episodes run."""
    rng = np.random.default_rng(0)
    return _run_single(make_kart_env({}), steps, lambda obs: kart_driver(obs, rng))


def bench_vec(k: int, steps: int, layout: str) -> tuple[float, float, float]:
    """Robot-steps/s (wall, CPU) and batch steps/s (CPU) for K robots."""
    vec = make_vec_env(k, {"layout": layout})
    seed = 0
    obs, _ = vec.reset(seeds=seed)
    robot_steps, batch_steps, clock = 0, 0, Clock()
    while robot_steps < steps:
        actions = heuristic(obs)
        with clock:
            obs, _, term, trunc, infos = vec.step(actions)
        robot_steps += int(infos["active"].sum())
        batch_steps += 1
        if (term | trunc).all():
            seed += k
            obs, _ = vec.reset(seeds=seed)
    vec.close()
    return robot_steps / clock.wall, robot_steps / clock.cpu, batch_steps / clock.cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000, help="robot steps per measurement")
    parser.add_argument("--layout", default="stage2")
    args = parser.parse_args()
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"python {platform.python_version()}, {platform.machine()}, {cores} core(s) visible, "
          f"load average {os.getloadavg()[0]:.2f}; layout {args.layout}")  # fmt: skip
    make_env().close()  # warm-up: imports, first client
    wall, cpu, episodes = bench_single(args.steps, args.layout)
    print(f"single env    : {cpu:7.0f} steps/s per CPU-second  ({wall:7.0f} wall)  "
          f"[{args.steps} steps, {episodes} episodes]")  # fmt: skip
    wall, cpu, episodes = bench_kart(args.steps)
    print(f"kart circuit  : {cpu:7.0f} steps/s per CPU-second  ({wall:7.0f} wall)  "
          f"[{args.steps} steps, {episodes} episodes]")  # fmt: skip
    for k in (1, 8, 32):
        wall, cpu, batches = bench_vec(k, args.steps, args.layout)
        print(f"vec env K={k:<3} : {cpu:7.0f} robot-steps/s per CPU-second  ({wall:7.0f} wall)  "
              f"[{batches:6.0f} batch steps/s]")  # fmt: skip


if __name__ == "__main__":
    main()
