"""The robot's topics and their CDR payloads, encoded and decoded with ``rosbags`` only.

Both transports move the same bytes: a ROS 2 DDS sample (CDR with its 4-byte encapsulation
header), which is what zenoh-bridge-ros2dds puts on a Zenoh key and what rosbag2 stores. Keeping
one codec here means the env, the emulated robot and the bag recorder agree by construction.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from harness._lazy import require
from harness.errors import BackendError

__all__ = ["Codec", "Odom", "Scan", "Topic", "topic_name"]


class Topic(enum.Enum):
    """The topics the harness uses, with their ROS 2 message types."""

    CMD_VEL = "cmd_vel"
    ODOM = "odom"
    SCAN = "scan"
    CLOCK = "clock"  # only with use_sim_time; never namespaced
    CONFIRM = "rover_harness/confirm"  # operator confirmation of a reset (std_msgs/String)
    AWAITING = "rover_harness/awaiting"  # the env waiting for that confirmation


def topic_name(topic: Topic, namespace: str) -> str:
    """The relative ROS name of ``topic`` under ``namespace`` (no leading slash).

    >>> topic_name(Topic.ODOM, "tb3_1"), topic_name(Topic.ODOM, ""), topic_name(Topic.CLOCK, "a")
    ('tb3_1/odom', 'odom', 'clock')
    """
    ns = namespace.strip("/")
    if topic is Topic.CLOCK or not ns:
        return topic.value
    return f"{ns}/{topic.value}"


@dataclass(frozen=True)
class Odom:
    """One odometry sample: pose in the odom frame, body velocities, and when it was stamped
    (robot clock) and received (the driver's clock), in seconds."""

    stamp: float
    x: float
    y: float
    yaw: float
    lin_vel: float
    ang_vel: float
    received: float


@dataclass(frozen=True)
class Scan:
    """One LaserScan: ranges counter-clockwise from ``angle_min``, ``angle_increment`` apart."""

    stamp: float
    angle_min: float
    angle_increment: float
    ranges: npt.NDArray[np.float64]
    received: float


def _stamp(seconds: float) -> tuple[int, int]:
    sec = math.floor(seconds)
    return int(sec), min(round((seconds - sec) * 1e9), 999_999_999)


def _seconds(stamp: Any) -> float:
    return float(stamp.sec + stamp.nanosec * 1e-9)


class Codec:
    """CDR encode/decode of the robot's messages (``rosbags`` typestore for ROS 2 Jazzy).

    Args:
        stamped: ``cmd_vel`` is ``geometry_msgs/msg/TwistStamped`` (Jazzy) or plain ``Twist``
            (Humble and older robots).
    """

    def __init__(self, *, stamped: bool = True) -> None:
        typesys = require("rosbags.typesys", "zenoh", "the robot message codec")
        self.store: Any = typesys.get_typestore(typesys.Stores.ROS2_JAZZY)
        self.stamped = stamped
        self.types: dict[Topic, str] = {
            Topic.CMD_VEL: (
                "geometry_msgs/msg/TwistStamped" if stamped else "geometry_msgs/msg/Twist"
            ),
            Topic.ODOM: "nav_msgs/msg/Odometry",
            Topic.SCAN: "sensor_msgs/msg/LaserScan",
            Topic.CLOCK: "rosgraph_msgs/msg/Clock",
            Topic.CONFIRM: "std_msgs/msg/String",
            Topic.AWAITING: "std_msgs/msg/String",
        }
        t = self.store.types
        self._time, self._header = t["builtin_interfaces/msg/Time"], t["std_msgs/msg/Header"]
        self._vec, self._twist = t["geometry_msgs/msg/Vector3"], t["geometry_msgs/msg/Twist"]
        self._string = t["std_msgs/msg/String"]

    def _ser(self, msg: Any, topic: Topic) -> bytes:
        return bytes(self.store.serialize_cdr(msg, self.types[topic]))

    def _de(self, data: bytes, topic: Topic) -> Any:
        try:
            return self.store.deserialize_cdr(data, self.types[topic])
        except Exception as err:
            raise BackendError(
                f"a {topic.value} payload of {len(data)} bytes is not a valid CDR "
                f"{self.types[topic]}: {err}"
            ) from err

    def header(self, stamp: float, frame: str) -> Any:
        sec, nsec = _stamp(stamp)
        return self._header(stamp=self._time(sec=sec, nanosec=nsec), frame_id=frame)

    def _twist_of(self, v: float, w: float) -> Any:
        return self._twist(
            linear=self._vec(x=float(v), y=0.0, z=0.0), angular=self._vec(x=0.0, y=0.0, z=float(w))
        )

    # -------------------------------------------------------------- cmd_vel
    def encode_cmd(self, v: float, w: float, stamp: float) -> bytes:
        """A velocity command (m/s, rad/s) as ``cmd_vel`` bytes."""
        twist = self._twist_of(v, w)
        if not self.stamped:
            return self._ser(twist, Topic.CMD_VEL)
        stamped = self.store.types["geometry_msgs/msg/TwistStamped"]
        return self._ser(
            stamped(header=self.header(stamp, "base_link"), twist=twist), Topic.CMD_VEL
        )

    def decode_cmd(self, data: bytes) -> tuple[float, float]:
        """(v, omega) of ``cmd_vel`` bytes."""
        msg = self._de(data, Topic.CMD_VEL)
        twist = msg.twist if self.stamped else msg
        return float(twist.linear.x), float(twist.angular.z)

    # ----------------------------------------------------------------- odom
    def encode_odom(
        self, x: float, y: float, yaw: float, v: float, w: float, stamp: float
    ) -> bytes:
        t = self.store.types
        quat = t["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0)
        )
        pose = t["geometry_msgs/msg/PoseWithCovariance"](
            pose=t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
                orientation=quat,
            ),
            covariance=np.zeros(36, dtype=np.float64),
        )
        twist = t["geometry_msgs/msg/TwistWithCovariance"](
            twist=self._twist_of(v, w), covariance=np.zeros(36, dtype=np.float64)
        )
        msg = t["nav_msgs/msg/Odometry"](
            header=self.header(stamp, "odom"),
            child_frame_id="base_footprint",
            pose=pose,
            twist=twist,
        )
        return self._ser(msg, Topic.ODOM)

    def decode_odom(self, data: bytes, received: float) -> Odom:
        msg = self._de(data, Topic.ODOM)
        q = msg.pose.pose.orientation
        yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
        p = msg.pose.pose.position
        return Odom(
            stamp=_seconds(msg.header.stamp),
            x=float(p.x),
            y=float(p.y),
            yaw=yaw,
            lin_vel=float(msg.twist.twist.linear.x),
            ang_vel=float(msg.twist.twist.angular.z),
            received=received,
        )

    # ----------------------------------------------------------------- scan
    def encode_scan(
        self,
        ranges: npt.ArrayLike,
        stamp: float,
        *,
        angle_min: float = 0.0,
        angle_increment: float | None = None,
        range_min: float = 0.12,
        range_max: float = 3.5,
        scan_time: float = 0.2,
    ) -> bytes:
        r = np.asarray(ranges, dtype=np.float32).ravel()
        inc = 2.0 * math.pi / r.size if angle_increment is None else angle_increment
        msg = self.store.types["sensor_msgs/msg/LaserScan"](
            header=self.header(stamp, "base_scan"),
            angle_min=float(angle_min),
            angle_max=float(angle_min + inc * (r.size - 1)),
            angle_increment=float(inc),
            time_increment=0.0,
            scan_time=float(scan_time),
            range_min=float(range_min),
            range_max=float(range_max),
            ranges=r,
            intensities=np.zeros(0, dtype=np.float32),
        )
        return self._ser(msg, Topic.SCAN)

    def decode_scan(self, data: bytes, received: float) -> Scan:
        msg = self._de(data, Topic.SCAN)
        return Scan(
            stamp=_seconds(msg.header.stamp),
            angle_min=float(msg.angle_min),
            angle_increment=float(msg.angle_increment),
            ranges=np.asarray(msg.ranges, dtype=np.float64),
            received=received,
        )

    # ---------------------------------------------------------- clock, text
    def encode_clock(self, seconds: float) -> bytes:
        sec, nsec = _stamp(seconds)
        msg = self.store.types["rosgraph_msgs/msg/Clock"](clock=self._time(sec=sec, nanosec=nsec))
        return self._ser(msg, Topic.CLOCK)

    def decode_clock(self, data: bytes) -> float:
        return _seconds(self._de(data, Topic.CLOCK).clock)

    def encode_text(self, topic: Topic, text: str) -> bytes:
        return self._ser(self._string(data=text), topic)

    def decode_text(self, topic: Topic, data: bytes) -> str:
        return str(self._de(data, topic).data)
