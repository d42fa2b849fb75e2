"""A sequential design's record in the statement, and the checks ``verify`` makes of it.

The statement's ``design`` block (``docs/sequential.md``) records, per requirement, how and
after how many plan-order rollouts it was settled and the e-process values there. A requirement
**passes** when its certify e-process reached 1/α with no incomplete rollout before it; it
**fails** when its fail e-process reached 1/α, when the certify boundary went out of reach
within the maximum N, or when the maximum N was reached; otherwise it is **undecided**.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from harness.campaign import Requirement

__all__ = ["DesignRecord", "DesignRequirement", "Prior", "check_design_record"]

_Count = Annotated[int, Field(ge=0)]
_Decision = Literal["continue", "pass", "fail", "futile", "exhausted"]
_DECISIONS: tuple[_Decision, ...] = ("continue", "pass", "fail", "futile", "exhausted")


class _Record(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Prior(_Record):
    """The Beta prior of both e-processes."""

    a: float
    b: float


class DesignRequirement(_Record):
    """How one requirement (``rule``: its name) was settled; the counts are ``None`` while it
    is ``continue``."""

    rule: str
    decision: _Decision
    settled_at: _Count | None
    passes_at_settlement: _Count | None
    passes_or_incomplete_at_settlement: _Count | None
    log_e_certify: float | None
    log_e_fail: float | None
    log_boundary: float
    anytime_lower_bound: float

    @property
    def status(self) -> Literal["passed", "failed", "undecided"]:
        """The requirement's status before incomplete rollouts are taken into account."""
        if self.decision in ("fail", "futile", "exhausted"):
            return "failed"
        settled = self.passes_at_settlement is not None and self.settled_at is not None
        return "passed" if self.decision == "pass" and settled else "undecided"


class DesignRecord(_Record):
    """The ``design`` block of a sequential run's statement."""

    kind: Literal["sequential"]
    method: str
    prior: Prior
    max_rollouts: Annotated[int, Field(ge=1)]
    stopping_time: Annotated[int, Field(ge=1)]
    first_incomplete: _Count | None
    stop_reason: str
    combination: str
    requirements: tuple[DesignRequirement, ...]

    def clean_before(self, settled_at: int | None) -> bool:
        """Whether no rollout before ``settled_at`` is incomplete."""
        first = self.first_incomplete
        return first is None or (settled_at is not None and first >= settled_at)


def check_design_record(
    requirements: Sequence[Requirement], record: DesignRecord, planned: int
) -> list[str]:
    """Re-derive each recorded settlement from its counts; the reasons it does not follow."""
    from harness.stats import SequentialDesign

    if record.max_rollouts != planned:
        return [f"design.max_rollouts {record.max_rollouts!r} is not the planned {planned}"]
    if [e.rule for e in record.requirements] != [r.name for r in requirements]:
        return ["design.requirements: expected one entry per requirement, in their order"]
    reasons: list[str] = []
    for i, (req, entry) in enumerate(zip(requirements, record.requirements, strict=True)):
        if entry.decision == "continue":
            continue
        n, kc = entry.settled_at, entry.passes_at_settlement
        kf = entry.passes_or_incomplete_at_settlement
        if n is None or kc is None or kf is None:
            reasons.append(f"design.requirements[{i}]: expected integer settlement counts")
            continue
        if not kc <= kf <= n <= planned:
            reasons.append(f"design.requirements[{i}]: impossible counts {kc}, {kf} of {n}")
            continue
        design = SequentialDesign(
            req.min_satisfaction, req.confidence, planned, record.prior.a, record.prior.b
        )
        up = design.codes(np.array([kc]), n)[0]
        down = design.codes(np.array([kf]), n)[0]
        derived = "pass" if up == 1 else _DECISIONS[int(down)] if down != 1 else "continue"
        if derived != entry.decision:
            reasons.append(
                f"design.requirements[{i}] ({req.name}): recorded {entry.decision!r} after {n} "
                f"rollouts, but {kc} (certify side) and {kf} (fail side) passes give {derived!r}"
            )
        if not math.isclose(entry.log_boundary, -math.log(1.0 - req.confidence), rel_tol=1e-12):
            reasons.append(f"design.requirements[{i}].log_boundary is not ln(1/(1 - confidence))")
    return reasons
