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


class FailsAtStepThree(gymnasium.Wrapper):
    """Raises a plain RuntimeError (not a HarnessError) at step 3 of every episode."""

    def reset(self, *, seed: int | None = None, options: Any = None) -> Any:
        self._steps = 0
        return self.env.reset(seed=seed, options=options)

    def step(self, action: Any) -> Any:
        self._steps += 1
        if self._steps == 3:
            raise RuntimeError("simulated simulator fault, every time")
        return self.env.step(action)


def make_failing_env(params: Any = None) -> gymnasium.Env:
    from backends.pybullet import make_env as make_turtlebot

    return FailsAtStepThree(make_turtlebot(params))


class LosesTheLinkAtStepThree(gymnasium.Wrapper):
    """Raises the robot backend's RobotLinkError at step 3 of every episode (a robot that
    stopped answering)."""

    def reset(self, *, seed: int | None = None, options: Any = None) -> Any:
        self._steps = 0
        return self.env.reset(seed=seed, options=options)

    def step(self, action: Any) -> Any:
        from harness.errors import RobotLinkError

        self._steps += 1
        if self._steps == 3:
            raise RobotLinkError("tb3: the link is lost (no odometry for 0.5 s)")
        return self.env.step(action)


def make_link_losing_env(params: Any = None) -> gymnasium.Env:
    from backends.pybullet import make_env as make_turtlebot

    return LosesTheLinkAtStepThree(make_turtlebot(params))


class DeclaresBadly(gymnasium.Wrapper):
    """The TurtleBot3 env whose population declaration raises."""

    def scenario_population(self, varied: Any) -> Any:
        raise RuntimeError("no idea what I draw")


def make_badly_declaring_env(params: Any = None) -> gymnasium.Env:
    from backends.pybullet import make_env as make_turtlebot

    return DeclaresBadly(make_turtlebot(params))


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
