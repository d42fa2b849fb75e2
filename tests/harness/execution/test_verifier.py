"""Tests for harness/execution/_verifier.py: the one running computation of a campaign's metrics."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from harness.execution import RolloutResult, RolloutStatus, StreamingVerifier
from harness.metrics import compute_metrics, evaluate
from harness.rules import RuleSet, load_rules
from harness.traces import Trace
from tests.harness.verdict.verdict_runs import RULES as SLOW_RULES

RULES = (
    SLOW_RULES
    + """\
  - id: near
    name: Near
    description: the distance ends below 0.5
    formula: F(dist < 0.5)
    signals: {dist: m}
"""
)


@pytest.fixture
def ruleset(tmp_path: Path) -> RuleSet:
    path = tmp_path / "rules.yaml"
    path.write_text(RULES)
    return load_rules(path)


def _trace(i: int, rng: np.random.Generator) -> Trace:
    speed = np.full(20, rng.uniform(0.5, 1.5)) + rng.uniform(0.0, 0.01, 20)
    dist = np.linspace(2.0, rng.uniform(0.0, 1.0), 20)
    return Trace(f"rollout-{i:05d}", {"speed": speed, "dist": dist}, dt=0.1)


def _ok(i: int, trace: Trace) -> RolloutResult:
    return RolloutResult(i, 100 + i, RolloutStatus.OK, trace=trace)


def test_rollouts_arriving_out_of_order_give_the_batch_metrics(ruleset: RuleSet) -> None:
    rng = np.random.default_rng(3)
    traces = [_trace(i, rng) for i in range(12)]
    verifier = StreamingVerifier(ruleset)
    assert [p.rule_id for p in verifier.progress()] == ["slow", "near"]
    assert all(math.isnan(p.rate) and p.verified == 0 for p in verifier.progress())
    for i in rng.permutation(len(traces)).tolist():
        verifier.add(_ok(i, traces[i]))
    batch = evaluate(ruleset, traces)
    got = verifier.matrix()
    assert got.trace_ids == batch.trace_ids  # plan order, not arrival order
    np.testing.assert_array_equal(got.rho, batch.rho)
    np.testing.assert_array_equal(got.satisfied, batch.satisfied)
    streamed, whole = compute_metrics(ruleset, got), compute_metrics(ruleset, batch)
    assert streamed.model_dump(mode="json") == whole.model_dump(mode="json")
    counts = batch.satisfied.sum(axis=0).tolist()
    assert [(p.satisfied, p.verified) for p in verifier.progress()] == [(k, 12) for k in counts]
    assert 0 < counts[0] < 12  # both outcomes occur for each rule: a real mix
    assert 0 < counts[1] < 12


def test_a_duplicate_is_ignored_and_drop_forgets_a_rollout(ruleset: RuleSet) -> None:
    rng = np.random.default_rng(5)
    traces = [_trace(i, rng) for i in range(4)]
    verifier = StreamingVerifier(ruleset)
    for i, trace in enumerate(traces):
        verifier.add(_ok(i, trace))
    verifier.add(_ok(2, traces[2]))  # a retried unit that did finish
    assert len(verifier) == 4
    row = verifier.satisfied_row(3).tolist()
    before = [p.satisfied for p in verifier.progress()]
    verifier.drop(3)
    assert len(verifier) == 3
    assert [p.satisfied for p in verifier.progress()] == [
        b - r for b, r in zip(before, row, strict=True)
    ]
    assert verifier.matrix().trace_ids == tuple(t.trace_id for t in traces[:3])


def test_a_trace_the_rules_cannot_read_is_an_error_naming_rollout_and_seed(
    ruleset: RuleSet,
) -> None:
    verifier = StreamingVerifier(ruleset)
    bad = Trace("rollout-00007", {"speed": np.zeros(5)}, dt=0.1)  # no dist signal
    got = verifier.add(_ok(7, bad))
    assert got.status is RolloutStatus.ERROR
    assert got.error is not None
    assert "rollout 7 (seed 107)" in got.error
    assert "dist" in got.error
    assert len(verifier) == 0
    failed = RolloutResult(8, 108, RolloutStatus.CRASHED, error="worker died")
    assert verifier.add(failed) is failed
    assert len(verifier) == 0
