"""Scripted policies for retro games (black boxes to certify, and baselines for tests).

``airstriker_pilot`` flies Airstriker-Genesis-v0 with the action list of
``campaigns/airstriker_cert.yaml`` (``idle, fire, fire_left, fire_right, left, right``): the
game shoots on a press of B, not while B is held, so the pilot taps fire about every other
step and drifts left and right at random. It is stochastic, reproducibly so: the harness seeds
its ``rng`` per rollout.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["AIRSTRIKER_ACTIONS", "SMK_ACTIONS", "airstriker_pilot", "smk_full_throttle"]

#: The action list the pilot expects (``scenario.params.actions``).
AIRSTRIKER_ACTIONS = (
    "idle=",
    "fire=B",
    "fire_left=B+LEFT",
    "fire_right=B+RIGHT",
    "left=LEFT",
    "right=RIGHT",
)

_P = np.array([0.25, 0.25, 0.15, 0.15, 0.1, 0.1])


def airstriker_pilot(
    obs: npt.NDArray[np.float32], rng: list[np.random.Generator]
) -> npt.NDArray[np.int64]:
    """One action index per observation row (``obs`` is the game's RAM variables)."""
    return np.array([int(g.choice(len(_P), p=_P)) for g in rng[: len(obs)]], dtype=np.int64)


#: The pad of ``campaigns/mariokart_cert.yaml``, shaped like the kart circuit's actions:
#: throttle (B accelerate, nothing, Y brake) x steering (left, straight, right).
SMK_ACTIONS = (
    "accel_left=B+LEFT", "accel=B", "accel_right=B+RIGHT",
    "coast_left=LEFT", "coast=", "coast_right=RIGHT",
    "brake_left=Y+LEFT", "brake=Y", "brake_right=Y+RIGHT",
)  # fmt: skip


def smk_full_throttle(
    obs: npt.NDArray[np.float32], rng: list[np.random.Generator]
) -> npt.NDArray[np.int64]:
    """A baseline Super Mario Kart driver: accelerate, steering at random now and then."""
    return np.array(
        [int(g.choice((0, 1, 2), p=(0.15, 0.7, 0.15))) for g in rng[: len(obs)]], dtype=np.int64
    )
