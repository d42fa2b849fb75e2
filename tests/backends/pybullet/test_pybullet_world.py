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


@pytest.mark.pybullet
@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_place_all_answers_what_place_and_clearance_do(name: str) -> None:
    """The batched env's one call per step gives the per-robot methods' clearances bit for bit,
    over walks that graze and enter obstacles, jumps, and robots left out of some steps."""
    k = 4
    one, batch = PhysicsWorlds(LAYOUTS[name], k), PhysicsWorlds(LAYOUTS[name], k)
    rng = np.random.default_rng(11)
    try:
        pose = rng.uniform(-2.3, 2.3, size=(k, 3))
        for step in range(300):
            pose[:, 2] += rng.uniform(-0.3, 0.3, size=k)
            pose[:, 0] = np.clip(pose[:, 0] + 0.03 * np.cos(pose[:, 2]), -2.4, 2.4)
            pose[:, 1] = np.clip(pose[:, 1] + 0.03 * np.sin(pose[:, 2]), -2.4, 2.4)
            if step % 61 == 0:
                pose[:, :2] = rng.uniform(-2.4, 2.4, size=(k, 2))
            worlds = [w for w in range(k) if rng.random() < 0.8]
            poses = [Pose(*map(float, pose[w])) for w in worlds]
            t = 0.1 * step
            want = []
            for w, p in zip(worlds, poses, strict=True):
                one.place(w, p, t)
                want.append(one.clearance(w))
            assert batch.place_all(worlds, poses, [t] * len(worlds)) == want
            assert batch._placed == one._placed
    finally:
        one.close()
        batch.close()


@pytest.mark.pybullet
def test_ray_ends_are_the_plain_formula_bit_for_bit() -> None:
    """``scan`` writes x + r cos(theta) and y + r sin(theta) (world frame, r the range limits)
    as numpy computes them on whole arrays, whatever batch of robots it is given."""
    worlds = PhysicsWorlds(LAYOUTS["stage2"], 5)
    rng = np.random.default_rng(2)
    spec = worlds.spec
    try:
        for n in (1, 3, 5, 3):
            ks = sorted(rng.choice(5, n, replace=False).tolist())
            poses = [Pose(*map(float, rng.uniform(-2.3, 2.3, 3))) for _ in ks]
            worlds.scan(ks, poses, FRONT_ANGLES)
            frm, to, _, _ = worlds._buffers[(n, FRONT_ANGLES.size)]
            xy = np.array(poses)
            xy[:, :2] += worlds.offsets[ks]
            theta = xy[:, 2:3] + FRONT_ANGLES
            for got, r in ((frm, spec.range_min), (to, spec.range_max)):
                assert got[:, 0].tobytes() == (xy[:, :1] + r * np.cos(theta)).tobytes()
                assert got[:, 1].tobytes() == (xy[:, 1:2] + r * np.sin(theta)).tobytes()
                assert (got[:, 2] == spec.lidar_height).all()
    finally:
        worlds.close()


def _closed_mesh_ranges(worlds: PhysicsWorlds, k: int, poses: list[Pose], t: float) -> np.ndarray:
    """The lidar of world k against the whole layout as ONE closed mesh (caps included, the
    rotating group turned to time t) in a client of its own: what the split, capless ray
    bodies must answer bit for bit."""
    from backends.pybullet._world import WALL_HEIGHT

    pb = worlds._pb
    client = pb.connect(pb.DIRECT)
    try:
        layout, (ox, oy) = worlds.layout, worlds._origins[k]
        angle = layout.rotation_angle(t)
        groups = [(layout.static, 0.0), (layout.rotating, angle)] if layout.rotating else []
        for shapes, turn in groups or [(layout.static, 0.0)]:
            verts, tris = _closed(shapes, WALL_HEIGHT)
            shape = pb.createCollisionShape(
                pb.GEOM_MESH,
                vertices=verts,
                indices=tris,
                flags=pb.GEOM_FORCE_CONCAVE_TRIMESH,
                physicsClientId=client,
            )
            body = pb.createMultiBody(0, shape, basePosition=[ox, oy, 0], physicsClientId=client)
            if turn:  # turned as PhysicsWorlds.place turns it
                quat = [0.0, 0.0, math.sin(0.5 * turn), math.cos(0.5 * turn)]
                pb.resetBasePositionAndOrientation(
                    body, [ox, oy, 0.0], quat, physicsClientId=client
                )
        own = worlds._ray_client
        worlds._ray_client = client
        try:
            return worlds.scan([k] * len(poses), poses, FRONT_ANGLES)
        finally:
            worlds._ray_client = own
    finally:
        pb.disconnect(physicsClientId=client)


def _closed(shapes, height: float) -> tuple[list[list[float]], list[int]]:
    from backends.pybullet._physics import WALL_HEIGHT, _ring, wall_mesh

    verts, tris = wall_mesh(map(_ring, shapes), WALL_HEIGHT)
    base = 0
    for s in shapes:  # the ring of each shape, then its caps as fans
        n = 4 if hasattr(s, "half_x") else 64
        for i in range(1, n - 1):
            tris += [base, base + 2 * (i + 1), base + 2 * i]
            tris += [base + 1, base + 2 * i + 1, base + 2 * (i + 1) + 1]
        base += 2 * n
    assert len(verts) == base
    assert verts[1][2] == height
    return verts, tris


@pytest.mark.pybullet
@pytest.mark.parametrize("name", ["stage2", "moving", "dense"])
def test_split_capless_ray_bodies_answer_what_one_closed_mesh_does(name: str) -> None:
    worlds = PhysicsWorlds(LAYOUTS[name], 3)
    rng = np.random.default_rng(11)
    try:
        for k, t in ((0, 0.0), (2, 13.7)):
            worlds.place(k, Pose(0.0, 0.0, 0.0), t)  # turns world k's rotating group to t
            xy = rng.uniform(-2.4, 2.4, size=(300, 2))  # some inside obstacles, some touching
            poses = [
                Pose(x, y, yaw) for (x, y), yaw in zip(xy, rng.uniform(-4, 4, 300), strict=True)
            ]
            split = worlds.scan([k] * len(poses), poses, FRONT_ANGLES)
            np.testing.assert_array_equal(split, _closed_mesh_ranges(worlds, k, poses, t))
            assert (split < 3.5).mean() > 0.5  # most rays hit something
    finally:
        worlds.close()
