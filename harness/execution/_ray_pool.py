"""The Ray workers one executor owns: actors that build a runner and run work units on it.

A worker is started for a config (its constructor builds the runner) and can build its runner
again for another config in place (:meth:`WorkerBody.configure`): the process, with torch and
the backend imported, is kept. The pool holds the idle ones, started by
``RayExecutor.prepare`` or left by a run, for the next run to take.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from harness.execution._types import WorkerConfig, WorkUnit

__all__ = ["Worker", "WorkerBody", "WorkerPool"]


class WorkerBody:
    """The actor: builds its runner for a config, then runs work units on request."""

    def __init__(self, config: WorkerConfig) -> None:
        from harness.execution._rollout import RolloutRunner

        self._runner: Any = RolloutRunner(config)

    def ready(self, kept: bool = False) -> str:
        """Where this worker runs; ``kept``: it ran a run of the same executor before."""
        import ray

        where = f"pid {os.getpid()}, node {ray.get_runtime_context().get_node_id()}"
        return f"{where}; kept from the run before" if kept else where

    def configure(self, config: WorkerConfig) -> str:
        """Close this worker's runner and build one for ``config`` in the same process."""
        from harness.execution._rollout import RolloutRunner

        old, self._runner = self._runner, None
        if old is not None:
            old.close()
        self._runner = RolloutRunner(config)
        return self.ready(kept=True)

    def observation_shape(self, observation: Any = None) -> list[int] | None:
        if observation is not None:
            from harness.execution._rollout import probe_policy

            probe_policy(self._runner.policy, observation, self._runner.config.policy.kind)
        shape = getattr(self._runner.policy, "observation_shape", None)
        return None if shape is None else [int(n) for n in shape]

    def run(self, unit: WorkUnit, attempt: int) -> Iterator[Any]:
        # a generator method: Ray streams each rollout's result the moment it ends
        yield from self._runner.run_iter(unit, attempt=attempt)


@dataclass
class Worker:
    """One actor, the config its runner is (being) built for, and the ref that answers once
    it is (``None`` once the answer was read). ``rebuilt``: that answer is a ``configure``'s,
    so an actor that failed to start is one that failed to start for an earlier config;
    ``superseded``: the answer for that config, if it was not read."""

    actor: Any
    config: WorkerConfig
    answer: Any
    started: float = field(default_factory=time.monotonic)
    rebuilt: bool = False
    superseded: Any = None


class WorkerPool:
    """The idle workers of one executor, up to ``size`` of them (each holds its CPUs)."""

    def __init__(self, ray: Any, size: int, cpus_per_worker: float) -> None:
        self.ray = ray
        self.size = size
        self.cpus_per_worker = cpus_per_worker
        self.idle: list[Worker] = []
        self._actor_class = ray.remote(WorkerBody)

    def new(self, config: WorkerConfig, resources: dict[str, float] | None = None) -> Worker:
        """Start a worker for ``config`` (returns at once; its answer comes when it is up)."""
        actor = self._actor_class.options(
            num_cpus=self.cpus_per_worker, max_restarts=0, max_task_retries=0, resources=resources
        ).remote(config)
        return Worker(actor, config, actor.ready.remote())

    def fill(self, config: WorkerConfig) -> None:
        """Have ``size`` idle workers for ``config``: idle ones of another config build their
        runner again for it, new ones start for the rest."""
        self.idle = [self._for(worker, config) for worker in self._usable()]
        self.idle += [self.new(config) for _ in range(self.size - len(self.idle))]

    def take(self, config: WorkerConfig) -> Worker | None:
        """An idle worker for ``config`` (one already built for it first), or ``None``."""
        self.idle = sorted(self._usable(), key=lambda w: (w.config == config, w.answer is None))
        return self._for(self.idle.pop(), config) if self.idle else None

    def find(self, config: WorkerConfig) -> Worker | None:
        """An idle worker started or built for ``config``, left in the pool."""
        return next((w for w in reversed(self.idle) if w.config == config), None)

    def put(self, worker: Worker) -> None:
        """Keep an idle worker for the next run (killed when the pool is full)."""
        if len(self.idle) < self.size:
            self.idle.append(worker)
        else:
            self.kill(worker)

    def read(self, worker: Worker, timeout: float | None = None) -> Any:
        """The worker's answer (raising what the worker raised). Every answer is read before
        it is dropped: an error Ray holds and nobody read (a ``configure`` that could not load
        the next policy) is printed when it is freed."""
        if worker.superseded is not None:
            with contextlib.suppress(Exception):  # done by now: the actor runs calls in order
                self.ray.get(worker.superseded, timeout=timeout)
            worker.superseded = None
        return self.ray.get(worker.answer, timeout=timeout)

    def kill(self, worker: Worker) -> None:
        """Kill a worker (its answers read first, if they are in)."""
        if worker.answer is not None:
            with contextlib.suppress(Exception):
                self.read(worker, timeout=0)
        with contextlib.suppress(Exception):
            self.ray.kill(worker.actor, no_restart=True)

    def clear(self) -> None:
        """Kill every idle worker."""
        idle, self.idle = self.idle, []
        for worker in idle:
            self.kill(worker)

    def _for(self, worker: Worker, config: WorkerConfig) -> Worker:
        """``worker``, asked again where it runs (it was idle), or built again for ``config``
        (after its constructor, if that is still running)."""
        if worker.config != config:
            if worker.answer is not None and not self.ray.wait([worker.answer], timeout=0)[0]:
                worker.superseded = worker.answer  # still starting (or building) for the other
            worker.config, worker.started, worker.rebuilt = config, time.monotonic(), True
            worker.answer = worker.actor.configure.remote(config)
        elif worker.answer is None:
            worker.answer = worker.actor.ready.remote(kept=True)
        return worker

    def _usable(self) -> list[Worker]:
        """The idle workers, without those whose answer says they failed (killed)."""
        usable = []
        for worker in self.idle:
            if worker.answer is not None and self.ray.wait([worker.answer], timeout=0)[0]:
                try:
                    self.read(worker)
                except Exception:
                    self.kill(worker)
                    continue
            usable.append(worker)
        return usable
