"""The Zenoh transport on real peers over loopback: the zenoh-bridge-ros2dds key layout and
payloads, a rollout against a robot in this process, and ``use_sim_time``."""

from __future__ import annotations

import json
import threading
import time

import pytest

zenoh = pytest.importorskip("zenoh")
pytest.importorskip("gymnasium")

from harness.errors import BackendError  # noqa: E402
from tests.backends.robot import rig  # noqa: E402

pytestmark = [pytest.mark.zenoh]


def test_cmd_vel_is_a_cdr_twiststamped_on_the_bridge_key(tmp_path) -> None:
    wiring = rig.Wiring("zenoh")
    robot = rig.ScriptedRobot(wiring, ns="bot1")
    got: list[bytes] = []
    seen = threading.Event()
    port = rig.free_port()  # a third peer, that the driver connects to as well
    listener = zenoh.open(
        zenoh.Config.from_json5(
            json.dumps(
                {
                    "mode": "peer",
                    "listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
                    "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
                }
            )
        )
    )

    def on_sample(sample: object) -> None:
        got.append(sample.payload.to_bytes())  # type: ignore[attr-defined]
        seen.set()

    sub = listener.declare_subscriber("bot1/cmd_vel", on_sample)
    ends = [f"tcp/127.0.0.1:{wiring.port}", f"tcp/127.0.0.1:{port}"]
    env = rig.make_env(wiring, ns="bot1", max_steps=2, connect=ends)
    try:
        rig.wait_for(
            lambda: env.unwrapped.command(0.0, 0.0) and seen.wait(0.05), 10, "the listener"
        )
        env.reset(seed=0)
        env.step(1)
        *_, trunc, info = env.step(1)
        assert trunc
        assert info["outcome"] == "timeout"
        assert seen.wait(5)
        time.sleep(0.2)
    finally:
        env.close()
        sub.undeclare()
        listener.close()
        robot.close()
    assert got[0][:4] == b"\x00\x01\x00\x00"  # the DDS sample's CDR header, as the bridge puts it
    assert {len(p) for p in got} == {76}
    sent = [c[1:] for c in robot.commands]
    assert [c for c in sent if c != (0.0, 0.0)] == [(0.15, 0.75), (0.15, 0.75)]
    assert sent[-1] == (0.0, 0.0)  # stopped at the end of the episode (and again on close)


def test_use_sim_time_runs_the_control_period_on_clock() -> None:
    wiring = rig.Wiring("zenoh")
    robot = rig.ScriptedRobot(wiring, clock_rate=0.5)  # the simulator runs at half speed
    # at half speed a 5 Hz scan arrives every 0.4 wall seconds: leave the watchdog room
    env = rig.make_env(wiring, use_sim_time=True, max_steps=50, stale_s=1.5)
    try:
        env.reset(seed=0)
        times = [env.step(2)[4]["signals"]["t"] for _ in range(4)]
        # step k waits on /clock until its tick, k dt after the reset's sample: it observes at
        # k dt sim seconds or later, however late the machine runs (paced on the wall clock,
        # at half speed, 4 steps would end at 0.2 sim s). Only float rounding of the summed
        # ticks is allowed for.
        assert all(t >= 0.1 * k - 1e-9 for k, t in enumerate(times, 1)), times
    finally:
        env.close()
        robot.close()


def test_a_second_driver_of_the_robot_is_refused_through_the_router() -> None:
    wiring = rig.Wiring("zenoh")
    wiring.robot_mode = "router"  # as zenoh-bridge-ros2dds runs on the robot
    robot = rig.ScriptedRobot(wiring)
    other = zenoh.open(
        zenoh.Config.from_json5(
            json.dumps(
                {
                    "mode": "client",
                    "connect": {"endpoints": [f"tcp/127.0.0.1:{wiring.port}"]},
                    "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
                }
            )
        )
    )
    token = other.liveliness().declare_token("rover_harness/driver/tb3/another-worker")
    env = rig.make_env(wiring, mode="client")
    try:
        with pytest.raises(BackendError, match="1 other node"):
            env.reset(seed=0)
        token.undeclare()
        env.reset(seed=0)
    finally:
        env.close()
        other.close()
        robot.close()
