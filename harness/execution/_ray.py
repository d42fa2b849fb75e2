"""The Ray executor: work units scheduled on Ray actors, each owning its backends and policy.

The driver keeps one work unit in flight per actor. The actor's ``run`` is a Ray generator that
yields each rollout's result the step it ends, and the driver waits on those streams with
``ray.wait``, so every rollout reaches the verifier the moment it finishes. An actor that dies
(a crashed process, a lost node) or runs a unit past its deadline is killed and replaced, and
the rollouts of its unit not delivered yet go back to the front of the queue for any actor to
take (in their original slots), up to ``retries`` times; after that each of them is reported as
not completed, with the reason. A policy that kills its actor's process (it runs inside it)
cannot be told from a lost worker: that too is a crash, retried, then incomplete; a policy's
failure the actor sees (what it raised or answered) is a result, streamed like any other.

Ray is started in ``harness.execution._ray_start``, the actors live in
``harness.execution._ray_pool``; Ray is imported only when a run starts.
"""

from __future__ import annotations

import os
import re
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from harness._lazy import require
from harness.errors import ExecutionError, PolicyError
from harness.execution._capacity import check_fits, machine_cpus, machine_memory
from harness.execution._ray_pool import Worker, WorkerPool
from harness.execution._ray_start import RayConnection, check_reachable
from harness.execution._retry import give_up, next_attempt
from harness.execution._types import (
    Executor,
    LogSink,
    ResultSink,
    RolloutStatus,
    WorkerConfig,
    WorkUnit,
    robot_config,
)

__all__ = ["RayExecutor"]

#: Seconds to wait for a first worker to come up before deciding none can.
_START_TIMEOUT_S = 120.0

_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def _last_line(err: BaseException) -> str:
    """The line of a Ray error that says what went wrong (the end of the remote traceback)."""
    text = _ANSI.sub("", str(getattr(err, "error_msg", None) or err))
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return lines[-1] if lines else type(err).__name__


class RayExecutor(Executor):
    """Run work units on Ray actors.

    Inside a ``with`` block the Ray instance and the idle actors stay up between runs, and an
    actor whose runner holds another config builds it again in place for the next run.

    Args:
        workers: number of actors (each takes ``cpus_per_worker`` CPUs).
        address: a Ray cluster to join (``ray.init(address=...)``); ``None`` joins the cluster
            named by ``RAY_ADDRESS`` if set, else starts a local instance with ``workers`` CPUs.
        cpus_per_worker: CPUs each actor reserves.
        robots: real robots, one actor each (``workers`` is then their number): actor n asks
            for the custom resource ``robot:<name>`` (so it lands on the node wired to that
            robot) and drives it with ``params["namespace"] = name``. A local instance this
            executor starts offers every ``robot:<name>`` itself. Their actors are never kept.
    """

    name = "ray"

    def __init__(
        self,
        *,
        workers: int,
        address: str | None = None,
        cpus_per_worker: float = 1.0,
        robots: Sequence[str] = (),
    ) -> None:
        if workers < 1:
            raise ExecutionError(f"workers must be at least 1, found {workers}")
        self.robots = tuple(robots)
        if self.robots and workers != len(self.robots):
            raise ExecutionError(
                f"one worker per robot: {len(self.robots)} robots, found workers={workers}"
            )
        self.workers = workers
        self.address = address
        self.cpus_per_worker = cpus_per_worker
        cpus = max(1, int(workers * cpus_per_worker))
        joins = address or os.environ.get("RAY_ADDRESS") or None  # else a local instance
        self.connection = RayConnection(joins, cpus, self.robots)
        self.pool: WorkerPool | None = None
        self._early_log: list[str] = []  # what prepare() had to say, for the next run's log

    def prepare(self, config: WorkerConfig) -> None:
        self._check_fits(config, None)
        if self.held and not self.robots:  # each robot's actor is placed when its run starts
            pool = self._pool(self._early_log.append)  # joining checks the address
            self._check_fits(config, pool)
            pool.fill(config)
        elif self.connection.address:
            check_reachable(self.connection.address)

    def _check_fits(self, config: WorkerConfig, pool: WorkerPool | None) -> None:
        """Refuse more workers, or a larger batch, than the Ray instance can serve: before a
        local instance starts, this machine's CPUs and memory; once ``pool`` is on a cluster,
        the cluster's (``ray.cluster_resources()``)."""
        if self.connection.address is None and pool is None:
            where, cpus, memory = "this machine", float(machine_cpus()), float(machine_memory())
        elif self.connection.address is not None and pool is not None:
            total = pool.ray.cluster_resources()
            where = f"the Ray cluster at {self.connection.address}"
            cpus, memory = float(total.get("CPU", 0.0)), float(total.get("memory", float("inf")))
        else:
            return
        workers, per_worker = self.workers, self.cpus_per_worker
        check_fits(
            config, workers=workers, cpus_per_worker=per_worker, cpus=cpus, memory=memory,
            where=where,
        )  # fmt: skip

    def policy_shape(self, config: WorkerConfig, observation: Any = None) -> tuple[int, ...] | None:
        worker = None if self.pool is None else self.pool.find(config)
        if worker is None or self.pool is None:
            raise LookupError("no worker was started for this config (prepare())")
        ray = self.pool.ray
        try:
            if worker.answer is not None:
                self.pool.read(worker, timeout=_START_TIMEOUT_S)
            shape = ray.get(
                worker.actor.observation_shape.remote(observation), timeout=_START_TIMEOUT_S
            )
        except Exception as err:
            built = isinstance(err, ray.exceptions.RayTaskError)  # configure() raised
            constructed = getattr(err, "actor_init_failed", False) and not worker.rebuilt
            if not (built or constructed):  # the process died, or failed an earlier config
                raise LookupError(f"the worker did not answer: {_last_line(err)}") from err
            raise PolicyError(re.sub(r"^[\w.]+(Error|Exception): ", "", _last_line(err))) from err
        return None if shape is None else tuple(shape)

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
        try:
            self._check_fits(config, None)
            pool = self._pool(log)
            self._check_fits(config, pool)
            for line in self._early_log:
                log(line)
            self._early_log = []
            run = _Scheduler(self, pool, config, units, retries, timeout_s, on_result, log, stop)
            run.run()
        finally:
            if not self.held:
                self.close()

    def close(self) -> None:
        if self.pool is not None:
            self.pool.clear()
            self.connection.close(self.pool.ray)
            self.pool = None

    def _pool(self, log: LogSink) -> WorkerPool:
        """The worker pool, on a Ray instance that is up (joined or started now if need be)."""
        ray = require("ray", "ray", "the Ray executor")
        if self.connection.open(ray, log) or self.pool is None:  # a new instance: a new pool
            self.pool = WorkerPool(ray, 0 if self.robots else self.workers, self.cpus_per_worker)
        return self.pool


@dataclass
class _Slot:
    """One worker place: its current worker, and the unit it runs."""

    number: int
    worker: Worker | None = None
    unit: WorkUnit | None = None
    attempt: int = 0
    stream: Any = None  # the ObjectRefGenerator of the unit being run
    delivered: set[int] = field(default_factory=set)
    deadline: float = float("inf")
    retired: bool = False  # its worker cannot be built any more: no other is started here

    @property
    def ready(self) -> bool:
        return self.worker is not None and self.worker.answer is None


@dataclass
class _Scheduler:
    """One run's loop: keeps a unit in flight on each slot's worker until the queue is empty."""

    executor: RayExecutor
    pool: WorkerPool
    config: WorkerConfig
    units: Sequence[WorkUnit]
    retries: int
    timeout_s: float | None
    on_result: ResultSink
    log: LogSink
    stop: threading.Event | None  # set by a sequential run once settled: the actors are killed

    def __post_init__(self) -> None:
        self.ray = self.pool.ray
        self.queue: deque[tuple[WorkUnit, int]] = deque((u, 1) for u in self.units)
        self.slots = [_Slot(n) for n in range(min(self.executor.workers, max(1, len(self.units))))]
        self.start_failures = 0
        self.ever_ready = False

    def _spawn(self, slot: _Slot) -> None:
        """Give the slot an idle worker (none with robots), else a new one."""
        slot.worker = self.pool.take(self.config)
        if slot.worker is None and self.executor.robots:
            robot = self.executor.robots[slot.number]
            slot.worker = self.pool.new(robot_config(self.config, robot), {f"robot:{robot}": 1})
        elif slot.worker is None:
            slot.worker = self.pool.new(self.config)

    def _retire(self, slot: _Slot) -> None:
        if slot.worker is not None:
            self.pool.kill(slot.worker)
        slot.worker, slot.retired = None, True
        self.log(f"worker {slot.number} is not started again")
        if all(s.retired for s in self.slots):
            while self.queue:
                unit, attempt = self.queue.popleft()
                give_up(
                    unit, RolloutStatus.CRASHED, "no Ray worker left to run it", attempt,
                    self.on_result,
                )  # fmt: skip

    def _replace(self, slot: _Slot) -> None:
        if slot.worker is not None:
            self.pool.kill(slot.worker)
        slot.worker, slot.unit, slot.stream, slot.deadline = None, None, None, float("inf")
        if self.queue or any(s.unit is not None for s in self.slots):
            self._spawn(slot)

    def run(self) -> None:
        if not self.queue:
            return
        for slot in self.slots:
            self._spawn(slot)
        try:
            while self.queue or any(s.unit is not None for s in self.slots):
                if self.stop is not None and self.stop.is_set():
                    self.log("stop requested: the workers are stopped")
                    break
                self._dispatch()
                self._wait_once()
                self._check_start()
        finally:
            for slot in self.slots:
                if slot.worker is not None and slot.unit is None:
                    self.pool.put(slot.worker)  # idle (ready, or still starting): kept
                elif slot.worker is not None:
                    self.pool.kill(slot.worker)

    def _dispatch(self) -> None:
        for slot in self.slots:
            if not self.queue:
                return
            if slot.retired:
                continue
            if slot.worker is None:
                self._spawn(slot)  # a place left empty when there was nothing to run
            elif slot.ready and slot.unit is None:
                unit, attempt = self.queue.popleft()
                slot.unit, slot.attempt = unit, attempt
                slot.stream = slot.worker.actor.run.remote(unit, attempt)
                slot.delivered = set()
                if self.timeout_s is not None:
                    slot.deadline = time.monotonic() + self.timeout_s * len(unit.tasks)

    def _wait_once(self) -> None:
        owners: dict[int, _Slot] = {}  # what each slot waits for: its worker's answer, or stream
        for slot in self.slots:
            answer = None if slot.worker is None else slot.worker.answer
            if answer is not None or slot.stream is not None:
                owners[id(answer if answer is not None else slot.stream)] = slot
        waitables = [s.stream if s.ready else s.worker.answer for s in owners.values() if s.worker]
        if not waitables:
            time.sleep(0.05)
            return
        next_deadline = min((s.deadline for s in self.slots), default=float("inf"))
        wait_s = min(max(0.0, next_deadline - time.monotonic()), 1.0)
        done, _ = self.ray.wait(waitables, num_returns=1, timeout=wait_s)
        for item in done:
            slot = owners[id(item)]
            if slot.stream is item:
                self._on_streamed(slot)
            elif slot.worker is not None:
                self._on_ready(slot, slot.worker)
        now = time.monotonic()
        for slot in self.slots:
            if slot.unit is not None and now > slot.deadline:
                assert self.timeout_s is not None
                budget = self.timeout_s * len(slot.unit.tasks)
                self._failed(
                    slot, RolloutStatus.TIMEOUT, f"worker timed out (no result within {budget:g} s)"
                )

    def _on_ready(self, slot: _Slot, worker: Worker) -> None:
        try:
            where = self.pool.read(worker)
        except Exception as err:
            worker.answer = None  # read
            self.start_failures += 1
            reason = _last_line(err)
            self.log(f"worker {slot.number} failed to start: {reason}")
            if getattr(err, "actor_init_failed", False) and not worker.rebuilt:
                if not self.ever_ready:
                    # its own constructor raised (bad checkpoint, unknown backend): so will
                    # every one
                    raise ExecutionError(f"the Ray workers cannot start: {reason}") from err
                # it built for the workers before (what it needs is gone now: a policy server
                # that died): the place is left empty, the others go on
                self._retire(slot)
                return
            if not self.ever_ready and self.start_failures > self.retries + len(self.slots):
                raise ExecutionError(f"no Ray worker could start; the last said: {reason}") from err
            self._replace(slot)
            return
        worker.answer = None
        embedded = self.executor.connection.embedded
        if not self.ever_ready and embedded is not None:
            embedded.record()  # the runtime-env agent has started workers by now
        self.ever_ready = True
        took = time.monotonic() - worker.started
        self.log(f"worker {slot.number} ready ({where}) {took:.2f} s after it was started")

    def _on_streamed(self, slot: _Slot) -> None:
        """The next result of a slot's unit is in (or the unit is over, or its worker died)."""
        unit = slot.unit
        assert unit is not None
        try:
            ref = next(slot.stream)
        except StopIteration:
            slot.unit = None
            slot.stream = None
            slot.deadline = float("inf")
            return
        try:
            result = self.ray.get(ref)
        except Exception as err:
            self.log(f"unit {unit.number}: {_last_line(err)}")
            self._failed(slot, RolloutStatus.CRASHED, f"worker died: {type(err).__name__}")
            return
        slot.delivered.add(result.index)
        self.on_result(result)

    def _failed(self, slot: _Slot, status: RolloutStatus, reason: str) -> None:
        """Replace the slot's worker; the rollouts of its unit not delivered yet go again."""
        unit, attempt = slot.unit, slot.attempt
        assert unit is not None
        left = [t.index for t in unit.tasks if t.index not in slot.delivered]
        self.log(f"unit {unit.number} {left} attempt {attempt}: {reason}")
        slot.unit = None
        again = next_attempt(
            unit, slot.delivered, attempt, self.retries, (status, reason), self.on_result
        )
        if again is not None:
            self.queue.appendleft(again)
        self._replace(slot)

    def _check_start(self) -> None:
        """Stop waiting when no worker is up and none has come up for ``_START_TIMEOUT_S``."""
        if any(s.ready for s in self.slots):
            return
        newest = max((s.worker.started for s in self.slots if s.worker), default=None)
        if newest is None or time.monotonic() - newest <= _START_TIMEOUT_S:
            return
        message = (
            f"no Ray worker became ready within {_START_TIMEOUT_S:g} s; does the cluster "
            f"have {self.executor.cpus_per_worker:g} free CPU per worker?"
        )
        if not self.ever_ready:
            raise ExecutionError(message)
        self.log(message)  # workers ran, then the cluster lost them all: report, do not hang
        while self.queue:
            unit, attempt = self.queue.popleft()
            give_up(
                unit, RolloutStatus.CRASHED, "no Ray worker left to run it", attempt, self.on_result
            )
