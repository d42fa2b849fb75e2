"""``rover-harness robot sim|confirm``: an emulated TurtleBot3, and the operator's reset button.

``robot sim`` runs the PyBullet TurtleBot3 behind the real ROS 2 or Zenoh interfaces (so a
real-robot campaign can be rehearsed on a laptop); ``robot confirm`` tells a rollout waiting
for an operator reset (``reset: operator``) that the robot is in place. Both reach the backends
by module name only (``harness`` never imports ``backends``).
"""

from __future__ import annotations

import argparse
import importlib
import math
import threading
import time
from typing import Any

from harness.cli._output import add_json_option, print_json
from harness.errors import BackendConfigError, RobotLinkError


def _link_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--transport", choices=("ros2", "zenoh"), default="ros2", help="middleware (default ros2)"
    )
    p.add_argument(
        "--ns", default="", metavar="NS", help="robot namespace, tb3_1 -> tb3_1/odom (default none)"
    )
    p.add_argument(
        "--domain-id",
        type=int,
        help="ROS 2, and Zenoh with rmw_zenoh keys: domain (default $ROS_DOMAIN_ID, else 0)",
    )
    p.add_argument(
        "--mode",
        choices=("peer", "client", "router"),
        default="peer",
        help="Zenoh: session mode (default peer)",
    )
    p.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh: connect to, e.g. tcp/10.0.0.5:7447 (repeatable; default none)",
    )
    p.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh: listen on, e.g. tcp/0.0.0.0:7447 (repeatable; default none)",
    )
    p.add_argument(
        "--no-multicast",
        action="store_true",
        help="Zenoh: no multicast scouting (default: scouting on)",
    )
    p.add_argument(
        "--key-layout",
        choices=("ros2dds", "rmw_zenoh"),
        default="ros2dds",
        help="Zenoh: zenoh-bridge-ros2dds keys, or rmw_zenoh_cpp's (with --domain-id; default "
        "ros2dds)",
    )


def _link_params(args: argparse.Namespace) -> dict[str, object]:
    if args.transport == "ros2":
        return {"domain_id": args.domain_id}
    params: dict[str, object] = {
        "mode": args.mode,
        "connect": list(args.connect),
        "listen": list(args.listen),
        "multicast": not args.no_multicast,
        "key_layout": args.key_layout,
    }
    if args.key_layout == "rmw_zenoh" and args.domain_id is not None:
        params["domain_id"] = args.domain_id
    return params


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "robot",
        help="emulated TurtleBot3 (sim) and operator reset confirmation (confirm)",
        description="Tools for real-robot campaigns (ros2/turtlebot3-nav, zenoh/turtlebot3-nav).",
    )
    sub = p.add_subparsers(dest="robot_command", metavar="ACTION", required=True)
    sim = sub.add_parser(
        "sim",
        help="the PyBullet TurtleBot3 behind real ROS 2 / Zenoh topics, on the wall clock",
        description=(
            "Publish odom and scan of a simulated TurtleBot3 Burger and obey cmd_vel, over real "
            "DDS or Zenoh, until Ctrl-C. Rehearse a real-robot campaign against it."
        ),
    )
    _link_options(sim)
    sim.add_argument(
        "--layout", default="stage2", help="arena: empty, stage2, moving, dense (default stage2)"
    )
    sim.add_argument(
        "--start",
        type=float,
        nargs=2,
        default=(0.0, 0.0),
        metavar=("X", "Y"),
        help="start (default 0 0)",
    )
    sim.add_argument("--start-yaw", type=float, default=0.0, metavar="RAD", help="(default 0)")
    sim.add_argument(
        "--twist",
        action="store_true",
        help="cmd_vel is plain Twist, as on Humble (default TwistStamped)",
    )
    sim.add_argument(
        "--scan-samples", type=int, default=360, help="360 (LDS-01, default) or ~460 (LDS-02)"
    )
    sim.add_argument("--scan-hz", type=float, default=5.0, help="scan rate (default 5)")
    sim.add_argument("--odom-hz", type=float, default=20.0, help="odometry rate (default 20)")
    sim.add_argument(
        "--no-return",
        choices=("inf", "nan", "zero"),
        default="inf",
        help="value of a miss (default inf)",
    )
    sim.add_argument(
        "--dropout", type=float, default=0.0, help="fraction of samples with no return (default 0)"
    )
    sim.add_argument(
        "--cmd-log",
        metavar="FILE",
        help="append each cmd_vel received as a JSON line (default none)",
    )
    sim.add_argument(
        "--mute-after",
        type=float,
        metavar="S",
        help="stop publishing S s after motion starts (default never)",
    )
    sim.add_argument("--mute-for", type=float, metavar="S", help="... for S s (default: for good)")
    sim.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="exit after S s (default: run until Ctrl-C)",
    )
    sim.set_defaults(handler=_sim)
    confirm = sub.add_parser(
        "confirm",
        help="confirm an operator reset: the robot is placed and the arena clear",
        description=(
            "Wait for a rollout announcing that it awaits the operator (reset: operator) on "
            "this robot, and confirm it. Exit status 0 confirmed, 2 nothing waiting."
        ),
    )
    _link_options(confirm)
    confirm.add_argument(
        "--timeout", type=float, default=10.0, metavar="S", help="wait this long (default 10)"
    )
    add_json_option(confirm, "the reset confirmed")
    confirm.set_defaults(handler=_confirm)


def _sim(args: argparse.Namespace) -> int:
    sim = importlib.import_module("backends.robot.sim")
    same = "transport layout start_yaw scan_samples scan_hz odom_hz no_return dropout cmd_log"
    same += " mute_after mute_for duration"  # the options named as SimOptions' fields
    opts = sim.SimOptions(
        **{name: getattr(args, name) for name in same.split()},
        namespace=args.ns,
        start=tuple(args.start),
        stamped=not args.twist,
        link=_link_params(args),
    )
    return int(sim.run_sim(opts))


def _confirm(args: argparse.Namespace) -> int:
    robot = importlib.import_module("backends.robot")
    sim = importlib.import_module("backends.robot.sim")
    topic = robot.Topic
    codec = robot.Codec()
    waiting: list[str] = []
    announced = threading.Event()

    def sink(t: Any, data: bytes) -> None:
        if t is topic.AWAITING:
            waiting.append(codec.decode_text(t, data))
            announced.set()

    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise BackendConfigError(
            f"--timeout: expected a positive number of seconds, found {args.timeout}"
        )
    link = sim.make_link(args.transport, args.ns, (topic.CONFIRM,), _link_params(args), True)
    try:
        link.open((topic.AWAITING,), sink)
        if not announced.wait(args.timeout):
            raise RobotLinkError(
                f"no rollout is waiting for an operator on {args.transport} robot "
                f"{args.ns or '(no namespace)'} (waited {args.timeout} s)"
            )
        nonce = waiting[-1]
        for _ in range(5):
            link.send(topic.CONFIRM, codec.encode_text(topic.CONFIRM, nonce))
            time.sleep(0.1)
        link.flush(1.0)
    finally:
        link.close()
    if args.json:
        return print_json(
            "robot confirm", {"transport": args.transport, "namespace": args.ns, "nonce": nonce}, 0
        )
    print(f"confirmed the reset of robot {args.ns or '(no namespace)'} ({nonce})")
    return 0
