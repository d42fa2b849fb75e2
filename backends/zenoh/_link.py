"""eclipse-zenoh sessions moving CDR bytes on a robot's Zenoh key layout.

``key_layout: ros2dds`` (the default): zenoh-bridge-ros2dds on the robot. The key of a topic is
its ROS name without the leading slash (``tb3_1/cmd_vel``), the payload the DDS sample (CDR with
its 4-byte header) -- what the bridge produces and expects, so the harness talks to a robot's
bridge directly, with no ROS 2 on the driver.

``key_layout: rmw_zenoh``: a robot whose ROS 2 runs on ``rmw_zenoh_cpp`` (no bridge). The key
is ``<domain_id>/<name>/<dds type name>/<type hash>`` and every sample carries rmw_zenoh's
attachment (:func:`rmw_zenoh_key`, :meth:`ZenohLink.send`); the payload is the same CDR.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import threading
import time
from collections.abc import Iterable, Mapping
from typing import Any

from backends.robot import Codec, MessageSink, Topic, domain_id_from, topic_name
from harness._lazy import require
from harness.errors import BackendConfigError, RobotLinkError

__all__ = ["KEY_LAYOUTS", "ZenohLink", "rmw_zenoh_key", "zenoh_config"]

#: How ROS topics map to Zenoh keys: zenoh-bridge-ros2dds's, or rmw_zenoh_cpp's.
KEY_LAYOUTS = ("ros2dds", "rmw_zenoh")

_MODES = ("peer", "client", "router")


def _endpoints(name: str, value: object) -> list[str]:
    if value is None:
        return []
    items = [value] if isinstance(value, str) else value
    if not isinstance(items, list | tuple) or not all(
        isinstance(e, str) and "/" in e for e in items
    ):
        raise BackendConfigError(
            f"parameter {name!r} must be a Zenoh endpoint like 'tcp/192.168.1.5:7447' or a "
            f"list of them, found {value!r}"
        )
    return list(items)


def zenoh_config(params: Mapping[str, object]) -> str:
    """The session configuration (JSON) for ``mode``, ``connect``, ``listen``, ``multicast``.

    >>> json.loads(zenoh_config({"connect": "tcp/127.0.0.1:7447", "multicast": False}))["mode"]
    'peer'
    """
    mode = params.get("mode", "peer")
    if mode not in _MODES:
        raise BackendConfigError(f"parameter 'mode' must be one of {list(_MODES)}, found {mode!r}")
    multicast = params.get("multicast", True)
    if not isinstance(multicast, bool):
        raise BackendConfigError(
            f"parameter 'multicast' must be true or false, found {multicast!r}"
        )
    config: dict[str, Any] = {
        "mode": mode,
        "connect": {"endpoints": _endpoints("connect", params.get("connect"))},
        "listen": {"endpoints": _endpoints("listen", params.get("listen"))},
        "scouting": {"multicast": {"enabled": multicast}, "gossip": {"enabled": multicast}},
    }
    return json.dumps(config)


def rmw_zenoh_key(topic: Topic, namespace: str, domain_id: int, codec: Codec) -> str:
    """The key rmw_zenoh_cpp puts ``topic`` on: ``<domain_id>/<name>/<dds type>/<type hash>``.

    Source: ros2/rmw_zenoh, ``rmw_zenoh_cpp/src/detail/liveliness_utils.cpp``
    (``TopicInfo::TopicInfo``: ``topic_keyexpr_`` = domain id, ``/``, the topic name with one
    leading and trailing slash stripped, ``/``, type, ``/``, type hash), the type name as
    ``type_support_common.cpp`` spells it (``<pkg>::msg::dds_::<Name>_``) and the REP-2011 type
    hash (``RIHS01_<sha256 hex>``, computed here by ``rosbags`` for Jazzy's definitions).

    >>> rmw_zenoh_key(Topic.ODOM, "tb3_1", 0, Codec())[:54]
    '0/tb3_1/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_3cc'
    """
    ros_type = codec.types[topic]
    package, kind, name = ros_type.split("/")
    dds_type = f"{package}::{kind}::dds_::{name}_"
    return (
        f"{domain_id}/{topic_name(topic, namespace)}/{dds_type}/{codec.store.hash_rihs01(ros_type)}"
    )


def _layout(params: Mapping[str, object]) -> tuple[str, int | None]:
    layout = params.get("key_layout", "ros2dds")
    if layout not in KEY_LAYOUTS:
        raise BackendConfigError(
            f"parameter 'key_layout' must be one of {list(KEY_LAYOUTS)}, found {layout!r}"
        )
    domain = params.get("domain_id")
    if layout == "ros2dds":
        if domain is not None:
            raise BackendConfigError(
                "parameter 'domain_id' is part of rmw_zenoh keys only (key_layout: rmw_zenoh); "
                "zenoh-bridge-ros2dds keys carry no domain (the bridge's own ROS_DOMAIN_ID does)"
            )
        return str(layout), None
    if domain is None:  # as rmw_zenoh_cpp itself: $ROS_DOMAIN_ID, else 0
        text = os.environ.get("ROS_DOMAIN_ID", "").strip()
        domain = int(text) if text.isdigit() else 0
    return str(layout), domain_id_from(domain)


class ZenohLink:
    """A Zenoh session publishing ``publishes`` and subscribing what :meth:`open` asks for."""

    name = "zenoh"

    def __init__(
        self,
        namespace: str,
        publishes: Iterable[Topic],
        params: Mapping[str, object],
        *,
        stamped: bool = True,
    ) -> None:
        self.namespace = namespace
        self._publishes = tuple(publishes)
        self._config = zenoh_config(params)
        self.layout, self._domain = _layout(params)
        self._codec = Codec(stamped=stamped) if self._domain is not None else None
        self._seq: dict[Topic, int] = {}
        self._zenoh = require("zenoh", "zenoh", "the Zenoh robot transport")
        self._session: Any = None
        self._pubs: dict[Topic, Any] = {}
        self._subs: list[Any] = []
        self._token: Any = None
        self._lock = threading.Lock()
        self._closed = False

    def open(self, topics: Iterable[Topic], sink: MessageSink) -> None:
        zenoh = self._zenoh
        try:
            self._session = zenoh.open(zenoh.Config.from_json5(self._config))
            for t in self._publishes:
                self._pubs[t] = self._session.declare_publisher(
                    self.key(t),
                    congestion_control=zenoh.CongestionControl.BLOCK,
                    express=True,
                    reliability=zenoh.Reliability.RELIABLE,
                )
            if Topic.CMD_VEL in self._publishes:  # a driver: say so, for other drivers to see
                self._token = self._session.liveliness().declare_token(
                    f"{self._drivers_key()}/{self._session.zid()}"
                )
            for t in topics:
                self._subs.append(
                    self._session.declare_subscriber(
                        self.key(t),
                        lambda sample, t=t: sink(t, sample.payload.to_bytes()),
                    )
                )
        except Exception as err:
            self.close()
            raise RobotLinkError(f"zenoh: cannot open the session ({self._config}): {err}") from err

    def key(self, topic: Topic) -> str:
        """The Zenoh key of ``topic`` in this link's layout."""
        if self._codec is None or self._domain is None:
            return topic_name(topic, self.namespace)
        return rmw_zenoh_key(topic, self.namespace, self._domain, self._codec)

    def _attachment(self, topic: Topic) -> Any:
        """rmw_zenoh's attachment: sequence number (from 1, per publisher), source time (ns
        since the epoch) and a 16-byte publisher GID, serialized with zenoh-ext.

        Source: ros2/rmw_zenoh ``rmw_zenoh_cpp/src/detail/attachment_helpers.cpp``
        (``AttachmentData::serialize_to_zbytes``: ``zenoh::ext::Serializer`` of int64, int64,
        ``std::array<uint8_t, 16>``; 33 bytes). An rmw_zenoh subscriber drops a sample without
        one. rmw_zenoh derives its GID from the publisher's liveliness token, which this link
        does not declare; any 16 bytes are accepted, so it is a digest of the session and key.
        """
        ext = require("zenoh.ext", "zenoh", "the rmw_zenoh key layout")
        seq = self._seq.get(topic, 0) + 1
        self._seq[topic] = seq
        gid = hashlib.sha256(f"{self._session.zid()}/{self.key(topic)}".encode()).digest()[:16]
        return ext.z_serialize((ext.Int64(seq), ext.Int64(time.time_ns()), gid))

    def send(self, topic: Topic, data: bytes) -> None:
        pub = self._pubs.get(topic)
        if pub is None:
            raise RobotLinkError(f"zenoh: this link does not publish {topic.value!r}")
        with self._lock:
            if self._closed:
                return
            if self._codec is None:
                pub.put(data)
            else:
                pub.put(data, attachment=self._attachment(topic))

    def matched(self, topic: Topic) -> bool:
        pub = self._pubs.get(topic)
        return pub is not None and bool(pub.matching_status.matching)

    def _drivers_key(self) -> str:
        return f"rover_harness/driver/{self.namespace or '_'}"

    def other_drivers(self) -> int:
        """Other harness drivers of this robot (their liveliness tokens)."""
        ours = f"{self._drivers_key()}/{self._session.zid()}"
        replies = self._session.liveliness().get(f"{self._drivers_key()}/*", timeout=0.5)
        keys = {str(r.ok.key_expr) for r in replies if r.ok is not None}
        return len(keys - {ours})

    def flush(self, timeout_s: float) -> bool:
        del timeout_s  # express puts leave at once; Zenoh has no end-to-end acknowledgement
        return True

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        for s in [*self._subs, self._token]:
            if s is not None:
                with contextlib.suppress(Exception):
                    s.undeclare()
        if self._session is not None:
            self._session.close()
