"""Sequential certification of a rate: a Beta-mixture e-process, valid under optional stopping.

The question per requirement is H0: p ≤ θ (the rule holds in at most a fraction θ of rollouts)
against p > θ. After ``n`` rollouts in plan order with ``k`` passes, the **certify** e-process is
the likelihood ratio mixed over p > θ only (a Beta(a, b) prior truncated to (θ, 1)):

    M⁺(k, n) = B(a+k, b+n−k)·(1 − I_θ(a+k, b+n−k)) / [B(a, b)·(1 − I_θ(a, b))] / [θ^k (1−θ)^(n−k)]

Each mixed ratio ``Π (p/θ)^x ((1−p)/(1−θ))^(1−x)`` with p > θ has expectation ≤ 1 per step under
every p0 ≤ θ, so M⁺ is a non-negative supermartingale under the whole null, and by Ville's
inequality ``P(∃n: M⁺ ≥ 1/α) ≤ α``: a requirement declared PASSED when M⁺ first reaches 1/α is
wrong with probability at most α **whatever the stopping rule** (peeking, stopping early, the
other requirements' decisions). The mirrored **fail** e-process M⁻ (prior truncated to (0, θ))
reaching 1/α is anytime-valid evidence that p < θ at the same level. A requirement that can no
longer reach the certify boundary within the campaign's maximum N, even if every remaining
rollout passes, is settled as failed too (curtailment: a deterministic consequence of the design,
with no error cost). One that reaches the maximum N undecided is not certified.

Both e-processes depend on (k, n) only, so the whole design is a table over the binomial lattice:
its exact operating characteristics (the probability of certifying, the expected and quantile
stopping times at any true rate) follow from one dynamic programme over that lattice, with no
simulation.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import Enum
from functools import cached_property
from typing import NamedTuple

import numpy as np

from harness.stats._fixed import check_power, check_rate, least_n_for_power

__all__ = [
    "METHOD",
    "Decision",
    "JointWalk",
    "OperatingPoint",
    "RequirementWalk",
    "SequentialDesign",
    "SequentialPlan",
    "anytime_lower_bound",
    "sequential_n",
]

#: The method's name as a verdict records it.
METHOD = "beta-mixture e-process (Ville's inequality), truncated at the maximum N"


class Decision(Enum):
    """Where a requirement stands after a rollout."""

    CONTINUE = "continue"
    PASS = "pass"  # the certify boundary was reached
    FAIL = "fail"  # the fail boundary was reached
    FUTILE = "futile"  # the certify boundary is out of reach within the maximum N
    EXHAUSTED = "exhausted"  # the maximum N was reached undecided


class OperatingPoint(NamedTuple):
    """Exact behaviour of the design when the true rate is ``rate``."""

    rate: float
    p_certify: float
    p_fail: float  # fail boundary, futility or exhaustion: every way of not certifying
    mean_n: float
    quantile_n: int  # the ``q``-quantile of the stopping time (q given to the call)


def _log_beta_tail(
    a: np.ndarray | float, b: np.ndarray | float, x: float, upper: bool
) -> np.ndarray:
    """ln(1 − I_x(a, b)) or ln I_x(a, b); −inf where the tail underflows (no boundary there)."""
    from scipy.special import betainc, betaincc

    tail = betaincc(a, b, x) if upper else betainc(a, b, x)
    with np.errstate(divide="ignore"):
        return np.asarray(np.log(tail), dtype=np.float64)


@dataclass(frozen=True)
class SequentialDesign:
    """The sequential test of one requirement: threshold, confidence, maximum N and prior.

    Args:
        threshold: θ, the rate to demonstrate (0 < θ < 1).
        confidence: 1 − α; both boundaries sit at 1/α.
        max_rollouts: the largest number of rollouts the campaign plans.
        prior_a, prior_b: the Beta prior mixed over each side of θ (Beta(1, 1): uniform).

    >>> d = SequentialDesign(0.5, 0.95, 200)
    >>> d.first_pass, d.codes(np.array([0, 7]), 7).tolist()  # 7 of 7 passes certify
    (7, [2, 1])
    """

    threshold: float
    confidence: float
    max_rollouts: int
    prior_a: float = 1.0
    prior_b: float = 1.0

    def __post_init__(self) -> None:
        check_rate(self.threshold, self.confidence)
        if self.max_rollouts < 1:
            raise ValueError(f"max_rollouts: expected >= 1, found {self.max_rollouts}")
        if not (self.prior_a > 0 and self.prior_b > 0):
            raise ValueError(f"prior: expected a, b > 0, found {self.prior_a}, {self.prior_b}")

    @property
    def alpha(self) -> float:
        return 1.0 - self.confidence

    @property
    def log_boundary(self) -> float:
        """ln(1/α): both e-processes are compared with it."""
        return -math.log(self.alpha)

    def log_e(self, k: np.ndarray | int, n: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
        """ln M⁺ and ln M⁻ after ``k`` passes in ``n`` rollouts (numpy-broadcast).

        >>> up, down = SequentialDesign(0.5, 0.95, 10).log_e(0, 0)
        >>> float(up), float(down)
        (0.0, 0.0)
        """
        return self._log_e_side(k, n, True), self._log_e_side(k, n, False)

    def _log_e_side(self, k: np.ndarray | int, n: np.ndarray | int, up: bool) -> np.ndarray:
        """ln M⁺ (``up``) or ln M⁻ after ``k`` passes in ``n`` rollouts."""
        from scipy.special import betaln

        k_ = np.asarray(k, dtype=np.float64)
        n_ = np.asarray(n, dtype=np.float64)
        a, b, t = self.prior_a, self.prior_b, self.threshold
        ak, bk = a + k_, b + n_ - k_
        base = betaln(ak, bk) - betaln(a, b) - k_ * math.log(t) - (n_ - k_) * math.log1p(-t)
        tail = _log_beta_tail(ak, bk, t, up) - float(_log_beta_tail(a, b, t, up))
        return np.asarray(base + tail, dtype=np.float64)

    @cached_property
    def boundaries(self) -> tuple[np.ndarray, np.ndarray]:
        """``(certify, fail)`` for n = 0..N: the fewest passes in n rollouts at which M⁺
        reaches 1/α (n + 1 where no k does), and the most at which M⁻ does (−1 where none).

        >>> certify, fail = SequentialDesign(0.5, 0.95, 10).boundaries
        >>> certify.tolist(), fail.tolist()
        ([1, 2, 3, 4, 5, 6, 7, 7, 8, 9, 10], [-1, -1, -1, -1, -1, -1, -1, 0, 0, 0, 0])
        """
        # Neither depends on the maximum N: computed once up to the next power of two, they
        # serve every design of the same threshold, confidence and prior up to it (plan's
        # search over the maximum N builds dozens).
        top = 1 << max(0, self.max_rollouts - 1).bit_length()
        certify, fail = _boundaries(
            self.threshold, self.confidence, self.prior_a, self.prior_b, top
        )
        return certify[: self.max_rollouts + 1], fail[: self.max_rollouts + 1]

    def codes(self, k: np.ndarray, n: int) -> np.ndarray:
        """Decision codes (see ``_CODES``) after ``k`` passes (an array) in ``n`` rollouts."""
        big_n = self.max_rollouts
        k = np.asarray(k, dtype=np.int64)
        codes = np.zeros(k.shape, dtype=np.int8)
        if n == 0:
            return codes  # nothing is decided before the first rollout
        certify, fail = self.boundaries
        # the best the certify side can still do: every remaining rollout passes (M⁺ grows
        # with each pass), which ends at k + N − n passes of N
        codes[k + big_n - n < certify[big_n]] = _CODES[Decision.FUTILE]
        codes[k <= fail[n]] = _CODES[Decision.FAIL]
        codes[k >= certify[n]] = _CODES[Decision.PASS]
        if n == big_n:
            codes[codes == 0] = _CODES[Decision.EXHAUSTED]
        return codes

    @cached_property
    def table(self) -> np.ndarray:
        """Decision codes over the whole lattice, ``table[n, k]`` (0 where k > n).

        (N+1)² bytes: meant for the vectorised simulation of moderate designs.
        """
        big_n = self.max_rollouts
        out = np.zeros((big_n + 1, big_n + 1), dtype=np.int8)
        for n in range(1, big_n + 1):
            out[n, : n + 1] = self.codes(np.arange(n + 1), n)
        return out

    @cached_property
    def first_pass(self) -> int | None:
        """The fewest rollouts that can certify (all passing); ``None`` if none within N.

        >>> SequentialDesign(0.9, 0.95, 200).first_pass
        43
        """
        ns = np.arange(1, self.max_rollouts + 1)
        up, _ = self.log_e(ns, ns)
        hit = np.flatnonzero(up >= self.log_boundary)
        return int(ns[hit[0]]) if hit.size else None

    def operating_point(self, rate: float, quantile: float = 0.95) -> OperatingPoint:
        """Exact P(certify), mean and ``quantile`` stopping time at true rate ``rate``.

        A dynamic programme over the binomial lattice; each row is decided only where
        probability mass is still alive (a band between the two boundaries).
        """
        if not 0.0 <= rate <= 1.0:
            raise ValueError(f"rate: expected 0 <= p <= 1, found {rate}")
        big_n = self.max_rollouts
        certify, fail = self.boundaries
        alive = np.ones(1)
        stop_at = np.zeros(big_n + 1)
        p_certify = 0.0
        for n in range(1, big_n + 1):
            step = np.zeros(n + 1)
            step[:n] += alive * (1.0 - rate)
            step[1:] += alive * rate
            # k passes stop the design at n when k >= certify[n] (certified), k <= fail[n]
            # (failed) or k + N − n < certify[N] (futile: see ``codes``), and all at n = N
            up = int(certify[n])
            below = max(int(fail[n]) + 1, int(certify[big_n]) - (big_n - n), 0)
            p_certify += float(step[up:].sum())
            if n == big_n or below >= up:
                stop_at[n] = float(step.sum())
                break
            stop_at[n] = float(step[:below].sum()) + float(step[up:].sum())
            step[:below] = 0.0
            step[up:] = 0.0
            alive = step
            if not alive.any():
                break
        cumulative = np.cumsum(stop_at)
        q_n = int(np.searchsorted(cumulative, quantile * cumulative[-1] - 1e-12))
        mean_n = float(np.dot(np.arange(big_n + 1), stop_at))
        return OperatingPoint(rate, p_certify, 1.0 - p_certify, mean_n, q_n)

    def simulate(self, outcomes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Stopping time and decision code of each row of a (campaigns, N) boolean array.

        The vectorised twin of :class:`RequirementWalk` without incomplete rollouts (used by
        the statistical test and benchmark).
        """
        rows, cols = outcomes.shape
        if cols != self.max_rollouts:
            raise ValueError(f"expected {self.max_rollouts} columns, found {cols}")
        table = self.table
        n = np.arange(1, cols + 1, dtype=np.int32)[None, :]
        times = np.empty(rows, dtype=np.int64)
        codes = np.empty(rows, dtype=np.int8)
        for lo in range(0, rows, _CHUNK):
            block = outcomes[lo : lo + _CHUNK]
            k = np.cumsum(block, axis=1, dtype=np.int32)
            stopped = table[n, k]
            first = np.argmax(stopped != 0, axis=1)  # the last column is always a stop
            times[lo : lo + len(block)] = first + 1
            codes[lo : lo + len(block)] = stopped[np.arange(len(block)), first]
        return times, codes


@functools.lru_cache(maxsize=16)
def _boundaries(
    threshold: float, confidence: float, prior_a: float, prior_b: float, max_rollouts: int
) -> tuple[np.ndarray, np.ndarray]:
    """:attr:`SequentialDesign.boundaries` for n = 0..``max_rollouts``.

    At fixed n, M⁺ grows and M⁻ shrinks with every pass (each mixed ratio does), so both are
    thresholds in k, found by one bisection over k for all n at once.
    """
    design = SequentialDesign(threshold, confidence, max_rollouts, prior_a, prior_b)
    n = np.arange(max_rollouts + 1, dtype=np.int64)
    bound = design.log_boundary

    def first_k(reached: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """The smallest k in 0..n with ``reached(k)`` (n + 1 where none), given that it is
        false below some k and true from there on."""
        lo, hi = np.zeros_like(n), n + 1
        while np.any(lo < hi):
            mid = np.minimum((lo + hi) // 2, n)
            yes = reached(mid)
            active = lo < hi
            hi = np.where(active & yes, mid, hi)
            lo = np.where(active & ~yes, mid + 1, lo)
        return lo

    certify = first_k(lambda k: design._log_e_side(k, n, True) >= bound)
    fail = first_k(lambda k: ~(design._log_e_side(k, n, False) >= bound)) - 1
    certify.setflags(write=False)
    fail.setflags(write=False)
    return certify, fail


#: Simulated campaigns handled at once (bounds the memory of :meth:`SequentialDesign.simulate`).
_CHUNK = 8192

_CODES = {
    Decision.CONTINUE: 0,
    Decision.PASS: 1,
    Decision.FAIL: 2,
    Decision.FUTILE: 3,
    Decision.EXHAUSTED: 4,
}
_DECISIONS = {code: decision for decision, code in _CODES.items()}


class SequentialPlan(NamedTuple):
    """The maximum N a sequential design needs for the power, and its stopping time there."""

    max_rollouts: int
    at_expected: OperatingPoint  # P(certify), mean and 95th-percentile N at the expected rate
    at_threshold: OperatingPoint  # the same at p = θ (the hardest case)


def sequential_n(
    threshold: float, confidence: float, expected: float, power: float, *, limit: int = 20_000
) -> SequentialPlan:
    """The smallest maximum N whose sequential design certifies with ``power`` at ``expected``.

    P(certify) grows with the maximum N (only the futility region depends on it, and it
    shrinks), so a doubling search and a bisection find it.

    Raises:
        ValueError: ``expected`` is not above ``threshold``, or no N up to ``limit`` suffices.

    >>> plan = sequential_n(0.5, 0.95, 0.9, 0.8)
    >>> plan.max_rollouts, plan.at_expected.quantile_n
    (14, 14)
    """
    check_power(threshold, expected, power)
    if least_n_for_power(threshold, confidence, expected, power) > limit:  # skip the search
        raise ValueError(f"no maximum N up to {limit} reaches power {power} at {expected}")

    def enough(n: int) -> bool:
        point = SequentialDesign(threshold, confidence, n).operating_point(expected)
        return point.p_certify >= power

    low, high = 0, 1
    while not enough(high):
        low, high = high, high * 2
        if high > limit:
            if enough(limit):
                high = limit
                break
            raise ValueError(f"no maximum N up to {limit} reaches power {power} at {expected}")
    while high - low > 1:
        mid = (low + high) // 2
        low, high = (low, mid) if enough(mid) else (mid, high)
    design = SequentialDesign(threshold, confidence, high)
    return SequentialPlan(high, design.operating_point(expected), design.operating_point(threshold))


def anytime_lower_bound(k: int, n: int, confidence: float, prior: tuple[float, float]) -> float:
    """The largest θ' the certify e-process rejects after ``k`` of ``n``: a lower confidence
    bound valid at any stopping time (0 when it rejects none).

    >>> round(anytime_lower_bound(100, 100, 0.95, (1.0, 1.0)), 3)
    0.956
    """
    if n == 0 or k == 0:
        return 0.0
    boundary = -math.log(1.0 - confidence)

    def rejects(theta: float) -> bool:
        up, _ = SequentialDesign(theta, confidence, max(n, 1), *prior).log_e(k, n)
        return bool(up >= boundary)

    low, high = 0.0, k / n
    if not rejects(1e-9):
        return 0.0
    for _ in range(60):
        mid = (low + high) / 2
        low, high = (mid, high) if rejects(mid) else (low, mid)
    return low


class RequirementWalk:
    """One requirement followed along plan-order outcomes (``None``: the rollout is incomplete).

    An incomplete rollout counts as a failure on the certify side and as a pass on the fail
    side, so neither decision leans on it; a requirement that reaches the certify boundary with
    incomplete rollouts behind it is settled but only ``undecided`` (``docs/sequential.md``).
    """

    def __init__(self, design: SequentialDesign) -> None:
        self.design = design
        self.n = 0
        self.k_certify = 0  # incomplete counted as failed
        self.k_fail = 0  # incomplete counted as passed
        self.incomplete = 0
        self.settled: Decision = Decision.CONTINUE
        self.settled_n = 0
        self.settled_k = 0
        self.settled_k_fail = 0

    def push(self, passed: bool | None) -> Decision:
        if self.settled is not Decision.CONTINUE or self.n >= self.design.max_rollouts:
            return self.settled
        self.n += 1
        self.k_certify += passed is True
        self.k_fail += passed is not False
        self.incomplete += passed is None
        up = self.design.codes(np.array([self.k_certify]), self.n)[0]
        down = self.design.codes(np.array([self.k_fail]), self.n)[0]
        if up == _CODES[Decision.PASS]:
            self.settled = Decision.PASS
        elif down != 0 and down != _CODES[Decision.PASS]:
            self.settled = _DECISIONS[int(down)]
        if self.settled is not Decision.CONTINUE:
            self.settled_n = self.n
            self.settled_k, self.settled_k_fail = self.k_certify, self.k_fail
        return self.settled

    def log_e(self) -> tuple[float, float]:
        """ln M⁺ (incomplete as failures) and ln M⁻ (incomplete as passes) now."""
        up, _ = self.design.log_e(self.k_certify, self.n)
        _, down = self.design.log_e(self.k_fail, self.n)
        return float(up), float(down)


class JointWalk:
    """Every requirement of a campaign, walked together: the campaign's stopping rule.

    The run stops at the first rollout after which some requirement failed (the intersection
    can no longer hold) or every requirement passed; requirements settled earlier stay as they
    were settled.
    """

    def __init__(self, designs: Sequence[SequentialDesign]) -> None:
        if not designs:
            raise ValueError("a sequential campaign needs at least one requirement")
        self.walks = tuple(RequirementWalk(d) for d in designs)
        self.n = 0
        self.stopped = False

    def push(self, row: Sequence[bool | None]) -> bool:
        """Add the next rollout (one outcome per requirement); True once the run may stop."""
        if self.stopped:
            return True
        self.n += 1
        decisions = [w.push(x) for w, x in zip(self.walks, row, strict=True)]
        failed = any(d not in (Decision.CONTINUE, Decision.PASS) for d in decisions)
        self.stopped = failed or all(d is Decision.PASS for d in decisions)
        return self.stopped

    @property
    def reason(self) -> str:
        failed = [w for w in self.walks if w.settled not in (Decision.CONTINUE, Decision.PASS)]
        if failed:
            return f"a requirement was settled as {failed[0].settled.value}"
        if self.stopped:
            return "every requirement reached the certify boundary"
        return "the rollouts ran out before the outcome was settled"
