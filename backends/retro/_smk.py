"""The paper's racing reward for Super Mario Kart, read from the game's RAM variables.

``retro/SuperMarioKart-Snes-v0`` with ``reward: pre`` (or ``post``, or a mapping of terms)
returns the terms of :mod:`backends._racing` each step instead of the scenario's reward, from
the variables of our integration's ``data.json``:

- R_cp from ``checkpoint`` and ``lap``: one checkpoint for each step forward of the game's
  checkpoint counter within a lap, one for crossing the finish line (``lap`` advances; the game
  stores lap + 128). A jump of more than :data:`MAX_CHECKPOINT_STEP` in one step is not
  driving (the counter wrapping at the line, or a kart reversing across it) and earns nothing;
  going back to a checkpoint already passed earns nothing either.
- R_motion and R_speed from ``kart_speed`` (:data:`KPH_PER_UNIT` kph per unit, the same scale
  as ``campaigns/mariokart_cert.yaml``'s ``speed`` signal);
- R_road from ``surface``: off the road is any code but :data:`ROAD_CODE` (64);
- R_time per step; the finish bonus when the scenario ends the race (``lap`` past 129).

The addresses and the speed scale come from community RAM maps (``../shared/FACTS.md``) and
are not checked against the game here: we have no ROM. ``tests/backends/retro/test_smk_reward.py``
checks the computation on ``info``-shaped variables; ``docs/backends-retro.md`` says what
needs the game.
"""

from __future__ import annotations

from collections.abc import Mapping

from backends._params import reward_from_param
from backends._racing import RACING_REWARD_PRESETS, RacingReward, RacingRewardTerms, racing_reward
from harness.errors import BackendConfigError

__all__ = [
    "KPH_PER_UNIT",
    "MAX_CHECKPOINT_STEP",
    "RACING_GAMES",
    "REQUIRED_VARIABLES",
    "ROAD_CODE",
    "SmkRacingReward",
    "racing_preset",
]

#: Games whose ``reward`` parameter takes the racing presets.
RACING_GAMES = ("SuperMarioKart-Snes-v0",)
#: The RAM variables the reward reads.
REQUIRED_VARIABLES = ("checkpoint", "kart_speed", "lap", "surface")
KPH_PER_UNIT = 0.1
ROAD_CODE = 64
LAP_OFFSET = 128
MAX_CHECKPOINT_STEP = 3


def racing_preset(game: str, value: object) -> RacingReward:
    """The ``reward`` parameter of ``retro/<game>`` as racing terms, or a clear error.

    >>> racing_preset("SuperMarioKart-Snes-v0", "post").road_growth
    0.05
    """
    if game not in RACING_GAMES:
        raise BackendConfigError(
            f"parameter 'reward': retro game {game!r} has no reward presets (the scenario's "
            f"reward is used without one); presets exist for {list(RACING_GAMES)}"
        )
    if isinstance(value, Mapping) and "cp_spacing" in value:
        raise BackendConfigError(
            f"parameter 'reward' of retro game {game!r}: 'cp_spacing' is the kart circuit's "
            "checkpoint spacing; the game counts its own checkpoints"
        )
    try:
        return reward_from_param(RacingReward, value, RACING_REWARD_PRESETS)
    except BackendConfigError as err:
        raise BackendConfigError(f"parameter 'reward' of retro game {game!r}: {err}") from err


class SmkRacingReward:
    """One episode's racing reward: the best checkpoint reached and the steps off the road.

    >>> r = SmkRacingReward(RacingReward())
    >>> r.reset({"checkpoint": 0, "lap": 128, "kart_speed": 0, "surface": 64})
    >>> r.step({"checkpoint": 1, "lap": 128, "kart_speed": 500, "surface": 64}, False).cp
    1.0
    """

    def __init__(self, cfg: RacingReward) -> None:
        self.cfg = cfg
        self._lap = 0
        self._best = 0
        self._off = 0

    def reset(self, values: Mapping[str, float]) -> None:
        """Start an episode from the variables at the start line."""
        self._lap = int(values["lap"]) - LAP_OFFSET
        self._best = int(values["checkpoint"])
        self._off = 0

    def step(self, values: Mapping[str, float], finished: bool) -> RacingRewardTerms:
        """The terms of one step, from the variables after it."""
        lap, cp = int(values["lap"]) - LAP_OFFSET, int(values["checkpoint"])
        new = 0
        if lap > self._lap:
            new, self._lap, self._best = 1, lap, cp
        elif 0 < cp - self._best <= MAX_CHECKPOINT_STEP:
            new, self._best = cp - self._best, cp
        elif abs(cp - self._best) > MAX_CHECKPOINT_STEP:
            self._best = cp  # the counter wrapped or the kart reversed over the line
        self._off = self._off + 1 if int(values["surface"]) != ROAD_CODE else 0
        kph = abs(float(values["kart_speed"])) * KPH_PER_UNIT
        return racing_reward(
            self.cfg,
            new_checkpoints=new,
            speed_ms=kph / 3.6,
            off_steps=self._off,
            finished=finished,
        )
