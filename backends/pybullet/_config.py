"""Validated parameters of the navigation env (what ``make_env(params)`` accepts)."""

from __future__ import annotations

from dataclasses import dataclass

from backends._params import FromParams, integer, number, reward_from_param
from backends.pybullet._world import DEFAULT_LAYOUT, get_layout
from backends.turtlebot3._rewards import PRE, REWARD_PRESETS, RewardConfig
from backends.turtlebot3._robot import BURGER
from harness.traces import MAX_STEPS

__all__ = ["NavConfig"]


@dataclass(frozen=True)
class NavConfig(FromParams):
    """Everything that defines the task, checked once at construction.

    Attributes:
        layout: arena name (see ``LAYOUTS``).
        max_steps: steps before the episode is truncated (the paper's 800-timestep budget).
        lin_vel: constant commanded linear velocity (m/s), at most the Burger's 0.22.
        dt: control period (s): one action, one observation, one trace sample.
        reward: reward terms (preset name or mapping accepted by ``from_params``).
        goal_radius: the goal counts as reached closer than this (m).
        collision_range: a collision is any range closer than this (m) from the lidar axis.
        goal_clearance: drawn goals keep at least this distance (m) from obstacle surfaces.
        min_goal_distance: drawn goals lie at least this far (m) from the start.

    >>> NavConfig.from_params({"layout": "empty", "reward": "post"}).reward.obstacle_scale
    2.0
    """

    CONFIGURES = "the TurtleBot3 navigation env"

    layout: str = DEFAULT_LAYOUT
    max_steps: int = 800
    lin_vel: float = 0.15
    dt: float = 0.1
    reward: RewardConfig = PRE
    goal_radius: float = 0.20
    collision_range: float = 0.15
    goal_clearance: float = 0.30
    min_goal_distance: float = 0.50

    def __post_init__(self) -> None:
        get_layout(self.layout)
        integer("max_steps", self.max_steps, high=MAX_STEPS)
        checks = {
            "lin_vel": (0.0, BURGER.max_lin_vel, False),
            "dt": (0.0, 10.0, True),
            "goal_radius": (0.0, 2.0, True),
            "collision_range": (0.0, 1.0, False),
            "goal_clearance": (0.0, 1.0, False),
            "min_goal_distance": (0.0, 4.0, False),
        }
        for name, (low, high, low_open) in checks.items():
            value = number(name, getattr(self, name), low=low, high=high, low_open=low_open)
            object.__setattr__(self, name, value)
        object.__setattr__(
            self, "reward", reward_from_param(RewardConfig, self.reward, REWARD_PRESETS)
        )
