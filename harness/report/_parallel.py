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
import threading
from collections.abc import Callable
from typing import TypeVar

__all__ = ["both", "can_fork"]

A = TypeVar("A")
B = TypeVar("B")

#: Environment variable that turns the fork off (``0``): the same page, on one core.
ENV = "ROVER_REPORT_FORK"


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
            data = pickle.dumps(there(), protocol=pickle.HIGHEST_PROTOCOL)
            with os.fdopen(write_end, "wb") as out:
                out.write(data)
            status = 0
        finally:
            os._exit(status)
    os.close(write_end)
    try:
        a = here()
    finally:
        with os.fdopen(read_end, "rb") as pipe:
            data = pipe.read()
        _, wait_status = os.waitpid(pid, 0)
    if os.waitstatus_to_exitcode(wait_status) != 0 or not data:
        return a, there()  # the child failed: the same work here, so its error surfaces here
    b: B = pickle.loads(data)
    return a, b
