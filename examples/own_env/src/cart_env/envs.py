"""The cart env and its factory.

A cart on a straight rail between two walls at ``-wall`` and ``+wall`` (m) is pushed left, not
at all, or right (``Discrete(3)``) and must come to rest at ``target`` (m). Observation
(float32): position error ``x - target`` (m), velocity (m/s), distance to the nearer wall (m).

rover-harness reads, besides the Gymnasium API:

* ``info["signals"]`` at reset and every step: the sample its rules are evaluated on;
  ``signal_units`` names each signal's unit and ``dt`` the time between two samples.
* ``info["outcome"]``: ``running`` until the episode ends, then this env's own names:
  ``docked`` (at rest within 5 cm of the target), ``crashed`` (hit a wall) or ``timeout``.
* ``reset_options``: the options ``reset(options=...)`` reads, which a campaign may vary.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np

#: The factory's parameters (``scenario.params`` of a campaign, ``--param`` of ``train``).
DEFAULTS: dict[str, Any] = {"wall": 2.0, "max_steps": 200, "dt": 0.1, "reward": "shaped"}

#: Rewards ``train --reward NAME`` may name.
REWARDS = ("shaped", "sparse")

PUSH = (-1.0, 0.0, 1.0)  # m/s^2 for actions 0, 1, 2
FRICTION = 0.2  # 1/s


class CartDockEnv(gymnasium.Env[np.ndarray, np.int64]):
    """One cart; ``make_cart(params)`` builds it."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 - gymnasium's convention

    #: What ``reset(options=...)`` reads: ``start`` and ``target`` positions (m).
    reset_options = ("start", "target")

    def __init__(self, *, wall: float, max_steps: int, dt: float, reward: str) -> None:
        if reward not in REWARDS:
            raise ValueError(f"cart: unknown reward {reward!r}; this env names {list(REWARDS)}")
        self.wall, self.max_steps, self.dt, self.reward = float(wall), int(max_steps), dt, reward
        high = np.array([2 * self.wall, 10.0, self.wall], dtype=np.float32)
        self.observation_space = gymnasium.spaces.Box(-high, high, dtype=np.float32)
        self.action_space = gymnasium.spaces.Discrete(len(PUSH))
        self.signal_units = {"t": "s", "x": "m", "speed": "m/s", "error": "m", "margin": "m"}

    def reset(
        self, *, seed: int | None = None, options: Mapping[str, object] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)  # self.np_random: the only source of randomness
        opts = dict(options or {})
        unknown = sorted(set(opts) - set(self.reset_options))
        if unknown:
            raise ValueError(f"cart: unknown reset option(s) {unknown}")
        limit = self.wall - 0.5
        self.x = float(opts.get("start", self.np_random.uniform(-limit, limit)))  # type: ignore[arg-type]
        self.target = float(opts.get("target", 0.0))  # type: ignore[arg-type]
        if not (abs(self.x) <= limit and abs(self.target) <= limit):
            raise ValueError(f"cart: start and target must lie within +-{limit} m")
        self.v, self.steps, self.outcome = 0.0, 0, "running"
        return self._obs(), self._info()

    def step(self, action: np.int64) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        before = abs(self.x - self.target)
        self.v += (PUSH[int(action)] - FRICTION * self.v) * self.dt
        self.x += self.v * self.dt
        self.steps += 1
        if abs(self.x) >= self.wall:
            self.outcome = "crashed"
        elif abs(self.x - self.target) < 0.05 and abs(self.v) < 0.05:
            self.outcome = "docked"
        elif self.steps >= self.max_steps:
            self.outcome = "timeout"
        reward = {"docked": 10.0, "crashed": -10.0}.get(self.outcome, 0.0)
        if self.reward == "shaped":
            reward += before - abs(self.x - self.target)
        terminated = self.outcome in ("docked", "crashed")
        return self._obs(), reward, terminated, self.outcome == "timeout", self._info()

    def _obs(self) -> np.ndarray:
        margin = self.wall - abs(self.x)
        return np.array([self.x - self.target, self.v, margin], dtype=np.float32)

    def _info(self) -> dict[str, Any]:
        signals = {
            "t": self.steps * self.dt,
            "x": self.x,
            "speed": abs(self.v),
            "error": abs(self.x - self.target),
            "margin": self.wall - abs(self.x),
        }
        return {"signals": signals, "outcome": self.outcome}


def make_cart(params: Mapping[str, object]) -> CartDockEnv:
    """The factory rover-harness calls with a campaign's ``scenario.params`` (a mapping)."""
    unknown = sorted(set(params) - set(DEFAULTS))
    if unknown:
        raise ValueError(f"cart: unknown parameter(s) {unknown}; accepted: {sorted(DEFAULTS)}")
    return CartDockEnv(**{**DEFAULTS, **params})  # type: ignore[arg-type]
