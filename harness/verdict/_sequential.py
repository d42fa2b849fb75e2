"""Requirement results of a sequential design, and the checks ``verify`` makes of its record.

The statement's ``design`` block (``docs/sequential.md``) records, per requirement, how and
after how many plan-order rollouts it was settled and the e-process values there. A requirement
**passes** when its certify e-process reached 1/α with no incomplete rollout before it; it
**fails** when its fail e-process reached 1/α, when the certify boundary went out of reach
within the maximum N, or when the maximum N was reached; otherwise it is **undecided**. The
outcome is the intersection, as for a fixed design.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from harness.campaign import Requirement
from harness.errors import VerificationError
from harness.verdict._decide import Outcome, RequirementResult, RequirementStatus

__all__ = ["check_design_record", "decide_sequential", "is_sequential"]

_FAILED = ("fail", "futile", "exhausted")


def is_sequential(predicate: Mapping[str, Any]) -> bool:
    """Whether a statement's predicate records a sequential design."""
    design = predicate.get("design")
    return isinstance(design, Mapping) and design.get("kind") == "sequential"


def _entry(record: Mapping[str, Any], i: int, rule: str) -> Mapping[str, Any]:
    entries = record.get("requirements")
    if not isinstance(entries, list) or i >= len(entries) or not isinstance(entries[i], Mapping):
        raise VerificationError(f"design.requirements[{i}]: expected an entry for rule {rule!r}")
    entry: Mapping[str, Any] = entries[i]
    if entry.get("rule") != rule:
        raise VerificationError(
            f"design.requirements[{i}].rule: expected {rule!r}, found {entry.get('rule')!r}"
        )
    return entry


def decide_sequential(
    requirements: Sequence[Requirement],
    counts: Mapping[str, tuple[int, int]],
    record: Mapping[str, Any],
    *,
    incomplete: int,
) -> tuple[tuple[RequirementResult, ...], Outcome]:
    """Requirement results and outcome of a sequential run from its ``design`` record.

    ``counts`` are (passes, complete rollouts) over the first τ rollouts; ``lower_bound`` is
    the anytime-valid bound the record gives (Clopper–Pearson is not valid under stopping).
    """
    results = []
    for i, req in enumerate(requirements):
        entry = _entry(record, i, req.rule)
        k, n = counts[req.rule]
        decision = entry.get("decision")
        settled_at = entry.get("settled_at")
        passes = entry.get("passes_at_settlement")
        if decision in _FAILED:
            status = RequirementStatus.FAILED
        elif decision == "pass" and passes is not None and settled_at is not None:
            # an incomplete rollout before settlement makes the pass undecided (as fixed-N)
            clean = incomplete == 0 or _clean_before(record, settled_at)
            status = RequirementStatus.PASSED if clean else RequirementStatus.UNDECIDED
        else:
            status = RequirementStatus.UNDECIDED
        bound = entry.get("anytime_lower_bound")
        results.append(
            RequirementResult(
                req.rule,
                req.min_satisfaction,
                req.confidence,
                k,
                n,
                float(bound) if isinstance(bound, int | float) else 0.0,
                status,
            )
        )
    statuses = {r.status for r in results}
    if RequirementStatus.FAILED in statuses:
        outcome = Outcome.NOT_CERTIFIED
    elif RequirementStatus.UNDECIDED in statuses or incomplete:
        outcome = Outcome.INCONCLUSIVE
    else:
        outcome = Outcome.CERTIFIED
    return tuple(results), outcome


def _clean_before(record: Mapping[str, Any], settled_at: int) -> bool:
    first = record.get("first_incomplete")
    return first is None or (isinstance(first, int) and first >= settled_at)


def check_design_record(
    requirements: Sequence[Requirement], record: Mapping[str, Any], planned: int
) -> list[str]:
    """Re-derive each recorded settlement from its counts; the reasons it does not follow."""
    from harness.stats import SequentialDesign

    reasons: list[str] = []
    max_n = record.get("max_rollouts")
    if max_n != planned:
        reasons.append(f"design.max_rollouts {max_n!r} is not the planned {planned}")
        return reasons
    prior = record.get("prior") or {}
    a, b = float(prior.get("a", 1.0)), float(prior.get("b", 1.0))
    for i, req in enumerate(requirements):
        try:
            entry = _entry(record, i, req.rule)
        except VerificationError as err:
            reasons.append(str(err))
            continue
        decision = entry.get("decision")
        if decision == "continue":
            continue
        n, kc, kf = (
            entry.get("settled_at"),
            entry.get("passes_at_settlement"),
            entry.get("passes_or_incomplete_at_settlement"),
        )
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in (n, kc, kf)):
            reasons.append(f"design.requirements[{i}]: expected integer settlement counts")
            continue
        assert isinstance(n, int)
        assert isinstance(kc, int)
        assert isinstance(kf, int)
        if not 0 <= kc <= kf <= n <= planned:
            reasons.append(f"design.requirements[{i}]: impossible counts {kc}, {kf} of {n}")
            continue
        design = SequentialDesign(req.min_satisfaction, req.confidence, planned, a, b)
        up = design.codes(np.array([kc]), n)[0]
        down = design.codes(np.array([kf]), n)[0]
        names = {0: "continue", 1: "pass", 2: "fail", 3: "futile", 4: "exhausted"}
        derived = "pass" if up == 1 else names[int(down)] if down != 1 else "continue"
        if derived != decision:
            reasons.append(
                f"design.requirements[{i}] ({req.rule}): recorded {decision!r} after {n} "
                f"rollouts, but {kc} (certify side) and {kf} (fail side) passes give {derived!r}"
            )
        boundary = entry.get("log_boundary")
        if not isinstance(boundary, int | float) or not math.isclose(
            boundary, -math.log(1.0 - req.confidence), rel_tol=1e-12
        ):
            reasons.append(f"design.requirements[{i}].log_boundary is not ln(1/(1 - confidence))")
    return reasons
