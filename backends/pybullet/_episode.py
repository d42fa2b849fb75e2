"""One robot's episode: reset options, action -> pose, sensing -> outcome, reward and signals.

Shared by the single env and the vectorised env so that robot k of a
``TurtleBot3NavVecEnv`` runs exactly the same logic as a ``TurtleBot3NavEnv``; only the
physics queries (placing bodies, casting rays, closest points) are batched by the caller.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from backends.pybullet._config import NavConfig
from backends.pybullet._world import ARENA_HALF, Layout, get_layout, goal_candidates
from backends.turtlebot3._rewards import Outcome, RewardConfig, RewardTerms, compute_reward
from backends.turtlebot3._robot import (
    ACTION_ANG_VELS,
    BURGER,
    OBS_SIZE,
    Pose,
    RobotSpec,
    execute_command,
    goal_polar,
    integrate_pose,
    wrap_angle,
)
from backends.turtlebot3._task import SIGNAL_UNITS, action_index
from harness.campaign import ScenarioDraw, ScenarioPopulation
from harness.errors import BackendConfigError, BackendError

__all__ = [
    "RESET_OPTIONS",
    "SIGNAL_NAMES",
    "SIGNAL_UNITS",
    "RobotEpisode",
    "StepResult",
    "TaskProperties",
    "nav_population",
]

#: The signals of every sample, in the order :attr:`RobotEpisode.last_values` holds them.
SIGNAL_NAMES: tuple[str, ...] = tuple(SIGNAL_UNITS)

#: Keys ``reset(options=...)`` accepts.
RESET_OPTIONS = ("goal", "start", "start_yaw")

_START = (0.0, 0.0)


def nav_population(cfg: NavConfig, varied: Collection[str]) -> ScenarioPopulation:
    """What a navigation episode draws from its seed: the goal, one of the goal grid's free
    cells (:func:`goal_candidates`), each equally likely, unless ``goal`` is set per rollout;
    the start pose and the layout are fixed unless set per rollout (``varied``)."""
    layout = get_layout(cfg.layout)
    fixed = [f"layout {layout.name} ({layout.description})"]
    if "start" not in varied:
        fixed.append(f"start position ({_START[0]:g}, {_START[1]:g}) m")
    if "start_yaw" not in varied:
        fixed.append("start heading 0 rad (facing +x)")
    draws = []
    if "goal" not in varied:
        where = (
            f"a point of the 0.1 m grid at least {cfg.goal_clearance:g} m from every obstacle "
            f"surface and {cfg.min_goal_distance:g} m from the start"
        )
        if "start" in varied:  # the free cells depend on the start
            draws.append(
                ScenarioDraw(name="goal", kind="finite", description=f"{where}, equally likely")
            )
        else:
            n = len(goal_candidates(layout, cfg.goal_clearance, _START, cfg.min_goal_distance))
            text = f"one of {n:,} free cells ({where}), each equally likely"
            draws.append(ScenarioDraw(name="goal", kind="finite", values=n, description=text))
    return ScenarioPopulation(draws=tuple(draws), fixed=tuple(fixed))


def _point(name: str, value: object) -> tuple[float, float]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise BackendConfigError(
            f"option {name!r} must be (x, y) in metres, found {value!r}"
        ) from err
    if arr.shape != (2,) or not np.isfinite(arr).all():
        raise BackendConfigError(f"option {name!r} must be (x, y) in metres, found {value!r}")
    return float(arr[0]), float(arr[1])


class TaskProperties:
    """What the harness reads off any env of this task: the control period and the units."""

    config: NavConfig

    @property
    def dt(self) -> float:
        """Control period (s): the time between two samples of ``info["signals"]``."""
        return self.config.dt

    @property
    def signal_units(self) -> dict[str, str]:
        """Unit of each signal in ``info["signals"]``."""
        return dict(SIGNAL_UNITS)

    @property
    def reset_options(self) -> tuple[str, ...]:
        """The options ``reset(options=...)`` reads (``sampling.vary`` keys)."""
        return RESET_OPTIONS

    @property
    def reward_config(self) -> RewardConfig:
        """The reward terms in use."""
        return self.config.reward


class StepResult:
    """What one step returns for one robot (the gymnasium 5-tuple, unbatched)."""

    __slots__ = ("info", "obs", "reward", "terminated", "truncated")

    def __init__(
        self,
        obs: npt.NDArray[np.float32],
        reward: float,
        terminated: bool,
        truncated: bool,
        info: dict[str, Any],
    ) -> None:
        self.obs, self.reward, self.info = obs, reward, info
        self.terminated, self.truncated = terminated, truncated


#: The outcomes that end an episode as terminated (the others: running, or truncated).
TERMINAL_OUTCOMES = frozenset((Outcome.GOAL, Outcome.COLLISION))

#: ``Outcome.RUNNING``, read once: on Python 3.11 every read of an enum member goes through the
#: enum class's attribute lookup, a measurable share of a robot-step.
RUNNING = Outcome.RUNNING


class RobotEpisode:
    """State machine of one robot between resets.

    Usage per step: ``pose = ep.propose(action)``; the caller places the body at ``pose`` at
    time ``ep.pending_time`` and senses; then ``ep.commit(front_ranges, clearance)``.
    """

    def __init__(
        self,
        cfg: NavConfig,
        spec: RobotSpec = BURGER,
        obs_out: npt.NDArray[np.float32] | None = None,
    ) -> None:
        self.cfg = cfg
        #: where observations are written (a row of a batched env's table); None: a new array
        self.obs_out = obs_out
        self.spec = spec
        self.layout: Layout = get_layout(cfg.layout)
        #: the (v, omega) each action executes (a pure function of the config and the robot)
        self._commands = tuple(execute_command(cfg.lin_vel, w, spec) for w in ACTION_ANG_VELS)
        # the constants of a step, read here once instead of through cfg and spec every step
        self._dt = cfg.dt
        self._body_radius, self._range_max = spec.body_radius, spec.range_max
        self._collision_range, self._goal_radius = cfg.collision_range, cfg.goal_radius
        self._max_steps = cfg.max_steps
        self._reward = cfg.reward
        self.pose = Pose(*_START, 0.0)
        self.goal = (0.0, 0.0)
        self.steps = 0
        self.outcome = Outcome.RUNNING
        self._prev_ang_vel = 0.0
        self._pending: tuple[Pose, int, float, float] | None = None
        self.last_obs: npt.NDArray[np.float32] | None = None
        #: the last sample, one value per name of :data:`SIGNAL_NAMES`
        self.last_values: tuple[float, ...] = ()
        self.started = False

    @property
    def last_signals(self) -> dict[str, float]:
        """The last sample as ``{name: value}`` (what ``info["signals"]`` holds)."""
        return dict(zip(SIGNAL_NAMES, self.last_values, strict=True))

    @property
    def done(self) -> bool:
        """True once the episode has ended (goal, collision or timeout)."""
        return self.outcome is not RUNNING

    @property
    def pending_time(self) -> float:
        """Simulation time (s) of the pose returned by the last :meth:`propose`."""
        return (self.steps + 1) * self._dt

    # ----------------------------------------------------------------- reset
    def reset(self, rng: np.random.Generator, options: Mapping[str, object] | None) -> Pose:
        """Start an episode; returns the start pose (to place before sensing).

        A reset that fails (bad options) leaves no episode running: ``step`` then asks for a
        reset instead of continuing the previous episode.
        """
        self.started = False
        opts = dict(options or {})
        unknown = sorted(str(k) for k in opts if k not in RESET_OPTIONS)
        if unknown:
            raise BackendConfigError(
                f"unknown reset option(s) {unknown}; accepted: {list(RESET_OPTIONS)}"
            )
        start = _START
        if opts.get("start") is not None:
            start = self._check_free(
                "start", _point("start", opts["start"]), self.cfg.collision_range
            )
        yaw = 0.0
        if opts.get("start_yaw") is not None:
            raw = opts["start_yaw"]
            if isinstance(raw, bool) or not isinstance(raw, int | float | np.floating | np.integer):
                raise BackendConfigError(
                    f"option 'start_yaw' must be a number (rad), found {raw!r}"
                )
            if not math.isfinite(float(raw)):
                raise BackendConfigError(f"option 'start_yaw' must be finite, found {raw!r}")
            yaw = wrap_angle(float(raw))
        if opts.get("goal") is not None:
            self.goal = self._check_free("goal", _point("goal", opts["goal"]), 0.0)
        else:
            cands = goal_candidates(
                self.layout, self.cfg.goal_clearance, start, self.cfg.min_goal_distance
            )
            if len(cands) == 0:
                raise BackendConfigError(
                    f"no free goal in layout {self.layout.name!r} with goal_clearance="
                    f"{self.cfg.goal_clearance} and min_goal_distance={self.cfg.min_goal_distance}"
                )
            gx, gy = cands[int(rng.integers(len(cands)))]
            self.goal = (float(gx), float(gy))
        self.pose = Pose(start[0], start[1], yaw)
        self.steps = 0
        self.outcome = Outcome.RUNNING
        self._prev_ang_vel = 0.0
        self._pending = None
        self.started = True
        return self.pose

    def _check_free(self, name: str, p: tuple[float, float], margin: float) -> tuple[float, float]:
        if max(abs(p[0]), abs(p[1])) >= ARENA_HALF:
            raise BackendConfigError(
                f"option {name!r} = {p} is outside the arena; expected |x|, |y| < {ARENA_HALF} m"
            )
        d = float(self.layout.surface_distance(p)[0])
        if d < margin:
            where = "inside an obstacle" if d < 0 else f"{d:.3f} m from an obstacle"
            raise BackendConfigError(
                f"option {name!r} = {p} is {where} in layout {self.layout.name!r}; expected free "
                f"space at least {margin} m from obstacle surfaces"
            )
        return p

    def observe_reset(
        self, front_ranges: npt.NDArray[np.float64], clearance: float
    ) -> tuple[npt.NDArray[np.float32], dict[str, Any]]:
        """Observation and info at the start pose."""
        goal_dist, heading = goal_polar(self.pose, self.goal)
        self._sense(front_ranges, clearance, goal_dist, heading, 0.0, 0.0, 0.0, -1, False, False)
        return self.last_obs, {  # type: ignore[return-value]
            "signals": self.last_signals,
            "outcome": self.outcome.value,
            "goal": self.goal,
        }

    # ------------------------------------------------------------------ step
    def propose(self, action: object) -> Pose:
        """Validate the action and integrate the pose over one control period."""
        if not self.started:
            raise BackendError("step() called before reset(); call reset() first")
        if self.outcome is not RUNNING:
            raise BackendError(
                f"step() called after the episode ended ({self.outcome.value}); call reset()"
            )
        index = action_index(action)
        v, w = self._commands[index]
        new_pose = integrate_pose(self.pose, v, w, self._dt)
        self._pending = (new_pose, index, v, ACTION_ANG_VELS[index])
        return new_pose

    def commit(self, front_ranges: npt.NDArray[np.float64], clearance: float) -> StepResult:
        """Finish the step with the sensing at the proposed pose."""
        terms = self.advance(front_ranges, clearance, float(front_ranges.min()))
        info = {
            "signals": self.last_signals,
            "outcome": self.outcome.value,
            "goal": self.goal,
            "reward_terms": terms,
        }
        assert self.last_obs is not None
        return StepResult(self.last_obs, terms.total, self.terminated, self.truncated, info)

    @property
    def terminated(self) -> bool:
        """The episode ended at the goal or in a collision."""
        return self.outcome in TERMINAL_OUTCOMES

    @property
    def truncated(self) -> bool:
        """The episode ran out of steps."""
        return self.outcome is Outcome.TIMEOUT

    def advance(
        self,
        front_ranges: npt.NDArray[np.float64],
        clearance: float,
        nearest: float,
        write_ranges: bool = True,
    ) -> RewardTerms:
        """:meth:`commit` without building the info dict (what a batched env needs).

        ``nearest`` is ``front_ranges.min()``, which a batched env takes for all robots at
        once; with ``write_ranges`` False the caller has written the ranges into the
        observation row (a batched env, for all robots at once).
        """
        assert self._pending is not None, "commit() without propose()"
        new_pose, index, v, ang_cmd = self._pending
        self._pending = None
        yaw_rate = wrap_angle(new_pose.yaw - self.pose.yaw) / self._dt
        self.pose = new_pose
        steps = self.steps = self.steps + 1
        obstacle_dist = min(clearance + self._body_radius, self._range_max)
        collision_range = self._collision_range
        collided = clearance <= 0.0 or obstacle_dist < collision_range or nearest < collision_range
        goal_dist, heading = goal_polar(new_pose, self.goal)
        reached = not collided and goal_dist < self._goal_radius
        if collided:
            outcome = self.outcome = Outcome.COLLISION
        elif reached:
            outcome = self.outcome = Outcome.GOAL
        elif steps >= self._max_steps:
            outcome = self.outcome = Outcome.TIMEOUT
        else:
            outcome = self.outcome
        prev, self._prev_ang_vel = self._prev_ang_vel, ang_cmd
        self._sense(
            front_ranges if write_ranges else None,
            clearance,
            goal_dist,
            heading,
            yaw_rate,
            v,
            ang_cmd,
            index,
            collided,
            reached,
        )
        return compute_reward(self._reward, heading, front_ranges, outcome, ang_cmd, prev, nearest)

    def _sense(
        self,
        front_ranges: npt.NDArray[np.float64] | None,
        clearance: float,
        goal_dist: float,
        heading: float,
        yaw_rate: float,
        lin_vel: float,
        ang_vel: float,
        action: int,
        collided: bool,
        reached: bool,
    ) -> None:
        """Observation and sample at the current pose (``front_ranges`` None: the caller wrote
        them into :attr:`obs_out`)."""
        x, y, yaw = self.pose
        obs = self.obs_out
        if obs is None:
            obs = np.empty(OBS_SIZE, dtype=np.float32)
        if front_ranges is not None:
            obs[:-2] = front_ranges
        obs[-2] = goal_dist
        obs[-1] = heading
        self.last_obs = obs
        self.last_values = (  # in SIGNAL_NAMES order
            self.steps * self._dt,
            x,
            y,
            yaw,
            yaw_rate,
            lin_vel,
            ang_vel,
            goal_dist,
            heading,
            min(clearance + self._body_radius, self._range_max),
            clearance,
            float(collided),
            float(reached),
            float(action),
        )
