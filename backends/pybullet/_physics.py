"""PyBullet bodies for a layout: K worlds side by side, lidar rays and closest points.

:class:`PhysicsWorlds` builds K copies of one layout in one pair of PyBullet DIRECT clients,
each world with its robot, so that all K lidars are cast in one ``rayTestBatch`` call.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import operator
import os
import sys
import weakref
from collections.abc import Iterable, Iterator, Sequence
from types import ModuleType
from typing import Any

import numpy as np
import numpy.typing as npt

from backends.pybullet._world import WALL_HEIGHT, Box, Layout, Shape
from backends.turtlebot3._robot import BURGER, Pose, RobotSpec
from harness._lazy import require
from harness.errors import BackendError

__all__ = ["WORLD_SPACING", "PhysicsWorlds", "wall_mesh"]

#: Distance between neighbouring worlds in a client; far beyond the 3.5 m lidar range, and the
#: walls close each arena anyway.
WORLD_SPACING = 20.0

#: Facets of a cylinder's ray mesh; the inscribed polygon is at most r(1 - cos(pi/n)) inside
#: the true surface (0.2 mm for r = 0.15 m).
_CYLINDER_FACETS = 64

#: Added to the pruned closest-point radius against GJK tolerance (m).
_PRUNE_SLACK = 1e-3

#: Rays per rayTestBatch call, below PyBullet's 16384 limit (a ray is lost at the limit).
_RAY_CHUNK = 16000

#: A rayTestBatch hit's fraction along the ray (1.0 for a miss).
_HIT_FRACTION = operator.itemgetter(2)

#: A getClosestPoints point's distance (negative in contact).
_DISTANCE = operator.itemgetter(8)


_F64 = npt.NDArray[np.float64]

#: A ray buffer: starts and ends ``(n * m, 3)``, and the x and y planes ``(2, n, m)`` of both.
_RayBuffer = tuple[_F64, _F64, _F64, _F64]


def _max_surface_speed(layout: Layout) -> float:
    """Fastest any obstacle surface point moves (m/s): the rotating group's outer edge."""
    if not layout.rotating or layout.rotation_period is None:
        return 0.0
    reach = max(math.hypot(c.x, c.y) + c.radius for c in layout.rotating)
    return 2.0 * math.pi / layout.rotation_period * reach


def _ring(shape: Shape) -> list[tuple[float, float]]:
    """The outline of a box, or of a cylinder as a polygon of ``_CYLINDER_FACETS`` sides."""
    if isinstance(shape, Box):
        x, y, hx, hy = shape.x, shape.y, shape.half_x, shape.half_y
        return [(x - hx, y - hy), (x + hx, y - hy), (x + hx, y + hy), (x - hx, y + hy)]
    return [
        (shape.x + shape.radius * math.cos(a), shape.y + shape.radius * math.sin(a))
        for a in (2 * math.pi * i / _CYLINDER_FACETS for i in range(_CYLINDER_FACETS))
    ]


def wall_mesh(
    rings: Iterable[Iterable[tuple[float, float]]], height: float
) -> tuple[list[list[float]], list[int]]:
    """Triangle mesh (vertices, indices) of vertical walls standing on closed outlines.

    No top or bottom caps: a ray parallel to the ground never hits a horizontal triangle in
    Bullet (both ends on one side, or in the plane), so caps would only lengthen every ray's
    walk through the mesh's tree.
    """
    verts: list[list[float]] = []
    tris: list[int] = []
    for ring in rings:
        base = len(verts)
        for x, y in ring:
            verts += [[float(x), float(y), 0.0], [float(x), float(y), height]]
        n = (len(verts) - base) // 2
        for i in range(n):
            j = (i + 1) % n
            lo_i, hi_i, lo_j, hi_j = base + 2 * i, base + 2 * i + 1, base + 2 * j, base + 2 * j + 1
            tris += [lo_i, lo_j, hi_j, lo_i, hi_j, hi_i]
    return verts, tris


@contextlib.contextmanager
def _quiet_stderr() -> Iterator[None]:
    """Silence C-level writes to fd 2 (pybullet prints its build time there on import)."""
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no fd 2 (embedded interpreter): nothing to silence
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _pybullet() -> ModuleType:
    loaded = sys.modules.get("pybullet")
    if loaded is not None:
        return loaded
    with _quiet_stderr():
        return require("pybullet", "pybullet", "the PyBullet TurtleBot3 backend")


def connect_direct(pb: ModuleType) -> int:
    """A new PyBullet DIRECT client, or a BackendError saying why there is none."""
    try:
        client = int(pb.connect(pb.DIRECT))
    except pb.error as err:
        raise BackendError(f"could not start a PyBullet DIRECT client: {err}") from err
    if client < 0:
        raise BackendError("could not start a PyBullet DIRECT client (connect gave -1)")
    return client


def _disconnect(pb: ModuleType, clients: Sequence[int]) -> None:
    for client in clients:
        with contextlib.suppress(Exception):
            pb.disconnect(physicsClientId=client)


class PhysicsWorlds:
    """K copies of a layout, each with one robot, in PyBullet DIRECT clients of their own.

    Robots are kinematic: the env integrates the pose and places the body with
    ``resetBasePositionAndOrientation``; PyBullet answers the lidar rays and the closest
    obstacle distances. World k is offset by ``k * WORLD_SPACING`` along x.

    Two clients hold the same obstacles: the *geometry* client has them as exact primitives
    (boxes, cylinders) together with the robot bodies, for ``getClosestPoints``; the *ray*
    client has them as triangle meshes and nothing else, for ``rayTestBatch``. Bullet casts
    rays against meshes about four times faster than against primitives, and a ray batch is
    tested against every body of its client whatever the collision filter, hence the split.
    Each static shape is a mesh body of its own: a ray walks the tree of only the bodies whose
    box it crosses. A ray's hit fraction does not depend on that split (the same triangles, at
    the same body origin, give the same per-triangle fractions, and the nearest is kept).
    """

    def __init__(self, layout: Layout, num_worlds: int = 1, spec: RobotSpec = BURGER) -> None:
        pb = _pybullet()
        self._pb = pb
        self.layout = layout
        self.spec = spec
        self.num_worlds = num_worlds
        clients: list[int] = []
        self._finalizer = weakref.finalize(self, _disconnect, pb, clients)
        for _ in range(2):
            clients.append(connect_direct(pb))
        self._client, self._ray_client = clients
        self._rotor_angle = [0.0] * num_worlds
        self._buffers: dict[tuple[int, int], _RayBuffer] = {}
        self._placed = [(0.0, 0.0, 0.0)] * num_worlds
        self._last_clearance: list[tuple[float, float, float, float] | None] = [None] * num_worlds
        self._obstacle_speed = _max_surface_speed(layout)
        self._radii = np.array([spec.range_min, spec.range_max]).reshape(2, 1, 1)
        self.offsets = np.array([[k * WORLD_SPACING, 0.0] for k in range(num_worlds)])
        self._origins = [(float(ox), float(oy)) for ox, oy in self.offsets]
        self._z = 0.5 * spec.body_height + 0.01  # the robot body's centre height
        robot_shape = pb.createCollisionShape(
            pb.GEOM_CYLINDER,
            radius=spec.body_radius,
            height=spec.body_height,
            physicsClientId=self._client,
        )
        self._static: list[int] = []
        self._rotors: list[tuple[int, int]] = []  # (primitive body, ray mesh body)
        self._robots: list[int] = []
        for ox, oy in self.offsets:
            self._static.append(self._primitive_body(layout.static, ox, oy))
            for shape in layout.static:
                self._ray_body((shape,), ox, oy)
            if layout.rotating:
                self._rotors.append(
                    (
                        self._primitive_body(layout.rotating, ox, oy),
                        self._ray_body(layout.rotating, ox, oy),
                    )
                )
            self._robots.append(
                pb.createMultiBody(
                    0,
                    robot_shape,
                    basePosition=[ox, oy, self._z],
                    physicsClientId=self._client,
                )
            )
        #: per world, the bodies its robot's clearance is measured to
        self._obstacles: list[tuple[int, ...]] = [
            (static, rotor[0]) if self._rotors else (static,)
            for static, rotor in itertools.zip_longest(self._static, self._rotors)
        ]
        self._limit = spec.range_max - spec.body_radius  # the clearance's cap

    def _primitive_body(self, shapes: Sequence[Shape], ox: float, oy: float) -> int:
        """``shapes`` as one body of exact primitives in the geometry client."""
        return int(
            self._pb.createMultiBody(
                0, self._compound(shapes), basePosition=[ox, oy, 0], physicsClientId=self._client
            )
        )

    def _ray_body(self, shapes: Sequence[Shape], ox: float, oy: float) -> int:
        """``shapes`` as one mesh body in the ray client."""
        pb = self._pb
        verts, tris = wall_mesh(map(_ring, shapes), WALL_HEIGHT)
        mesh_shape = pb.createCollisionShape(
            pb.GEOM_MESH,
            vertices=verts,
            indices=tris,
            flags=pb.GEOM_FORCE_CONCAVE_TRIMESH,
            physicsClientId=self._ray_client,
        )
        return int(
            pb.createMultiBody(
                0, mesh_shape, basePosition=[ox, oy, 0], physicsClientId=self._ray_client
            )
        )

    def _compound(self, shapes: Sequence[Shape]) -> int:
        pb, n = self._pb, len(shapes)
        types, radii, halves, lengths, frames = [], [], [], [], []
        for s in shapes:
            if isinstance(s, Box):
                types.append(pb.GEOM_BOX)
                radii.append(0.0)
                halves.append([s.half_x, s.half_y, WALL_HEIGHT / 2])
                lengths.append(0.0)
            else:
                types.append(pb.GEOM_CYLINDER)
                radii.append(s.radius)
                halves.append([0.0, 0.0, 0.0])
                lengths.append(WALL_HEIGHT)
            frames.append([s.x, s.y, WALL_HEIGHT / 2])
        return int(
            pb.createCollisionShapeArray(
                shapeTypes=types,
                radii=radii,
                halfExtents=halves,
                lengths=lengths,
                collisionFramePositions=frames,
                collisionFrameOrientations=[[0, 0, 0, 1]] * n,
                physicsClientId=self._client,
            )
        )

    def place(self, k: int, pose: Pose, t: float) -> None:
        """Put robot k at ``pose`` and the rotating obstacles of world k at time ``t``."""
        pb = self._pb
        x, y, yaw = pose
        ox, oy = self._origins[k]
        half = 0.5 * yaw
        self._placed[k] = (x, y, t)
        pb.resetBasePositionAndOrientation(
            self._robots[k],
            (ox + x, oy + y, self._z),
            (0.0, 0.0, math.sin(half), math.cos(half)),
            physicsClientId=self._client,
        )
        if self._rotors:
            angle = self.layout.rotation_angle(t)
            if angle != self._rotor_angle[k]:
                self._rotor_angle[k] = angle
                quat = [0.0, 0.0, math.sin(0.5 * angle), math.cos(0.5 * angle)]
                prim, mesh = self._rotors[k]
                for body, client in ((prim, self._client), (mesh, self._ray_client)):
                    pb.resetBasePositionAndOrientation(
                        body, [ox, oy, 0.0], quat, physicsClientId=client
                    )

    def place_all(
        self, worlds: Sequence[int], poses: Sequence[Pose], times: Sequence[float]
    ) -> list[float]:
        """:meth:`place` each listed robot, then take its :meth:`clearance` (what a batched
        env's step needs, in one call; robot k's clearance depends only on world k's bodies)."""
        out = []
        for k, pose, t in zip(worlds, poses, times, strict=True):
            self.place(k, pose, t)
            out.append(self.clearance(k))
        return out

    def _ray_buffer(self, n: int, m: int) -> _RayBuffer:
        """Ray starts and ends (each ``(n * m, 3)``) of one buffer, and its x and y planes."""
        found = self._buffers.get((n, m))
        if found is None:
            buf = np.full((2, n, m, 3), self.spec.lidar_height)
            found = self._buffers[(n, m)] = (
                buf[0].reshape(-1, 3),
                buf[1].reshape(-1, 3),
                buf[..., 0],
                buf[..., 1],
            )
        return found

    def scan(
        self, worlds: Sequence[int], poses: Sequence[Pose], angles: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.float64]:
        """Lidar ranges of the listed robots at the given relative angles, in ONE ray batch.

        Rays start at ``range_min`` from the lidar axis (outside the body, radius 0.105 m) and
        end at ``range_max``; a ray with no hit reads ``range_max``.

        Returns:
            array (len(worlds), len(angles)) of ranges in metres.
        """
        spec = self.spec
        n, m = len(worlds), angles.size
        if n == 0:
            return np.empty((0, m))
        origins = self._origins
        xy = np.fromiter(  # world frame: the origin's offset added in Python (the same sums)
            itertools.chain.from_iterable(
                (origins[k][0] + x, origins[k][1] + y, yaw)
                for k, (x, y, yaw) in zip(worlds, poses, strict=True)
            ),
            np.float64,
            3 * n,
        ).reshape(n, 3)
        theta = xy[:, 2:3] + angles
        # (2, n, m, 3): starts, ends, z preset; xs, ys: its x and y planes. x + r cos(theta) is
        # computed as r cos(theta), then + x, straight into the planes (the same two roundings)
        frm, to, xs, ys = self._ray_buffer(n, m)
        radii = self._radii
        np.add(np.multiply(radii, np.cos(theta), out=xs), xy[:, :1], out=xs)
        np.add(np.multiply(radii, np.sin(theta), out=ys), xy[:, 1:2], out=ys)
        fractions: list[npt.NDArray[np.float64]] = []
        for lo in range(0, n * m, _RAY_CHUNK):
            try:
                hits = self._pb.rayTestBatch(
                    frm[lo : lo + _RAY_CHUNK],
                    to[lo : lo + _RAY_CHUNK],
                    numThreads=1,
                    physicsClientId=self._ray_client,
                )
            except self._pb.error as err:
                raise BackendError(f"PyBullet rayTestBatch failed for {n * m} rays: {err}") from err
            fractions.append(np.fromiter(map(_HIT_FRACTION, hits), np.float64, len(hits)))
        frac = fractions[0] if len(fractions) == 1 else np.concatenate(fractions)
        span = spec.range_max - spec.range_min
        return (spec.range_min + span * frac).reshape(n, m)

    def clearance(self, k: int) -> float:
        """Distance (m) from robot k's body surface to the nearest obstacle, <= 0 in contact.

        Capped at ``range_max - body_radius`` (nothing nearer than the lidar range). The query
        radius is pruned with the previous answer: the clearance is 1-Lipschitz in the robot's
        position, so it is at most the last one plus the distance moved since (robot travel
        and obstacle motion). Only the obstacles that can be nearest are tested, and the value
        is the one an unpruned query returns.
        """
        x, y, t = self._placed[k]
        limit = self._limit
        last = self._last_clearance[k]
        radius = limit
        if last is not None:
            c0, x0, y0, t0 = last
            moved = math.hypot(x - x0, y - y0) + self._obstacle_speed * abs(t - t0)
            radius = min(limit, c0 + moved + _PRUNE_SLACK)
        best = self._nearest(k, radius)
        if best is None and radius < limit:  # cannot happen by the bound; stay exact anyway
            best = self._nearest(k, limit)
        value = limit if best is None else best
        self._last_clearance[k] = (value, x, y, t)
        return value

    def _nearest(self, k: int, radius: float) -> float | None:
        pb, cid, robot = self._pb, self._client, self._robots[k]
        best: float | None = None
        for body in self._obstacles[k]:
            pts: Any = pb.getClosestPoints(robot, body, radius, physicsClientId=cid)
            if pts:
                nearest = min(map(_DISTANCE, pts))
                if best is None or nearest < best:
                    best = float(nearest)
        return best

    def close(self) -> None:
        """Disconnect the client (idempotent)."""
        self._finalizer()
