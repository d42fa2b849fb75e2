"""eclipse-zenoh sessions moving CDR bytes on the zenoh-bridge-ros2dds key layout.

The key of a topic is its ROS name without the leading slash (``tb3_1/cmd_vel``), the payload
the DDS sample (CDR with its 4-byte header) -- what the bridge on the robot produces and
expects, so the harness talks to a robot's bridge directly, with no ROS 2 on the driver.
"""

from __future__ import annotations

import contextlib
import json
import threading
from collections.abc import Iterable, Mapping
from typing import Any

from backends.robot import MessageSink, Topic, topic_name
from harness._lazy import require
from harness.errors import BackendConfigError, RobotLinkError

__all__ = ["ZENOH_PARAMS", "ZenohLink", "zenoh_config"]

#: This transport's parameters (beside ``RobotConfig``'s).
ZENOH_PARAMS = ("mode", "connect", "listen", "multicast")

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


class ZenohLink:
    """A Zenoh session publishing ``publishes`` and subscribing what :meth:`open` asks for."""

    name = "zenoh"

    def __init__(
        self, namespace: str, publishes: Iterable[Topic], params: Mapping[str, object]
    ) -> None:
        self.namespace = namespace
        self._publishes = tuple(publishes)
        self._config = zenoh_config(params)
        self._zenoh = require("zenoh", "zenoh", "the Zenoh robot transport")
        self._session: Any = None
        self._pubs: dict[Topic, Any] = {}
        self._subs: list[Any] = []
        self._token: Any = None
        self._lock = threading.Lock()
        self._closed = False

    def open(self, topics: Iterable[Topic], sink: MessageSink) -> None:
        z = self._zenoh
        try:
            self._session = z.open(z.Config.from_json5(self._config))
            for t in self._publishes:
                self._pubs[t] = self._session.declare_publisher(
                    topic_name(t, self.namespace),
                    congestion_control=z.CongestionControl.BLOCK,
                    express=True,
                    reliability=z.Reliability.RELIABLE,
                )
            if Topic.CMD_VEL in self._publishes:  # a driver: say so, for other drivers to see
                self._token = self._session.liveliness().declare_token(
                    f"{self._drivers_key()}/{self._session.zid()}"
                )
            for t in topics:
                self._subs.append(
                    self._session.declare_subscriber(
                        topic_name(t, self.namespace),
                        lambda sample, t=t: sink(t, sample.payload.to_bytes()),
                    )
                )
        except Exception as err:
            self.close()
            raise RobotLinkError(f"zenoh: cannot open the session ({self._config}): {err}") from err

    def send(self, topic: Topic, data: bytes) -> None:
        pub = self._pubs.get(topic)
        if pub is None:
            raise RobotLinkError(f"zenoh: this link does not publish {topic.value!r}")
        with self._lock:
            if not self._closed:
                pub.put(data)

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
