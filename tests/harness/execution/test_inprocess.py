"""The in-process executor's retries: the same rule as Ray's (harness.execution._retry)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from harness.execution import InProcessExecutor, RolloutStatus, RolloutTask, cut_units
from harness.registry import register_backend
from tests.harness.execution import policies
from tests.harness.execution.conftest import Collector, worker_config

pytestmark = pytest.mark.pybullet

TASKS = [RolloutTask(i, 7000 + 13 * i) for i in range(4)]
UNITS = cut_units(TASKS, 2)


def _config():
    register_backend(
        "test/flaky-nav", "tests.harness.execution.flaky_backend:make_env", replace=True
    )
    return replace(worker_config(max_steps=30), backend="test/flaky-nav")


def _run(retries: int) -> Collector:
    out = Collector()
    InProcessExecutor().run(
        _config(), UNITS, retries=retries, timeout_s=None, on_result=out.on_result, log=out.log
    )
    return out


def test_a_simulator_fault_reruns_the_undelivered_rollouts_and_changes_nothing() -> None:
    reference = _run(retries=1)
    assert len(reference.digests()) == 4
    assert not reference.lines
    policies.arm("sim-fault")
    out = _run(retries=1)
    assert not (policies.MARKERS / "sim-fault").exists()  # the fault did fire
    assert any("attempt 1: RuntimeError('simulated simulator fault')" in x for x in out.lines)
    assert out.digests() == reference.digests()
    assert {r.attempts for r in out.results if r.index in (0, 1)} == {2}
    assert {r.attempts for r in out.results if r.index in (2, 3)} == {1}


def test_a_fault_past_the_retries_reports_the_unit_crashed_and_runs_the_rest() -> None:
    policies.arm("sim-fault")
    out = _run(retries=0)
    by_index = {r.index: r for r in out.results}
    assert sorted(by_index) == [0, 1, 2, 3]
    for i in (0, 1):
        assert by_index[i].status is RolloutStatus.CRASHED
        assert "simulated simulator fault" in str(by_index[i].error)
        assert "(1 attempt)" in str(by_index[i].error)
    assert all(by_index[i].complete for i in (2, 3))


def _endless(timeout_s: float | None, retries: int) -> Collector:
    register_backend(
        "test/endless", "tests.harness.execution.flaky_backend:make_endless_env", replace=True
    )
    config = replace(worker_config(), backend="test/endless", params={})
    out = Collector()
    InProcessExecutor().run(
        config, UNITS[:1], retries=retries, timeout_s=timeout_s, on_result=out.on_result,
        log=out.log,
    )  # fmt: skip
    return out


def test_a_rollout_past_its_timeout_ends_timed_out_after_its_retries() -> None:
    out = _endless(timeout_s=0.2, retries=1)
    assert sorted(r.index for r in out.results) == [0, 1]
    for r in out.results:
        assert r.status is RolloutStatus.TIMEOUT
        assert r.incomplete
        assert r.trace is None
        assert "timed out (no result within 0.4 s) (2 attempts)" in str(r.error)
    assert sum("attempt 1: timed out" in x for x in out.lines) == 1
    assert sum("attempt 2: timed out" in x for x in out.lines) == 1


def test_a_timeout_the_rollouts_end_within_changes_nothing() -> None:
    reference = _run(retries=0)
    out = Collector()
    InProcessExecutor().run(
        _config(), UNITS, retries=0, timeout_s=300.0, on_result=out.on_result, log=out.log
    )
    assert out.digests() == reference.digests()
    assert len(out.digests()) == 4
    assert not out.lines
