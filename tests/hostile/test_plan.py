"""Hostile inputs to ``rover-harness plan``."""

from __future__ import annotations

import pytest


@pytest.mark.hostile("silent")
def test_plan_refuses_set_without_a_campaign(rover) -> None:
    result = rover(
        "plan", "--threshold", "0.9", "--confidence", "0.95", "--set", "sampling.rollouts=3"
    )
    result.clear_error(2)
    assert "--set" in result.err


@pytest.mark.hostile("silent")
def test_plan_refuses_a_confidence_no_certification_means(rover) -> None:
    result = rover("plan", "--threshold", "0.9", "--confidence", "1e-10")
    result.clear_error(2)
    assert "--confidence" in result.err


@pytest.mark.hostile("traceback")
@pytest.mark.parametrize("extra", [["--expected", "0.9900001"], ["--power", "0.9999999"]])
def test_plan_at_the_edge_of_what_any_n_reaches_is_an_answer_not_a_crash(
    rover, extra: list[str]
) -> None:
    result = rover("plan", "--threshold", "0.99", "--confidence", "0.95", *extra, timeout=120)
    assert result.code == 0, result.err
    assert "Traceback" not in result.err
