"""Hostile arguments to ``rover-harness robot sim`` and ``robot confirm``, and a hostile
``cmd_vel`` to the simulated robot (the commands run in a child process: ``--duration nan``
used to run for good)."""

from __future__ import annotations

import math

import pytest

SIM = ("robot", "sim", "--transport", "zenoh")


def _case(cls: str, argv: list[str], said: str) -> object:
    return pytest.param(argv, said, marks=pytest.mark.hostile(cls), id=" ".join(argv))


@pytest.mark.parametrize(
    ("argv", "said"),
    [
        _case("silent", ["--start", "nan", "nan"], "start must lie inside the arena's walls"),
        _case("silent", ["--start", "1e9", "1e9"], "start must lie inside the arena's walls"),
        _case("traceback", ["--start-yaw", "inf"], "start_yaw must be a finite angle, found inf"),
        _case("hang", ["--duration", "nan"], "duration must be a finite time >= 0 s, found nan"),
        _case("silent", ["--duration", "-1"], "duration must be a finite time >= 0 s, found -1"),
        _case("silent", ["--mute-after", "-1"], "mute_after must be a finite time >= 0 s"),
    ],
)
def test_sim_options_no_robot_can_have_are_refused(rover, argv: list[str], said: str) -> None:
    result = rover(*SIM, *argv, timeout=60)
    result.clear_error(2)
    assert said in result.err


@pytest.mark.hostile("hang")
@pytest.mark.parametrize("timeout", ["nan", "inf", "-1"])
def test_confirm_refuses_a_timeout_that_is_no_time(rover, timeout: str) -> None:
    result = rover("robot", "confirm", "--transport", "zenoh", "--timeout", timeout, timeout=60)
    result.clear_error(2)
    assert f"--timeout: expected a positive number of seconds, found {timeout}" in result.err


@pytest.mark.hostile("silent")
def test_a_non_finite_cmd_vel_stops_the_simulated_robot(capsys) -> None:
    from backends.robot import Codec, Topic
    from backends.robot.sim import SimOptions, _Sim

    sim = _Sim(SimOptions(transport="zenoh", layout="empty"), link=None)
    codec = Codec(stamped=True)
    sim.on_message(Topic.CMD_VEL, codec.encode_cmd(0.2, 0.5, 1.0))
    for v, w in ((math.nan, 0.0), (0.1, math.inf), (-math.inf, math.nan)):
        sim.on_message(Topic.CMD_VEL, codec.encode_cmd(v, w, 1.0))
        assert sim.cmd == (0.0, 0.0)
    assert "ignored a non-finite cmd_vel" in capsys.readouterr().err
