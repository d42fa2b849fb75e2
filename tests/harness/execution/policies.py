"""Callable policies for the execution tests, named ``tests.harness.execution.policies:NAME``.

They run inside Ray workers as well as in the driver, so the one-shot faults (crash, hang) are
armed by a marker file in :data:`MARKERS`: the first rollout step that finds the marker removes
it and misbehaves, so a retried rollout runs normally.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

#: Where tests arm one-shot faults (one folder per user, shared by driver and Ray workers).
MARKERS = Path(tempfile.gettempdir()) / f"rover-harness-test-markers-{os.getuid()}"

#: Discrete action 0 turns left at 1.5 rad/s (TurtleBot3 machine-learning action set).
TURN_LEFT = 0
STRAIGHT = 2


def arm(name: str) -> Path:
    """Arm the one-shot fault ``name`` (``crash`` or ``hang``)."""
    MARKERS.mkdir(parents=True, exist_ok=True)
    path = MARKERS / name
    path.write_text("armed\n")
    return path


def disarm_all() -> None:
    if MARKERS.exists():
        for p in MARKERS.iterdir():
            p.unlink(missing_ok=True)


def _claim(name: str) -> bool:
    """True exactly once per arming, whichever process asks first."""
    try:
        (MARKERS / name).unlink()
    except FileNotFoundError:
        return False
    return True


def turn_left(obs: np.ndarray) -> np.ndarray:
    """Always turn left (a poor driver: it circles and rarely reaches the goal)."""
    return np.full(obs.shape[0], TURN_LEFT, dtype=np.int64)


def seek_goal(obs: np.ndarray) -> np.ndarray:
    """Steer toward the goal heading (the last observation entry), straight when aligned."""
    heading = obs[:, -1]
    actions = np.full(obs.shape[0], STRAIGHT, dtype=np.int64)
    actions[heading > 0.3] = 0
    actions[(heading > 0.05) & (heading <= 0.3)] = 1
    actions[(heading < -0.05) & (heading >= -0.3)] = 3
    actions[heading < -0.3] = 4
    return actions


def crash_once(obs: np.ndarray) -> np.ndarray:
    """``seek_goal``, but the first call after ``arm("crash")`` kills its process."""
    if _claim("crash"):
        os._exit(17)
    return seek_goal(obs)


_previous: list[np.ndarray] = []


def crash_once_after_a_rollout_ended(obs: np.ndarray) -> np.ndarray:
    """``seek_goal``; once armed, kills its process mid-unit, just after one rollout ended.

    A robot whose episode ended keeps its last observation, so an unchanged row means its
    rollout is over (and its result already streamed) while the others still run.
    """
    if _previous and _previous[0].shape == obs.shape:
        unchanged = np.all(obs == _previous[0], axis=1)
        if unchanged.any() and not unchanged.all() and _claim("crash-late"):
            time.sleep(0.3)  # let the streamed result of the ended rollout reach the driver
            os._exit(18)
    _previous[:] = [obs.copy()]
    return seek_goal(obs)


def hang_once(obs: np.ndarray) -> np.ndarray:
    """``seek_goal``, but the first call after ``arm("hang")`` never returns."""
    if _claim("hang"):
        time.sleep(3600)
    return seek_goal(obs)


def hang_always(obs: np.ndarray) -> np.ndarray:
    """Never returns: every attempt times out."""
    time.sleep(3600)
    return seek_goal(obs)


def bad_action(obs: np.ndarray) -> np.ndarray:
    """Answers action 99 (outside Discrete(5)) for the second row of every batch."""
    out = seek_goal(obs)
    if out.shape[0] > 1:
        out[1] = 99
    return out


def slow_seek_goal(obs: np.ndarray) -> np.ndarray:
    """``seek_goal`` that takes 5 ms per call, so a test can kill a run half way."""
    time.sleep(0.005)
    return seek_goal(obs)


def slow_turn_left(obs: np.ndarray) -> np.ndarray:
    """``turn_left`` at 5 ms per call: every rollout runs to ``max_steps``, slowly."""
    time.sleep(0.005)
    return turn_left(obs)
