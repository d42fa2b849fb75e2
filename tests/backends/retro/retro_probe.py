"""Checks that need an emulator, each run in a fresh process (one emulator per process).

``python tests/backends/retro/retro_probe.py NAME`` prints one JSON object on its last line.
"""

from __future__ import annotations

import json
import sys

import numpy as np

ACTIONS = ["idle=", "fire=B", "fire_left=B+LEFT", "fire_right=B+RIGHT", "left=LEFT", "right=RIGHT"]
PARAMS = {
    "actions": ACTIONS,
    "max_steps": 60,
    "noop_max": 30,
    "signals": ["firing: button(B) 1", "score_rate: rate(score) 1/s", "alive: not_in(lives, 0) 1"],
}


def _episode(env, seed: int) -> list[list[float]]:
    env.reset(seed=seed)
    rows = []
    rng = np.random.default_rng(seed)
    for _ in range(60):
        _, _, term, trunc, info = env.step(int(rng.integers(6)))
        rows.append(list(info["signals"].values()))
        if term or trunc:
            break
    return rows


def check() -> dict[str, object]:
    from gymnasium.utils.env_checker import check_env

    from harness.errors import BackendError
    from harness.registry import make_env

    env = make_env("retro/Airstriker-Genesis-v0", PARAMS)
    out: dict[str, object] = {"variables": list(env.variables), "dt": env.dt}
    out["units"] = env.signal_units
    check_env(env)
    _, info = env.reset(seed=3)
    out["reset_signals"] = info["signals"]
    a = _episode(env, 11)
    out["same_seed_identical"] = a == _episode(env, 11)
    out["other_seed_differs"] = a != _episode(env, 12)
    out["steps"] = len(a)
    try:
        make_env("retro/Airstriker-Genesis-v0", PARAMS)
        out["second"] = "created"
    except BackendError as err:
        out["second"] = str(err)
    env.close()
    again = make_env("retro/Airstriker-Genesis-v0", PARAMS)
    out["after_close"] = again.reset(seed=0)[1]["outcome"]
    again.close()
    return out


def stable_actions() -> dict[str, object]:
    from harness.registry import make_env

    out: dict[str, object] = {}
    for kind in ("discrete", "multi_discrete", "filtered"):
        env = make_env("retro/Airstriker-Genesis-v0", {"actions": kind, "max_steps": 5})
        env.reset(seed=0)
        env.step(env.action_space.sample())
        out[kind] = str(env.action_space)
        env.close()
    return out


if __name__ == "__main__":
    result = {"check": check, "stable_actions": stable_actions}[sys.argv[1]]()
    print(json.dumps(result, default=str))
