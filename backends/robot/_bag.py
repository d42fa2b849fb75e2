"""Each real rollout's raw topics as a rosbag2 in MCAP storage (written with ``rosbags``).

The bag holds the exact CDR bytes that crossed the link (``cmd_vel`` sent, ``odom`` and ``scan``
received) stamped with their wall-clock time, so ``ros2 bag play`` or Foxglove can replay the
rollout. Bag format: rosbag2 metadata version 9, storage ``mcap``. The env attaches the bag's
files to the rollout's trace, so a campaign archives it beside the trace in its run directory
(``harness.execution._attachments``).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

from backends.robot._msgs import Codec, Topic, topic_name
from harness._lazy import require
from harness.errors import BackendError

__all__ = ["RECORDED", "BagRecorder", "read_bag"]

#: The topics a bag holds.
RECORDED = (Topic.CMD_VEL, Topic.ODOM, Topic.SCAN)


def read_bag(path: Path) -> dict[str, bytes]:
    """The files of a closed bag folder (rosbag2 folders are flat), by name."""
    try:
        return {f.name: f.read_bytes() for f in sorted(path.iterdir())}
    except OSError as err:
        raise BackendError(f"cannot read the rosbag2 {path}: {err}") from err


class BagRecorder:
    """A rosbag2 (MCAP) being written; thread-safe ``write``; ``close()`` returns its folder."""

    def __init__(self, directory: str | Path, name: str, codec: Codec, namespace: str) -> None:
        rosbag2 = require("rosbags.rosbag2", "zenoh", "rosbag2 recording")
        self.path = Path(directory).expanduser().resolve() / name
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if self.path.exists():
                raise BackendError(f"bag {self.path} already exists; refusing to overwrite it")
            self._writer = rosbag2.Writer(
                self.path, version=9, storage_plugin=rosbag2.StoragePlugin.MCAP
            )
            self._writer.open()
        except OSError as err:
            raise BackendError(f"cannot write the rosbag2 {self.path}: {err}") from err
        self._lock = threading.Lock()
        self._conns = {
            t: self._writer.add_connection(
                "/" + topic_name(t, namespace), codec.types[t], typestore=codec.store
            )
            for t in RECORDED
        }
        self.messages = 0

    def write(self, topic: Topic, data: bytes) -> None:
        conn = self._conns.get(topic)
        if conn is None:
            return
        with self._lock:
            if self._writer is not None:
                self._writer.write(conn, time.time_ns(), data)
                self.messages += 1

    def close(self) -> Path:
        with self._lock:
            writer, self._writer = self._writer, None
        if writer is not None:
            writer.close()
        return self.path
