"""``RobotNavEnv``: the TurtleBot3 navigation task on a robot reached through a Transport.

Same observation and action spaces, signals and units as ``pybullet/turtlebot3-nav``, so the
shipped policies and ``specs/turtlebot3.yaml`` apply unchanged. What differs is that the world
is real: poses come from odometry in the frame of the pose where the episode started, ranges
from whatever LaserScan arrives, time from a fixed control period on the wall clock (or
``/clock``), and every way out of a rollout stops the robot.
"""

from __future__ import annotations

import gc
import math
import shutil
import tempfile
import time
from collections.abc import Collection, Mapping
from typing import Any

import gymnasium
import numpy as np
import numpy.typing as npt

from backends.robot._config import ResetMode, RobotConfig
from backends.robot._msgs import Codec, Odom, Scan, Topic
from backends.robot._reset import ResetProcedure
from backends.robot._safety import Watchdog, stale_reason, stop_on_signals
from backends.robot._sensors import Sensors
from backends.robot._transport import Clock, SimClock, Transport, WallClock
from backends.turtlebot3 import (
    ACTION_ANG_VELS,
    SIGNAL_UNITS,
    Outcome,
    Pose,
    action_index,
    action_space,
    compute_reward,
    front_ranges_from_scan,
    goal_polar,
    make_observation,
    observation_space,
    wrap_angle,
)
from harness.campaign import ScenarioDraw, ScenarioPopulation
from harness.errors import BackendConfigError, BackendError, HarnessError, RobotLinkError

__all__ = [
    "ROBOT_SIGNAL_UNITS",
    "RobotNavEnv",
    "goal_cells",
    "relative_pose",
    "robot_population",
    "settle_heap",
]

#: The PyBullet env's signals, plus the age of the sensor data each step used and the period
#: the step actually took.
ROBOT_SIGNAL_UNITS: Mapping[str, str] = {
    **SIGNAL_UNITS,
    "odom_age": "s",
    "scan_age": "s",
    "period": "s",
}

#: Goals are drawn on this grid (m), like the PyBullet backend's.
GOAL_STEP = 0.1

#: Robots driven by an open env of this process: (transport, namespace) -> True.
_DRIVEN: set[tuple[str, str]] = set()


_heap_frozen = False


def settle_heap() -> None:
    """Run the garbage collector now, between rollouts, and freeze what survives the first time.

    A full collection over a heap holding torch, SB3 and a middleware can take longer than a
    control period, and the automatic one may start in the middle of a rollout (a watchdog stop,
    a long period in the trace). Frozen objects (``gc.freeze``: everything loaded before the
    first rollout) are never scanned again, so later collections, here and automatic, stay short.
    """
    global _heap_frozen
    gc.collect()
    if not _heap_frozen:
        gc.freeze()
        _heap_frozen = True


def relative_pose(start: Odom, odom: Odom) -> Pose:
    """``odom``'s pose in the frame of ``start`` (the pose where the episode began).

    >>> s = Odom(0.0, 1.0, 1.0, math.pi / 2, 0.0, 0.0, 0.0)
    >>> p = relative_pose(s, Odom(0.0, 1.0, 2.0, math.pi / 2, 0.0, 0.0, 0.0))
    >>> round(p.x, 9), round(p.y, 9), p.yaw
    (1.0, 0.0, 0.0)
    """
    dx, dy = odom.x - start.x, odom.y - start.y
    c, s = math.cos(start.yaw), math.sin(start.yaw)
    return Pose(c * dx + s * dy, -s * dx + c * dy, wrap_angle(odom.yaw - start.yaw))


def nearest_return(scan: Scan, range_min: float, range_max: float) -> float:
    """Smallest valid range of the whole scan (NaN, 0 and out-of-range mean "no return")."""
    r = scan.ranges
    valid = r[np.isfinite(r) & (r >= range_min) & (r <= range_max)]
    return float(valid.min()) if valid.size else range_max


def goal_cells(cfg: RobotConfig) -> npt.NDArray[np.float64]:
    """The goals a seed can draw: the points of the ``GOAL_STEP`` grid ``goal_margin`` inside
    the arena and at least ``min_goal_distance`` from the start, in the start frame."""
    n = math.floor((cfg.half - cfg.goal_margin) / GOAL_STEP + 1e-9)
    grid = np.arange(-n, n + 1) * GOAL_STEP
    gx, gy = np.meshgrid(grid, grid, indexing="ij")
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    return pts[np.hypot(pts[:, 0], pts[:, 1]) >= cfg.min_goal_distance]


def robot_population(cfg: RobotConfig, varied: Collection[str]) -> ScenarioPopulation:
    """What a real robot's rollout draws from its seed: the goal, one of :func:`goal_cells`,
    each equally likely, unless ``goal`` is set per rollout; fixed: the start pose the reset
    procedure gives and the arena. What the real world does differently from one rollout to
    the next (floor, light, battery) is not drawn, and not controlled."""
    start = {
        ResetMode.OPERATOR: "the pose an operator places the robot at and confirms",
        ResetMode.RETURN: "the first rollout's start pose, driven back to",
        ResetMode.NONE: "wherever the last rollout ended",
    }[cfg.reset]
    fixed = (f"start: {start} (reset: {cfg.reset.value})", f"arena {cfg.arena:g} m square")
    if "goal" in varied:
        return ScenarioPopulation(fixed=fixed)
    n = len(goal_cells(cfg))
    text = (
        f"one of {n:,} cells (a point of the {GOAL_STEP:g} m grid {cfg.goal_margin:g} m inside "
        f"the arena and at least {cfg.min_goal_distance:g} m from the start, in the start "
        "frame), each equally likely"
    )
    draw = ScenarioDraw(name="goal", kind="finite", values=n, description=text)
    return ScenarioPopulation(draws=(draw,), fixed=fixed)


class RobotNavEnv(gymnasium.Env[npt.NDArray[np.float32], np.int64]):
    """A TurtleBot3 driving to a goal, for real, through ``transport``.

    ``info["outcome"]`` is one of ``running``, ``goal``, ``collision``, ``geofence``,
    ``timeout``; a lost link raises :class:`RobotLinkError` (an infrastructure error: the
    rollout is neither a pass nor a fail). ``reset(options={"goal": (x, y)})`` sets the goal in
    the start frame; otherwise it is drawn from the seed inside the arena.
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 - gymnasium's convention

    def __init__(self, transport: Transport, config: RobotConfig) -> None:
        self.config = config
        self.render_mode = None
        self.observation_space = observation_space()  # type: ignore[assignment]
        self.action_space = action_space()  # type: ignore[assignment]
        self.codec = Codec(stamped=config.stamped)
        self.clock: Clock = SimClock() if config.use_sim_time else WallClock()
        self.transport = transport
        self.sensors = Sensors(self.codec, self.clock)
        self._recorder: Any = None
        self._bag_tmp: str | None = None
        self.last_command: tuple[float, float] = (0.0, 0.0)
        self.commands_sent = 0
        self._closed = False
        self._running = False
        self._episodes = 0
        self._home: Odom | None = None
        self._robot_key = (transport.name, config.namespace)
        if self._robot_key in _DRIVEN:
            self._closed = True
            raise BackendConfigError(
                f"robot {config.namespace or '(no namespace)'} over {transport.name} is already "
                "driven by another env in this process: one rollout at a time per robot (set "
                "execution.batch: 1 and one worker per robot)"
            )
        topics = [Topic.ODOM, Topic.SCAN, Topic.CONFIRM]
        if config.use_sim_time:
            topics.append(Topic.CLOCK)
        try:
            transport.open(topics, self.sensors.sink)
        except HarnessError:
            raise
        except Exception as err:
            raise RobotLinkError(f"{transport.name}: cannot open the robot link: {err}") from err
        _DRIVEN.add(self._robot_key)
        self.watchdog = Watchdog(self.clock, self.emergency_stop, self.sensors.ages, config.stale_s)
        stop_on_signals(self)
        self._resetter = ResetProcedure(self)

    # ------------------------------------------------------------ properties
    @property
    def dt(self) -> float:
        """Control period (s)."""
        return self.config.dt

    @property
    def signal_units(self) -> dict[str, str]:
        return dict(ROBOT_SIGNAL_UNITS)

    @property
    def reset_options(self) -> tuple[str, ...]:
        """The options ``reset(options=...)`` reads (``sampling.vary`` keys)."""
        return ("goal",)

    @property
    def goal(self) -> tuple[float, float]:
        return self._goal

    # -------------------------------------------------------------- commands
    def command(self, v: float, w: float) -> tuple[float, float]:
        """Send (v, omega) clipped to the robot's limits; returns what was sent."""
        spec = self.config.spec
        v = min(max(float(v), -spec.max_lin_vel), spec.max_lin_vel)
        w = min(max(float(w), -spec.max_ang_vel), spec.max_ang_vel)
        if not (math.isfinite(v) and math.isfinite(w)):
            v = w = 0.0
        stamp = self.clock.now() if self.config.use_sim_time else time.time()
        data = self.codec.encode_cmd(v, w, stamp)
        self.transport.send(Topic.CMD_VEL, data)
        if self._recorder is not None:
            self._recorder.write(Topic.CMD_VEL, data)
        self.last_command = (v, w)
        self.commands_sent += 1
        return v, w

    def emergency_stop(self) -> None:
        """Zero velocity, sent now and flushed (safe from any thread and from signal handlers)."""
        if self._closed:
            return
        try:
            self.command(0.0, 0.0)
            self.transport.flush(0.25)
        except Exception:
            pass

    # ----------------------------------------------------------------- reset
    def reset(
        self, *, seed: int | None = None, options: Mapping[str, object] | None = None
    ) -> tuple[npt.NDArray[np.float32], dict[str, Any]]:
        """Stop, bring the robot to a start pose (``config.reset``), wait until it is still,
        and start an episode there."""
        super().reset(seed=seed)
        self._end_rollout()
        self._running = False
        if self._closed:
            raise BackendError("reset() after close()")
        goal = self._goal_option(options)
        self.emergency_stop()
        self.sensors.restart()  # a message stamped far off in the last rollout stops counting
        settle_heap()
        start = self._resetter.run(self._home)
        if self._home is None:
            self._home = start
        self._start = start
        if goal is None:
            goal = self._draw_goal()
        self._goal = goal
        self._steps = 0
        self._outcome = Outcome.RUNNING
        self._prev_ang = 0.0
        self._periods: list[float] = []
        self._episodes += 1
        self._start_recording(seed)
        _, scan = self.sensors.latest()
        assert scan is not None  # the reset waited for fresh sensors
        obs, signals = self._observe(start, scan, -1, 0.0, 0.0)
        self._running = True
        self.watchdog.watch(self.clock.now() + self.config.dt)
        return obs, {"signals": signals, "outcome": Outcome.RUNNING.value, "goal": goal}

    def _goal_option(self, options: Mapping[str, object] | None) -> tuple[float, float] | None:
        opts = dict(options or {})
        unknown = sorted(str(k) for k in opts if k != "goal")
        if unknown:
            raise BackendConfigError(f"unknown reset option(s) {unknown}; accepted: ['goal']")
        if opts.get("goal") is None:
            return None
        try:
            g = np.asarray(opts["goal"], dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise BackendConfigError(f"option 'goal' must be (x, y) in metres: {err}") from err
        half = self.config.half
        if g.shape != (2,) or not np.isfinite(g).all() or np.abs(g).max() >= half:
            raise BackendConfigError(
                f"option 'goal' must be (x, y) inside the arena (|x|, |y| < {half} m from the "
                f"start pose), found {opts['goal']!r}"
            )
        return float(g[0]), float(g[1])

    def scenario_population(self, varied: Collection[str]) -> ScenarioPopulation:
        """What each rollout's seed draws and what is fixed (:func:`robot_population`)."""
        return robot_population(self.config, varied)

    def _draw_goal(self) -> tuple[float, float]:
        cfg = self.config
        pts = goal_cells(cfg)
        if len(pts) == 0:
            raise BackendConfigError(
                f"no goal in an arena of {cfg.arena} m with goal_margin={cfg.goal_margin} and "
                f"min_goal_distance={cfg.min_goal_distance}"
            )
        x, y = pts[int(self.np_random.integers(len(pts)))]
        return round(float(x), 9), round(float(y), 9)

    # ------------------------------------------------------------------ step
    def step(
        self, action: object
    ) -> tuple[npt.NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Send the action's command, wait one control period, sense, decide the outcome."""
        if not self._running:
            raise BackendError("step() called before reset() or after the episode ended")
        try:
            index = action_index(action)
        except HarnessError:
            self.emergency_stop()
            raise
        self._check_link()
        cfg = self.config
        ang_cmd = ACTION_ANG_VELS[index]
        now = self.clock.now()
        if now > self._tick + cfg.dt:  # the policy overran its period: the watchdog stopped us
            self._tick = now
        self.watchdog.command_sent(None)
        _, w = self.command(cfg.lin_vel, ang_cmd)
        self._tick += cfg.dt
        self.clock.sleep_until(self._tick)
        self._check_link()
        odom, scan = self.sensors.latest()
        assert odom is not None
        assert scan is not None
        self._steps += 1
        pose = relative_pose(self._start, odom)
        try:
            obs, signals = self._observe(odom, scan, index, w, odom.ang_vel)
        except BackendError:
            self.emergency_stop()  # no command may stand on a scan that cannot be read
            raise
        outcome = self._decide(pose, signals)
        self._outcome = outcome
        signals["collided"] = float(outcome is Outcome.COLLISION)
        signals["goal_reached"] = float(outcome is Outcome.GOAL)
        terms = compute_reward(
            cfg.reward,
            heading=signals["goal_heading"],
            front_ranges=obs[:-2].astype(np.float64),
            outcome=outcome,
            ang_vel=ang_cmd,
            prev_ang_vel=self._prev_ang,
        )
        self._prev_ang = ang_cmd
        info: dict[str, Any] = {
            "signals": signals,
            "outcome": outcome.value,
            "goal": self._goal,
            "reward_terms": terms,
        }
        if outcome is Outcome.RUNNING:
            self.watchdog.command_sent(self.clock.now() + cfg.dt)
        else:
            self.emergency_stop()
            info["trace_meta"] = self._end_rollout()
        terminated = outcome in (Outcome.GOAL, Outcome.COLLISION, Outcome.GEOFENCE)
        return obs, terms.total, terminated, outcome is Outcome.TIMEOUT, info

    def _check_link(self) -> None:
        reason = self.watchdog.link_lost or stale_reason(self.sensors.ages(), self.config.stale_s)
        if reason is None:
            return
        self.emergency_stop()
        steps = self._steps
        self._end_rollout()
        raise RobotLinkError(
            f"{self.transport.name} robot {self.config.namespace!r}: step {steps}: {reason}"
        )

    def _decide(self, pose: Pose, signals: Mapping[str, float]) -> Outcome:
        cfg = self.config
        if signals["obstacle_dist"] < cfg.collision_range:
            return Outcome.COLLISION
        if max(abs(pose.x), abs(pose.y)) > cfg.half:
            return Outcome.GEOFENCE
        if signals["goal_dist"] < cfg.goal_radius:
            return Outcome.GOAL
        if self._steps >= cfg.max_steps:
            return Outcome.TIMEOUT
        return Outcome.RUNNING

    def _observe(
        self, odom: Odom, scan: Scan, action: int, ang_cmd: float, yaw_rate: float
    ) -> tuple[npt.NDArray[np.float32], dict[str, float]]:
        spec = self.config.spec
        try:
            front = front_ranges_from_scan(
                scan.ranges,
                angle_min=scan.angle_min,
                angle_increment=scan.angle_increment,
                spec=spec,
            )
        except ValueError as err:
            raise BackendError(f"{self.transport.name}: unusable LaserScan: {err}") from err
        pose = relative_pose(self._start, odom)
        goal_dist, heading = goal_polar(pose, self._goal)
        obs = make_observation(front, goal_dist, heading)
        obstacle = nearest_return(scan, spec.range_min, spec.range_max)
        now = self.clock.now()
        if action < 0:  # the reset's sample: time starts here
            self._t0 = self._last = self._tick = now
        period = now - self._last
        self._last = now
        if action >= 0:
            self._periods.append(period)
        signals = {
            "t": now - self._t0,
            "x": pose.x,
            "y": pose.y,
            "yaw": pose.yaw,
            "yaw_rate": yaw_rate,
            "lin_vel": odom.lin_vel,
            "ang_vel": ang_cmd,
            "goal_dist": goal_dist,
            "goal_heading": heading,
            "obstacle_dist": obstacle,
            "clearance": obstacle - spec.body_radius,
            "collided": 0.0,
            "goal_reached": 0.0,
            "action": float(action),
            "odom_age": now - odom.received,
            "scan_age": now - scan.received,
            "period": period if action >= 0 else 0.0,
        }
        return obs, signals

    # ------------------------------------------------------------- recording
    def _start_recording(self, seed: int | None) -> None:
        if not self.config.bag:
            return
        from backends.robot._bag import BagRecorder

        if self.config.bag_dir is None:
            self._bag_tmp = tempfile.mkdtemp(prefix="rover-harness-bag-")
        name = f"episode-{self._episodes:04d}-seed-{seed}"
        folder = self.config.bag_dir or self._bag_tmp
        self._recorder = BagRecorder(folder, name, self.codec, self.config.namespace)
        self.sensors.tap = self._recorder.write

    def _stop_recording(self) -> dict[str, bytes] | None:
        """Close the bag; its files (the trace's attachment ``rosbag2``), or None if none."""
        if self._recorder is None:
            return None
        from backends.robot._bag import read_bag

        self.sensors.tap = None
        recorder, self._recorder = self._recorder, None
        try:
            return read_bag(recorder.close())
        finally:
            if self._bag_tmp is not None:
                shutil.rmtree(self._bag_tmp, ignore_errors=True)
                self._bag_tmp = None

    def _end_rollout(self) -> dict[str, object]:
        """Pause the watchdog, close the bag; the rollout's metadata for its trace."""
        self.watchdog.pause()
        self._running = False
        meta: dict[str, object] = {
            "transport": self.transport.name,
            "namespace": self.config.namespace,
            "reset": self.config.reset.value,
            "out_of_order": self.sensors.out_of_order,
            "undecodable": self.sensors.undecodable,
        }
        periods = np.asarray(getattr(self, "_periods", []), dtype=np.float64)
        if periods.size:
            jitter = np.abs(periods - self.config.dt)
            meta.update(
                period_mean_s=float(periods.mean()),
                period_max_s=float(periods.max()),
                jitter_p99_s=float(np.percentile(jitter, 99)),
            )
        files = self._stop_recording()
        if files is not None:
            meta["rosbag2"] = files  # the runner archives it and puts its path and digest here
        return meta

    def close(self) -> None:
        """Stop the robot and release the link (idempotent)."""
        if self._closed:
            return
        self.emergency_stop()
        try:
            self._end_rollout()
        finally:
            self._closed = True
            _DRIVEN.discard(self._robot_key)
            self.watchdog.close()
            self.transport.close()
        super().close()
