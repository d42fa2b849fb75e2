"""harness.metrics._outcomes: an env's own outcome names are counted; names a trace cannot
claim (the harness's own, markup, overlong) fall back to the signals."""

from __future__ import annotations

import numpy as np
import pytest

from harness.metrics import outcome_counts, trace_outcome
from harness.traces import Trace


def _trace(outcome: object, **signals: float) -> Trace:
    data = {"x": np.zeros(2), **{k: np.array([0.0, v]) for k, v in signals.items()}}
    return Trace("t", data, meta={"outcome": outcome})


@pytest.mark.parametrize("name", ["docked", "crashed", "lap_2", "goal", "timeout"])
def test_an_env_outcome_name_is_the_rollout_outcome(name: str) -> None:
    assert trace_outcome(_trace(name)) == name


@pytest.mark.parametrize(
    "recorded",
    ["running", "error", "unknown", "policy_failed", "<b>x</b>", "Docked", "a" * 41, "", 3, None],
)
def test_a_name_a_trace_cannot_claim_falls_back_to_the_signals(recorded: object) -> None:
    assert trace_outcome(_trace(recorded)) == "unknown"
    assert trace_outcome(_trace(recorded, collided=1.0)) == "collision"


def test_counts_put_the_env_names_between_the_fixed_ones() -> None:
    counts = outcome_counts(["docked", "crashed", "docked", "goal"], incomplete=1)
    assert list(counts.items()) == [
        ("goal", 1),
        ("collision", 0),
        ("timeout", 0),
        ("crashed", 1),
        ("docked", 2),
        ("error", 1),
        ("unknown", 0),
    ]
