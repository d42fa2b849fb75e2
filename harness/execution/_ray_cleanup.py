"""Cleaning up after an embedded Ray instance whose driver was killed.

A local Ray instance started by ``rover-harness run`` lives as long as its driver. When the
driver is SIGKILLed, the GCS and raylet go with it, but Ray's dashboard agent and runtime-env
agent are re-parented to init and stay alive (reproduced with Ray 2.61). So the driver records
the processes of the instance it started, with their start times, in
``$XDG_STATE_HOME/rover-harness/ray/<driver pid>.json`` (default ``~/.local/state/...``),
and removes the record when it shuts Ray down. The next local start (:func:`cleanup_stale_ray`,
also available as ``python -m harness.execution._ray_cleanup``) kills the processes of every
record whose driver is gone, checking each one's start time so that a reused pid is never
touched. Only Linux has the ``/proc`` this needs; elsewhere the functions do nothing.

A worker process the raylet started after the record was last written (a large start
interrupted while its workers still come up) is not in it; the record also holds the instance's
node id (``ray.get_runtime_context().get_node_id()``), which every process of that node is
started with (``--node-id=<id>`` on its command line, until a worker renames itself once it is
up, and then it exits with its raylet): those are killed too.
"""

from __future__ import annotations

import contextlib
import os
import signal
from pathlib import Path

from harness._files import atomic_write_json, load_json

__all__ = ["EmbeddedRay", "cleanup_stale_ray", "state_dir"]

_PROC = Path("/proc")


def state_dir() -> Path:
    """Where the records of embedded Ray instances are kept."""
    base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(base) / "rover-harness" / "ray"


def _start_time(pid: int) -> int | None:
    """The process's start time in clock ticks since boot, or ``None`` if it is not alive."""
    try:
        text = (_PROC / str(pid) / "stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()  # after "pid (comm) "
    if fields[0] in ("Z", "X"):  # a zombie is dead, whoever reaps it
        return None
    return int(fields[19])


def _is_ray(pid: int) -> bool:
    """Whether a process is one of Ray's (``ray::`` workers and agents, GCS, raylet, monitors)."""
    try:
        argv = (_PROC / str(pid) / "cmdline").read_bytes().split(b"\0")
    except OSError:
        return False
    first = argv[0].decode("utf-8", "replace")
    names = ("gcs_server", "raylet")
    return (
        first.startswith("ray::")
        or Path(first).name in names
        or any(b"/ray/" in a or b"/ray\\" in a for a in argv)
    )


def _descendants(pid: int) -> list[int]:
    children: dict[int, list[int]] = {}
    for entry in _PROC.glob("[0-9]*/stat"):
        with contextlib.suppress(OSError, ValueError, IndexError):
            text = entry.read_text()
            ppid = int(text[text.rindex(")") + 2 :].split()[1])
            children.setdefault(ppid, []).append(int(entry.parent.name))
    found: list[int] = []
    todo = [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return sorted(found)


class EmbeddedRay:
    """The record of the Ray instance this process started."""

    def __init__(self, node_id: str | None = None) -> None:
        self.pid = os.getpid()
        self.path = state_dir() / f"{self.pid}.json"
        self.node_id = node_id

    def record(self) -> None:
        """Write (or refresh) the list of this process's descendants, with their start times."""
        if not _PROC.is_dir():
            return
        processes = [
            [p, t]
            for p in _descendants(self.pid)
            if _is_ray(p) and (t := _start_time(p)) is not None
        ]
        doc = {
            "driver": [self.pid, _start_time(self.pid)],
            "processes": processes,
            "node_id": self.node_id,
        }
        with contextlib.suppress(OSError):  # bookkeeping must never stop a run
            atomic_write_json(self.path, doc)

    def forget(self) -> None:
        """Remove the record (Ray was shut down cleanly)."""
        with contextlib.suppress(OSError):
            self.path.unlink()


def cleanup_stale_ray() -> list[int]:
    """Kill the leftover processes of embedded Ray instances whose driver died; their pids."""
    folder = state_dir()
    if not _PROC.is_dir() or not folder.is_dir():
        return []
    killed: list[int] = []
    for record in sorted(folder.glob("*.json")):
        try:
            doc = load_json(record.read_text())
            driver, driver_start = doc["driver"]
            processes = [(int(p), int(t)) for p, t in doc["processes"]]
        except (OSError, ValueError, KeyError, TypeError):
            record.unlink(missing_ok=True)  # unreadable: nothing can be safely killed from it
            continue
        if driver_start is not None and _start_time(int(driver)) == driver_start:
            continue  # that driver is still running its instance
        node = doc.get("node_id")
        started_on_node = _started_on(node) if isinstance(node, str) and node else []
        for pid, started in [*processes, *started_on_node]:
            if pid not in killed and _start_time(pid) == started:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
        record.unlink(missing_ok=True)
    return killed


def _started_on(node_id: str) -> list[tuple[int, int]]:
    """The live processes (pid, start time) started for Ray node ``node_id``."""
    mark = f"--node-id={node_id}".encode()
    found = []
    for entry in _PROC.glob("[0-9]*/cmdline"):
        with contextlib.suppress(OSError, ValueError):
            if mark in entry.read_bytes().split(b"\0"):
                pid = int(entry.parent.name)
                started = _start_time(pid)
                if started is not None and pid != os.getpid():
                    found.append((pid, started))
    return found


if __name__ == "__main__":  # the documented manual command
    pids = cleanup_stale_ray()
    print(f"killed {len(pids)} leftover Ray processes: {pids}" if pids else "nothing to clean up")
