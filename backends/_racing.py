"""The racing reward terms after the paper's racing study (Eq. 1 and its post-verification change).

One definition for both racing backends: the PyBullet kart circuit (``pybullet/kart-circuit``)
and Super Mario Kart through stable-retro (``retro/SuperMarioKart-Snes-v0``, terms read from
the game's RAM variables: ``backends.retro._smk``).

pre  = R_cp + R_motion + R_road + R_time
post = R_cp + R_motion + up R_road + up R_speed

- R_cp: ``cp_weight`` for every new checkpoint passed (on the kart circuit checkpoints stand
  every ``cp_spacing`` m along the centre line; the game has its own); passing one again after
  reversing earns nothing.
- R_motion: ``-motion_weight`` per step slower than ``motion_min_speed`` (m/s).
- R_road: ``-(road_weight + road_growth * n)`` per step off the road, ``n`` the steps since the
  kart left it: the post preset's "larger penalty when the car left the track for extended
  periods".
- R_time: ``-time_weight`` per step (shorter laps).
- R_speed: ``-speed_weight`` per kph above ``speed_limit_kph`` (0 in the pre preset).
- finishing the race adds ``finish_bonus``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

from backends._params import reward_terms
from harness.errors import BackendConfigError

__all__ = [
    "RACING_POST",
    "RACING_PRE",
    "RACING_REWARD_PRESETS",
    "RacingReward",
    "RacingRewardTerms",
    "racing_reward",
]


@dataclass(frozen=True)
class RacingReward:
    """Weights of the reward terms (see the module docstring)."""

    cp_weight: float = 1.0
    cp_spacing: float = 5.0
    motion_weight: float = 0.5
    motion_min_speed: float = 2.0
    road_weight: float = 0.2
    road_growth: float = 0.0
    time_weight: float = 0.1
    speed_weight: float = 0.0
    speed_limit_kph: float = 90.0
    finish_bonus: float = 10.0

    def __post_init__(self) -> None:
        reward_terms(self, nonnegative=True)
        if self.cp_spacing <= 0:
            raise BackendConfigError(
                f"reward term 'cp_spacing' must be > 0, found {self.cp_spacing}"
            )


class RacingRewardTerms(NamedTuple):
    """One step's reward, term by term (``info["reward_terms"]``)."""

    cp: float
    motion: float
    road: float
    time: float
    speed: float
    finish: float

    @property
    def total(self) -> float:
        return self.cp + self.motion + self.road + self.time + self.speed + self.finish


def racing_reward(
    cfg: RacingReward,
    *,
    new_checkpoints: int,
    speed_ms: float,
    off_steps: int,
    finished: bool,
) -> RacingRewardTerms:
    """The terms of one step; ``off_steps`` counts the consecutive steps off the road (0 on it).

    >>> terms = racing_reward(RACING_POST, new_checkpoints=1, speed_ms=25.0, off_steps=0,
    ...                       finished=False)
    >>> terms.speed
    -1.0
    """
    kph = 3.6 * speed_ms
    road = -(cfg.road_weight + cfg.road_growth * (off_steps - 1)) if off_steps > 0 else 0.0
    return RacingRewardTerms(
        cp=cfg.cp_weight * new_checkpoints,
        motion=-cfg.motion_weight if speed_ms < cfg.motion_min_speed else 0.0,
        road=road,
        time=-cfg.time_weight,
        speed=-cfg.speed_weight * max(0.0, kph - cfg.speed_limit_kph),
        finish=cfg.finish_bonus if finished else 0.0,
    )


RACING_PRE = RacingReward()
RACING_POST = RacingReward(
    road_weight=1.0, road_growth=0.05, time_weight=0.0, speed_weight=0.2, speed_limit_kph=85.0
)
RACING_REWARD_PRESETS: Mapping[str, RacingReward] = {"pre": RACING_PRE, "post": RACING_POST}
