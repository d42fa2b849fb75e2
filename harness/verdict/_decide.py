"""Turn satisfaction counts into requirement results and one certification outcome.

A requirement passes only when the one-sided Clopper–Pearson lower bound of its satisfaction
rate reaches the threshold. Incomplete rollouts (crashed, timed out) are neither passes nor
failures; with ``m`` of them the decision is conservative:

- a requirement **fails** when it fails even if all ``m`` had passed (bound on ``k+m`` of
  ``n+m``): the missing rollouts cannot rescue it, so NOT_CERTIFIED is justified;
- otherwise, with ``m > 0``, it is **undecided**, even when it would pass with all ``m``
  counted as failures: rollouts that crash may be exactly the unsafe ones, and a certificate
  must rest on a sample that was run as planned. The outcome is then INCONCLUSIVE.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import NamedTuple

from harness.campaign import Requirement
from harness.errors import VerificationError
from harness.metrics import clopper_pearson_lower

__all__ = [
    "Count",
    "Outcome",
    "RequirementResult",
    "RequirementStatus",
    "decide",
    "exit_status",
    "lower_bound",
]


class Outcome(Enum):
    """The certification outcome of a campaign."""

    CERTIFIED = "certified"
    NOT_CERTIFIED = "not_certified"
    INCONCLUSIVE = "inconclusive"


#: Process exit status per outcome (2 is kept for bad input and usage errors).
_EXIT = {Outcome.CERTIFIED: 0, Outcome.NOT_CERTIFIED: 1, Outcome.INCONCLUSIVE: 3}


def exit_status(outcome: Outcome) -> int:
    """Exit status of ``rover-harness run``/``verify``: 0 certified, 1 not, 3 inconclusive.

    >>> [exit_status(o) for o in Outcome]
    [0, 1, 3]
    """
    return _EXIT[outcome]


class RequirementStatus(Enum):
    PASSED = "passed"
    FAILED = "failed"
    UNDECIDED = "undecided"


class Count(NamedTuple):
    """``k`` rollouts satisfied the rule out of ``n`` complete rollouts."""

    k: int
    n: int


@dataclass(frozen=True)
class RequirementResult:
    """One requirement checked against the complete rollouts."""

    rule: str
    threshold: float
    confidence: float
    k: int
    n: int
    lower_bound: float
    status: RequirementStatus

    @property
    def passed(self) -> bool:
        return self.status is RequirementStatus.PASSED

    def to_json(self) -> dict[str, object]:
        return {
            "rule": self.rule,
            "threshold": self.threshold,
            "confidence": self.confidence,
            "k": self.k,
            "n": self.n,
            "lower_bound": self.lower_bound,
            "passed": self.passed,
            "status": self.status.value,
        }


def lower_bound(k: int, n: int, confidence: float) -> float:
    """One-sided Clopper–Pearson lower bound; 0 when there are no successes or no rollouts.

    >>> round(lower_bound(990, 1000, 0.95), 4), lower_bound(0, 0, 0.95)
    (0.9831, 0.0)
    """
    return 0.0 if k == 0 or n == 0 else clopper_pearson_lower(k, n, confidence)


def decide(
    requirements: Sequence[Requirement],
    counts: Mapping[str, tuple[int, int]],
    *,
    incomplete: int,
) -> tuple[tuple[RequirementResult, ...], Outcome]:
    """Check every requirement and combine them into one outcome.

    Args:
        requirements: the campaign's requirements.
        counts: rule id -> ``(k, n)``: satisfied and complete rollouts.
        incomplete: planned rollouts that produced no usable trace.

    >>> req = Requirement(rule="safe", min_satisfaction=0.9, confidence=0.95)
    >>> decide([req], {"safe": (299, 299)}, incomplete=0)[1]
    <Outcome.CERTIFIED: 'certified'>
    >>> decide([req], {"safe": (299, 299)}, incomplete=1)[1]
    <Outcome.INCONCLUSIVE: 'inconclusive'>
    >>> decide([req], {"safe": (10, 20)}, incomplete=1)[1]
    <Outcome.NOT_CERTIFIED: 'not_certified'>
    """
    if incomplete < 0:
        raise VerificationError(f"incomplete: expected a count >= 0, found {incomplete}")
    results = []
    for req in requirements:
        if req.rule not in counts:
            raise VerificationError(
                f"no satisfaction count for required rule {req.rule!r}; "
                f"counts cover {', '.join(sorted(counts)) or 'no rule'}"
            )
        k, n = counts[req.rule]
        if not 0 <= k <= n:
            raise VerificationError(f"rule {req.rule!r}: expected 0 <= k <= n, found k={k}, n={n}")
        bound = lower_bound(k, n, req.confidence)
        best = lower_bound(k + incomplete, n + incomplete, req.confidence)
        if best < req.min_satisfaction:
            status = RequirementStatus.FAILED
        elif incomplete:
            status = RequirementStatus.UNDECIDED
        else:
            status = RequirementStatus.PASSED
        results.append(
            RequirementResult(req.rule, req.min_satisfaction, req.confidence, k, n, bound, status)
        )
    statuses = {r.status for r in results}
    if RequirementStatus.FAILED in statuses:
        outcome = Outcome.NOT_CERTIFIED
    elif RequirementStatus.UNDECIDED in statuses or incomplete:
        outcome = Outcome.INCONCLUSIVE
    else:
        outcome = Outcome.CERTIFIED
    return tuple(results), outcome
