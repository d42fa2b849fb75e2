"""The one seam between the robot env and a middleware: a few byte pipes.

A :class:`Transport` (driver side) delivers the robot's ``odom``, ``scan`` and (optionally)
``clock`` samples as CDR bytes, and sends ``cmd_vel`` bytes. A
:class:`RobotLink` is the same from the robot's side (used by ``robot sim``). Everything else --
decoding, safety, timing, recording -- lives above, once, for every middleware.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable
from typing import Protocol

from backends.robot._msgs import Topic

__all__ = ["Clock", "MessageSink", "RobotLink", "SimClock", "Transport", "WallClock"]

#: Called from a middleware thread with each sample: (topic, CDR bytes). It must be quick.
MessageSink = Callable[[Topic, bytes], None]


class Transport(Protocol):
    """Driver side of the robot link."""

    name: str

    def open(self, topics: Iterable[Topic], sink: MessageSink) -> None:
        """Subscribe to ``topics`` (delivered to ``sink``) and make ``cmd_vel`` ready to send."""

    def send(self, topic: Topic, data: bytes) -> None:
        """Publish one ``cmd_vel`` (or confirmation) sample."""

    def flush(self, timeout_s: float) -> bool:
        """Wait until what was sent has left for the robot (acknowledged where possible)."""

    def matched(self, topic: Topic) -> bool:
        """Whether a subscriber of ``topic`` (the robot's ``cmd_vel``) is connected."""

    def other_drivers(self) -> int:
        """How many others command this robot (``cmd_vel`` publishers, harness drivers)."""

    def close(self) -> None:
        """Release the middleware (idempotent)."""


class RobotLink(Protocol):
    """Robot side of the link: publishes sensors, receives ``cmd_vel``."""

    def open(self, topics: Iterable[Topic], sink: MessageSink) -> None: ...

    def send(self, topic: Topic, data: bytes) -> None: ...

    def close(self) -> None: ...


class Clock(Protocol):
    """Control-period time base: seconds, monotonic."""

    def now(self) -> float: ...

    def sleep_until(self, t: float, cancel: threading.Event | None = None) -> None: ...


class WallClock:
    """``time.monotonic``: the default, and what a real robot runs on."""

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float, cancel: threading.Event | None = None) -> None:
        # sleep most of the way, then spin briefly: time.sleep overshoots by ~0.1-1 ms
        while True:
            left = t - time.monotonic()
            if left <= 0 or (cancel is not None and cancel.is_set()):
                return
            if left > 0.002:
                time.sleep(left - 0.001)
            else:
                time.sleep(0)


class SimClock:
    """Time from the ``/clock`` topic (``use_sim_time``): Gazebo's pace, not the wall's."""

    def __init__(self) -> None:
        self._t: float | None = None
        self._cv = threading.Condition()

    def update(self, t: float) -> None:
        with self._cv:
            if self._t is None or t >= self._t:
                self._t = t
            self._cv.notify_all()

    @property
    def started(self) -> bool:
        return self._t is not None

    def now(self) -> float:
        with self._cv:
            return -1.0 if self._t is None else self._t

    def sleep_until(self, t: float, cancel: threading.Event | None = None) -> None:
        with self._cv:
            while self._t is None or self._t < t:
                if cancel is not None and cancel.is_set():
                    return
                self._cv.wait(0.05)
