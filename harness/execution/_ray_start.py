"""Starting, joining, checking and stopping the Ray instance an executor runs on.

Everything here is Ray's public API (``ray.init`` options, ``ray.nodes()``, ``ray.shutdown``).
A local instance is started from the calling thread: the processes Ray forks die with the
thread that forked them, so the executor's owner (the driver's main thread) must call it.
"""

from __future__ import annotations

import os
import shutil
import socket
import tempfile
import time
from typing import Any

from harness.errors import ExecutionError
from harness.execution._archive import log_stamp
from harness.execution._ray_cleanup import EmbeddedRay, cleanup_stale_ray
from harness.execution._types import LogSink

__all__ = ["CONNECT_TIMEOUT_S", "RayConnection", "check_address", "check_reachable"]

#: Seconds to wait for a cluster's address to accept a connection before ``ray.init``, which
#: otherwise retries an unreachable address for minutes.
CONNECT_TIMEOUT_S = 10.0


def check_address(address: str) -> tuple[str, int] | None:
    """The host and port of a Ray address (``None`` for ``auto`` and ``local``, Ray's to
    resolve), refusing what no cluster can listen on before anything is started.

    An address is ``HOST:PORT`` (the GCS address ``ray start --head`` prints), ``ray://HOST:PORT``
    (a Ray Client server), ``auto`` or ``local``; the port is 1 to 65535.

    >>> check_address("10.0.0.5:6379"), check_address("ray://head:10001"), check_address("auto")
    (('10.0.0.5', 6379), ('head', 10001), None)
    >>> check_address("localhost:99999")
    Traceback (most recent call last):
    ...
    harness.errors.ExecutionError: --address 'localhost:99999': the port must be 1 to 65535, ...

    Raises:
        ExecutionError: anything else (an empty string, no port, another scheme).
    """
    if address in ("auto", "local"):
        return None
    scheme, sep, rest = address.rpartition("://")
    host, colon, port = rest.rpartition(":")
    if (sep and scheme != "ray") or not colon or not host.strip("[]") or not port.isdigit():
        raise ExecutionError(
            f"--address {address!r}: expected HOST:PORT (the GCS address `ray start --head` "
            "prints), 'auto' or 'ray://HOST:PORT'"
        )
    if not 1 <= int(port) <= 65535:
        raise ExecutionError(f"--address {address!r}: the port must be 1 to 65535, found {port}")
    return host.strip("[]"), int(port)


def check_reachable(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Fail fast, with the reason, when a Ray address does not accept TCP connections.

    ``auto`` (the address file ``ray start`` leaves) and ``local`` are Ray's to resolve.

    >>> check_reachable("127.0.0.1:1", timeout_s=2)
    Traceback (most recent call last):
    ...
    harness.errors.ExecutionError: cannot join the Ray cluster at 127.0.0.1:1: ...
    """
    where = check_address(address)
    if where is None:
        return
    try:
        with socket.create_connection(where, timeout=timeout_s):
            pass
    except OSError as err:
        reason = "timed out" if isinstance(err, TimeoutError) else (err.strerror or str(err))
        raise ExecutionError(
            f"cannot join the Ray cluster at {address}: {reason} (within {timeout_s:g} s); is "
            "`ray start --head` running there, and is the port the GCS port it printed?"
        ) from err


class RayConnection:
    """This process's connection to Ray: a cluster it joined, or a local instance it started.

    Args:
        address: the cluster to join (``ray.init(address=...)``); ``None`` starts a local
            instance with ``cpus`` CPUs and one ``robot:<name>`` resource per robot.
    """

    def __init__(self, address: str | None, cpus: int, robots: tuple[str, ...]) -> None:
        self.address = address
        self.cpus = cpus
        self.robots = robots
        self.owned = False  # this connection joined or started the Ray this process uses
        self.embedded: EmbeddedRay | None = None  # the record of the local instance started
        self.nowhere: str | None = None  # the empty folder Ray was started from (_init)

    def open(self, ray: Any, log: LogSink) -> bool:
        """Join or start Ray, unless this process is connected already (then it uses that
        connection); True when this call connected. A local instance this connection started
        whose node Ray reports dead (its raylet was lost) is shut down and started again."""
        if ray.is_initialized():
            if self.embedded is None or any(node["Alive"] for node in ray.nodes()):
                return False
            log("the local Ray instance lost its node (raylet); starting a new one")
            self.close(ray)
        common: dict[str, Any] = {
            "include_dashboard": False,
            "log_to_driver": False,
            "logging_level": "ERROR",
        }
        try:
            if self.address:
                check_reachable(self.address)
                self._init(ray, address=self.address, **common)
                self.owned = True
                log(f"joined the Ray cluster at {self.address}")
                return True
            killed = cleanup_stale_ray()
            if killed:
                log(f"killed {len(killed)} processes a killed run's Ray instance left: {killed}")
            began = time.time()
            # "local": a fresh instance even when `ray start` left one running on this machine
            resources = {f"robot:{r}": 1.0 for r in self.robots}
            self._init(
                ray, address="local", num_cpus=self.cpus, resources=resources or None, **common
            )
        except ExecutionError:
            raise
        except Exception as err:
            where = f"the Ray cluster at {self.address}" if self.address else "a local Ray instance"
            raise ExecutionError(f"cannot start or join {where}: {err}") from err
        self.owned = True
        self.embedded = EmbeddedRay(ray.get_runtime_context().get_node_id())
        self.embedded.record()
        log(
            f"started a local Ray instance with {self.cpus} worker CPUs in "
            f"{time.time() - began:.2f} s (from {log_stamp(began)})"
        )
        return True

    def _init(self, ray: Any, **options: Any) -> None:
        """``ray.init(**options)`` from an empty folder of this connection's own.

        ray.init puts the driver's current folder first on every worker's ``sys.path``, and a
        local instance starts its workers in it: started from there, a ``torch.py`` or
        ``numpy.py`` in the folder the command was started from stays out of them. (A job
        ``working_dir`` would do it too, but Ray then starts a second set of workers.) The
        folder lives until :meth:`close`.
        """
        nowhere = tempfile.mkdtemp(prefix="rover-ray-")
        here = os.getcwd()
        os.chdir(nowhere)
        try:
            ray.init(**options)
        except BaseException:
            shutil.rmtree(nowhere, ignore_errors=True)
            raise
        finally:
            os.chdir(here)
        self.nowhere = nowhere

    def close(self, ray: Any) -> None:
        """Disconnect if this connection connected (stopping the local instance it started)."""
        if not self.owned:
            return
        self.owned = False
        ray.shutdown()
        if self.nowhere is not None:
            shutil.rmtree(self.nowhere, ignore_errors=True)  # Ray may have left files there
            self.nowhere = None
        if self.embedded is not None:
            self.embedded.forget()
            self.embedded = None
