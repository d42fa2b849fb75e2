"""Parameters, frames, goals and the codec of the real-robot env: no middleware needed."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("rosbags")

from backends.robot import Codec, Odom, RobotConfig, Scan, Topic, relative_pose, split_params
from backends.robot._env import nearest_return
from harness.errors import BackendConfigError, BackendError


def test_unknown_parameters_name_every_accepted_one() -> None:
    with pytest.raises(BackendConfigError, match=r"unknown parameter\(s\) \['layuot'\].*domain_id"):
        split_params({"layuot": "x"}, ("domain_id",), "ros2/turtlebot3-nav")


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"reset": "teleport"}, "'reset' must be one of"),
        ({"model": "waffle"}, "'model' must be one of"),
        ({"stale_s": 0}, "'stale_s' must be in"),
        ({"dt": float("nan")}, "'dt' must be in"),
        ({"arena": 1.0, "goal_margin": 0.5}, "leaves no goal"),
        ({"max_steps": True}, r"'max_steps' must be an integer in \[1, 1000000\]"),
        ({"namespace": "tb3 1"}, "without spaces"),
        ({"stamped": "yes"}, "true or false"),
        ({"lin_vel": 0.25}, "'lin_vel' must be in"),  # above the Burger's 0.22 m/s
        ({"bag": "no"}, "'bag' must be true or false"),
        ({"bag": False, "bag_dir": "bags"}, "needs bag: true"),
    ],
)
def test_bad_parameters_are_rejected_with_the_key(params: dict[str, object], message: str) -> None:
    with pytest.raises(BackendConfigError, match=message):
        RobotConfig(**params)  # type: ignore[arg-type]


def test_defaults_are_the_pybullet_tasks_and_a_safe_real_robot() -> None:
    cfg = RobotConfig(namespace="/tb3_1/")
    assert (cfg.dt, cfg.max_steps, cfg.lin_vel, cfg.goal_radius) == (0.1, 800, 0.15, 0.2)
    assert (cfg.stale_s, cfg.reset.value, cfg.half) == (0.5, "operator", 1.25)
    assert (cfg.bag, cfg.bag_dir) == (True, None)  # every rollout's rosbag2 is archived
    assert cfg.namespace == "tb3_1"
    assert RobotConfig(model="waffle_pi", lin_vel=0.25).spec.max_ang_vel == 1.82


def test_poses_are_taken_in_the_frame_of_the_start_pose() -> None:
    start = Odom(0.0, 2.0, -1.0, math.pi, 0.0, 0.0, 0.0)
    ahead = Odom(0.0, 1.0, -1.0, math.pi, 0.0, 0.0, 0.0)  # 1 m along the start heading
    p = relative_pose(start, ahead)
    assert p.x == pytest.approx(1.0)
    assert p.y == pytest.approx(0.0, abs=1e-12)
    assert p.yaw == pytest.approx(0.0)


def test_nearest_return_ignores_nan_zero_and_out_of_range() -> None:
    scan = Scan(0.0, 0.0, 0.1, np.array([np.nan, 0.0, 0.05, 9.0, np.inf, 0.8, 1.2]), 0.0)
    assert nearest_return(scan, 0.12, 3.5) == 0.8
    empty = Scan(0.0, 0.0, 0.1, np.array([np.nan, 0.0]), 0.0)
    assert nearest_return(empty, 0.12, 3.5) == 3.5


def test_cdr_sizes_match_the_ros2_wire_format() -> None:
    c = Codec()
    assert len(c.encode_cmd(0.1, 0.5, 1.5)) == 76  # TwistStamped: 68 B + the frame "base_link"
    assert len(Codec(stamped=False).encode_cmd(0.1, 0.5, 1.5)) == 52  # Twist
    assert c.encode_cmd(0.1, 0.5, 1.5)[:4] == b"\x00\x01\x00\x00"  # CDR little-endian header
    assert len(c.encode_scan(np.full(360, 1.0), 0.0)) > 360 * 4


def test_codec_round_trips_what_the_robot_and_the_driver_exchange() -> None:
    c = Codec()
    assert c.decode_cmd(c.encode_cmd(0.15, -0.75, 12.25)) == (0.15, -0.75)
    odom = c.decode_odom(c.encode_odom(1.0, -2.0, 3.0, 0.1, 0.2, 1234.5), received=7.0)
    assert (odom.x, odom.y, odom.lin_vel, odom.ang_vel) == (1.0, -2.0, 0.1, 0.2)
    assert odom.yaw == pytest.approx(3.0)
    assert odom.stamp == pytest.approx(1234.5)
    ranges = np.linspace(0.5, 3.0, 460)
    scan = c.decode_scan(c.encode_scan(ranges, 5.0), received=1.0)
    assert scan.ranges.size == 460
    assert scan.angle_increment == pytest.approx(2 * math.pi / 460)
    np.testing.assert_allclose(scan.ranges, ranges, rtol=1e-6)
    assert c.decode_text(Topic.CONFIRM, c.encode_text(Topic.CONFIRM, "ab12")) == "ab12"


def test_a_payload_that_is_not_cdr_is_a_backend_error_naming_the_topic() -> None:
    with pytest.raises(BackendError, match="odom payload of 3 bytes"):
        Codec().decode_odom(b"\x00\x01\x00", received=0.0)
