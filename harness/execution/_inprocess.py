"""The in-process executor: the same work units as the Ray executor, run in the driver."""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any, Protocol

from harness.errors import HarnessError
from harness.execution._rollout import RolloutRunner
from harness.execution._types import (
    RolloutResult,
    RolloutStatus,
    WorkerConfig,
    WorkUnit,
    robot_config,
)

__all__ = ["Executor", "InProcessExecutor", "give_up"]

#: Called in the driver with each rollout result as soon as it is known.
ResultSink = Callable[[RolloutResult], None]
#: Called with one line for ``run.log`` when something worth recording happens.
LogSink = Callable[[str], None]


class Executor(Protocol):
    """Runs work units and hands every rollout result to ``on_result`` as it arrives."""

    name: str

    def run(
        self,
        config: WorkerConfig,
        units: Sequence[WorkUnit],
        *,
        retries: int,
        timeout_s: float | None,
        on_result: ResultSink,
        log: LogSink,
        stop: threading.Event | None = None,
    ) -> None:
        """Run ``units``; once ``stop`` is set, start no new rollout and return soon."""
        ...


def give_up(
    unit: WorkUnit, status: RolloutStatus, reason: str, attempts: int, on_result: ResultSink
) -> None:
    """Report every rollout of ``unit`` as not completed, naming each one and the reason."""
    for task in unit.tasks:
        on_result(
            RolloutResult(
                task.index,
                task.seed,
                status,
                error=(
                    f"rollout {task.index} (seed {task.seed}): {reason} "
                    f"({attempts} attempt{'s' if attempts != 1 else ''})"
                ),
                attempts=attempts,
            )
        )


class InProcessExecutor:
    """Run every work unit in this process, one after the other, without Ray.

    A rollout that raises a HarnessError is reported by the runner itself; any other exception
    (a backend bug, a simulator failure) rebuilds the runner and retries the unit up to
    ``retries`` times. Timeouts are not enforced in process: nothing can stop a stuck call.

    Args:
        policy: an already loaded policy object; by default each runner loads the campaign's.
        robot: the one real robot this process drives (its name is the scenario's namespace).
    """

    name = "inprocess"

    def __init__(self, *, policy: Any = None, robot: str | None = None) -> None:
        self._policy = policy
        self.robot = robot

    def run(
        self,
        config: WorkerConfig,
        units: Sequence[WorkUnit],
        *,
        retries: int,
        timeout_s: float | None,
        on_result: ResultSink,
        log: LogSink,
        stop: threading.Event | None = None,
    ) -> None:
        del timeout_s
        if self.robot is not None:
            config = robot_config(config, self.robot)
        runner: RolloutRunner | None = None
        try:
            for unit in units:
                if stop is not None and stop.is_set():
                    return
                attempt, rest = 1, unit
                while rest.tasks:
                    delivered: set[int] = set()
                    try:
                        if runner is None:
                            runner = RolloutRunner(config, policy=self._policy)
                        for result in runner.run_iter(rest, attempt=attempt):
                            delivered.add(result.index)
                            on_result(result)
                            if stop is not None and stop.is_set():
                                return
                    except HarnessError:
                        raise
                    except Exception as err:
                        log(f"unit {unit.number} attempt {attempt} failed: {err!r}")
                        if runner is not None:
                            runner.close()
                        runner = None
                        rest = WorkUnit(
                            unit.number,
                            unit.start,
                            tuple(t for t in rest.tasks if t.index not in delivered),
                        )
                        if attempt > retries:
                            give_up(rest, RolloutStatus.CRASHED, repr(err), attempt, on_result)
                            break
                        attempt += 1
                        continue
                    break
        finally:
            if runner is not None:
                runner.close()
