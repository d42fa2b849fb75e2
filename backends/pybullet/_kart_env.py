"""``KartCircuitEnv``: a kart racing one lap of a circuit after Mario Circuit 1, in PyBullet."""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from typing import Any

import gymnasium
import numpy as np
import numpy.typing as npt

from backends._racing import racing_reward
from backends.pybullet._kart_config import KartConfig
from backends.pybullet._kart_physics import DIRT, KART, ROAD, KartState, KartWorld, tyre_forces
from backends.pybullet._kart_track import Circuit, get_circuit
from harness.campaign import ScenarioDraw, ScenarioPopulation
from harness.errors import BackendConfigError, BackendError, PolicyError

__all__ = [
    "KART_ACTIONS",
    "KART_SIGNAL_UNITS",
    "RAY_ANGLES",
    "KartCircuitEnv",
    "kart_observation_space",
]

#: Action ``3 * throttle + steer``: throttle accelerate / coast / brake, steer left / straight
#: / right (the game pad's B, nothing, Y and the d-pad), as (throttle, steer) pairs.
KART_ACTIONS: tuple[tuple[int, int], ...] = tuple(
    (throttle, steer) for throttle in (1, 0, -1) for steer in (1, 0, -1)
)

#: Directions of the track-edge rays relative to the kart's heading (rad), right to left.
RAY_ANGLES = np.radians([-90.0, -60.0, -35.0, -15.0, 0.0, 15.0, 35.0, 60.0, 90.0])
#: Longest ray (m); also how far ahead the road edges are searched.
RAY_RANGE = 60.0
#: Centre-line distances ahead (m) whose direction the observation gives.
LOOKAHEAD = (10, 25, 50)

OBS_SIZE = len(RAY_ANGLES) + 7 + len(LOOKAHEAD)

#: Unit of every signal in ``info["signals"]``; "1" marks dimensionless values.
KART_SIGNAL_UNITS: Mapping[str, str] = {
    "t": "s",
    "x": "m",
    "y": "m",
    "yaw": "rad",
    "speed": "kph",
    "yaw_rate": "rad/s",
    "accel": "1",
    "brake": "1",
    "steer": "1",
    "off_track": "1",
    "surface": "1",
    "wall_contact": "1",
    "lateral_offset": "m",
    "heading_error": "rad",
    "progress": "lap",
    "lap": "1",
    "checkpoint": "1",
    "action": "1",
}

RESET_OPTIONS = ("start_offset", "start_yaw")


def kart_observation_space() -> gymnasium.spaces.Box:
    """Rays (fraction of 60 m), speed, lateral offset, heading error, yaw rate, steering,
    side slip, off-track flag, directions of the centre line ahead (see ``KartCircuitEnv``)."""
    n = len(RAY_ANGLES)
    low = np.concatenate([np.zeros(n), [-0.2, -3, -np.pi, -5, -1, -3, 0], [-np.pi] * 3])
    high = np.concatenate([np.ones(n), [1.2, 3, np.pi, 5, 1, 3, 1], [np.pi] * 3])
    return gymnasium.spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _action_index(action: object) -> int:
    n = len(KART_ACTIONS)
    if isinstance(action, np.ndarray) and action.shape == () and action.dtype.kind in "iu":
        action = action.item()
    if (
        isinstance(action, bool | np.bool_)
        or not isinstance(action, int | np.integer)
        or not 0 <= int(action) < n
    ):
        raise PolicyError(
            f"action must be an integer in 0..{n - 1} (3 * throttle + steer; throttle "
            f"accelerate/coast/brake, steer left/straight/right), found {action!r}"
        )
    return int(action)


class _Edges:
    """The two road edges as segments, for the track-edge rays."""

    def __init__(self, circuit: Circuit) -> None:
        self.n = circuit.n
        self.left = circuit.offset_line(circuit.half_width)
        self.right = circuit.offset_line(-circuit.half_width)
        # every third sample: 3 m chords, within 0.2 m of the tightest edge (r = 6 m)
        back, ahead = 15, int(RAY_RANGE) + 15
        self.window = np.arange(-back, ahead, 3)
        self.stride = 3

    def ray_lengths(self, x: float, y: float, yaw: float, index: int) -> npt.NDArray[np.float64]:
        """Distance (m, capped at ``RAY_RANGE``) along each ray to the first road edge."""
        idx = (index + self.window) % self.n
        nxt = (idx + self.stride) % self.n
        p = np.concatenate([self.left[idx], self.right[idx]])
        e = np.concatenate([self.left[nxt], self.right[nxt]]) - p
        ang = yaw + RAY_ANGLES
        dx, dy = np.cos(ang)[:, None], np.sin(ang)[:, None]
        wx, wy = p[:, 0] - x, p[:, 1] - y
        denom = dx * e[:, 1] - dy * e[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (wx * e[:, 1] - wy * e[:, 0]) / denom
            u = (wx * dy - wy * dx) / denom
        hit = (t > 0) & (u >= 0) & (u <= 1)
        t = np.where(hit, t, RAY_RANGE)
        out: npt.NDArray[np.float64] = np.minimum(t.min(axis=1), RAY_RANGE)
        return out


class KartCircuitEnv(gymnasium.Env[npt.NDArray[np.float32], np.int64]):
    """A kart racing ``laps`` laps of a circuit laid out after Mario Circuit 1.

    Observation (float32, see :func:`kart_observation_space`): 9 track-edge rays, forward
    speed / 40 m/s, lateral offset / half road width, heading error to the centre line (rad),
    yaw rate (rad/s), steering angle / lock, side slip / 10 m/s, off-track flag, and the
    direction of the centre line 10, 25 and 50 m ahead relative to the heading (rad).
    Action: ``Discrete(9)``, ``3 * throttle + steer`` (see ``KART_ACTIONS``). The episode
    terminates when the race is finished or the kart stalls, and is truncated after
    ``max_steps``.

    ``info["signals"]`` holds the trace sample (units in ``signal_units``), ``info["outcome"]``
    one of ``running``, ``finished``, ``stalled`` (no new checkpoint for ``stall_steps``),
    ``timeout``. ``reset(options=...)`` accepts
    ``start_offset`` (m, left of the centre line) and ``start_yaw`` (rad, relative to the
    track); otherwise both are drawn from the seed (``start_jitter``).
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 - gymnasium's convention

    def __init__(self, render_mode: str | None = None, **params: object) -> None:
        if render_mode is not None:
            raise BackendConfigError(
                f"render_mode {render_mode!r} is not supported; the env runs headless (None)"
            )
        self.config = KartConfig.from_params(params)
        self.render_mode = None
        self.circuit = get_circuit(self.config.layout)
        self.observation_space = kart_observation_space()  # type: ignore[assignment]
        self.action_space = gymnasium.spaces.Discrete(len(KART_ACTIONS))
        self._h = self.config.dt / self.config.substeps
        self._world = KartWorld(self.circuit, KART, self._h)
        self._edges = _Edges(self.circuit)
        self._started = False
        self._done = False
        self._outcome = "running"

    @property
    def dt(self) -> float:
        """Control period (s): the time between two samples of ``info["signals"]``."""
        return self.config.dt

    @property
    def reset_options(self) -> tuple[str, ...]:
        """The options ``reset(options=...)`` reads (``sampling.vary`` keys)."""
        return RESET_OPTIONS

    @property
    def signal_units(self) -> dict[str, str]:
        """Unit of each signal in ``info["signals"]``."""
        return dict(KART_SIGNAL_UNITS)

    def scenario_population(self, varied: Collection[str]) -> ScenarioPopulation:
        """What each rollout's seed draws (the start's lateral offset and heading, uniform over
        ``start_jitter``) unless set per rollout (``varied``), and what is fixed
        (``harness.campaign.ScenarioPopulation``)."""
        jitter = self.config.start_jitter
        ranges = {
            "start_offset": (jitter, "m left of the centre line"),
            "start_yaw": (jitter / 20.0, "rad from the track's heading"),
        }
        laps = f"{self.config.laps} lap{'s' if self.config.laps != 1 else ''}"
        fixed = [f"circuit {self.circuit.name}, {laps}, starting at rest on the start line"]
        draws = []
        for name, (half, unit) in ranges.items():
            if name in varied:
                continue
            if half == 0.0:
                fixed.append(f"{name} 0 {unit}")
                continue
            text = f"uniform on [{-half:g}, {half:g}) {unit}"
            draws.append(ScenarioDraw(name=name, kind="continuous", description=text))
        return ScenarioPopulation(draws=tuple(draws), fixed=tuple(fixed))

    # ----------------------------------------------------------------- reset
    def reset(
        self, *, seed: int | None = None, options: Mapping[str, object] | None = None
    ) -> tuple[npt.NDArray[np.float32], dict[str, Any]]:
        """Put the kart at rest on the start line (offset and heading from the seed or options)."""
        super().reset(seed=seed)
        self._started = False
        opts = dict(options or {})
        unknown = sorted(str(k) for k in opts if k not in RESET_OPTIONS)
        if unknown:
            raise BackendConfigError(
                f"unknown reset option(s) {unknown}; accepted: {list(RESET_OPTIONS)}"
            )
        jitter = self.config.start_jitter
        offset = float(self.np_random.uniform(-jitter, jitter))
        yaw_off = float(self.np_random.uniform(-jitter, jitter)) / 20.0
        offset = self._option(opts, "start_offset", offset, self.circuit.half_width - 1.0)
        yaw_off = self._option(opts, "start_yaw", yaw_off, math.pi)
        c = self.circuit
        heading = c.heading_at(0)
        x0, y0 = c.points[0] + offset * c.normals[0]
        self._world.reset(float(x0), float(y0), heading + yaw_off)
        self._state = self._world.state()
        self._track = c.locate(self._state.x, self._state.y, None)
        self._steps, self._steer = 0, 0.0
        self._distance = 0.0
        self._best_cp = 0
        self._since_cp = 0
        self._off_steps = 0
        self._done, self._outcome, self._started = False, "running", True
        obs, signals = self._sense(-1, False)
        return obs, {"signals": signals, "outcome": self._outcome}

    @staticmethod
    def _option(opts: Mapping[str, object], name: str, default: float, limit: float) -> float:
        raw = opts.get(name)
        if raw is None:
            return default
        if isinstance(raw, bool) or not isinstance(raw, int | float | np.integer | np.floating):
            raise BackendConfigError(f"option {name!r} must be a number, found {raw!r}")
        value = float(raw)
        if not math.isfinite(value) or abs(value) > limit:
            raise BackendConfigError(f"option {name!r} must be within +-{limit}, found {raw!r}")
        return value

    # ------------------------------------------------------------------ step
    def step(
        self, action: object
    ) -> tuple[npt.NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Hold the action's throttle and steering for one control period."""
        if not self._started:
            raise BackendError("step() called before reset(); call reset() first")
        if self._done:
            raise BackendError(
                f"step() called after the episode ended ({self._outcome}); call reset()"
            )
        index = _action_index(action)
        throttle, steer_cmd = KART_ACTIONS[index]
        spec, world, h = KART, self._world, self._h
        state = self._state
        target = steer_cmd * spec.max_steer
        surface = DIRT if abs(self._track.lateral) > self.circuit.half_width else ROAD
        for _ in range(self.config.substeps):
            delta = spec.steer_rate * h
            self._steer += max(-delta, min(delta, target - self._steer))
            force = tyre_forces(spec, state, self._steer, throttle, surface, h)
            state = world.step(force, state)
        self._state = state
        self._advance(state)
        self._steps += 1
        wall = world.touching_wall()
        cp = math.floor(self._distance / self.config.reward.cp_spacing)
        new_cp = max(0, cp - self._best_cp)
        self._best_cp = max(self._best_cp, cp)
        self._since_cp = 0 if new_cp else self._since_cp + 1
        off = abs(self._track.lateral) > self.circuit.half_width
        self._off_steps = self._off_steps + 1 if off else 0
        finished = self._distance >= self.config.laps * self.circuit.length
        if finished:
            self._outcome = "finished"
        elif self._since_cp >= self.config.stall_steps:
            self._outcome = "stalled"
        elif self._steps >= self.config.max_steps:
            self._outcome = "timeout"
        self._done = self._outcome != "running"
        terms = racing_reward(
            self.config.reward,
            new_checkpoints=new_cp,
            speed_ms=state.speed,
            off_steps=self._off_steps,
            finished=finished,
        )
        obs, signals = self._sense(index, wall)
        info = {"signals": signals, "outcome": self._outcome, "reward_terms": terms}
        terminated = self._outcome in ("finished", "stalled")
        return obs, terms.total, terminated, self._outcome == "timeout", info

    def _advance(self, state: KartState) -> None:
        """Follow the kart along the centre line; the distance driven counts reversing."""
        old = self._track.s
        self._track = self.circuit.locate(state.x, state.y, self._track.index)
        length = self.circuit.length
        ds = (self._track.s - old + length / 2) % length - length / 2
        self._distance += ds

    def _sense(self, action: int, wall: bool) -> tuple[npt.NDArray[np.float32], dict[str, float]]:
        state, track, c = self._state, self._track, self.circuit
        yaw = _wrap(state.yaw)
        u = state.forward_speed
        slip = -state.vx * math.sin(yaw) + state.vy * math.cos(yaw)
        heading_error = _wrap(yaw - track.heading)
        off = abs(track.lateral) > c.half_width
        rays = self._edges.ray_lengths(state.x, state.y, yaw, track.index) / RAY_RANGE
        ahead = [_wrap(c.heading_at(track.index + d) - yaw) for d in LOOKAHEAD]
        obs = np.empty(OBS_SIZE, dtype=np.float32)
        n = len(RAY_ANGLES)
        obs[:n] = rays
        obs[n:] = (
            u / 40.0,
            track.lateral / c.half_width,
            heading_error,
            state.yaw_rate,
            self._steer / KART.max_steer,
            slip / 10.0,
            float(off),
            *ahead,
        )
        space = self.observation_space
        np.clip(obs, space.low, space.high, out=obs)  # type: ignore[attr-defined]
        throttle, steer = KART_ACTIONS[action] if action >= 0 else (0, 0)
        progress = self._distance / c.length
        signals = {
            "t": self._steps * self.config.dt,
            "x": state.x,
            "y": state.y,
            "yaw": yaw,
            "speed": 3.6 * state.speed,
            "yaw_rate": state.yaw_rate,
            "accel": float(throttle > 0),
            "brake": float(throttle < 0),
            "steer": float(steer),
            "off_track": float(off),
            "surface": float(128 if wall else (DIRT.code if off else ROAD.code)),
            "wall_contact": float(wall),
            "lateral_offset": track.lateral,
            "heading_error": heading_error,
            "progress": progress,
            "lap": float(max(0, math.floor(progress))),
            "checkpoint": float(self._best_cp),
            "action": float(action),
        }
        return obs, signals

    def close(self) -> None:
        """Release the PyBullet client."""
        self._world.close()
        super().close()
