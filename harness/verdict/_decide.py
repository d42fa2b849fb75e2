"""Turn satisfaction counts into requirement results and one certification outcome.

A requirement of a fixed design passes only when the one-sided Clopper–Pearson lower bound of
its satisfaction rate reaches the threshold. A rollout its policy failed (it raised, answered
late or malformed, or its process died) is a failure of every requirement: it is in each
requirement's ``n`` and never in its ``k``. Incomplete rollouts (an infrastructure fault: a
crashed simulator or worker, a worker timeout) are neither passes nor failures; with ``m`` of
them the decision is conservative:

- a requirement **fails** when it fails even if all ``m`` had passed (bound on ``k+m`` of
  ``n+m``): the missing rollouts cannot rescue it, so NOT_CERTIFIED is justified;
- otherwise, with ``m > 0``, it is **undecided**, even when it would pass with all ``m``
  counted as failures: rollouts that crash may be exactly the unsafe ones, and a certificate
  must rest on a sample that was run as planned. The outcome is then INCONCLUSIVE.

A sequential design settles each requirement as its record says (``_sequential``); the outcome
is combined from the statuses by the same rule (:func:`outcome_of`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from enum import Enum
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from harness.campaign import Requirement
from harness.errors import VerificationError
from harness.metrics import clopper_pearson_lower
from harness.verdict._sequential import DesignRecord

__all__ = [
    "Outcome",
    "RequirementResult",
    "RequirementStatus",
    "decide",
    "exit_status",
    "lower_bound",
    "outcome_of",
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


_Unit = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]
_Count = Annotated[int, Field(ge=0)]


class RequirementResult(BaseModel):
    """One requirement checked against the complete rollouts (``k`` of ``n`` satisfied); an
    entry of the statement's ``requirements``. ``passed`` repeats ``status`` for readers.

    ``rule`` is the requirement's name (``Requirement.name``); a joint requirement also has
    ``rules`` as its campaign gives them (a list, or ``all``), which is left out otherwise."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    rule: str
    rules: Annotated[
        Literal["all"] | tuple[str, ...] | None, Field(exclude_if=lambda v: v is None)
    ] = None
    threshold: _Unit
    confidence: Annotated[float, Field(gt=0.0, lt=1.0)]
    k: _Count
    n: _Count
    lower_bound: _Unit
    passed: bool
    status: RequirementStatus

    @property
    def requirement(self) -> Requirement:
        """The requirement this result is of."""
        rule = {"rule": self.rule} if self.rules is None else {"rules": self.rules}
        return Requirement(**rule, min_satisfaction=self.threshold, confidence=self.confidence)


def lower_bound(k: int, n: int, confidence: float) -> float:
    """One-sided Clopper–Pearson lower bound; 0 when there are no successes or no rollouts.

    >>> round(lower_bound(990, 1000, 0.95), 4), lower_bound(0, 0, 0.95)
    (0.9831, 0.0)
    """
    return 0.0 if k == 0 or n == 0 else clopper_pearson_lower(k, n, confidence)


def outcome_of(statuses: Sequence[RequirementStatus], incomplete: int) -> Outcome:
    """The outcome of the requirements together: NOT_CERTIFIED when one failed, INCONCLUSIVE
    when one is undecided or a rollout is incomplete, CERTIFIED otherwise.

    >>> outcome_of([RequirementStatus.PASSED], 0), outcome_of([RequirementStatus.PASSED], 1)
    (<Outcome.CERTIFIED: 'certified'>, <Outcome.INCONCLUSIVE: 'inconclusive'>)
    """
    if RequirementStatus.FAILED in statuses:
        return Outcome.NOT_CERTIFIED
    if RequirementStatus.UNDECIDED in statuses or incomplete:
        return Outcome.INCONCLUSIVE
    return Outcome.CERTIFIED


def _fixed(req: Requirement, k: int, n: int, incomplete: int) -> tuple[RequirementStatus, float]:
    best = lower_bound(k + incomplete, n + incomplete, req.confidence)
    if best < req.min_satisfaction:
        status = RequirementStatus.FAILED
    else:
        status = RequirementStatus.UNDECIDED if incomplete else RequirementStatus.PASSED
    return status, lower_bound(k, n, req.confidence)


def _sequential(
    req: Requirement, design: DesignRecord, i: int, incomplete: int
) -> tuple[RequirementStatus, float]:
    """A sequential requirement: as its record settled it; a pass with an incomplete rollout
    before its settlement is undecided (as for a fixed design). The bound is the record's
    anytime-valid one (Clopper–Pearson is not valid under stopping)."""
    entries = design.requirements
    if i >= len(entries) or entries[i].rule != req.name:
        raise VerificationError(f"design.requirements[{i}]: expected an entry for {req.name!r}")
    entry = entries[i]
    status = RequirementStatus(entry.status)
    if (
        status is RequirementStatus.PASSED
        and incomplete
        and not design.clean_before(entry.settled_at)
    ):
        status = RequirementStatus.UNDECIDED
    return status, entry.anytime_lower_bound


def decide(
    requirements: Sequence[Requirement],
    counts: Mapping[str, tuple[int, int]],
    *,
    incomplete: int,
    design: DesignRecord | None = None,
) -> tuple[tuple[RequirementResult, ...], Outcome]:
    """Check every requirement and combine them into one outcome.

    Args:
        requirements: the campaign's requirements.
        counts: requirement name (a rule id, or a joint requirement's name) -> ``(k, n)``:
            rollouts that satisfied it, and the complete and policy-failed ones (for a
            sequential run, over the first τ rollouts).
        incomplete: planned rollouts that produced no usable trace.
        design: a sequential run's record, which settled each requirement; ``None`` for a
            fixed design (Clopper–Pearson).

    >>> req = Requirement(rule="safe", min_satisfaction=0.9, confidence=0.95)
    >>> decide([req], {"safe": (299, 299)}, incomplete=0)[1]
    <Outcome.CERTIFIED: 'certified'>
    >>> decide([req], {"safe": (299, 299)}, incomplete=1)[1]
    <Outcome.INCONCLUSIVE: 'inconclusive'>
    >>> decide([req], {"safe": (10, 20)}, incomplete=1)[1]
    <Outcome.NOT_CERTIFIED: 'not_certified'>
    >>> decide([req], {"safe": (299, 299 + 40)}, incomplete=0)[1]  # 40 policy failures
    <Outcome.NOT_CERTIFIED: 'not_certified'>
    """
    if incomplete < 0:
        raise VerificationError(f"incomplete: expected a count >= 0, found {incomplete}")
    results = []
    for i, req in enumerate(requirements):
        if req.name not in counts:
            raise VerificationError(
                f"no satisfaction count for required rule {req.name!r}; "
                f"counts cover {', '.join(sorted(counts)) or 'no rule'}"
            )
        k, n = counts[req.name]
        if not 0 <= k <= n:
            raise VerificationError(f"rule {req.name!r}: expected 0 <= k <= n, found k={k}, n={n}")
        status, bound = (
            _fixed(req, k, n, incomplete)
            if design is None
            else _sequential(req, design, i, incomplete)
        )
        results.append(
            RequirementResult(
                rule=req.name,
                rules=req.rules,
                threshold=req.min_satisfaction,
                confidence=req.confidence,
                k=k,
                n=n,
                lower_bound=bound,
                passed=status is RequirementStatus.PASSED,
                status=status,
            )
        )
    return tuple(results), outcome_of([r.status for r in results], incomplete)
