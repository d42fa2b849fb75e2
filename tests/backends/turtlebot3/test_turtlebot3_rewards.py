"""The reward of one TurtleBot3 step, term by term (the PyBullet and the real-robot env's)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backends.turtlebot3 import POST, PRE, Outcome, compute_reward

FAR = np.full(24, 3.5)


@pytest.mark.parametrize(
    ("outcome", "terminal"),
    [
        (Outcome.RUNNING, 0.0),
        (Outcome.GOAL, 100.0),
        (Outcome.COLLISION, -50.0),
        (Outcome.TIMEOUT, -50.0),
        (Outcome.GEOFENCE, -50.0),
    ],
)
def test_the_terminal_term_is_the_outcomes(outcome: Outcome, terminal: float) -> None:
    assert compute_reward(PRE, 0.0, FAR, outcome, 0.0, 0.0) == (1.0, 0.0, terminal, 0.0)


def test_heading_obstacle_and_turn_terms() -> None:
    near = FAR.copy()
    near[12] = 0.25  # one ray straight ahead at 0.25 m: 1 + 4 exp(0) less a bit
    pre = compute_reward(PRE, -math.pi / 2, near, Outcome.RUNNING, -1.5, 1.5, 0.25)
    post = compute_reward(POST, math.pi, near, Outcome.RUNNING, -1.5, 1.5, 0.25)
    assert pre.yaw == 0.0
    assert post.yaw == -1.0
    assert pre.obstacle == pytest.approx(-4.882, abs=1e-3)
    assert post.obstacle == 2 * pre.obstacle  # post doubles R_obstacle
    assert pre.alpha == 0.0
    assert post.alpha == -0.75
    assert post.total == post.yaw + post.obstacle + post.terminal + post.alpha


def test_nearest_beyond_the_obstacle_range_skips_the_obstacle_term() -> None:
    """``nearest`` is a shortcut: it never changes the terms."""
    for ranges in (FAR, np.linspace(0.3, 3.5, 24)):
        with_nearest = compute_reward(POST, 0.3, ranges, Outcome.RUNNING, 0.75, 0.0, ranges.min())
        assert with_nearest == compute_reward(POST, 0.3, ranges, Outcome.RUNNING, 0.75, 0.0)
