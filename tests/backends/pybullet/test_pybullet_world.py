"""Layouts and the PyBullet worlds built from them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backends.pybullet._physics import PhysicsWorlds
from backends.pybullet._world import (
    ARENA_HALF,
    GOAL_GRID,
    LAYOUTS,
    get_layout,
    goal_candidates,
)
from backends.turtlebot3._robot import FRONT_ANGLES, Pose
from harness.errors import BackendConfigError


def test_the_arena_matches_the_turtlebot3_stages() -> None:
    assert ARENA_HALF == 2.35
    assert GOAL_GRID[0] == -2.1
    assert GOAL_GRID[-1] == 2.0
    assert len(GOAL_GRID) == 42
    stage2 = LAYOUTS["stage2"]
    cylinders = [s for s in stage2.static if hasattr(s, "radius")]
    assert sorted((c.x, c.y, c.radius) for c in cylinders) == sorted(
        (sx, sy, 0.15) for sx in (1.0, -1.0) for sy in (1.0, -1.0)
    )
    moving = LAYOUTS["moving"]
    assert moving.rotation_angle(80.0) == pytest.approx(2 * math.pi)
    assert len(moving.rotating) == 4


def test_surface_distance() -> None:
    stage2 = LAYOUTS["stage2"]
    d = stage2.surface_distance([(0.0, 0.0), (1.0, 1.0), (2.3, 0.0), (3.0, 0.0)])
    np.testing.assert_allclose(d, [math.sqrt(2) - 0.15, -0.15, 0.05, -0.65])
    swept = LAYOUTS["moving"].surface_distance([(math.sqrt(2), 0.0)], swept=True)
    assert swept[0] == pytest.approx(-0.15)


def test_goal_candidates_keep_clear_of_obstacles_and_the_start() -> None:
    for layout in LAYOUTS.values():
        cands = goal_candidates(layout, 0.3, (0.0, 0.0), 0.5)
        assert len(cands) > 100
        assert (layout.surface_distance(cands, swept=True) >= 0.3).all()
        assert (np.hypot(cands[:, 0], cands[:, 1]) >= 0.5).all()


def test_unknown_layout_lists_the_known_ones() -> None:
    with pytest.raises(BackendConfigError, match=r"unknown layout 3; expected one of: 'empty'"):
        get_layout(3)


@pytest.mark.pybullet
def test_k_worlds_see_the_same_arena() -> None:
    worlds = PhysicsWorlds(LAYOUTS["dense"], 3)
    try:
        poses = [Pose(0.3, -0.2, 0.4)] * 3
        for k in range(3):
            worlds.place(k, poses[k], 0.0)
        ranges = worlds.scan(range(3), poses, FRONT_ANGLES)
        assert ranges.shape == (3, 24)
        np.testing.assert_allclose(ranges[1], ranges[0], atol=1e-9)
        np.testing.assert_allclose(ranges[2], ranges[0], atol=1e-9)
        clear = [worlds.clearance(k) for k in range(3)]
        expected = LAYOUTS["dense"].surface_distance((0.3, -0.2))[0] - 0.105
        assert clear == pytest.approx([expected] * 3, abs=1e-3)  # box corners: GJK margin
    finally:
        worlds.close()
        worlds.close()  # idempotent


@pytest.mark.pybullet
@pytest.mark.parametrize("name", ["stage2", "moving"])
def test_pruned_clearance_equals_a_full_query(name: str) -> None:
    worlds = PhysicsWorlds(LAYOUTS[name], 1)
    rng = np.random.default_rng(3)
    try:
        x = y = yaw = 0.0
        for step in range(400):
            yaw += rng.uniform(-0.2, 0.2)
            x = float(np.clip(x + 0.02 * math.cos(yaw), -2.0, 2.0))
            y = float(np.clip(y + 0.02 * math.sin(yaw), -2.0, 2.0))
            if step % 97 == 0:  # jumps, as at a reset
                x, y = rng.uniform(-2, 2, size=2).tolist()
            worlds.place(0, Pose(x, y, yaw), 0.1 * step)
            full = worlds._nearest(0, 3.5 - 0.105)
            assert worlds.clearance(0) == (3.395 if full is None else full)
    finally:
        worlds.close()
