"""Exact (Clopper–Pearson) binomial bounds for a satisfaction rate.

A certification claim "the rule holds in at least L of rollouts, with 95% confidence" needs a
bound that is valid for every n, including 0 or n successes; the exact Clopper–Pearson interval
is the conservative standard (FACTS.md: 990/1000 at 95% -> one-sided lower bound 0.9831).

``Beta⁻¹`` is ``scipy.special.betaincinv``, the inverse of the regularised incomplete beta
function: the same value, bit for bit, as ``scipy.stats.beta.ppf`` (a test holds the two
together over a grid), without importing ``scipy.stats``, a heavy import for every process that
signs or checks a verdict.
"""

from __future__ import annotations

__all__ = ["clopper_pearson", "clopper_pearson_lower"]


def _check(k: int, n: int, confidence: float) -> None:
    if n <= 0 or not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n and n >= 1, found k={k}, n={n}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), found {confidence}")


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided exact interval for a binomial proportion (k successes in n trials).

    ``lower = Beta⁻¹(α/2; k, n−k+1)`` (0 when k = 0), ``upper = Beta⁻¹(1−α/2; k+1, n−k)``
    (1 when k = n), with α = 1 − confidence.

    >>> lo, hi = clopper_pearson(990, 1000)
    >>> round(lo, 4), round(hi, 4)
    (0.9817, 0.9952)
    >>> clopper_pearson(0, 10)[0], clopper_pearson(10, 10)[1]
    (0.0, 1.0)
    """
    from scipy.special import betaincinv  # not scipy.stats: a heavy import

    _check(k, n, confidence)
    alpha = 1.0 - confidence
    lower = 0.0 if k == 0 else float(betaincinv(k, n - k + 1, alpha / 2))
    upper = 1.0 if k == n else float(betaincinv(k + 1, n - k, 1 - alpha / 2))
    return lower, upper


def clopper_pearson_lower(k: int, n: int, confidence: float = 0.95) -> float:
    """One-sided exact lower bound: the rate is at least this, with the given confidence.

    ``L = Beta⁻¹(α; k, n−k+1)``; 0 when k = 0. With zero failures it is ``α^(1/n)``.

    >>> round(clopper_pearson_lower(990, 1000), 4)
    0.9831
    >>> round(clopper_pearson_lower(299, 299), 4)  # 299 clean runs certify 0.99 at 95%
    0.99
    """
    from scipy.special import betaincinv  # not scipy.stats: a heavy import

    _check(k, n, confidence)
    alpha = 1.0 - confidence
    if k == 0:
        return 0.0
    if k == n:
        return float(alpha ** (1.0 / n))  # closed form; avoids ppf round-off at the edge
    return float(betaincinv(k, n - k + 1, alpha))
