"""``TurtleBot3NavEnv``: the turtlebot3_machine_learning navigation task as a gymnasium env."""

from __future__ import annotations

from collections.abc import Collection, Mapping
from typing import Any

import gymnasium
import numpy as np
import numpy.typing as npt

from backends.pybullet._config import NavConfig
from backends.pybullet._episode import RobotEpisode, TaskProperties, nav_population
from backends.pybullet._physics import PhysicsWorlds
from backends.turtlebot3._robot import ACTION_ANG_VELS, FRONT_ANGLES
from backends.turtlebot3._task import observation_space
from harness.campaign import ScenarioPopulation
from harness.errors import BackendConfigError

__all__ = ["TurtleBot3NavEnv"]


class TurtleBot3NavEnv(TaskProperties, gymnasium.Env[npt.NDArray[np.float32], np.int64]):
    """A TurtleBot3 Burger driving to a goal in a ROBOTIS stage arena, simulated in PyBullet.

    Observation: 24 front lidar ranges (right to left over 180 degrees), goal distance, goal
    heading (float32). Action: ``Discrete(5)``, angular velocity
    ``(1.5, 0.75, 0, -0.75, -1.5)`` rad/s at constant linear velocity ``lin_vel``. The episode
    terminates at the goal or a collision and is truncated after ``max_steps``.

    ``info["signals"]`` (at reset and every step) holds the trace sample, ``info["outcome"]``
    one of ``running``, ``goal``, ``collision``, ``timeout``. ``reset(options=...)`` accepts
    ``goal=(x, y)``, ``start=(x, y)`` and ``start_yaw`` (rad).

    Keyword arguments are the fields of :class:`NavConfig`; ``reward`` may be ``"pre"``,
    ``"post"``, a mapping of terms or a :class:`RewardConfig`.
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 - gymnasium's convention

    def __init__(self, render_mode: str | None = None, **params: object) -> None:
        if render_mode is not None:
            raise BackendConfigError(
                f"render_mode {render_mode!r} is not supported; the env runs headless (None)"
            )
        self.config = NavConfig.from_params(params)
        self.render_mode = None
        self.observation_space = observation_space()  # type: ignore[assignment]
        self.action_space = gymnasium.spaces.Discrete(len(ACTION_ANG_VELS))
        self._episode = RobotEpisode(self.config)
        self._world = PhysicsWorlds(self._episode.layout, 1)

    @property
    def goal(self) -> tuple[float, float]:
        """The current episode's goal (x, y) in metres."""
        return self._episode.goal

    def scenario_population(self, varied: Collection[str]) -> ScenarioPopulation:
        """What each rollout's seed draws (the goal cell) and what is fixed, when the reset
        options ``varied`` are set per rollout (``harness.campaign.ScenarioPopulation``)."""
        return nav_population(self.config, varied)

    def reset(
        self, *, seed: int | None = None, options: Mapping[str, object] | None = None
    ) -> tuple[npt.NDArray[np.float32], dict[str, Any]]:
        """Start an episode at the start pose, with a goal drawn from the seed (or given)."""
        super().reset(seed=seed)
        ep = self._episode
        pose = ep.reset(self.np_random, options)
        self._world.place(0, pose, 0.0)
        ranges = self._world.scan((0,), (pose,), FRONT_ANGLES)[0]
        return ep.observe_reset(ranges, self._world.clearance(0))

    def step(
        self, action: object
    ) -> tuple[npt.NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Drive one control period with the action's angular velocity."""
        ep = self._episode
        pose = ep.propose(action)
        self._world.place(0, pose, ep.pending_time)
        ranges = self._world.scan((0,), (pose,), FRONT_ANGLES)[0]
        r = ep.commit(ranges, self._world.clearance(0))
        return r.obs, r.reward, r.terminated, r.truncated, r.info

    def close(self) -> None:
        """Release the PyBullet client."""
        self._world.close()
        super().close()
