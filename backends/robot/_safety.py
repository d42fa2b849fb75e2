"""What keeps a real robot from driving off on its own: the watchdog and the stop hooks.

:class:`Watchdog` is a thread beside the control loop. While a rollout runs it sends zero
velocity at once when odometry or scans go stale (the link is lost), and when the policy has not
answered within one control period of its observation (a slow policy must not leave the last
command running). :func:`stop_on_signals` makes SIGINT and SIGTERM send zero velocity before
the process unwinds, and an ``atexit`` hook covers a normal interpreter exit.
"""

from __future__ import annotations

import atexit
import contextlib
import signal
import threading
import weakref
from collections.abc import Callable
from types import FrameType
from typing import Any

from backends.robot._transport import Clock

__all__ = ["Watchdog", "stale_reason", "stop_on_signals"]

#: How often the watchdog looks (s): well inside a 0.1 s control period.
POLL_S = 0.005


def stale_reason(ages: tuple[float, float], stale_s: float) -> str | None:
    """Why the link is lost when the newest odometry or scan is older than ``stale_s``, or None.

    >>> stale_reason((0.7, 0.1), 0.5)
    'no odometry for 0.700 s (stale_s = 0.5 s): the robot link is lost'
    """
    odom_age, scan_age = ages
    age = max(odom_age, scan_age)
    if age <= stale_s:
        return None
    which = "odometry" if odom_age >= scan_age else "scan"
    return f"no {which} for {age:.3f} s (stale_s = {stale_s} s): the robot link is lost"


class Watchdog:
    """Sends zero velocity when sensors are stale or the policy is late.

    Args:
        clock: the control clock.
        stop: sends zero velocity (must be thread-safe and quick).
        ages: returns the age (s) of the newest odometry and scan, ``inf`` if none yet.
        stale_s: oldest acceptable sensor age.
    """

    def __init__(
        self,
        clock: Clock,
        stop: Callable[[], None],
        ages: Callable[[], tuple[float, float]],
        stale_s: float,
    ) -> None:
        self._clock, self._stop, self._ages, self.stale_s = clock, stop, ages, stale_s
        self._lock = threading.Lock()
        self._deadline: float | None = None
        self._watching = False
        self.link_lost: str | None = None  # why, once the link was declared lost
        self.link_lost_at: float | None = None
        self.late = 0  # times the policy missed its deadline in this rollout
        self._halt = threading.Event()
        self._thread = threading.Thread(target=self._run, name="robot-watchdog", daemon=True)
        self._thread.start()

    def watch(self, deadline: float | None) -> None:
        """Watch the sensors and expect the next command before ``deadline`` (None: no deadline)."""
        with self._lock:
            self._watching, self._deadline = True, deadline

    def command_sent(self, deadline: float | None) -> None:
        with self._lock:
            self._deadline = deadline

    def pause(self) -> None:
        """Stop watching (between rollouts); clears the late count and a lost link."""
        with self._lock:
            self._watching, self._deadline = False, None
            self.link_lost = self.link_lost_at = None
            self.late = 0

    def _run(self) -> None:
        while not self._halt.wait(POLL_S):
            with self._lock:
                if not self._watching or self.link_lost is not None:
                    continue
                now = self._clock.now()
                stale = stale_reason(self._ages(), self.stale_s)
                if stale is not None:
                    self.link_lost = f"{stale}; zero velocity sent"
                    self.link_lost_at = now
                    self._stop()
                elif self._deadline is not None and now > self._deadline:
                    self._deadline = None
                    self.late += 1
                    self._stop()

    def close(self) -> None:
        self._halt.set()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=1.0)


_Handler = Callable[[int, FrameType | None], Any] | int | None


class _SignalHooks:
    """SIGINT/SIGTERM handlers that call every live stop function, then chain to the old one."""

    def __init__(self) -> None:
        self.stops: weakref.WeakSet[Any] = weakref.WeakSet()
        self.previous: dict[int, _Handler] = {}
        self.installed = False

    def install(self) -> None:
        if self.installed or threading.current_thread() is not threading.main_thread():
            return  # signal handlers can only be set from the main thread
        for sig in (signal.SIGINT, signal.SIGTERM):
            self.previous[sig] = signal.getsignal(sig)
            signal.signal(sig, self._handle)
        atexit.register(self.stop_all)
        self.installed = True

    def stop_all(self) -> None:
        for owner in list(self.stops):
            with contextlib.suppress(Exception):
                owner.emergency_stop()

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.stop_all()
        prev = self.previous.get(signum)
        if callable(prev):
            prev(signum, frame)
            return
        if prev == signal.SIG_IGN:
            return
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise SystemExit(128 + signum)  # unwinds through every close() on the way out


_HOOKS = _SignalHooks()


def stop_on_signals(owner: Any) -> None:
    """Call ``owner.emergency_stop()`` on SIGINT, SIGTERM and interpreter exit.

    ``owner`` is held weakly; handlers are installed once, from the main thread (in a thread
    that is not the main one the atexit hook and ``close()`` still apply).
    """
    _HOOKS.stops.add(owner)
    _HOOKS.install()
    # atexit runs last-registered first: stop before any link registered since closes itself
    atexit.unregister(_HOOKS.stop_all)
    atexit.register(_HOOKS.stop_all)
