"""Checks of backend parameters shared by every backend (one wording for every bad value)."""

from __future__ import annotations

import math

from harness.errors import BackendConfigError

__all__ = ["number"]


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
