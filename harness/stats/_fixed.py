"""Fixed-N designs: the exact binomial test the Clopper–Pearson bound implies, and its size.

A fixed design runs N rollouts and certifies a requirement when the one-sided Clopper–Pearson
lower bound of ``k/N`` reaches θ. That bound reaches θ exactly when ``P(Bin(N, θ) ≥ k) ≤ α``
(the Beta–binomial identity), so the design certifies when ``k`` reaches the critical count
``c(N)``, and its power at a true rate p is ``P(Bin(N, p) ≥ c(N))``, with no approximation.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = [
    "FixedPlan",
    "PowerDips",
    "critical_passes",
    "fixed_n",
    "fixed_power",
    "least_n_for_power",
    "power_dips",
    "zero_failure_n",
]

#: The largest N the planners look at (the campaign file's own limit).
MAX_N = 1_000_000


class FixedPlan(NamedTuple):
    """The fixed N a requirement needs, and what it gives at the expected rate."""

    n: int
    critical: int  # passes needed among the n rollouts
    power: float  # P(certify) at the expected rate


def zero_failure_n(threshold: float, confidence: float) -> int:
    """The smallest N a fixed design can pass at all (every rollout passing): ⌈ln α / ln θ⌉.

    >>> zero_failure_n(0.99, 0.95), zero_failure_n(0.9, 0.95), zero_failure_n(0.999, 0.95)
    (299, 29, 2995)
    """
    check_rate(threshold, confidence)
    return math.ceil(math.log(1.0 - confidence) / math.log(threshold) - 1e-12)


def critical_passes(n: np.ndarray | int, threshold: float, confidence: float) -> np.ndarray:
    """Passes out of ``n`` that certify (``n + 1`` where none do): min c with P(Bin(n,θ) ≥ c) ≤ α.

    >>> int(critical_passes(299, 0.99, 0.95)), int(critical_passes(298, 0.99, 0.95))
    (299, 299)
    """
    from scipy.stats import binom

    check_rate(threshold, confidence)
    n_ = np.asarray(n, dtype=np.int64)
    alpha = 1.0 - confidence
    c = np.asarray(binom.ppf(1.0 - alpha, n_, threshold), dtype=np.int64) + 1
    # ppf works in floating point: step c to the exact boundary of the tail condition
    for _ in range(3):
        over = binom.sf(c - 1, n_, threshold) > alpha
        c = np.where(over, c + 1, c)
        under = (c > 0) & (binom.sf(c - 2, n_, threshold) <= alpha)
        c = np.where(under, c - 1, c)
    return np.minimum(c, n_ + 1)


def fixed_power(
    n: np.ndarray | int, threshold: float, confidence: float, rate: float
) -> np.ndarray:
    """P(certify) of the fixed-N design when the true rate is ``rate``.

    >>> round(float(fixed_power(299, 0.99, 0.95, 1.0)), 6)
    1.0
    """
    from scipy.stats import binom

    c = critical_passes(n, threshold, confidence)
    return np.asarray(binom.sf(c - 1, np.asarray(n), rate), dtype=np.float64)


def fixed_n(threshold: float, confidence: float, expected: float, power: float) -> FixedPlan:
    """The smallest N whose fixed design certifies with probability ≥ ``power`` at ``expected``.

    Raises:
        ValueError: ``expected`` is not above ``threshold`` (no N gives the power), or no
            N up to one million does.

    >>> fixed_n(0.99, 0.95, 1.0, 0.8).n
    299
    >>> fixed_n(0.9, 0.95, 0.97, 0.8)
    FixedPlan(n=76, critical=73, power=0.805...)
    """
    check_rate(threshold, confidence)
    check_power(threshold, expected, power)
    start = max(
        zero_failure_n(threshold, confidence),
        least_n_for_power(threshold, confidence, expected, power),
    )
    block = 256
    while start <= MAX_N:
        ns = np.arange(start, min(start + block, MAX_N + 1))
        got = fixed_power(ns, threshold, confidence, expected)
        hit = np.flatnonzero(got >= power)
        if hit.size:
            n = int(ns[hit[0]])
            return FixedPlan(n, int(critical_passes(n, threshold, confidence)), float(got[hit[0]]))
        start, block = start + block, block * 2
    raise ValueError(f"no fixed N up to {MAX_N} reaches power {power} at rate {expected}")


class PowerDips(NamedTuple):
    """Where a fixed design's power falls below the target again after first reaching it.

    The power is a sawtooth in N: each time the critical count steps up, it drops. ``stable``
    is the smallest N from which the power stays at or above the target for every N up to
    ``checked_to``; ``dips`` are the N between the first one reaching the target and
    ``stable`` whose power is below it, ``lowest`` the lowest power among them.
    """

    stable: int
    dips: tuple[int, ...]
    lowest: float | None
    checked_to: int


def power_dips(
    threshold: float, confidence: float, expected: float, power: float, *, first: int | None = None
) -> PowerDips:
    """The N from which a fixed design's power stays at or above ``power`` at ``expected``.

    Checked exactly up to four times the first N reaching the power (at least 1,000 more):
    the sawtooth's dips shrink as N grows.

    >>> d = power_dips(0.9, 0.95, 0.97, 0.8)
    >>> d.stable, d.dips[0], d.dips[-1], round(d.lowest, 3)
    (89, 77, 88, 0.729)
    """
    start = first if first is not None else fixed_n(threshold, confidence, expected, power).n
    top = min(MAX_N, max(4 * start, start + 1000))
    ns = np.arange(start, top + 1)
    got = fixed_power(ns, threshold, confidence, expected)
    below = np.flatnonzero(got < power)
    if not below.size:
        return PowerDips(start, (), None, top)
    stable = int(ns[below[-1]]) + 1
    return PowerDips(stable, tuple(int(n) for n in ns[below]), float(got[below].min()), top)


def check_rate(threshold: float, confidence: float) -> None:
    """Refuse a threshold or confidence outside (0, 1)."""
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"threshold: expected 0 < θ < 1, found {threshold}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence: expected 0 < c < 1, found {confidence}")


def least_n_for_power(threshold: float, confidence: float, expected: float, power: float) -> int:
    """A lower bound on the N of any design (fixed or sequential, at most N rollouts) that
    certifies with ``power`` at ``expected`` and with at most ``1 - confidence`` at the threshold.

    Coupling each rollout at rate ``expected`` with one at ``threshold`` makes the two sequences
    differ with probability at most ``N * (expected - threshold)``, so no event's probability
    (certifying) differs by more: ``power <= (1 - confidence) + N * (expected - threshold)``.
    A rate a hair above the threshold is thus ruled out at once, not after a million N.

    >>> least_n_for_power(0.99, 0.95, 0.9900001, 0.8)  # 0.75 / 1e-7, less a rounding margin
    7499999
    """
    gap = power - (1.0 - confidence)
    return math.floor(gap / (expected - threshold) * (1 - 1e-9)) if gap > 0 else 0


def check_power(threshold: float, expected: float, power: float) -> None:
    """Refuse an expected rate at or below the threshold (no design has power there) and a
    power outside (0, 1)."""
    if not threshold < expected <= 1.0:
        raise ValueError(
            f"expected rate: a design has power only above the threshold {threshold}, "
            f"found {expected}"
        )
    if not 0.0 < power < 1.0:
        raise ValueError(f"power: expected 0 < power < 1, found {power}")
