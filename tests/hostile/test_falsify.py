"""Hostile arguments to ``rover-harness falsify`` (each in a child process: a bound that failed
would start a search that runs for hours)."""

from __future__ import annotations

import pytest


@pytest.mark.hostile("traceback")
def test_a_negative_seed_is_refused(signed_run, tmp_path, rover) -> None:
    out = tmp_path / "search"
    result = rover("falsify", signed_run.campaign, "--seed", "-1", "--out", out, timeout=60)
    result.clear_error(2)
    assert "--seed: expected an integer >= 0, found -1" in result.err
    assert not out.exists()


@pytest.mark.hostile("silent")
def test_a_population_of_zero_is_refused(signed_run, tmp_path, rover) -> None:
    out = tmp_path / "search"
    result = rover("falsify", signed_run.campaign, "--population", "0", "--out", out, timeout=60)
    result.clear_error(2)
    assert "--population: expected rollouts per generation in 1.." in result.err
    assert not out.exists()


@pytest.mark.hostile("hang")
def test_a_budget_no_machine_serves_is_refused_before_a_folder(signed_run, tmp_path, rover):
    out = tmp_path / "search"
    result = rover(
        "falsify", signed_run.campaign, "--budget", "100000000", "--population", "100000000",
        "--out", out, timeout=60,
    )  # fmt: skip
    result.clear_error(2)
    assert "--budget: expected a number of rollouts in 1..1000000, found 100000000" in result.err
    assert not out.exists()
