"""The Ray executor on real Ray and PyBullet: same traces as in process, faults retried."""

from __future__ import annotations

import pytest

from harness.execution import InProcessExecutor, RayExecutor, RolloutStatus, RolloutTask, cut_units
from tests.harness.execution import policies
from tests.harness.execution.conftest import Collector, worker_config

pytestmark = [pytest.mark.ray, pytest.mark.pybullet]

TASKS = [RolloutTask(i, 5000 + 31 * i) for i in range(6)]
UNITS = cut_units(TASKS, 2)


def run(executor, config, *, retries=2, timeout_s=30.0) -> Collector:
    out = Collector()
    executor.run(
        config, UNITS, retries=retries, timeout_s=timeout_s, on_result=out.on_result, log=out.log
    )
    return out


@pytest.fixture(scope="module")
def reference() -> dict[int, str]:
    out = run(InProcessExecutor(), worker_config())
    assert len(out.digests()) == len(TASKS)
    return out.digests()


def test_ray_with_one_or_two_workers_gives_the_in_process_traces(ray_local, reference) -> None:
    for workers in (1, 2):
        out = run(RayExecutor(workers=workers), worker_config())
        assert out.digests() == reference
        assert sorted(r.index for r in out.results) == list(range(6))


def test_a_worker_that_dies_mid_campaign_has_its_unit_retried(ray_local, reference) -> None:
    marker = policies.arm("crash")
    out = run(RayExecutor(workers=2), worker_config("crash_once"))
    assert not marker.exists()  # the fault did fire
    assert any("worker died" in line for line in out.lines)
    assert out.digests() == reference
    assert max(r.attempts for r in out.results) == 2


def test_results_stream_per_rollout_and_only_undelivered_ones_are_retried(
    ray_local, reference
) -> None:
    marker = policies.arm("crash-late")
    out = ConfirmingCollector()
    # one worker running the units of two in turn: the worker dies once the driver holds the
    # ended rollout's result (an odd count of results), so the outcome does not depend on load
    RayExecutor(workers=1).run(
        worker_config("crash_once_after_a_rollout_ended"),
        UNITS,
        retries=2,
        timeout_s=60.0,
        on_result=out.on_result,
        log=out.log,
    )
    assert not marker.exists()
    assert any("worker died" in line for line in out.lines), out.lines
    attempts = {r.index: r.attempts for r in out.results}
    # in the unit hit, the rollout that had ended was kept; only its unit-mate ran again
    assert any({attempts[i], attempts[i + 1]} == {1, 2} for i in range(0, 6, 2)), attempts
    assert out.digests() == reference


class ConfirmingCollector(Collector):
    """A collector that tells a worker waiting to crash which results reached the driver."""

    def on_result(self, result) -> None:
        super().on_result(result)
        policies.confirm_delivery(result.index)


def test_a_unit_past_its_timeout_is_killed_and_retried(ray_local, reference) -> None:
    marker = policies.arm("hang")
    out = run(RayExecutor(workers=2), worker_config("hang_once"), timeout_s=2.0)
    assert not marker.exists()
    assert any("timed out" in line for line in out.lines)
    assert out.digests() == reference


def test_a_unit_that_never_completes_is_reported_not_dropped(ray_local) -> None:
    out = Collector()
    RayExecutor(workers=2).run(
        worker_config("hang_always"),
        UNITS[:1],
        retries=1,
        timeout_s=1.0,
        on_result=out.on_result,
        log=out.log,
    )
    assert [(r.index, r.status, r.attempts) for r in out.results] == [
        (0, RolloutStatus.TIMEOUT, 2),
        (1, RolloutStatus.TIMEOUT, 2),
    ]
    assert f"rollout 1 (seed {TASKS[1].seed})" in out.results[1].error
    assert "timed out" in out.results[1].error


def test_workers_that_cannot_start_stop_the_run_with_the_reason(ray_local, tmp_path) -> None:
    from dataclasses import replace

    from harness.errors import ExecutionError
    from harness.execution import PolicySource

    bad = tmp_path / "bad.zip"
    bad.write_text("not a zip")
    config = replace(worker_config(), policy=PolicySource("sb3", str(bad), {"algo": "PPO"}))
    out = Collector()
    with pytest.raises(ExecutionError) as caught:
        RayExecutor(workers=2).run(
            config, UNITS, retries=2, timeout_s=30.0, on_result=out.on_result, log=out.log
        )
    message = str(caught.value)
    assert message.startswith("the Ray workers cannot start: harness.errors.PolicyError: ")
    assert str(bad) in message
    assert "Traceback" not in message
    assert out.results == []
