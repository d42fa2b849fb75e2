"""Test backends: the real PyBullet TurtleBot3 env, failing once or holding once when armed."""

from __future__ import annotations

import time
from typing import Any

import gymnasium

from tests.harness.execution import policies


class FailsOnceAtStepThree(gymnasium.Wrapper):
    """Raises a plain RuntimeError (not a HarnessError) at step 3 while ``sim-fault`` is armed."""

    def reset(self, *, seed: int | None = None, options: Any = None) -> Any:
        self._steps = 0
        return self.env.reset(seed=seed, options=options)

    def step(self, action: Any) -> Any:
        self._steps += 1
        if self._steps == 3 and policies._claim("sim-fault"):
            raise RuntimeError("simulated simulator fault")
        return self.env.step(action)


def make_env(params: Any = None) -> gymnasium.Env:
    from backends.pybullet import make_env as make_turtlebot

    return FailsOnceAtStepThree(make_turtlebot(params))


class HoldsOnceArmed(gymnasium.Wrapper):
    """While ``hold`` is armed, the first step writes ``held`` into the markers folder and
    never returns: the process running it can be killed mid-run, whatever the machine's speed."""

    def step(self, action: Any) -> Any:
        if policies._claim("hold"):
            (policies.MARKERS / "held").write_text("held\n")
            while True:
                time.sleep(3600)
        return self.env.step(action)


def make_holding_env(params: Any = None) -> gymnasium.Env:
    from backends.pybullet import make_env as make_turtlebot

    return HoldsOnceArmed(make_turtlebot(params))


class Endless(gymnasium.Env[Any, Any]):
    """A backend whose episodes never end (no goal, no collision, no step limit)."""

    def __init__(self, params: Any = None) -> None:
        import numpy as np

        self.observation_space = gymnasium.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.action_space = gymnasium.spaces.Discrete(5)
        self.dt = 0.1
        self._obs = np.zeros(2, dtype=np.float32)
        self._steps = 0

    def _info(self) -> dict[str, Any]:
        return {"signals": {"t": self._steps * self.dt}, "outcome": "running"}

    def reset(self, *, seed: int | None = None, options: Any = None) -> Any:
        super().reset(seed=seed)
        self._steps = 0
        return self._obs, self._info()

    def step(self, action: Any) -> Any:
        self._steps += 1
        return self._obs, 0.0, False, False, self._info()


def make_endless_env(params: Any = None) -> gymnasium.Env:
    return Endless(params)
