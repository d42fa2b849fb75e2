"""harness.verdict._decide: fixed (Clopper–Pearson) and sequential decisions, one outcome rule."""

from __future__ import annotations

import pytest
from scipy.stats import beta

from harness.campaign import Requirement
from harness.errors import VerificationError
from harness.verdict import (
    DesignRecord,
    DesignRequirement,
    Outcome,
    Prior,
    RequirementStatus,
    decide,
    exit_status,
    lower_bound,
    outcome_of,
)

SAFE = Requirement(rule="safe", min_satisfaction=0.9)


def test_lower_bound_is_the_one_sided_clopper_pearson_bound() -> None:
    assert lower_bound(990, 1000, 0.95) == pytest.approx(0.9831, abs=1e-4)
    assert lower_bound(37, 50, 0.9) == pytest.approx(beta.ppf(0.1, 37, 14))
    assert lower_bound(0, 50, 0.95) == 0.0
    assert lower_bound(0, 0, 0.95) == 0.0
    assert lower_bound(299, 299, 0.95) == pytest.approx(0.99, abs=1e-4)


def test_passes_only_when_the_bound_reaches_the_threshold() -> None:
    # 299/299 gives a 95% bound of 0.99005 >= 0.99; 298/298 gives 0.98999 < 0.99.
    req = Requirement(rule="safe", min_satisfaction=0.99)
    (res,), outcome = decide([req], {"safe": (299, 299)}, incomplete=0)
    assert outcome is Outcome.CERTIFIED
    assert res.passed
    assert (res.k, res.n, res.threshold, res.confidence) == (299, 299, 0.99, 0.95)
    (res,), outcome = decide([req], {"safe": (298, 298)}, incomplete=0)
    assert outcome is Outcome.NOT_CERTIFIED
    assert res.status is RequirementStatus.FAILED
    assert res.lower_bound < 0.99


def test_every_requirement_must_pass() -> None:
    reqs = [SAFE, Requirement(rule="fast", min_satisfaction=0.5)]
    results, outcome = decide(reqs, {"safe": (100, 100), "fast": (40, 100)}, incomplete=0)
    assert [r.passed for r in results] == [True, False]
    assert outcome is Outcome.NOT_CERTIFIED


def test_incomplete_rollouts_make_a_passing_run_inconclusive() -> None:
    (res,), outcome = decide([SAFE], {"safe": (100, 100)}, incomplete=1)
    assert outcome is Outcome.INCONCLUSIVE
    assert res.status is RequirementStatus.UNDECIDED
    assert not res.passed
    assert res.lower_bound == lower_bound(100, 100, 0.95)


def test_a_requirement_that_fails_even_if_missing_ones_passed_is_not_certified() -> None:
    # 50/100 complete, 5 missing: even 55/105 is far below 0.9.
    (res,), outcome = decide([SAFE], {"safe": (50, 100)}, incomplete=5)
    assert outcome is Outcome.NOT_CERTIFIED
    assert res.status is RequirementStatus.FAILED
    # 28/30 with 60 missing: 88/90 would pass, so the missing ones decide -> undecided.
    (res,), _ = decide([SAFE], {"safe": (28, 30)}, incomplete=60)
    assert lower_bound(88, 90, 0.95) >= 0.9
    assert res.status is RequirementStatus.UNDECIDED


def test_exit_status_mapping() -> None:
    assert exit_status(Outcome.CERTIFIED) == 0
    assert exit_status(Outcome.NOT_CERTIFIED) == 1
    assert exit_status(Outcome.INCONCLUSIVE) == 3


@pytest.mark.parametrize(
    ("counts", "incomplete", "fragment"),
    [
        ({}, 0, "no satisfaction count"),
        ({"safe": (5, 4)}, 0, "k=5, n=4"),
        ({"safe": (1, 1)}, -1, ">= 0"),
    ],
)
def test_bad_counts(counts: dict[str, tuple[int, int]], incomplete: int, fragment: str) -> None:
    with pytest.raises(VerificationError, match=fragment):
        decide([SAFE], counts, incomplete=incomplete)


def test_outcome_of_combines_statuses_for_both_designs() -> None:
    passed, failed, undecided = RequirementStatus
    assert outcome_of([passed, passed], 0) is Outcome.CERTIFIED
    assert outcome_of([passed, passed], 1) is Outcome.INCONCLUSIVE
    assert outcome_of([passed, undecided], 0) is Outcome.INCONCLUSIVE
    assert outcome_of([undecided, failed], 3) is Outcome.NOT_CERTIFIED


def _design(decision: str, settled_at: int | None, first_incomplete: int | None) -> DesignRecord:
    settled = settled_at is not None
    entry = DesignRequirement(
        rule="safe",
        decision=decision,  # type: ignore[arg-type]
        settled_at=settled_at,
        passes_at_settlement=settled_at,
        passes_or_incomplete_at_settlement=settled_at,
        log_e_certify=3.5 if settled else None,
        log_e_fail=-2.0,
        log_boundary=2.995732273553991,
        anytime_lower_bound=0.93,
    )
    return DesignRecord(
        kind="sequential",
        method="beta-mixture",
        prior=Prior(a=1.0, b=1.0),
        max_rollouts=100,
        stopping_time=settled_at or 100,
        first_incomplete=first_incomplete,
        stop_reason="test",
        combination="intersection",
        requirements=(entry,),
    )


@pytest.mark.parametrize(
    ("decision", "settled_at", "first_incomplete", "incomplete", "status", "outcome"),
    [
        ("pass", 40, None, 0, RequirementStatus.PASSED, Outcome.CERTIFIED),
        ("pass", 40, 50, 1, RequirementStatus.PASSED, Outcome.INCONCLUSIVE),  # after it
        ("pass", 40, 12, 1, RequirementStatus.UNDECIDED, Outcome.INCONCLUSIVE),  # before it
        ("futile", 40, None, 0, RequirementStatus.FAILED, Outcome.NOT_CERTIFIED),
        ("exhausted", 100, 3, 1, RequirementStatus.FAILED, Outcome.NOT_CERTIFIED),
        ("continue", None, None, 0, RequirementStatus.UNDECIDED, Outcome.INCONCLUSIVE),
    ],
)
def test_a_sequential_design_decides_from_its_record(
    decision: str,
    settled_at: int | None,
    first_incomplete: int | None,
    incomplete: int,
    status: RequirementStatus,
    outcome: Outcome,
) -> None:
    design = _design(decision, settled_at, first_incomplete)
    (res,), got = decide([SAFE], {"safe": (40, 40)}, incomplete=incomplete, design=design)
    assert (res.status, got) == (status, outcome)
    assert res.lower_bound == 0.93  # the record's anytime-valid bound, not Clopper–Pearson
    assert res.passed is (status is RequirementStatus.PASSED)


def test_a_sequential_record_must_name_the_requirements_in_order() -> None:
    with pytest.raises(VerificationError, match=r"design.requirements\[0\]: expected an entry"):
        decide(
            [Requirement(rule="other", min_satisfaction=0.9)],
            {"other": (1, 1)},
            incomplete=0,
            design=_design("pass", 4, None),
        )
