"""rclpy on real DDS, moving CDR bytes (``raw=True`` subscriptions, serialized publishes).

One class serves both ends: the driver (subscribes ``odom``/``scan``, publishes ``cmd_vel``)
and the emulated robot of ``robot sim`` (the reverse). Its own rclpy context has no signal
handlers (rclpy's would shut the context down on Ctrl-C before zero velocity is sent) and its
own executor thread.
"""

from __future__ import annotations

import atexit
import itertools
import os
import threading
import warnings
import weakref
from collections.abc import Iterable
from typing import Any

from backends.robot import MessageSink, Topic, topic_name
from harness._lazy import require
from harness.errors import RobotLinkError

__all__ = ["Ros2Link"]

_NODE_IDS = itertools.count()


def _msg_types(stamped: bool) -> dict[Topic, Any]:
    geometry = require("geometry_msgs.msg", "ros2", "the ROS 2 robot transport")
    nav = require("nav_msgs.msg", "ros2", "the ROS 2 robot transport")
    sensor = require("sensor_msgs.msg", "ros2", "the ROS 2 robot transport")
    rosgraph = require("rosgraph_msgs.msg", "ros2", "the ROS 2 robot transport")
    std = require("std_msgs.msg", "ros2", "the ROS 2 robot transport")
    return {
        Topic.CMD_VEL: geometry.TwistStamped if stamped else geometry.Twist,
        Topic.ODOM: nav.Odometry,
        Topic.SCAN: sensor.LaserScan,
        Topic.CLOCK: rosgraph.Clock,
        Topic.CONFIRM: std.String,
        Topic.AWAITING: std.String,
    }


def _qos(topic: Topic) -> Any:
    qos = require("rclpy.qos", "ros2", "the ROS 2 robot transport")
    if topic is Topic.SCAN:
        return qos.qos_profile_sensor_data  # best effort, depth 5, as the LDS driver publishes
    if topic is Topic.CLOCK:
        return qos.QoSProfile(depth=1, reliability=qos.ReliabilityPolicy.BEST_EFFORT)
    return qos.QoSProfile(depth=10, reliability=qos.ReliabilityPolicy.RELIABLE)


class Ros2Link:
    """A ROS 2 node publishing ``publishes`` and subscribing what :meth:`open` asks for.

    Args:
        namespace: prefix of every topic but ``clock``.
        publishes: topics this end sends.
        domain_id: ROS domain (None: ``$ROS_DOMAIN_ID``, else 0).
        stamped: ``cmd_vel`` as ``TwistStamped`` (else ``Twist``).
    """

    name = "ros2"

    def __init__(
        self,
        namespace: str,
        publishes: Iterable[Topic],
        *,
        domain_id: int | None = None,
        stamped: bool = True,
    ) -> None:
        self.namespace = namespace
        self.domain_id = domain_id
        self._publishes = tuple(publishes)
        self._types = _msg_types(stamped)
        self._rclpy = require("rclpy", "ros2", "the ROS 2 robot transport")
        self._node: Any = None
        self._ctx: Any = None
        self._pubs: dict[Topic, Any] = {}
        self._lock = threading.Lock()
        self._halt = threading.Event()
        self._thread: threading.Thread | None = None

    def open(self, topics: Iterable[Topic], sink: MessageSink) -> None:
        try:
            with warnings.catch_warnings():
                # rclpy's parameter parsing imports lark, which imports the deprecated sre_* modules
                warnings.filterwarnings("ignore", "module 'sre_", DeprecationWarning)
                self._start_node(topics, sink)
        except Exception as err:
            self.close()
            raise RobotLinkError(f"ros2: cannot start the node: {err}") from err
        self._thread = threading.Thread(target=self._spin, name="ros2-link", daemon=True)
        self._thread.start()
        # rclpy aborts the interpreter if its context is still spinning at exit
        atexit.register(_close_weakly, weakref.ref(self))

    def _start_node(self, topics: Iterable[Topic], sink: MessageSink) -> None:
        rclpy = self._rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self._ctx = Context()
        rclpy.init(
            context=self._ctx,
            domain_id=self.domain_id,
            signal_handler_options=SignalHandlerOptions.NO,
        )
        self._node = rclpy.create_node(
            f"rover_harness_{os.getpid()}_{next(_NODE_IDS)}", context=self._ctx
        )
        for t in self._publishes:
            self._pubs[t] = self._node.create_publisher(
                self._types[t], topic_name(t, self.namespace), _qos(t)
            )
        for t in topics:
            self._node.create_subscription(
                self._types[t],
                topic_name(t, self.namespace),
                lambda data, t=t: sink(t, data),
                _qos(t),
                raw=True,
            )
        self._executor = SingleThreadedExecutor(context=self._ctx)
        self._executor.add_node(self._node)

    def _spin(self) -> None:
        while not self._halt.is_set() and self._ctx.ok():
            try:
                self._executor.spin_once(timeout_sec=0.05)
            except Exception:
                return

    def send(self, topic: Topic, data: bytes) -> None:
        pub = self._pubs.get(topic)
        if pub is None:
            raise RobotLinkError(f"ros2: this link does not publish {topic.value!r}")
        with self._lock:
            if self._halt.is_set():
                return
            pub.publish(data)

    def matched(self, topic: Topic) -> bool:
        pub = self._pubs.get(topic)
        return pub is not None and pub.get_subscription_count() > 0

    def other_drivers(self) -> int:
        """Other publishers of ``cmd_vel`` (a teleop node, a second harness worker)."""
        ours = 1 if Topic.CMD_VEL in self._pubs else 0
        return max(0, self._node.count_publishers(topic_name(Topic.CMD_VEL, self.namespace)) - ours)

    def flush(self, timeout_s: float) -> bool:
        from rclpy.duration import Duration

        ok = True
        with self._lock:
            for pub in self._pubs.values():
                try:
                    ok = bool(pub.wait_for_all_acked(Duration(seconds=timeout_s))) and ok
                except Exception:
                    ok = False
        return ok

    def close(self) -> None:
        with self._lock:
            if self._halt.is_set():
                return
            self._halt.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        executor = getattr(self, "_executor", None)
        if executor is not None:
            executor.remove_node(self._node)
            executor.shutdown(timeout_sec=1.0)
        if self._node is not None:
            self._node.destroy_node()
        if self._ctx is not None:
            self._ctx.try_shutdown()


def _close_weakly(ref: weakref.ref[Ros2Link]) -> None:
    link = ref()
    if link is not None:
        link.close()
