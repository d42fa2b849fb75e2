"""One robot-agnostic TurtleBot3 navigation env for real robots, and the seam to a middleware.

``RobotNavEnv`` runs the task of ``pybullet/turtlebot3-nav`` (same spaces, signals, units) on a
robot reached through a :class:`Transport`; ``backends.ros2`` (rclpy/DDS) and ``backends.zenoh``
(eclipse-zenoh) provide the two transports, and ``backends.robot.sim`` the emulated robot of
``rover-harness robot sim``. Importing this package needs numpy and gymnasium only.
"""

from __future__ import annotations

from harness._lazy import require

require("gymnasium", "pybullet", "the real-robot TurtleBot3 env")

from backends.robot._config import (  # noqa: E402
    MODELS,
    ResetMode,
    RobotConfig,
    domain_id_from,
    split_params,
)
from backends.robot._env import ROBOT_SIGNAL_UNITS, RobotNavEnv, relative_pose  # noqa: E402
from backends.robot._msgs import Codec, Odom, Scan, Topic, topic_name  # noqa: E402
from backends.robot._transport import (  # noqa: E402
    Clock,
    MessageSink,
    RobotLink,
    SimClock,
    Transport,
    WallClock,
)

__all__ = [
    "MODELS",
    "ROBOT_SIGNAL_UNITS",
    "Clock",
    "Codec",
    "MessageSink",
    "Odom",
    "ResetMode",
    "RobotConfig",
    "RobotLink",
    "RobotNavEnv",
    "Scan",
    "SimClock",
    "Topic",
    "Transport",
    "WallClock",
    "domain_id_from",
    "relative_pose",
    "split_params",
    "topic_name",
]
