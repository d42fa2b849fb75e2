"""What an executor can serve: a worker count against its CPUs, a batch against its memory.

Checked before any worker starts (``Executor.prepare`` and ``run``), so a value no machine can
serve is refused with the limit instead of starting 100,000 workers or building 10^8 envs. The
memory a batch takes is estimated from the backend's declared memory per env
(``harness.registry.env_memory``) times the envs every worker holds.
"""

from __future__ import annotations

import os

from harness.errors import ExecutionError
from harness.execution._rollout import worker_batch
from harness.execution._types import WorkerConfig

__all__ = ["check_fits", "machine_cpus", "machine_memory"]


def machine_cpus() -> int:
    """The CPUs of this machine (what ``execution.workers: auto`` starts one worker per)."""
    return max(1, os.cpu_count() or 1)


def machine_memory() -> int:
    """The physical memory of this machine, in bytes."""
    return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))


def check_fits(
    config: WorkerConfig,
    *,
    workers: int,
    cpus_per_worker: float,
    cpus: float,
    memory: float,
    where: str,
) -> None:
    """Refuse ``workers`` workers of ``cpus_per_worker`` CPUs each running ``config`` when
    ``where`` (``"this machine"``, a cluster) offers fewer than ``cpus`` CPUs in all, or when
    their envs' estimated memory is more than ``memory`` bytes.

    >>> from harness.execution import PolicySource
    >>> config = WorkerConfig("pybullet/turtlebot3-nav", {}, PolicySource("onnx"), batch=10**8)
    >>> check_fits(config, workers=1, cpus_per_worker=1, cpus=2, memory=2**34, where="here")
    Traceback (most recent call last):
    ...
    harness.errors.ExecutionError: execution.batch 100000000: ...

    Raises:
        ExecutionError: naming the value, what it needs and the limit ``where`` sets.
    """
    if workers * cpus_per_worker > cpus:
        most = int(cpus // cpus_per_worker)
        raise ExecutionError(
            f"{workers} workers (execution.workers or --workers): {where} offers {cpus:g} CPUs "
            f"and each worker takes {cpus_per_worker:g}, so at most {most} "
            f"worker{'s' if most != 1 else ''} can run"
        )
    from harness.registry import env_memory

    batch = worker_batch(config.backend, config.batch)
    per_env = env_memory(config.backend)
    need = workers * batch * per_env
    if need > memory:
        most = max(0, int(memory // (workers * per_env)))
        raise ExecutionError(
            f"execution.batch {config.batch}: {workers} worker(s) of {batch} envs of backend "
            f"{config.backend!r} ({per_env / 2**20:g} MB each) need about {need / 2**30:.3g} GiB, "
            f"more than the {memory / 2**30:.3g} GiB {where} has; at most batch {most} fits"
        )
