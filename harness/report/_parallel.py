"""Two halves of the report's work at once: one in a forked copy of the process.

Reading the traces and drawing the figures are CPU-bound Python (matplotlib), and once a run
ends its workers leave the second core idle. :func:`both` runs one callable in a ``fork()``ed
child and the other in this process; the child sends its result back pickled. It forks only
where that is safe and useful: a POSIX system with more than one usable core, and a process
running a single thread (a fork copies only the calling thread: a lock held by another, such
as a Ray client's, would stay held in the child). Otherwise, and whenever the child fails in
any way, the work is done here one after the other, so an error is raised in this process
with its own type and message, and the result never depends on which path ran.
"""

from __future__ import annotations

import os
import pickle
import select
import signal
import threading
import time
from collections.abc import Callable
from typing import TypeVar

__all__ = ["both", "can_fork"]

A = TypeVar("A")
B = TypeVar("B")

#: Environment variable that turns the fork off (``0``): the same page, on one core.
ENV = "ROVER_REPORT_FORK"

#: How long the parent waits for the child's half at least (seconds; else 10x its own half).
PATIENCE_S = 60.0


def can_fork() -> bool:
    """Whether :func:`both` may fork here (see the module docstring)."""
    if not hasattr(os, "fork") or os.environ.get(ENV, "1") == "0":
        return False
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return (cores or 1) > 1 and threading.active_count() == 1


def both(here: Callable[[], A], there: Callable[[], B]) -> tuple[A, B]:
    """``(here(), there())``, ``there`` in a forked child when :func:`can_fork`.

    >>> both(lambda: 1 + 1, lambda: "two")
    (2, 'two')
    """
    if not can_fork():
        return here(), there()
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: compute, send, leave without running the parent's exit handlers
        os.close(read_end)
        status = 1
        try:
            payload = pickle.dumps(there(), protocol=pickle.HIGHEST_PROTOCOL)
            with os.fdopen(write_end, "wb") as out:
                out.write(payload)
            status = 0
        finally:
            os._exit(status)
    os.close(write_end)
    started = time.monotonic()
    try:
        a = here()
    finally:
        patience = max(PATIENCE_S, 10 * (time.monotonic() - started))
        data = _collect(read_end, pid, patience)
    if data is None:
        return a, there()  # the child failed: the same work here, so its error surfaces here
    b: B = pickle.loads(data)
    return a, b


def _collect(fd: int, pid: int, patience: float) -> bytes | None:
    """The child's answer, or ``None`` if it failed or sent nothing within ``patience``
    seconds (then it is killed: a fork must never hang the report)."""
    chunks: list[bytes] = []
    deadline = time.monotonic() + patience
    with os.fdopen(fd, "rb", buffering=0) as pipe:
        while True:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([pipe], [], [], left)[0]:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                return None
            chunk = pipe.read(1 << 20)
            if not chunk:
                break
            chunks.append(chunk)
    _, status = os.waitpid(pid, 0)
    if os.waitstatus_to_exitcode(status) != 0 or not chunks:
        return None
    return b"".join(chunks)
