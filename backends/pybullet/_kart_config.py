"""Validated parameters of the kart circuit env (what ``make_kart_env(params)`` accepts)."""

from __future__ import annotations

from dataclasses import dataclass

from backends._params import FromParams, integer, number, reward_from_param
from backends._racing import RACING_PRE, RACING_REWARD_PRESETS, RacingReward
from backends.pybullet._kart_track import CIRCUITS
from harness.errors import BackendConfigError
from harness.traces import MAX_STEPS

__all__ = ["KartConfig"]


@dataclass(frozen=True)
class KartConfig(FromParams):
    """Everything that defines the race, checked once at construction.

    Attributes:
        layout: circuit name (``"mario-circuit-1"``).
        laps: laps to finish the race.
        max_steps: steps before the episode is truncated.
        dt: control period (s): one action, one observation, one trace sample.
        substeps: physics steps per control period.
        reward: reward terms (preset name, mapping or :class:`~backends._racing.RacingReward`).
        start_jitter: half-range of the start's lateral offset (m), drawn from the seed; the
            start heading varies by ``start_jitter / 20`` rad.
        stall_steps: the race ends (outcome ``stalled``) when the kart has passed no new
            checkpoint for this many steps: stuck against a wall, stopped or driving the
            wrong way. ``max_steps`` or more turns this off.

    >>> KartConfig.from_params({"reward": "post"}).reward.road_weight
    1.0
    """

    CONFIGURES = "the kart circuit env"

    layout: str = "mario-circuit-1"
    laps: int = 1
    max_steps: int = 900
    dt: float = 0.1
    substeps: int = 2
    reward: RacingReward = RACING_PRE
    start_jitter: float = 2.0
    stall_steps: int = 40

    def __post_init__(self) -> None:
        if self.layout not in CIRCUITS:
            raise BackendConfigError(
                f"unknown kart layout {self.layout!r}; expected one of {list(CIRCUITS)}"
            )
        limits = (("laps", 20), ("max_steps", MAX_STEPS), ("substeps", 20), ("stall_steps", 10**7))
        for name, high in limits:
            integer(name, getattr(self, name), high=high)
        object.__setattr__(self, "dt", number("dt", self.dt, low=0.0, high=1.0))
        jitter = number("start_jitter", self.start_jitter, low=0.0, high=5.0, low_open=False)
        object.__setattr__(self, "start_jitter", jitter)
        object.__setattr__(
            self, "reward", reward_from_param(RacingReward, self.reward, RACING_REWARD_PRESETS)
        )
