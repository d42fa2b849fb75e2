"""The kart in PyBullet: a rigid chassis driven by tyre forces, walls as a static mesh.

PyBullet integrates the chassis (mass, yaw inertia) and resolves its contacts with the walls;
the tyres are modelled here and applied as forces every physics step:

- each axle's lateral force is the Coulomb friction force that would cancel the axle's sideways
  slip within the step, capped at ``mu * load`` (the friction constraint a rigid-body solver
  uses, so it is stable at any step); past the cap the axle slides, so a kart that enters a
  bend too fast understeers off the road;
- the rear axle drives: engine force ``min(F_max, P / v)``, capped by rear grip; brakes
  likewise; rolling resistance and aerodynamic drag oppose the motion;
- the road and the off-road apron differ in tyre friction and drag: the dirt halves the top
  speed (58 against 117 kph), as it does in the game, and slows a fast kart hard, but a kart
  can drive on it (it does not bog down).

The world has no gravity and no ground body: the chassis moves in the plane at a fixed height
(tyre loads are the static ``m g`` split between the axles), so every contact is chassis-wall.
Each reset rebuilds the client's world, so an episode never inherits solver caches from an
earlier one and a seed gives bit-identical results whatever ran before.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from types import ModuleType

from backends.pybullet._kart_track import Circuit
from backends.pybullet._physics import _disconnect, _pybullet, connect_direct, wall_mesh

__all__ = ["DIRT", "KART", "ROAD", "KartSpec", "KartState", "KartWorld", "Surface"]

GRAVITY = 9.81


@dataclass(frozen=True)
class KartSpec:
    """A racing kart with its driver.

    Attributes:
        mass: kg. length, width, height: chassis box (m).
        front, rear: distance of the front / rear axle from the centre of mass (m).
        max_steer: steering lock (rad). steer_rate: how fast the wheels turn (rad/s).
        engine_force: largest drive force (N). engine_power: W (sets the top speed).
        brake_force: largest braking force (N). reverse_speed: fastest reverse (m/s).
        drag: aerodynamic drag coefficient k in F = k v^2 (N s^2/m^2).
    """

    mass: float = 150.0
    length: float = 1.8
    width: float = 1.2
    height: float = 0.5
    front: float = 0.55
    rear: float = 0.55
    max_steer: float = 0.35
    steer_rate: float = 3.0
    engine_force: float = 750.0
    engine_power: float = 15000.0
    brake_force: float = 1200.0
    reverse_speed: float = 3.0
    drag: float = 0.42


@dataclass(frozen=True)
class Surface:
    """Tyre friction coefficient, rolling-resistance coefficient and ground drag (N per m/s)
    of a surface."""

    name: str
    friction: float
    rolling: float
    code: int  # Super Mario Kart's surface code for the same kind of ground
    damping: float = 0.0


KART = KartSpec()
ROAD = Surface("road", friction=1.5, rolling=0.015, code=64)
#: ``damping`` puts the dirt's top speed at half the road's (16.2 of 32.4 m/s).
DIRT = Surface("dirt", friction=1.0, rolling=0.05, code=84, damping=35.0)

#: Wall height (m); the chassis centre rides at half the chassis height.
_WALL_HEIGHT = 1.5


class KartState:
    """The chassis in the plane: position (m), yaw (rad), world velocity (m/s), yaw rate."""

    __slots__ = ("vx", "vy", "x", "y", "yaw", "yaw_rate")

    def __init__(self, x: float, y: float, yaw: float, vx: float, vy: float, r: float) -> None:
        self.x, self.y, self.yaw, self.vx, self.vy, self.yaw_rate = x, y, yaw, vx, vy, r

    @property
    def forward_speed(self) -> float:
        """Velocity along the chassis (m/s, negative when reversing)."""
        return self.vx * math.cos(self.yaw) + self.vy * math.sin(self.yaw)

    @property
    def speed(self) -> float:
        """Magnitude of the velocity (m/s)."""
        return math.hypot(self.vx, self.vy)


def _clip(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


def tyre_forces(
    spec: KartSpec,
    state: KartState,
    steer: float,
    throttle: int,
    surface: Surface,
    h: float,
) -> tuple[float, float, float]:
    """Body-frame force (fx, fy) at the centre of mass and yaw torque for one physics step.

    ``throttle`` is 1 (accelerate), 0 (coast) or -1 (brake; reverse once stopped).
    """
    c, s = math.cos(state.yaw), math.sin(state.yaw)
    u = state.vx * c + state.vy * s
    v = -state.vx * s + state.vy * c
    r = state.yaw_rate
    m, a, b = spec.mass, spec.front, spec.rear
    m_f, m_r = m * b / (a + b), m * a / (a + b)
    mu = surface.friction
    # lateral friction of each axle: cancel the slip within the step, up to mu * load
    cd, sd = math.cos(steer), math.sin(steer)
    slip_f = -u * sd + (v + a * r) * cd
    slip_r = v - b * r
    f_front = -_clip(m_f * slip_f / h, mu * m_f * GRAVITY)
    f_rear = -_clip(m_r * slip_r / h, mu * m_r * GRAVITY)
    # longitudinal: drive / brake through the rear axle, rolling resistance, drag
    grip_r = mu * m_r * GRAVITY
    if throttle > 0:
        drive = min(spec.engine_force, spec.engine_power / max(abs(u), 1.0), grip_r)
    elif throttle < 0:
        if u > 0.3:
            drive = -min(spec.brake_force, mu * m * GRAVITY, m * u / h)
        else:  # stopped: reverse slowly
            drive = -min(0.3 * spec.engine_force, grip_r) if u > -spec.reverse_speed else 0.0
    else:
        drive = 0.0
    resist = surface.rolling * m * GRAVITY + spec.drag * u * u + surface.damping * abs(u)
    fx = drive - math.copysign(min(resist, m * abs(u) / h), u)
    fx_body = fx - sd * f_front
    fy_body = cd * f_front + f_rear
    torque = a * cd * f_front - b * f_rear
    return fx_body, fy_body, torque


class KartWorld:
    """One PyBullet DIRECT client holding the circuit's walls and one kart.

    Args:
        circuit: the track (its walls stand ``half_width + apron`` from the centre line).
        spec: the kart.
        h: physics step (s).
    """

    def __init__(self, circuit: Circuit, spec: KartSpec = KART, h: float = 0.05) -> None:
        pb = _pybullet()
        self._pb: ModuleType = pb
        self.circuit, self.spec, self.h = circuit, spec, h
        clients: list[int] = []
        self._finalizer = weakref.finalize(self, _disconnect, pb, clients)
        self._client = connect_direct(pb)
        clients.append(self._client)
        reach = circuit.half_width + circuit.apron
        sides = (circuit.offset_line(side * reach).tolist() for side in (1.0, -1.0))
        self._verts, self._tris = wall_mesh(sides, _WALL_HEIGHT)
        self._kart = -1
        self._z = 0.5 * spec.height

    def reset(self, x: float, y: float, yaw: float) -> None:
        """Rebuild the world with the kart at rest at (x, y), heading ``yaw``."""
        pb, cid, spec = self._pb, self._client, self.spec
        pb.resetSimulation(physicsClientId=cid)
        pb.setGravity(0, 0, 0, physicsClientId=cid)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=self.h, numSubSteps=1, deterministicOverlappingPairs=1,
            physicsClientId=cid,
        )  # fmt: skip
        wall_shape = pb.createCollisionShape(
            pb.GEOM_MESH,
            vertices=self._verts,
            indices=self._tris,
            flags=pb.GEOM_FORCE_CONCAVE_TRIMESH,
            physicsClientId=cid,
        )
        walls = pb.createMultiBody(0, wall_shape, physicsClientId=cid)
        pb.changeDynamics(walls, -1, lateralFriction=0.3, restitution=0.3, physicsClientId=cid)
        box = pb.createCollisionShape(
            pb.GEOM_BOX,
            halfExtents=[spec.length / 2, spec.width / 2, spec.height / 2],
            physicsClientId=cid,
        )
        self._kart = pb.createMultiBody(
            spec.mass,
            box,
            basePosition=[x, y, self._z],
            baseOrientation=[0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)],
            physicsClientId=cid,
        )
        pb.changeDynamics(
            self._kart, -1, lateralFriction=0.3, restitution=0.3, linearDamping=0.0,
            angularDamping=0.0, physicsClientId=cid,
        )  # fmt: skip
        self._walls = walls

    def state(self) -> KartState:
        """The chassis now."""
        pb, cid = self._pb, self._client
        (x, y, _), (_, _, qz, qw) = pb.getBasePositionAndOrientation(
            self._kart, physicsClientId=cid
        )
        (vx, vy, _), (_, _, r) = pb.getBaseVelocity(self._kart, physicsClientId=cid)
        return KartState(x, y, 2.0 * math.atan2(qz, qw), vx, vy, r)

    def step(self, force: tuple[float, float, float], state: KartState) -> KartState:
        """Apply a body-frame force and yaw torque for one physics step; the new state."""
        pb, cid, kart = self._pb, self._client, self._kart
        c, s = math.cos(state.yaw), math.sin(state.yaw)
        fx, fy, torque = force
        pb.applyExternalForce(
            kart, -1, [fx * c - fy * s, fx * s + fy * c, 0.0], [state.x, state.y, self._z],
            pb.WORLD_FRAME, physicsClientId=cid,
        )  # fmt: skip
        pb.applyExternalTorque(kart, -1, [0.0, 0.0, torque], pb.WORLD_FRAME, physicsClientId=cid)
        pb.stepSimulation(physicsClientId=cid)
        (x, y, z), (qx, qy, qz, qw) = pb.getBasePositionAndOrientation(kart, physicsClientId=cid)
        (vx, vy, vz), (wx, wy, r) = pb.getBaseVelocity(kart, physicsClientId=cid)
        yaw = 2.0 * math.atan2(qz, qw)
        if qx != 0.0 or qy != 0.0 or z != self._z or vz != 0.0 or wx != 0.0 or wy != 0.0:
            # a wall contact tipped the chassis out of the plane: put it back (yaw kept)
            pb.resetBasePositionAndOrientation(
                kart, [x, y, self._z], [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)],
                physicsClientId=cid,
            )  # fmt: skip
            pb.resetBaseVelocity(kart, [vx, vy, 0.0], [0.0, 0.0, r], physicsClientId=cid)
        return KartState(x, y, yaw, vx, vy, r)

    def touching_wall(self) -> bool:
        """True when the chassis is in contact with a wall after the last step."""
        pts = self._pb.getContactPoints(self._kart, self._walls, physicsClientId=self._client)
        return len(pts) > 0

    def close(self) -> None:
        """Disconnect the client (idempotent)."""
        self._finalizer()
