"""What every TurtleBot3 navigation env shares: signal units, the action decoder, the spaces.

The PyBullet env and the real-robot env (``backends.robot``) both import these, so the shipped
policies see the same observation and action spaces and the rules the same signals and units.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from backends.turtlebot3._robot import ACTION_ANG_VELS, BURGER, OBS_SIZE
from harness.errors import PolicyError

if TYPE_CHECKING:
    import gymnasium

__all__ = ["MAX_GOAL_DIST", "SIGNAL_UNITS", "action_index", "action_space", "observation_space"]

#: Unit of every signal in ``info["signals"]``; "1" marks dimensionless values (flags, index).
SIGNAL_UNITS: Mapping[str, str] = {
    "t": "s",
    "x": "m",
    "y": "m",
    "yaw": "rad",
    "yaw_rate": "rad/s",
    "lin_vel": "m/s",
    "ang_vel": "rad/s",
    "goal_dist": "m",
    "goal_heading": "rad",
    "obstacle_dist": "m",
    "clearance": "m",
    "collided": "1",
    "goal_reached": "1",
    "action": "1",
}

#: Upper bound on the goal distance in the observation (the arena diagonal is 6.65 m).
MAX_GOAL_DIST = 10.0


def action_index(action: object) -> int:
    """The action as an index into ``ACTION_ANG_VELS``, or a :class:`PolicyError` naming it.

    >>> action_index(np.int64(2))
    2
    """
    if type(action) is int and 0 <= action < len(ACTION_ANG_VELS):  # the common case, first
        return action
    if isinstance(action, bool | np.bool_):
        raise PolicyError(
            f"action must be an integer in 0..{len(ACTION_ANG_VELS) - 1}, found {action!r}"
        )
    if isinstance(action, np.ndarray) and action.shape == () and action.dtype.kind in "iu":
        action = action.item()
    if not isinstance(action, int | np.integer) or not 0 <= int(action) < len(ACTION_ANG_VELS):
        raise PolicyError(
            f"action must be an integer in 0..{len(ACTION_ANG_VELS) - 1} (Discrete(5): angular "
            f"velocity {list(ACTION_ANG_VELS)} rad/s), found {action!r} ({type(action).__name__})"
        )
    return int(action)


def observation_space() -> gymnasium.spaces.Box:
    """24 ranges in [0, 3.5] m, goal distance in [0, 10] m, goal heading in [-pi, pi] rad."""
    import gymnasium

    low = np.zeros(OBS_SIZE, dtype=np.float32)
    high = np.full(OBS_SIZE, BURGER.range_max, dtype=np.float32)
    high[-2] = MAX_GOAL_DIST
    low[-1], high[-1] = -np.pi, np.pi
    return gymnasium.spaces.Box(low=low, high=high, dtype=np.float32)


def action_space() -> gymnasium.spaces.Discrete:
    """``Discrete(5)``: one angular velocity of ``ACTION_ANG_VELS`` each."""
    import gymnasium

    return gymnasium.spaces.Discrete(len(ACTION_ANG_VELS))
