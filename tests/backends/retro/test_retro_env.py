"""The retro backend on stable-retro's Airstriker-Genesis-v0 (the one ROM it ships).

stable-retro allows one emulator per process, so the checks that need an emulator run in
fresh processes (``retro_probe.py``); the missing-ROM and configuration errors need none.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from backends.retro._signals import parse_signals
from harness.errors import BackendConfigError, MissingRomError
from harness.registry import envs_per_process, make_env, resolve

pytestmark = pytest.mark.retro

PROBE = Path(__file__).with_name("retro_probe.py")
REPO = Path(__file__).resolve().parents[3]


def probe(name: str) -> dict:
    done = subprocess.run(
        [sys.executable, str(PROBE), name], cwd=REPO, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def airstriker() -> dict:
    return probe("check")


def test_airstriker_env_passes_check_env_and_records_its_ram_variables(airstriker: dict) -> None:
    assert airstriker["variables"] == ["gameover", "lives", "score"]
    assert airstriker["dt"] == pytest.approx(4 / 60)
    signals = airstriker["reset_signals"]
    assert signals["lives"] == 3.0
    assert signals["score"] == 0.0
    assert signals["firing"] == 0.0
    assert signals["alive"] == 1.0
    units = airstriker["units"]
    assert units["score_rate"] == "1/s"
    assert units["lives"] == "1"
    assert units["t"] == "s"


def test_same_seed_same_trace_and_seeds_vary_the_start(airstriker: dict) -> None:
    assert airstriker["same_seed_identical"] is True
    assert airstriker["other_seed_differs"] is True


def test_one_emulator_per_process_is_a_clear_error_and_close_frees_it(airstriker: dict) -> None:
    assert "one emulator per process" in airstriker["second"]
    assert airstriker["after_close"] == "running"


def test_stable_retros_own_action_sets() -> None:
    spaces = probe("stable_actions")
    assert spaces["discrete"].startswith("Discrete(")
    assert spaces["multi_discrete"].startswith("MultiDiscrete(")
    assert spaces["filtered"].startswith("MultiBinary(")


def test_the_backend_declares_one_env_per_process() -> None:
    assert envs_per_process("retro/Airstriker-Genesis-v0") == 1
    assert resolve("retro/SuperMarioKart-Snes-v0").extra == "retro"


def test_missing_rom_names_game_file_sha1_and_import_command() -> None:
    with pytest.raises(MissingRomError) as info:
        make_env("retro/SuperMarioKart-Snes-v0", {})
    text = str(info.value)
    assert "SuperMarioKart-Snes-v0" in text
    assert "rom.sfc" in text
    assert "47e103d8398cf5b7cbb42b95df3a3c270691163b" in text
    assert "rover-harness retro import DIR" in text
    # a stable-retro game without its ROM points at stable-retro's own importer
    with pytest.raises(MissingRomError, match=r"rom\.md .*python -m stable_retro\.import DIR"):
        make_env("retro/SonicTheHedgehog-Genesis-v0", {})


def test_unknown_game_and_bad_parameters_are_named() -> None:
    with pytest.raises(BackendConfigError, match="unknown retro game 'Nope-Genesis-v0'"):
        make_env("retro/Nope-Genesis-v0", {})
    with pytest.raises(BackendConfigError, match="unknown parameter"):
        make_env("retro/Airstriker-Genesis-v0", {"speed": 2})
    with pytest.raises(BackendConfigError, match="'actions'"):
        make_env("retro/Airstriker-Genesis-v0", {"actions": "all"})
    with pytest.raises(BackendConfigError, match="'actions': expected 'name=BUTTON"):
        make_env("retro/Airstriker-Genesis-v0", {"actions": ["fire"]})
    with pytest.raises(BackendConfigError, match="'game' is 'X'"):
        make_env("retro/Airstriker-Genesis-v0", {"game": "X"})


@pytest.mark.parametrize(
    ("lines", "match"),
    [
        (["speed value(kart_speed) kph"], "expected 'name: op\\(args\\) unit'"),
        (["speed: value(nope) kph"], "not a variable of the game"),
        (["accel: button(Q) 1"], "unknown button 'Q'"),
        (["off: not_in(surface) 1"], "non-empty list of codes"),
        (["yaw: value(direction, wrap=256) rad"], "needs 'rate: true'"),
        (["lives: value(lives) 1"], "has the name of a game variable"),
        (["a: value(lives) 1", "a: value(score) 1"], "declared twice"),
    ],
)
def test_bad_signal_declarations_are_named(lines: list[str], match: str) -> None:
    variables = ["kart_speed", "surface", "direction", "lives", "score"]
    with pytest.raises(BackendConfigError, match=match):
        parse_signals(lines, variables, ["B", "Y"])


def test_derived_signals_compute_scale_rate_wrap_and_indicators() -> None:
    specs = {
        s.name: s
        for s in parse_signals(
            [
                "speed: value(kart_speed, scale=0.5, offset=1) kph",
                "yaw_rate: rate(direction, wrap=256, scale=2) rad/s",
                "off_track: not_in(surface, 64) 1",
                "accel: button(B) 1",
            ],
            ["kart_speed", "surface", "direction"],
            ["B", "Y"],
        )
    }
    before = {"kart_speed": 10.0, "surface": 64.0, "direction": 250.0}
    now = {"kart_speed": 20.0, "surface": 84.0, "direction": 2.0}
    assert specs["speed"].value(now, before, frozenset(), 0.1) == 11.0
    assert specs["yaw_rate"].value(now, before, frozenset(), 0.1) == pytest.approx(2 * 8 / 0.1)
    assert specs["yaw_rate"].value(now, None, frozenset(), 0.1) == 0.0
    assert specs["off_track"].value(now, before, frozenset(), 0.1) == 1.0
    assert specs["off_track"].value(before, None, frozenset(), 0.1) == 0.0
    assert specs["accel"].value(now, before, frozenset({"B"}), 0.1) == 1.0


def test_a_worker_is_never_asked_for_two_emulators() -> None:
    from harness.errors import RolloutError
    from harness.execution import worker_batch
    from harness.execution._rollout import make_batch_env

    assert worker_batch("retro/Airstriker-Genesis-v0", 8) == 1
    with pytest.raises(RolloutError, match="allows 1 env\\(s\\) per process"):
        make_batch_env("retro/Airstriker-Genesis-v0", {}, 2)
