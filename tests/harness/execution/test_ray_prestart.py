"""RayExecutor.prestart / warm_up / close: Ray and the workers start early, results unchanged."""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

from harness.execution import InProcessExecutor, RayExecutor, RolloutTask, cut_units
from tests.harness.execution.conftest import Collector, worker_config

pytestmark = [pytest.mark.ray, pytest.mark.pybullet]

UNITS = cut_units([RolloutTask(i, 900 + 7 * i) for i in range(4)], 2)


def _run(executor, config) -> Collector:
    out = Collector()
    executor.run(config, UNITS, retries=1, timeout_s=60.0, on_result=out.on_result, log=out.log)
    return out


def test_warm_workers_run_the_campaign_and_ray_is_down_after_close() -> None:
    import ray

    assert not ray.is_initialized()
    config = worker_config()
    reference = _run(InProcessExecutor(), config).digests()
    executor = RayExecutor(workers=2)
    try:
        executor.prestart()
        executor.warm_up(config)
        assert executor.check_policy(config) is None  # a callable policy declares no shape
        with pytest.raises(LookupError):
            executor.check_policy(worker_config(max_steps=5))  # not the warmed config
        out = _run(executor, config)
    finally:
        executor.close()
    assert out.digests() == reference
    assert any("started a local Ray instance" in line for line in out.lines)
    # run.log says how long Ray took to start, from when, and how long each worker took
    started = r"started a local Ray instance with 2 worker CPUs in [\d.]+ s \(from [\d\-T:.]+Z\)"
    assert sum(bool(re.fullmatch(started, line)) for line in out.lines) == 1
    ready = [line for line in out.lines if " ready (" in line]
    assert all(re.search(r"\) [\d.]+ s after it was started$", line) for line in ready)
    assert 1 <= sum(" ready (" in line for line in out.lines) <= 2  # warm workers only
    assert not ray.is_initialized()


def _pids(lines: list[str]) -> set[str]:
    """The worker pids named by ready lines (a run's log) or ready answers (``pid P, ...``)."""
    return set(re.findall(r"\bpid (\d+),", "\n".join(lines)))


def test_a_sessions_workers_are_kept_between_runs_and_built_again_for_another_config() -> None:
    import ray

    first, second = worker_config("seek_goal"), worker_config("turn_left")
    reference = [_run(InProcessExecutor(), c).digests() for c in (first, second)]
    assert reference[0] != reference[1]  # the second run shows which policy its workers hold
    executor = RayExecutor(workers=2)
    try:
        executor.prestart(first)
        runs = []
        with executor.session(lambda line: None):
            for config in (first, second, second):
                executor.warm_up(config)
                executor.check_policy(config)  # waits for Ray, then for a warm worker
                ray.get([ready for _, ready in executor._warm])  # both up before the run
                runs.append(_run(executor, config))
            assert len(executor._parked) == 2  # idle after the last run, until the session ends
            kept = ray.get([actor.ready.remote() for actor, _ in executor._parked])
        assert not executor._parked
    finally:
        executor.close()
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
        assert all("; kept from the run before)" in line for line in ready)
    assert not ray.is_initialized()


def test_a_kept_worker_that_died_while_idle_is_replaced_by_the_next_run() -> None:
    import os
    import signal

    config = worker_config()
    reference = _run(InProcessExecutor(), config).digests()
    executor = RayExecutor(workers=2)
    try:
        with executor.session(lambda line: None):
            first = _run(executor, config)
            assert len(executor._parked) == 2
            killed = min(_pids(first.lines))
            os.kill(int(killed), signal.SIGKILL)
            time.sleep(0.5)
            second = _run(executor, config)
    finally:
        executor.close()
    assert first.digests() == second.digests() == reference
    assert any(re.search(r"worker \d failed to start: ", line) for line in second.lines)
    assert _pids(second.lines)  # the other kept one ran (and maybe a new one)
    assert killed not in _pids(second.lines)


def _processes() -> list[str]:
    """The command lines of this process's descendants."""
    import os

    from harness.execution._ray_cleanup import _descendants

    found = []
    for pid in _descendants(os.getpid()):
        try:
            found.append(Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode())
        except OSError:
            continue  # gone meanwhile
    return found


def test_a_prestart_for_a_config_preloads_its_modules_in_the_workers_and_runs_no_monitor() -> None:
    import ray

    from harness.execution._ray import LOCAL_SYSTEM_CONFIG, preload_modules

    config = worker_config()
    names = list(preload_modules(config))
    assert names == ["harness.execution._rollout", "backends.pybullet"]  # a callable policy

    @ray.remote(num_cpus=0)
    def loaded(wanted: list[str]) -> list[str]:
        import sys

        return [name for name in wanted if name in sys.modules]

    executor = RayExecutor(workers=1)
    try:
        executor.prestart(config)
        executor.warm_up(config)
        assert executor.check_policy(config) is None
        # a worker the raylet started imported them before it was given anything to run
        assert ray.get(loaded.remote(names), timeout=120) == names
        running = _processes()
        assert any("raylet" in line for line in running)
        # no autoscaler monitor, log monitor or dashboard head was started (_lean_head): if a
        # Ray release moves what that relies on, this fails (and the monitors are killed late)
        unwanted = ("monitor.py", "log_monitor.py", "dashboard/dashboard.py")
        assert not [line for line in running if any(name in line for name in unwanted)]
        node = ray._private.worker._global_node
        assert sorted(node.all_processes) == ["gcs_server", "raylet"]
        # local sockets tried again every 100 ms, not every second (LOCAL_SYSTEM_CONFIG)
        assert LOCAL_SYSTEM_CONFIG.items() <= node._config.items()
    finally:
        executor.close()
    assert not ray.is_initialized()
    for _ in range(50):  # the raylet's workers are reaped a moment after it exits
        if not _processes():
            break
        time.sleep(0.1)
    assert _processes() == []


def test_the_lean_head_changes_ray_init_for_that_call_only() -> None:
    import ray
    import ray._private.node

    from harness.execution._ray import LEAN_HEAD_RAY, _lean_head

    assert ray.__version__.startswith(LEAN_HEAD_RAY), "check _lean_head against this Ray"
    base = ray._private.node.Node
    with _lean_head(ray) as lean:
        assert lean
        assert issubclass(ray._private.node.Node, base)
        assert ray._private.node.Node is not base
    assert ray._private.node.Node is base


def test_a_close_right_after_prestart_leaves_no_ray_running() -> None:
    import ray

    executor = RayExecutor(workers=1)
    executor.prestart(worker_config())
    executor.close()  # an error or Ctrl-C while the campaign is checked
    assert not ray.is_initialized()
    for _ in range(50):
        if not _processes():
            break
        time.sleep(0.1)
    assert _processes() == []
