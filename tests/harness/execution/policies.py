"""Callable policies for the execution tests, named ``tests.harness.execution.policies:NAME``.

They run inside Ray workers as well as in the driver, so the one-shot faults (crash, hang) are
armed by a marker file in :data:`MARKERS`: the first rollout step that finds the marker removes
it and misbehaves, so a retried rollout runs normally.

:data:`MARKERS` is private to one test session (named in ``$ROVER_TEST_MARKERS``, which the Ray
workers and subprocesses the session starts inherit): with one folder per user, a concurrent
session's ``disarm_all`` (or its workers) took this session's marker, and a fault "fired"
without anything crashing.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

#: Where tests arm one-shot faults (one folder per test session, shared by its driver and its
#: Ray workers through the environment they inherit).
MARKERS = Path(
    os.environ.setdefault(
        "ROVER_TEST_MARKERS",
        str(
            Path(tempfile.gettempdir()) / f"rover-harness-test-markers-{os.getuid()}-{os.getpid()}"
        ),
    )
)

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


#: One line per result that reached the driver (see :func:`confirm_delivery`).
DELIVERED = "delivered.log"


def crash_once_after_a_rollout_ended(obs: np.ndarray) -> np.ndarray:
    """``seek_goal``; once armed, kills its process mid-unit, just after one rollout ended.

    A robot whose episode ended keeps its last observation, so an unchanged row means its
    rollout is over (and its result streamed) while the other still runs. The process dies
    only once the driver has that result: run with one worker and units of two, the driver
    holds an even count of results when a unit starts and an odd one once the ended rollout's
    arrived (:func:`confirm_delivery` counts them), whatever the load; a fixed sleep let a slow
    driver miss it.
    """
    if _previous and _previous[0].shape == obs.shape:
        unchanged = np.all(obs == _previous[0], axis=1)
        if unchanged.any() and not unchanged.all() and _claim("crash-late"):
            log = MARKERS / DELIVERED
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                if log.exists() and len(log.read_text().splitlines()) % 2 == 1:
                    break
                time.sleep(0.01)
            os._exit(18)
    _previous[:] = [obs.copy()]
    return seek_goal(obs)


def confirm_delivery(index: int) -> None:
    """Called by the driver on every result: one line per result, for the policy above."""
    MARKERS.mkdir(parents=True, exist_ok=True)
    with (MARKERS / DELIVERED).open("a") as fh:
        fh.write(f"{index}\n")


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


def seek_goal_until_two_archived(obs: np.ndarray) -> np.ndarray:
    """``seek_goal``; once armed with a run's journal path (:func:`hold_at_two`), it blocks
    for good as soon as that journal holds two lines, after saying so (marker ``held``).

    No further rollout can end while it blocks, so a test that waits for ``held`` and then
    kills the run finds exactly two rollouts archived, however loaded the machine.
    """
    hold = MARKERS / "hold"
    if hold.exists():
        journal = Path(hold.read_text())
        if journal.exists() and len(journal.read_text().splitlines()) >= 2:
            (MARKERS / "held").write_text("held\n")
            time.sleep(3600)
    return seek_goal(obs)


def hold_at_two(journal: Path) -> Path:
    """Arm :func:`seek_goal_until_two_archived` for the run whose journal is ``journal``;
    returns the marker it writes once it blocks."""
    MARKERS.mkdir(parents=True, exist_ok=True)
    (MARKERS / "hold").write_text(str(journal))
    return MARKERS / "held"
