"""Checks of backend parameters shared by every backend (one wording for every bad value)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any, ClassVar, Self, TypeVar

from harness.errors import BackendConfigError

__all__ = ["FromParams", "integer", "number", "reward_from_param", "reward_terms"]

_Reward = TypeVar("_Reward")


class FromParams:
    """A frozen config dataclass built from a campaign's ``params``: unknown keys are an error.

    A subclass names what it configures in ``CONFIGURES`` (for the message).
    """

    CONFIGURES: ClassVar[str]

    @classmethod
    def accepted(cls) -> tuple[str, ...]:
        """Names of the accepted parameters."""
        return tuple(f.name for f in dataclasses.fields(cls))  # type: ignore[arg-type]

    @classmethod
    def from_params(cls, params: Mapping[str, object] | None = None) -> Self:
        """Build from a campaign's ``params`` mapping.

        Raises:
            BackendConfigError: naming the unknown keys and the accepted ones.
        """
        params = dict(params or {})
        unknown = sorted(str(k) for k in params if k not in cls.accepted())
        if unknown:
            raise BackendConfigError(
                f"unknown parameter(s) {unknown} for {cls.CONFIGURES}; "
                f"accepted: {list(cls.accepted())}"
            )
        return cls(**params)


def integer(name: str, value: object, *, low: int = 1, high: int | None = None) -> int:
    """``value`` as an integer in ``[low, high]`` (no upper bound when ``high`` is ``None``).

    >>> integer("laps", 3, high=20)
    3

    Raises:
        BackendConfigError: naming the parameter, the range and the value found.
    """
    if (
        isinstance(value, bool)
        or not isinstance(value, int)
        or value < low
        or (high is not None and value > high)
    ):
        if high is not None:
            kind = f"an integer in [{low}, {high}]"
        else:
            kind = "a positive integer" if low == 1 else f"an integer >= {low}"
        raise BackendConfigError(f"parameter {name!r} must be {kind}, found {value!r}")
    return value


def number(name: str, value: object, *, low: float, high: float, low_open: bool = True) -> float:
    """``value`` as a finite float in ``(low, high]`` (``[low, high]`` when not ``low_open``).

    >>> number("dt", 0.1, low=0.0, high=1.0)
    0.1

    Raises:
        BackendConfigError: naming the parameter, the range and the value found.
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise BackendConfigError(f"parameter {name!r} must be a number, found {value!r}")
    v = float(value)
    too_low = v <= low if low_open else v < low
    if not math.isfinite(v) or too_low or v > high:
        bracket = "(" if low_open else "["
        raise BackendConfigError(
            f"parameter {name!r} must be in {bracket}{low}, {high}], found {value!r}"
        )
    return v


def reward_terms(terms: Any, *, nonnegative: bool = False) -> None:
    """Check every field of a frozen reward dataclass is a finite number, and store it as float.

    Called from the dataclass's ``__post_init__``; ``nonnegative`` also refuses negative terms
    (weights that a preset subtracts).

    Raises:
        BackendConfigError: naming the term and the value found.
    """
    for f in dataclasses.fields(terms):
        value = getattr(terms, f.name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise BackendConfigError(f"reward term {f.name!r} must be a number, found {value!r}")
        if not math.isfinite(value) or (nonnegative and value < 0):
            rule = "finite and >= 0" if nonnegative else "finite"
            raise BackendConfigError(f"reward term {f.name!r} must be {rule}, found {value!r}")
        object.__setattr__(terms, f.name, float(value))


def reward_from_param(
    kind: type[_Reward], value: object, presets: Mapping[str, _Reward]
) -> _Reward:
    """The ``reward`` parameter as ``kind``: a preset name, a mapping of terms (starting from
    the preset named by its key ``preset``, ``pre`` by default), or a ``kind`` value.

    >>> from backends.turtlebot3 import REWARD_PRESETS, RewardConfig
    >>> terms = {"preset": "post", "goal_reward": 10}
    >>> reward_from_param(RewardConfig, terms, REWARD_PRESETS).goal_reward
    10.0

    Raises:
        BackendConfigError: naming the unknown preset or terms and the accepted ones.
    """
    if isinstance(value, kind):
        return value
    if isinstance(value, str):
        if value not in presets:
            raise BackendConfigError(
                f"unknown reward preset {value!r}; expected one of {sorted(presets)} "
                "or a mapping of reward terms"
            )
        return presets[value]
    if isinstance(value, Mapping):
        terms = dict(value)
        base = reward_from_param(kind, terms.pop("preset", "pre"), presets)
        names = [f.name for f in dataclasses.fields(kind)]  # type: ignore[arg-type]
        unknown = sorted(str(k) for k in terms if k not in names)
        if unknown:
            raise BackendConfigError(
                f"unknown reward term(s) {unknown}; accepted: {['preset', *names]}"
            )
        return dataclasses.replace(base, **terms)  # type: ignore[type-var]
    raise BackendConfigError(
        f"reward must be {', '.join(map(repr, presets))} or a mapping of reward terms, "
        f"found {value!r}"
    )
