"""Validated parameters of the real-robot navigation env, shared by every transport."""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass

from backends._params import FromParams, integer, number, reward_from_param
from backends.turtlebot3 import BURGER, PRE, REWARD_PRESETS, WAFFLE_PI, RewardConfig, RobotSpec
from harness.errors import BackendConfigError
from harness.traces import MAX_STEPS

__all__ = ["MODELS", "ResetMode", "RobotConfig", "domain_id_from", "split_params"]

#: Robot models by name: geometry and the limits commands are clipped to.
MODELS: Mapping[str, RobotSpec] = {"burger": BURGER, "waffle_pi": WAFFLE_PI}


class ResetMode(enum.StrEnum):
    """How the robot gets back to a start pose between rollouts."""

    OPERATOR = "operator"  # a person places it and confirms (terminal or `robot confirm`)
    RETURN = "return"  # drive back to the first rollout's start pose
    NONE = "none"  # start where the last rollout ended


@dataclass(frozen=True)
class RobotConfig(FromParams):
    """Everything that defines a real-robot rollout, checked once at construction.

    The task fields (``max_steps`` .. ``min_goal_distance``) mean what they mean in the PyBullet
    backend. Poses are taken in the frame of the pose where each episode started.

    Attributes:
        namespace: ROS namespace of the robot's topics (``tb3_1`` -> ``tb3_1/cmd_vel``).
        model: ``burger`` or ``waffle_pi``: commands are clipped to its limits.
        stamped: ``cmd_vel`` as ``TwistStamped`` (Jazzy); ``False`` for plain ``Twist`` (Humble).
        arena: side (m) of the square area centred on the start pose; leaving it is ``geofence``.
        goal_margin: drawn goals stay this far (m) inside the arena.
        stale_s: no odom or scan for longer than this stops the robot; the rollout is an
            infrastructure error.
        connect_timeout_s: how long a reset waits for fresh odom and scan.
        reset: ``operator``, ``return`` or ``none`` (see :class:`ResetMode`).
        still_lin, still_ang: a rollout starts only below these speeds (m/s, rad/s) ...
        still_timeout_s: ... reached within this time, else the reset fails.
        confirm_timeout_s: how long an operator reset waits for the confirmation.
        return_tolerance: ``reset: return`` stops within this distance (m) of the start pose.
        return_timeout_s: and gives up after this long.
        use_sim_time: the control period runs on ``/clock`` (Gazebo) instead of the wall clock.
        bag: record each rollout's raw topics as a rosbag2 (MCAP) and attach it to the
            rollout's trace, so a campaign archives it in its run directory.
        bag_dir: where the bags are written while recording, and kept (on the machine running
            the env); by default a temporary folder, removed once the bag is attached.
    """

    namespace: str = ""
    model: str = "burger"
    stamped: bool = True
    max_steps: int = 800
    lin_vel: float = 0.15
    dt: float = 0.1
    reward: RewardConfig = PRE
    goal_radius: float = 0.20
    collision_range: float = 0.15
    min_goal_distance: float = 0.50
    arena: float = 2.5
    goal_margin: float = 0.25
    stale_s: float = 0.5
    connect_timeout_s: float = 10.0
    reset: ResetMode = ResetMode.OPERATOR
    still_lin: float = 0.01
    still_ang: float = 0.05
    still_timeout_s: float = 10.0
    confirm_timeout_s: float = 600.0
    return_tolerance: float = 0.05
    return_timeout_s: float = 60.0
    use_sim_time: bool = False
    bag: bool = True
    bag_dir: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.namespace, str) or any(c.isspace() for c in self.namespace):
            raise BackendConfigError(
                f"parameter 'namespace' must be a ROS name without spaces, found {self.namespace!r}"
            )
        object.__setattr__(self, "namespace", self.namespace.strip("/"))
        if self.model not in MODELS:
            raise BackendConfigError(
                f"parameter 'model' must be one of {sorted(MODELS)}, found {self.model!r}"
            )
        for flag in ("stamped", "use_sim_time", "bag"):
            if not isinstance(getattr(self, flag), bool):
                raise BackendConfigError(
                    f"parameter {flag!r} must be true or false, found {getattr(self, flag)!r}"
                )
        integer("max_steps", self.max_steps, high=MAX_STEPS)
        spec = MODELS[self.model]
        ranges = {
            "lin_vel": (0.0, spec.max_lin_vel, True),
            "dt": (0.0, 10.0, False),
            "goal_radius": (0.0, 2.0, False),
            "collision_range": (0.0, 1.0, True),
            "min_goal_distance": (0.0, 10.0, True),
            "arena": (0.0, 100.0, False),
            "goal_margin": (0.0, 10.0, True),
            "stale_s": (0.0, 60.0, False),
            "connect_timeout_s": (0.0, 3600.0, False),
            "still_lin": (0.0, 1.0, False),
            "still_ang": (0.0, 10.0, False),
            "still_timeout_s": (0.0, 3600.0, False),
            "confirm_timeout_s": (0.0, 86400.0, False),
            "return_tolerance": (0.0, 1.0, False),
            "return_timeout_s": (0.0, 3600.0, False),
        }
        for name, (low, high, closed) in ranges.items():
            object.__setattr__(
                self,
                name,
                number(name, getattr(self, name), low=low, high=high, low_open=not closed),
            )
        if self.goal_margin >= self.arena / 2:
            raise BackendConfigError(
                f"parameter 'goal_margin' ({self.goal_margin} m) leaves no goal inside an arena "
                f"of {self.arena} m; expected less than half the arena"
            )
        try:
            object.__setattr__(self, "reset", ResetMode(self.reset))
        except ValueError:
            raise BackendConfigError(
                f"parameter 'reset' must be one of {[m.value for m in ResetMode]}, "
                f"found {self.reset!r}"
            ) from None
        if self.bag_dir is not None and not isinstance(self.bag_dir, str):
            raise BackendConfigError(f"parameter 'bag_dir' must be a path, found {self.bag_dir!r}")
        if self.bag_dir is not None and not self.bag:
            raise BackendConfigError(
                f"parameter 'bag_dir' ({self.bag_dir!r}) needs bag: true (it is where bags go)"
            )
        object.__setattr__(
            self, "reward", reward_from_param(RewardConfig, self.reward, REWARD_PRESETS)
        )

    @property
    def spec(self) -> RobotSpec:
        """The robot model's geometry and limits."""
        return MODELS[self.model]

    @property
    def half(self) -> float:
        """Half the arena side (m): the geofence is ``|x|, |y| <= half`` in the start frame."""
        return self.arena / 2


def split_params(
    params: Mapping[str, object] | None, transport_keys: tuple[str, ...], backend: str
) -> tuple[RobotConfig, dict[str, object]]:
    """The env's config and the transport's own parameters; unknown keys are an error.

    >>> cfg, rest = split_params({"reset": "none", "domain_id": 7}, ("domain_id",), "ros2/x")
    >>> cfg.reset.value, rest
    ('none', {'domain_id': 7})
    """
    params = dict(params or {})
    ours = {k: v for k, v in params.items() if k in RobotConfig.accepted()}
    theirs = {k: v for k, v in params.items() if k in transport_keys}
    unknown = sorted(str(k) for k in params if k not in ours and k not in theirs)
    if unknown:
        raise BackendConfigError(
            f"unknown parameter(s) {unknown} for {backend}; accepted: "
            f"{sorted([*RobotConfig.accepted(), *transport_keys])}"
        )
    return RobotConfig(**ours), theirs  # type: ignore[arg-type]


def domain_id_from(value: object) -> int | None:
    """A validated ROS domain id (0-232), or None for ``$ROS_DOMAIN_ID`` / 0 (every transport).

    >>> domain_id_from(7), domain_id_from(None)
    (7, None)
    """
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 232:
        raise BackendConfigError(
            f"parameter 'domain_id' must be an integer in 0..232 (0..101 is safe on every "
            f"platform), found {value!r}"
        )
    return value
