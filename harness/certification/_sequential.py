"""Sequential campaigns: decide in plan order after every rollout, stop the workers once settled.

Results arrive in any order; the decision only ever sees the **plan-order prefix** of rollouts
whose fate is known (a trace, or a final failure), so a fast failure is never seen before a
slow pass that precedes it in the plan. When the joint walk (``harness.stats.JointWalk``) says
the outcome is settled after rollout τ, the executor is told to stop; rollouts past τ that
finished anyway are kept out of the decision and out of ``traces/`` (moved to ``after_stop/``,
listed in ``run.log``), so the verdict and its archive describe exactly the first τ rollouts.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harness._runfolder import AFTER_STOP
from harness.campaign import Design
from harness.errors import CampaignError
from harness.stats import (
    METHOD,
    JointWalk,
    SequentialDesign,
    anytime_lower_bound,
    zero_failure_n,
)

if TYPE_CHECKING:
    from harness.campaign import Campaign, Requirement
    from harness.execution import RolloutResult, RunDir, StreamingVerifier, TraceRecord
    from harness.metrics import RobustnessMatrix
    from harness.verdict import DesignRecord, VerifiedStatement

__all__ = [
    "AFTER_STOP",
    "PRIOR",
    "SequentialState",
    "check_can_pass",
]

#: The Beta prior of both e-processes (uniform; ``docs/sequential.md`` says why).
PRIOR = (1.0, 1.0)


def designs_of(
    requirements: Sequence[Requirement], max_rollouts: int
) -> tuple[SequentialDesign, ...]:
    """One sequential design per requirement, with the campaign's maximum N."""
    return tuple(
        SequentialDesign(r.min_satisfaction, r.confidence, max_rollouts, *PRIOR)
        for r in requirements
    )


def columns_of(requirements: Sequence[Requirement], rule_ids: Sequence[str]) -> list[list[int]]:
    """Per requirement, the columns of the rules a rollout must all satisfy to satisfy it."""
    ids = list(rule_ids)
    return [[ids.index(rid) for rid in r.rule_ids(ids)] for r in requirements]


def check_can_pass(campaign: Campaign) -> None:
    """Refuse a campaign that can never pass, naming the N it needs (before anything runs).

    Each requirement is judged as the run judges it: at confidence ``1 − α / R`` when the
    campaign splits its error over ``certification.runs: R`` runs.

    Raises:
        CampaignError: a requirement cannot be met even if every planned rollout passes.
    """
    from harness.verdict import judged_requirements

    n = campaign.sampling.rollouts
    design = campaign.sampling.design
    line = campaign.locations.get("sampling.rollouts")
    where = f"{campaign.source}:{line}" if line else str(campaign.source)
    runs = campaign.certification.runs
    split = f", its share α / {runs} of certification.runs {runs}" if runs > 1 else ""
    for i, req in enumerate(judged_requirements(campaign)):
        if req.min_satisfaction <= 0.0:
            continue  # always met
        if req.min_satisfaction >= 1.0:
            raise CampaignError(
                f"{where}: requirements[{i}] ({req.name}): threshold 1.0 can never be "
                "demonstrated from a finite sample; use a rate below 1"
            )
        need = zero_failure_n(req.min_satisfaction, req.confidence)
        if design is Design.SEQUENTIAL:
            # the first N at which all passes certify; within the maximum N or far beyond it
            (seq,) = designs_of([req], max(n, 64 * need))
            need = seq.first_pass or need
        if n < need:
            raise CampaignError(
                f"{where}: sampling.rollouts: {n} rollouts can never pass requirements[{i}] "
                f"({req.name}: {req.min_satisfaction} at confidence {req.confidence:.4g}{split}): "
                f"even with every rollout passing the {design.value} design needs {need}; "
                f"`rover-harness plan {campaign.source}` sizes it"
            )


class SequentialState:
    """The driver's side of a sequential run: the plan-order frontier and the stop signal.

    ``sink`` archives and verifies each result (``records`` and ``failed`` by plan index).
    """

    def __init__(self, campaign: Campaign, verifier: StreamingVerifier, sink: Any) -> None:
        self.campaign = campaign
        self.verifier = verifier
        self.sink = sink
        self.walk = JointWalk(designs_of(campaign.requirements, campaign.sampling.rollouts))
        self.rule_columns = columns_of(campaign.requirements, verifier.rule_ids)
        self.frontier = 0  # plan indices below it are in the walk
        self.stop = threading.Event()
        self.delivered = 0  # results the executor handed over in this invocation
        self.advance()  # what a resumed run already holds

    @classmethod
    def of(
        cls, campaign: Campaign, verifier: StreamingVerifier, sink: Any
    ) -> SequentialState | None:
        """The state of a sequential campaign (``None`` for a fixed one), fed by ``sink``."""
        if campaign.sampling.design is not Design.SEQUENTIAL:
            return None
        return cls(campaign, verifier, sink)

    def on_result(self, result: RolloutResult) -> None:
        """The executor's sink: archive and verify as usual, then move the frontier."""
        self.delivered += 1
        self.sink.on_result(result)
        self.advance()

    def advance(self) -> None:
        """Push every newly contiguous plan index into the walk; set ``stop`` once settled."""
        planned = self.campaign.sampling.rollouts
        while not self.walk.stopped and self.frontier < planned:
            i = self.frontier
            if i in self.sink.records or i in self.sink.policy_failed:  # a policy failure fails
                sat = self.verifier.satisfied_row(i)
                row: list[bool | None] = [bool(sat[js].all()) for js in self.rule_columns]
            elif i in self.sink.failed:
                row = [None] * len(self.rule_columns)
            else:
                return
            self.frontier += 1
            if self.walk.push(row):
                self.stop.set()

    @property
    def stopping_time(self) -> int:
        return self.walk.n

    def trim(
        self,
        run: RunDir,
        records: dict[int, TraceRecord],
        failed: dict[int, RolloutResult],
        policy_failed: dict[int, TraceRecord] | None = None,
    ) -> None:
        """Keep the first τ rollouts only: move later traces (and later policy-failed ones'
        partial traces) to ``after_stop/``, log them."""
        tau = self.stopping_time
        policy_failed = {} if policy_failed is None else policy_failed
        late = sorted(i for i in (*records, *policy_failed) if i >= tau)
        for i in late:
            record = records.pop(i) if i in records else policy_failed.pop(i)
            run.folder.mkdir(AFTER_STOP)
            run.folder.rename(record.file, f"{AFTER_STOP}/{Path(record.file).name}")
            self.verifier.drop(i)
        for i in sorted(i for i in failed if i >= tau):
            del failed[i]
        if late:
            run.log(
                f"sequential: stopped after rollout {tau}; {len(late)} rollouts that finished "
                f"later are not part of the decision (moved to {AFTER_STOP}/): {late}"
            )

    def record(self, failed: Mapping[int, object]) -> DesignRecord:
        """The ``design`` block of the verdict: method, boundary, stopping time and reason."""
        return design_record(
            self.campaign.requirements,
            self.campaign.sampling.rollouts,
            self.walk,
            min(failed, default=None),
        )


def design_record(
    requirements: Sequence[Requirement],
    max_rollouts: int,
    walk: JointWalk,
    first_incomplete: int | None,
) -> DesignRecord:
    """What a verdict records about a sequential design and where it stopped.

    ``first_incomplete`` is the plan index of the first rollout before τ that did not complete.
    """
    from harness.verdict import DesignRecord, DesignRequirement, Prior

    entries = []
    for req, w in zip(requirements, walk.walks, strict=True):
        up, down = w.log_e()
        settled = w.settled.value != "continue"
        entries.append(
            DesignRequirement(
                rule=req.name,
                decision=w.settled.value,
                settled_at=w.settled_n if settled else None,
                passes_at_settlement=w.settled_k if settled else None,
                passes_or_incomplete_at_settlement=w.settled_k_fail if settled else None,
                log_e_certify=_finite(up),
                log_e_fail=_finite(down),
                log_boundary=-math.log(1.0 - req.confidence),
                anytime_lower_bound=anytime_lower_bound(w.k_certify, w.n, req.confidence, PRIOR),
            )
        )
    return DesignRecord(
        kind=Design.SEQUENTIAL.value,
        method=METHOD,
        prior=Prior(a=PRIOR[0], b=PRIOR[1]),
        max_rollouts=max_rollouts,
        stopping_time=walk.n,
        first_incomplete=first_incomplete,
        stop_reason=walk.reason,
        combination=(
            "intersection: CERTIFIED only when every requirement reaches its certify boundary; "
            "each requirement's false-pass probability is at most 1 - its confidence under any "
            "stopping, so the campaign's is at most the largest of them"
        ),
        requirements=tuple(entries),
    )


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def rewalk(
    requirements: Sequence[Requirement], matrix: RobustnessMatrix, statement: VerifiedStatement
) -> list[str]:
    """Walk the archived traces again in plan order; where the recorded design disagrees."""
    record = statement.predicate.design
    assert record is not None
    planned = statement.predicate.sampling.rollouts
    columns = columns_of(requirements, matrix.rule_ids)
    by_index = {t.index: i for i, t in enumerate(sorted(statement.traces, key=lambda t: t.index))}
    gaps = {r.index for r in statement.incomplete}
    policy_failed = {r.index for r in statement.policy_failed}
    tau = len(by_index) + len(gaps) + len(policy_failed)
    rows: list[list[bool | None]] = []
    for index in range(tau):
        if index in by_index:
            rows.append([bool(matrix.satisfied[by_index[index], js].all()) for js in columns])
        elif index in policy_failed:
            rows.append([False] * len(columns))
        elif index in gaps:
            rows.append([None] * len(columns))
        else:
            return [
                f"design: rollout {index} before the stopping time is neither archived nor listed"
            ]
    walk = JointWalk(designs_of(requirements, planned))
    for row in rows:
        if walk.push(row):
            break
    again = design_record(requirements, planned, walk, min(gaps, default=None))
    reasons = []
    if walk.n != tau:
        reasons.append(
            f"design: the archive settles the outcome after {walk.n} rollouts, but the run "
            f"stopped after {tau}"
        )
    for got, want in zip(again.requirements, record.requirements, strict=False):
        for key in ("decision", "settled_at", "passes_at_settlement"):
            if getattr(got, key) != getattr(want, key):
                reasons.append(
                    f"design: requirement {got.rule!r}: the archive gives {key} "
                    f"{getattr(got, key)!r}, the verdict records {getattr(want, key)!r}"
                )
    if again.stopping_time != record.stopping_time:
        reasons.append(
            f"design: stopping time {again.stopping_time} from the archive, "
            f"{record.stopping_time!r} in the verdict"
        )
    return reasons
