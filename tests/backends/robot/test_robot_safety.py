"""Each safety rule of the real-robot env, against a robot on real DDS (own domain id,
localhost discovery) in this process: what the robot receives is what is asserted."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("gymnasium")

from harness.errors import BackendConfigError, BackendError, PolicyError, RobotLinkError
from tests.backends.robot import rig

pytestmark = [pytest.mark.ros2]

ZERO = (0.0, 0.0)
STRAIGHT = 2  # action index of omega = 0


@pytest.fixture(scope="module")
def wiring() -> Iterator[rig.Wiring]:
    with rig.isolated_dds():
        yield rig.Wiring("ros2")


@pytest.fixture
def robot(wiring: rig.Wiring) -> Iterator[rig.ScriptedRobot]:
    bot = rig.ScriptedRobot(wiring)
    yield bot
    bot.close()


@pytest.fixture
def env(wiring: rig.Wiring, robot: rig.ScriptedRobot) -> Iterator[object]:
    e = rig.make_env(wiring, max_steps=50)
    yield e
    e.close()


def test_zero_velocity_when_the_episode_ends(wiring, robot) -> None:
    env = rig.make_env(wiring, max_steps=3)
    try:
        env.reset(seed=0)
        for _ in range(3):
            *_, _term, trunc, info = env.step(STRAIGHT)
        assert trunc
        assert info["outcome"] == "timeout"
        assert info["trace_meta"]["transport"] == "ros2"
        robot.wait_command(ZERO, since=0.0)
        time.sleep(0.1)
        assert robot.last_command() == ZERO
        assert [c[1] for c in robot.commands[-4:-1]] == [0.15] * 3
    finally:
        env.close()


def test_a_rollout_attaches_its_bag_and_keeps_no_temporary_copy(
    wiring, robot, tmp_path, monkeypatch
) -> None:
    import gc
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    for bag in (True, False):
        env = rig.make_env(wiring, max_steps=3, bag=bag)
        try:
            env.reset(seed=0)
            assert gc.get_freeze_count() > 0  # the reset collected and froze the heap
            assert len(list(tmp_path.iterdir())) == int(bag)  # recording, in a temporary folder
            for _ in range(3):
                *_, info = env.step(STRAIGHT)
        finally:
            env.close()
        files = info["trace_meta"].get("rosbag2")
        assert list(tmp_path.iterdir()) == []
        if not bag:
            assert files is None
            continue
        assert sorted(files) == ["episode-0001-seed-0.mcap", "metadata.yaml"]
        assert b"/tb3/odom" in files["metadata.yaml"]
        assert files["episode-0001-seed-0.mcap"].startswith(b"\x89MCAP0\r\n")


def test_zero_velocity_on_close_mid_episode(env, robot) -> None:
    env.reset(seed=0)
    env.step(STRAIGHT)
    t = time.monotonic()
    env.close()
    robot.wait_command(ZERO, since=t)
    assert robot.last_command() == ZERO


def test_zero_velocity_when_the_policy_answers_badly(env, robot) -> None:
    env.reset(seed=0)
    env.step(STRAIGHT)
    t = time.monotonic()
    with pytest.raises(PolicyError, match="action must be an integer"):
        env.step(7)
    robot.wait_command(ZERO, since=t)


def test_zero_velocity_when_the_policy_is_slower_than_the_period(env, robot) -> None:
    env.reset(seed=0)
    env.step(STRAIGHT)
    # the policy "thinks" until the watchdog's deadline (one period after the observation)
    # has passed and the robot has its stop: the command after the step's is the watchdog's
    rig.wait_for(lambda: env.watchdog.late == 1, 30, "the watchdog's deadline")
    rig.wait_for(lambda: robot.last_command() == ZERO, 30, "the watchdog's stop")
    assert env.watchdog.link_lost is None  # the deadline, not stale sensors
    env.step(STRAIGHT)  # the rollout goes on with the late answer
    assert robot.last_command() == (0.15, 0.0)


def test_watchdog_stops_the_robot_and_ends_the_rollout_as_a_link_error(env, robot) -> None:
    env.reset(seed=0)
    env.step(STRAIGHT)
    robot.publishing = False
    t = time.monotonic()
    with pytest.raises(RobotLinkError, match="link is lost") as caught:  # noqa: PT012
        for _ in range(600):  # a failure bound only: stale_s is 5 periods
            env.step(STRAIGHT)
    robot.wait_command(ZERO, since=t, timeout=30.0)
    assert robot.last_command() == ZERO
    assert "stale_s = 0.5" in str(caught.value)
    with pytest.raises(BackendError, match="before reset"):
        env.step(STRAIGHT)


def test_commands_are_clipped_to_the_robot_limits(wiring, robot) -> None:
    env = rig.make_env(wiring, model="waffle_pi")
    try:
        env.reset(seed=0)
        assert env.unwrapped.command(1.0, -9.0) == (0.26, -1.82)
        assert robot.wait_command((0.26, -1.82), since=0.0)
        assert env.unwrapped.command(float("nan"), 1.0) == ZERO
    finally:
        env.close()
    with pytest.raises(BackendConfigError, match="lin_vel"):
        rig.make_env(wiring, model="burger", lin_vel=0.3)


def test_leaving_the_geofence_ends_the_episode_and_stops(env, robot) -> None:
    env.reset(seed=0)
    env.step(STRAIGHT)
    with robot.lock:
        robot.pose = [1.3, 0.0, 0.0]  # beyond the 2.5 m arena's half side
    time.sleep(0.1)
    t = time.monotonic()
    _, _, term, trunc, info = env.step(STRAIGHT)
    assert info["outcome"] == "geofence"
    assert term
    assert not trunc
    assert info["signals"]["x"] > 1.25
    robot.wait_command(ZERO, since=t)


def test_a_rollout_never_starts_on_a_moving_robot(wiring, robot) -> None:
    env = rig.make_env(wiring, still_timeout_s=0.5)
    try:
        robot.still = False  # drives on whatever it is told
        sensors = env.unwrapped.sensors
        rig.wait_for(lambda: sensors.odom is not None and sensors.odom.lin_vel > 0.05, 10, "motion")
        with pytest.raises(BackendError, match="never starts on a moving robot"):
            env.reset(seed=0)
        assert all(c[1:] == ZERO for c in robot.commands)
        robot.still = True
        _obs, info = env.reset(seed=0)
        assert info["signals"]["t"] == 0.0
    finally:
        env.close()


def test_one_env_per_robot_in_a_process(env, wiring) -> None:
    with pytest.raises(BackendConfigError, match="one rollout at a time per robot"):
        rig.make_env(wiring)


def test_nan_and_zero_ranges_are_no_return_and_a_460_sample_scan_works(wiring) -> None:
    bot = rig.ScriptedRobot(wiring, scan_samples=460)
    env = rig.make_env(wiring)
    try:
        ranges = np.full(460, 1.5)
        ranges[::3] = np.nan
        ranges[1::3] = 0.0
        ranges[0] = 0.05  # below range_min: no return either
        bot.ranges = ranges
        time.sleep(0.3)
        obs, info = env.reset(seed=0)
        front = obs[:24]
        assert set(np.round(front, 3).tolist()) <= {1.5, 3.5}
        assert 3.5 in front.tolist()  # a NaN / 0.0 bin reads as max range, never as a hit
        assert info["signals"]["obstacle_dist"] == pytest.approx(1.5)
        _, _, term, _, info = env.step(STRAIGHT)
        assert not term  # no phantom collision
        assert info["signals"]["collided"] == 0.0
    finally:
        env.close()
        bot.close()


def test_out_of_order_odometry_is_dropped_and_counted(env, robot) -> None:
    env.reset(seed=0)
    env.step(STRAIGHT)
    before = env.unwrapped.sensors.out_of_order
    robot.publish_odom(9.0, 9.0, 0.0, 0.0, 0.0, stamp=time.time() - 5.0)  # old, arrives late
    time.sleep(0.1)
    _, _, _, _, info = env.step(STRAIGHT)
    assert env.unwrapped.sensors.out_of_order == before + 1
    assert abs(info["signals"]["x"]) < 1.0  # the pose did not jump back to the stale sample


def test_a_scan_whose_geometry_is_not_the_lidars_stops_the_robot_and_ends_the_rollout(
    env, robot
) -> None:
    # A NaN angle_min would fold all 24 front rays onto one sample: the policy would drive on
    # rays that point nowhere. It is the link's fault (BackendError: an incomplete rollout).
    from harness.errors import BackendError

    env.reset(seed=0)
    env.step(STRAIGHT)
    robot.angle_min = float("nan")
    time.sleep(0.3)
    since = time.monotonic()
    with pytest.raises(BackendError, match="unusable LaserScan: angle_min must be an angle"):
        env.step(STRAIGHT)
    robot.wait_command((0.0, 0.0), since)


def test_reset_return_drives_back_to_the_first_start_pose(wiring, robot) -> None:
    env = rig.make_env(wiring, reset="return", return_tolerance=0.03)
    try:
        env.reset(seed=0)
        for _ in range(8):
            env.step(0)  # curve left
        with robot.lock:
            away = list(robot.pose)
        assert np.hypot(away[0], away[1]) > 0.05
        env.reset(seed=1)
        with robot.lock:
            x, y, _ = robot.pose
        assert np.hypot(x, y) <= 0.03 + 0.02
        assert robot.last_command() == ZERO
    finally:
        env.close()


def test_reset_operator_waits_for_robot_confirm(wiring, robot) -> None:
    env = rig.make_env(wiring, reset="operator", confirm_timeout_s=30.0)
    try:
        cmd = [sys.executable, "-m", "harness", "robot", "confirm", "--transport", "ros2"]
        cmd += ["--ns", "tb3", "--timeout", "20"]
        confirm = subprocess.Popen(cmd, cwd=rig.REPO, stdout=subprocess.PIPE, text=True)
        _obs, info = env.reset(seed=0)
        out, _ = confirm.communicate(timeout=30)
        assert confirm.returncode == 0
        assert "confirmed the reset of robot tb3" in out
        assert info["outcome"] == "running"
    finally:
        env.close()


def test_robot_confirm_json_names_the_nonce_the_waiting_rollout_received(
    wiring, robot, capsys
) -> None:
    from harness.cli import main
    from tests.harness.cli.json_doc import read_document

    env = rig.make_env(wiring, reset="operator", confirm_timeout_s=30.0)
    argv = ["robot", "confirm", "--transport", "ros2", "--ns", "tb3", "--timeout", "20", "--json"]
    argv += ["--domain-id", str(wiring.driver_params()["domain_id"])]
    status: list[int] = []
    confirm = threading.Thread(target=lambda: status.append(main(argv)))
    try:
        confirm.start()
        _obs, info = env.reset(seed=0)
        confirm.join(30)
        assert info["outcome"] == "running"
        received = list(env.unwrapped.sensors.confirmations)
    finally:
        env.close()
    doc = read_document(capsys.readouterr().out, "robot confirm", status[0])
    assert status == [0]
    assert (doc["transport"], doc["namespace"]) == ("ros2", "tb3")
    assert doc["nonce"] in received


def test_robot_confirm_json_with_nothing_waiting_prints_nothing_on_stdout(wiring, capsys) -> None:
    from harness.cli import main

    argv = ["robot", "confirm", "--transport", "ros2", "--ns", "nobody", "--timeout", "0.3"]
    assert main([*argv, "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "no rollout is waiting for an operator" in captured.err


@pytest.mark.parametrize("ending", ["sigterm", "exit"])
def test_a_driver_process_ending_sends_zero_before_it_exits(wiring, robot, ending: str) -> None:
    script = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(rig.REPO)!r})
        from tests.backends.robot import rig
        env = rig.make_env(rig.Wiring("ros2"))
        env.reset(seed=0)
        print("driving", flush=True)
        for _ in range(10 if {ending!r} == "exit" else 10**9):
            env.step(2)
        sys.exit(0)  # without env.close(): the atexit hook must stop the robot
        """
    )
    driver = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert driver.stdout is not None
        assert driver.stdout.readline().strip() == "driving"
        robot.wait_command((0.15, 0.0), since=0.0, timeout=10)
        if ending == "sigterm":
            driver.terminate()
        driver.wait(10)
        exited = time.monotonic()
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.wait()
        driver.stdout.close()  # type: ignore[union-attr]
    assert driver.returncode == (128 + 15 if ending == "sigterm" else 0)
    stop = robot.wait_command(ZERO, since=0.0)
    assert stop < exited
    time.sleep(0.1)
    assert robot.last_command() == ZERO


def test_a_reset_waits_for_a_silent_robot_and_fails_if_it_stays_silent(wiring, robot) -> None:
    env = rig.make_env(wiring, connect_timeout_s=3.0)
    try:
        env.reset(seed=0)
        robot.publishing = False
        time.sleep(0.7)  # older than stale_s now
        threading.Timer(0.5, lambda: setattr(robot, "publishing", True)).start()
        t = time.monotonic()
        env.reset(seed=1)  # a gap between rollouts is not yet a failure
        assert time.monotonic() - t >= 0.4
        robot.publishing = False
        time.sleep(0.7)
        with pytest.raises(RobotLinkError, match=r"within connect_timeout_s = 3\.0 s"):
            env.reset(seed=2)
    finally:
        env.close()


def test_a_rollout_never_starts_while_another_node_commands_the_robot(wiring, robot) -> None:
    from backends.robot import Topic
    from backends.ros2 import make_link

    teleop = make_link("tb3", (Topic.CMD_VEL,), wiring.driver_params(), stamped=True)
    teleop.open((), lambda t, d: None)
    env = rig.make_env(wiring)
    try:
        rig.wait_for(lambda: env.unwrapped.transport.other_drivers() == 1, 10, "discovery")
        with pytest.raises(BackendError, match="1 other node"):
            env.reset(seed=0)
        teleop.close()
        rig.wait_for(lambda: env.unwrapped.transport.other_drivers() == 0, 10, "the teleop gone")
        env.reset(seed=0)
    finally:
        env.close()
        teleop.close()
