"""ROS 2 backend: a real TurtleBot3 (or anything speaking its topics) through rclpy and DDS.

``ros2/turtlebot3-nav`` -> :func:`make_env`. Parameters: those of
``backends.robot.RobotConfig`` plus ``domain_id``. See ``docs/backends-ros2.md``.
"""

from __future__ import annotations

from collections.abc import Mapping

from harness._lazy import require

require("rclpy", "ros2", "the ROS 2 TurtleBot3 backend")

from backends.robot import RobotNavEnv, Topic, domain_id_from, split_params  # noqa: E402
from backends.ros2._link import Ros2Link  # noqa: E402

__all__ = ["TRANSPORT_PARAMS", "Ros2Link", "make_env", "make_link"]

#: Parameters of this transport (beside ``RobotConfig``'s).
TRANSPORT_PARAMS = ("domain_id",)


def make_link(
    namespace: str, publishes: tuple[Topic, ...], params: Mapping[str, object], *, stamped: bool
) -> Ros2Link:
    """A ROS 2 link for either end (the env, ``robot sim``, ``robot confirm``)."""
    return Ros2Link(
        namespace, publishes, domain_id=domain_id_from(params.get("domain_id")), stamped=stamped
    )


def make_env(params: Mapping[str, object] | None = None) -> RobotNavEnv:
    """The factory ``harness.registry`` resolves ``"ros2/turtlebot3-nav"`` to."""
    config, rest = split_params(params, TRANSPORT_PARAMS, "ros2/turtlebot3-nav")
    link = make_link(
        config.namespace, (Topic.CMD_VEL, Topic.AWAITING), rest, stamped=config.stamped
    )
    return RobotNavEnv(link, config)
