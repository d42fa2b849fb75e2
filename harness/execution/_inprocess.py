"""The in-process executor: the same work units as the Ray executor, run in the driver."""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from typing import Any

from harness.execution._capacity import check_fits, machine_memory
from harness.execution._retry import next_attempt
from harness.execution._rollout import RolloutRunner
from harness.execution._types import (
    Executor,
    LogSink,
    ResultSink,
    RolloutStatus,
    WorkerConfig,
    WorkUnit,
    robot_config,
)

__all__ = ["InProcessExecutor"]


class InProcessExecutor(Executor):
    """Run every work unit in this process, one after the other, without Ray.

    Retries follow ``harness.execution._retry``, as on Ray: an attempt that raises (a backend
    bug, a simulator failure) rebuilds the runner and runs the unit's undelivered rollouts
    again; a policy's failure never raises here (the runner reports it, ``POLICY_FAILED``). A
    runner that cannot be built at all (the policy or backend refused) stops the run, as a Ray
    worker whose constructor fails does.

    ``timeout_s`` is enforced as on Ray: an attempt at a unit has ``timeout_s`` per rollout it
    holds, and once that has passed the runner takes no further step; its rollouts still running
    are a timed-out attempt (retried, then ``TIMEOUT``), and the runner is built again for the
    next one. The clock is read between steps: a step of the backend that never returns is not
    ended here (a policy call is bounded by the policy's own deadlines).

    Args:
        policy: an already loaded policy object; by default each runner loads the campaign's.
        robot: the one real robot this process drives (its name is the scenario's namespace).
    """

    name = "inprocess"

    def __init__(self, *, policy: Any = None, robot: str | None = None) -> None:
        self._policy = policy
        self.robot = robot

    def prepare(self, config: WorkerConfig) -> None:
        """Refuse a batch whose envs' estimated memory is more than this machine has."""
        memory = machine_memory()
        check_fits(
            config, workers=1, cpus_per_worker=0, cpus=1, memory=memory, where="this machine"
        )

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
        self.prepare(config)
        if self.robot is not None:
            config = robot_config(config, self.robot)
        runner: RolloutRunner | None = None
        try:
            for unit in units:
                attempt: tuple[WorkUnit, int] | None = (unit, 1)
                while attempt is not None:
                    if stop is not None and stop.is_set():
                        return
                    rest, number = attempt
                    if runner is None:
                        runner = RolloutRunner(config, policy=self._policy)
                    delivered: set[int] = set()
                    budget = None if timeout_s is None else timeout_s * len(rest.tasks)
                    deadline = None if budget is None else time.monotonic() + budget
                    results = runner.run_iter(rest, attempt=number, deadline=deadline)
                    while True:
                        try:  # the attempt's failures only: what on_result raises stops the run
                            result = next(results, None)
                        except Exception as err:
                            log(
                                f"unit {unit.number} {list(rest.indices)} attempt {number}: {err!r}"
                            )
                            runner.close()
                            runner = None
                            failure = (RolloutStatus.CRASHED, repr(err))
                            attempt = next_attempt(
                                rest, delivered, number, retries, failure, on_result
                            )
                            break
                        if result is None and len(delivered) < len(rest.tasks):
                            reason = f"timed out (no result within {budget:g} s)"
                            left = [i for i in rest.indices if i not in delivered]
                            log(f"unit {unit.number} {left} attempt {number}: {reason}")
                            runner.close()
                            runner = None
                            failure = (RolloutStatus.TIMEOUT, reason)
                            attempt = next_attempt(
                                rest, delivered, number, retries, failure, on_result
                            )
                            break
                        if result is None:
                            attempt = None
                            break
                        delivered.add(result.index)
                        on_result(result)
                        if stop is not None and stop.is_set():
                            return
        finally:
            if runner is not None:
                runner.close()
