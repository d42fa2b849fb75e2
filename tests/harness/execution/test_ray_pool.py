"""The Ray executor's workers: started early by prepare(), kept by a ``with`` block between runs
and built again in place for another config, released when the block ends."""

from __future__ import annotations

import os
import re
import signal
from pathlib import Path

import pytest

from harness.execution import InProcessExecutor, RayExecutor, RolloutTask, cut_units
from tests.harness.execution.conftest import Collector, wait_until, worker_config

pytestmark = [pytest.mark.ray, pytest.mark.pybullet]

UNITS = cut_units([RolloutTask(i, 900 + 7 * i) for i in range(4)], 2)


def _run(executor, config) -> Collector:
    out = Collector()
    executor.run(config, UNITS, retries=1, timeout_s=60.0, on_result=out.on_result, log=out.log)
    return out


def _pids(lines: list[str]) -> set[str]:
    """The worker pids named by ready lines (a run's log) or ready answers (``pid P, ...``)."""
    return set(re.findall(r"\bpid (\d+),", "\n".join(lines)))


def _descendants() -> list[str]:
    """The command lines of this process's descendants."""
    from harness.execution._ray_cleanup import _descendants

    found = []
    for pid in _descendants(os.getpid()):
        try:
            found.append(Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode())
        except OSError:
            continue  # gone meanwhile
    return found


def test_prepared_workers_run_the_campaign_and_ray_is_down_after_the_block() -> None:
    import ray

    assert not ray.is_initialized()
    config = worker_config()
    reference = _run(InProcessExecutor(), config).digests()
    with RayExecutor(workers=2) as executor:
        executor.prepare(config)
        assert executor.policy_shape(config) is None  # a callable policy declares no shape
        with pytest.raises(LookupError):
            executor.policy_shape(worker_config(max_steps=5))  # not the prepared config
        out = _run(executor, config)
    assert out.digests() == reference
    # run.log says how long Ray took to start, from when, and how long each worker took
    started = r"started a local Ray instance with 2 worker CPUs in [\d.]+ s \(from [\d\-T:.]+Z\)"
    assert sum(bool(re.fullmatch(started, line)) for line in out.lines) == 1
    ready = [line for line in out.lines if " ready (" in line]
    assert 1 <= len(ready) <= 2  # the prepared workers only (one may run both units)
    assert all(re.search(r"\) [\d.]+ s after it was started$", line) for line in ready)
    assert not ray.is_initialized()
    wait_until(lambda: not _descendants(), "Ray's processes exit after the block")


def test_a_held_executor_keeps_its_workers_and_builds_them_again_for_another_config() -> None:
    import ray

    first, second = worker_config("seek_goal"), worker_config("turn_left")
    reference = [_run(InProcessExecutor(), c).digests() for c in (first, second)]
    assert reference[0] != reference[1]  # the second run shows which policy its workers hold
    runs = []
    with RayExecutor(workers=2) as executor:
        for config in (first, second, second):
            executor.prepare(config)
            executor.policy_shape(config)  # waits for a worker built for it
            runs.append(_run(executor, config))
        assert executor.pool is not None
        assert len(executor.pool.idle) == 2  # idle after the last run, until the block ends
        kept = ray.get([w.actor.ready.remote() for w in executor.pool.idle])
    assert not ray.is_initialized()
    assert [r.digests() for r in runs] == [reference[0], reference[1], reference[1]]
    # the two processes kept at the end ran all three runs: no run started a process of its
    # own; built again for the new policy, then kept as they were
    processes = _pids(kept)
    assert len(processes) == 2
    for run in runs:
        assert _pids(run.lines)
        assert _pids(run.lines) <= processes
    assert not any("kept from the run before" in line for line in runs[0].lines)
    for run in runs[1:]:
        ready = [line for line in run.lines if " ready (" in line]
        assert ready
        assert all("; kept from the run before)" in line for line in ready)


def test_a_kept_worker_that_died_while_idle_is_replaced_by_the_next_run() -> None:
    import ray

    config = worker_config()
    reference = _run(InProcessExecutor(), config).digests()
    with RayExecutor(workers=2) as executor:
        first = _run(executor, config)
        assert executor.pool is not None
        assert len(executor.pool.idle) == 2
        victim = next(w for w in executor.pool.idle if w.answer is None)  # one that ran
        (killed,) = _pids([ray.get(victim.actor.ready.remote())])
        os.kill(int(killed), signal.SIGKILL)
        with pytest.raises(ray.exceptions.RayActorError):  # once Ray knows it is dead
            ray.get(victim.actor.ready.remote(), timeout=60)
        second = _run(executor, config)
    assert first.digests() == second.digests() == reference
    assert any(re.search(r"worker \d failed to start: ", line) for line in second.lines)
    assert _pids(second.lines)  # the other kept one ran (and maybe a new one)
    assert killed not in _pids(second.lines)


def test_a_run_outside_a_block_and_a_block_left_right_after_prepare_leave_no_ray() -> None:
    import ray

    out = _run(RayExecutor(workers=1), worker_config())
    assert len(out.digests()) == 4
    assert not ray.is_initialized()
    with RayExecutor(workers=1) as executor:
        executor.prepare(worker_config())  # then an error or Ctrl-C while the campaign is checked
    assert not ray.is_initialized()
    wait_until(lambda: not _descendants(), "Ray's processes exit after the block")
