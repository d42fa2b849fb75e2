"""Kinematics and the observation function (no simulator involved)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backends.turtlebot3._robot import (
    BURGER,
    FRONT_ANGLES,
    FRONT_BINS,
    OBS_SIZE,
    Pose,
    execute_command,
    front_ranges_from_scan,
    goal_polar,
    integrate_pose,
    observation_from,
    wrap_angle,
)


def test_front_rays_cover_the_front_half_right_to_left() -> None:
    assert FRONT_BINS.shape == (24,)
    assert np.all(np.diff(FRONT_ANGLES) > 0)
    assert FRONT_ANGLES[0] == pytest.approx(-math.pi / 2)
    assert FRONT_ANGLES[-1] == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(FRONT_ANGLES, -FRONT_ANGLES[::-1])  # symmetric about ahead
    assert OBS_SIZE == 26


def test_commands_within_wheel_limits_execute_unchanged() -> None:
    assert execute_command(0.15, 0.0) == (0.15, 0.0)
    v, w = execute_command(0.15, -0.75)
    assert (v, w) == pytest.approx((0.15, -0.75))


def test_saturated_outer_wheel_is_clipped_to_the_rim_speed_limit() -> None:
    v, w = execute_command(0.15, -1.5)
    right, left = v + w * 0.08, v - w * 0.08
    assert left == pytest.approx(BURGER.max_lin_vel)
    assert right == pytest.approx(0.03)
    assert (v, w) == pytest.approx((0.125, -1.1875))
    v, w = execute_command(0.0, 10.0)  # pure rotation: both wheels at the limit
    assert w == pytest.approx(2 * 0.22 / 0.16)
    assert v == pytest.approx(0.0)


def test_integration_follows_the_exact_arc() -> None:
    pose = Pose(0.0, 0.0, 0.0)
    steps = 100
    w = 2 * math.pi / (steps * 0.1)  # one full circle of radius v/w in 100 steps
    for _ in range(steps):
        pose = integrate_pose(pose, 0.1, w, 0.1)
    assert pose.x == pytest.approx(0.0, abs=1e-6)
    assert pose.y == pytest.approx(0.0, abs=1e-6)
    quarter = integrate_pose(Pose(0.0, 0.0, 0.0), 0.2, math.pi / 2, 1.0)
    r = 0.2 / (math.pi / 2)
    assert quarter == pytest.approx((r, r, math.pi / 2))


def test_goal_heading_is_wrapped() -> None:
    dist, heading = goal_polar(Pose(0.0, 0.0, 3.0), (-1.0, -0.1))
    assert dist == pytest.approx(math.hypot(1.0, 0.1))
    assert -math.pi <= heading <= math.pi
    assert heading == pytest.approx(wrap_angle(math.atan2(-0.1, -1.0) - 3.0))


def test_no_return_samples_read_as_max_range() -> None:
    scan = np.linspace(0.5, 3.0, 360)
    bins = FRONT_BINS
    scan[bins[0]] = 0.0
    scan[bins[1]] = np.nan
    scan[bins[2]] = np.inf
    scan[bins[3]] = 0.05  # below range_min
    front = front_ranges_from_scan(scan)
    np.testing.assert_array_equal(front[:4], [3.5] * 4)
    np.testing.assert_array_equal(front[4:], scan[bins[4:]])


def test_other_scan_resolutions_pick_the_nearest_sample() -> None:
    n = 460  # LDS-02
    inc = 2 * math.pi / n
    angles = np.arange(n) * inc
    scan = 1.0 + 0.1 * np.cos(angles)  # range encodes direction
    front = front_ranges_from_scan(scan, angle_increment=inc)
    np.testing.assert_allclose(front, 1.0 + 0.1 * np.cos(FRONT_ANGLES), atol=0.1 * inc)
    # A scan that starts at -pi (angle_min) gives the same directions.
    shifted = np.roll(scan, n // 2)
    again = front_ranges_from_scan(shifted, angle_min=-math.pi, angle_increment=inc)
    np.testing.assert_allclose(again, front)


def test_observation_from_a_scan_and_pose() -> None:
    scan = np.full(360, 2.0)
    obs = observation_from(scan, (1.0, 1.0, math.pi / 2), (1.0, 3.0))
    assert obs.dtype == np.float32
    assert obs.shape == (26,)
    np.testing.assert_array_equal(obs[:24], np.float32(2.0))
    assert obs[24] == pytest.approx(2.0)
    assert obs[25] == pytest.approx(0.0, abs=1e-7)


def test_bad_scans_are_refused() -> None:
    with pytest.raises(ValueError, match="at least one range"):
        front_ranges_from_scan([])
    with pytest.raises(ValueError, match="angle_increment"):
        front_ranges_from_scan([1.0, 2.0], angle_increment=0.0)
