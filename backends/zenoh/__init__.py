"""Zenoh backend: a TurtleBot3 behind zenoh-bridge-ros2dds, reached with eclipse-zenoh.

``zenoh/turtlebot3-nav`` -> :func:`make_env`. Parameters: those of
``backends.robot.RobotConfig`` plus ``mode``, ``connect``, ``listen``, ``multicast``,
``key_layout`` (``ros2dds`` or ``rmw_zenoh``) and ``domain_id`` (rmw_zenoh only). See
``docs/backends-ros2.md``.
"""

from __future__ import annotations

from collections.abc import Mapping

from harness._lazy import require

require("zenoh", "zenoh", "the Zenoh TurtleBot3 backend")

from backends.robot import RobotNavEnv, Topic, split_params  # noqa: E402
from backends.zenoh._link import ZenohLink, zenoh_config  # noqa: E402

__all__ = ["TRANSPORT_PARAMS", "ZenohLink", "make_env", "make_link", "zenoh_config"]

#: Parameters of this transport (beside ``RobotConfig``'s).
TRANSPORT_PARAMS = ("mode", "connect", "listen", "multicast", "key_layout", "domain_id")


def make_link(
    namespace: str, publishes: tuple[Topic, ...], params: Mapping[str, object], *, stamped: bool
) -> ZenohLink:
    """A Zenoh link for either end (the env, ``robot sim``, ``robot confirm``); ``stamped``
    names ``cmd_vel``'s type, part of its key in the rmw_zenoh layout."""
    return ZenohLink(namespace, publishes, params, stamped=stamped)


def make_env(params: Mapping[str, object] | None = None) -> RobotNavEnv:
    """The factory ``harness.registry`` resolves ``"zenoh/turtlebot3-nav"`` to."""
    config, rest = split_params(params, TRANSPORT_PARAMS, "zenoh/turtlebot3-nav")
    link = make_link(
        config.namespace, (Topic.CMD_VEL, Topic.AWAITING), rest, stamped=config.stamped
    )
    return RobotNavEnv(link, config)
