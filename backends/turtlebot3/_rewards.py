"""Reward terms of the navigation task, before and after the ROVER verification feedback.

``pre`` is the turtlebot3_machine_learning reward the paper starts from (R_yaw + R_obstacle +
R_terminal); ``post`` is the Designers' answer to the verdict: a penalty on changes of angular
velocity (R_alpha, against the failed "No Sharp Turns" rule) and a stronger obstacle penalty
(against "Don't Linger Near an Obstacle"). Every term is a field of :class:`RewardConfig`, so
campaigns can also pass their own values.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from backends._params import reward_terms
from backends.turtlebot3._robot import FRONT_ANGLES

__all__ = [
    "POST",
    "PRE",
    "REWARD_PRESETS",
    "Outcome",
    "RewardConfig",
    "RewardTerms",
    "compute_reward",
    "obstacle_reward",
]


class Outcome(StrEnum):
    """How an episode stands after a step."""

    RUNNING = "running"
    GOAL = "goal"
    COLLISION = "collision"
    TIMEOUT = "timeout"
    GEOFENCE = "geofence"  # a real robot left its arena (never produced in simulation)


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the reward terms.

    Attributes:
        yaw_weight: factor on R_yaw = 1 - 2|heading|/pi.
        obstacle_scale: factor on R_obstacle (1 in ``pre``, larger in ``post``).
        obstacle_range: front rays closer than this (m) trigger R_obstacle.
        goal_reward: R_terminal at the goal.
        collision_penalty: R_terminal at a collision.
        timeout_penalty: R_terminal when the episode is truncated at ``max_steps``.
        ang_change_weight: k in R_alpha = -k * |omega_t - omega_(t-1)| (commanded, rad/s).
    """

    yaw_weight: float = 1.0
    obstacle_scale: float = 1.0
    obstacle_range: float = 0.5
    goal_reward: float = 100.0
    collision_penalty: float = -50.0
    timeout_penalty: float = -50.0
    ang_change_weight: float = 0.0

    def __post_init__(self) -> None:
        reward_terms(self)


PRE = RewardConfig()
POST = RewardConfig(obstacle_scale=2.0, ang_change_weight=0.25)
REWARD_PRESETS: Mapping[str, RewardConfig] = {"pre": PRE, "post": POST}


class RewardTerms(NamedTuple):
    """One step's reward, term by term (their sum is the reward)."""

    yaw: float
    obstacle: float
    terminal: float
    alpha: float

    @property
    def total(self) -> float:
        """The reward returned by ``step``."""
        return self.yaw + self.obstacle + self.terminal + self.alpha


def obstacle_reward(
    ranges: npt.NDArray[np.float64], angles: npt.NDArray[np.float64], within: float = 0.5
) -> float:
    """R_obstacle of turtlebot3_machine_learning: 0 unless a front ray is within ``within``.

    For the rays within range, weights proportional to cos^6(angle) + 0.1 (normalised to sum 1)
    favour obstacles straight ahead; the penalty is -(1 + 4 * sum w_i exp(-3 clip(r_i - 0.25,
    0.01, 3.5))), between -1 and about -5.

    >>> obstacle_reward(np.array([1.0, 2.0]), np.array([0.0, 0.5]))
    0.0
    >>> round(obstacle_reward(np.array([0.25]), np.array([0.0])), 3)
    -4.882
    """
    values: list[float] = ranges.tolist()
    near = [i for i, r in enumerate(values) if r < within]
    if not near:
        return 0.0
    # Few rays at most: plain floats are faster than numpy here.
    weights = _ray_weights(angles)
    total_w = total = 0.0
    for i in near:
        w = weights[i]
        total_w += w
        total += w * math.exp(-3.0 * min(max(values[i] - 0.25, 0.01), 3.5))
    return -(1.0 + 4.0 * total / total_w)


_WEIGHTS: dict[bytes, list[float]] = {}


def _ray_weights(angles: npt.NDArray[np.float64]) -> list[float]:
    """cos^6(angle) + 0.1 per ray, computed once per set of ray angles (the env's are fixed)."""
    key = angles.tobytes()
    found = _WEIGHTS.get(key)
    if found is None:
        if len(_WEIGHTS) >= 16:  # a bound, for callers with ever new angles
            _WEIGHTS.clear()
        found = _WEIGHTS[key] = [math.cos(a) ** 6 + 0.1 for a in angles.tolist()]
    return found


#: The :class:`RewardConfig` field that is R_terminal of each way an episode ends (a real robot
#: leaving its arena ends like a timeout); R_terminal is 0 while it runs.
_TERMINAL_TERM: Mapping[Outcome, str] = {
    Outcome.GOAL: "goal_reward",
    Outcome.COLLISION: "collision_penalty",
    Outcome.TIMEOUT: "timeout_penalty",
    Outcome.GEOFENCE: "timeout_penalty",
}


def compute_reward(
    cfg: RewardConfig,
    heading: float,
    front_ranges: npt.NDArray[np.float64],
    outcome: Outcome,
    ang_vel: float,
    prev_ang_vel: float,
    nearest: float | None = None,
) -> RewardTerms:
    """All reward terms of one step of the simulated or the real robot: R_yaw = 1 - 2|heading|/pi
    (+1 facing the goal, -1 facing away), R_obstacle, R_terminal and R_alpha.

    ``heading`` is the goal heading after the step, ``ang_vel`` and ``prev_ang_vel`` the
    commanded angular velocities of this step and the one before; ``nearest`` is
    ``front_ranges.min()`` when the caller has it (no ray within ``cfg.obstacle_range`` means
    no obstacle term to compute).

    >>> compute_reward(PRE, 0.0, np.full(24, 3.5), Outcome.COLLISION, 0.0, 0.0).total
    -49.0
    """
    field = _TERMINAL_TERM.get(outcome)
    terminal: float = 0.0 if field is None else getattr(cfg, field)
    if nearest is not None and nearest >= cfg.obstacle_range:
        obstacle = 0.0
    else:
        obstacle = obstacle_reward(front_ranges, FRONT_ANGLES, cfg.obstacle_range)
    return RewardTerms(
        cfg.yaw_weight * (1.0 - 2.0 * abs(heading) / math.pi),
        cfg.obstacle_scale * obstacle,
        terminal,
        -cfg.ang_change_weight * abs(ang_vel - prev_ang_vel),
    )
