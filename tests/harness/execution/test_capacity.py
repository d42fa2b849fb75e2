"""Worker counts and batches no machine can serve are refused before anything starts."""

from __future__ import annotations

from dataclasses import replace

import pytest

from harness.errors import ExecutionError
from harness.execution import InProcessExecutor, RayExecutor, RolloutTask, cut_units
from harness.execution._capacity import check_fits, machine_cpus, machine_memory
from harness.registry import env_memory
from tests.harness.execution.conftest import Collector, worker_config

BIG_BATCH = 100_000_000


def test_more_workers_than_cpus_are_refused_with_the_limit() -> None:
    config = worker_config(batch=1)
    check_fits(config, workers=4, cpus_per_worker=1, cpus=4, memory=2**40, where="here")
    with pytest.raises(
        ExecutionError,
        match=r"5 workers \(execution.workers or --workers\): here offers 4 CPUs .* at most 4 ",
    ):
        check_fits(config, workers=5, cpus_per_worker=1, cpus=4, memory=2**40, where="here")


def test_a_batch_past_the_memory_is_refused_with_the_batch_that_fits() -> None:
    config = worker_config(batch=100)
    per_env = env_memory(config.backend)
    fits = 100 * 2 * per_env
    check_fits(config, workers=2, cpus_per_worker=1, cpus=2, memory=fits, where="here")
    with pytest.raises(ExecutionError, match=r"execution.batch 100: .* at most batch 99 fits"):
        check_fits(config, workers=2, cpus_per_worker=1, cpus=2, memory=fits - 1, where="here")


def test_the_ray_executor_refuses_more_workers_than_this_machine_before_ray_starts() -> None:
    executor = RayExecutor(workers=machine_cpus() + 1)
    with pytest.raises(ExecutionError, match=rf"this machine offers {machine_cpus()} CPUs"):
        executor.prepare(worker_config())
    assert executor.pool is None  # nothing was started
    assert not executor.connection.owned


def test_the_in_process_executor_refuses_a_batch_this_machine_cannot_hold() -> None:
    config = replace(worker_config(), batch=BIG_BATCH)
    units = cut_units([RolloutTask(0, 1)], BIG_BATCH)
    out = Collector()
    limit = f"{machine_memory() / 2**30:.3g} GiB this machine has"
    with pytest.raises(ExecutionError, match=rf"execution.batch {BIG_BATCH}: .*{limit}"):
        InProcessExecutor().run(
            config, units, retries=0, timeout_s=None, on_result=out.on_result, log=out.log
        )
    assert out.results == []
