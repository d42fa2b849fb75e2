"""Pre-flight: a bad key, policy, rule signal or varied parameter stops the run before any
folder or worker exists (``rover-harness run`` exits 2 naming it)."""

from __future__ import annotations

from pathlib import Path

import pytest

from harness.cli import main
from harness.verdict import generate_keypair
from tests.harness.execution.conftest import SPECS, write_campaign

pytestmark = pytest.mark.pybullet

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def key(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return generate_keypair(tmp_path_factory.mktemp("keys")).private_path


def refused(campaign: Path, out: Path, key: Path, capsys, *extra: str) -> str:
    argv = ["run", str(campaign), "--out", str(out), "--key", str(key), "--quiet", *extra]
    assert main(argv) == 2
    assert not out.exists(), "a run folder was made before the input was checked"
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    return err


@pytest.mark.parametrize(
    ("what", "expected"),
    [
        ("missing", "cannot read private key"),
        ("public", "expected a PEM private key"),
        ("garbage", "expected a PEM private key"),
    ],
)
def test_a_bad_signing_key_is_refused_before_any_rollout(
    tmp_path: Path, key: Path, capsys, what: str, expected: str
) -> None:
    bad = {
        "missing": tmp_path / "nope.key",
        "public": key.with_suffix(".pub"),
        "garbage": tmp_path / "garbage.key",
    }[what]
    (tmp_path / "garbage.key").write_bytes(b"\x00not a key\n")
    campaign = write_campaign(tmp_path)
    err = refused(campaign, tmp_path / "run", bad, capsys)
    assert str(bad) in err
    assert expected in err


def test_a_checkpoint_of_another_algorithm_is_refused_before_any_rollout(
    tmp_path: Path, key: Path, capsys
) -> None:
    campaign = write_campaign(tmp_path)
    model = ROOT / "models" / "turtlebot3_pre.zip"
    campaign.write_text(
        campaign.read_text().replace(
            "  kind: callable\n  target: tests.harness.execution.policies:seek_goal\n  trust: code",
            f"  kind: sb3\n  algo: DQN\n  path: {model}",
        )
    )
    err = refused(campaign, tmp_path / "run", key, capsys)  # the default executor is Ray
    assert "expected a DQN checkpoint, found one written by PPO" in err
    # Ray was started while the campaign was checked (prepare): the refusal stopped it again
    ray = pytest.importorskip("ray")
    assert not ray.is_initialized(), "a refused campaign left its Ray instance running"


def test_a_policy_target_that_does_not_exist_is_refused(tmp_path: Path, key: Path, capsys) -> None:
    campaign = write_campaign(tmp_path, policy="no_such_function")
    err = refused(campaign, tmp_path / "run", key, capsys, "--executor", "inprocess")
    assert "no_such_function" in err


def test_a_rule_on_a_signal_the_backend_does_not_record_is_refused(
    tmp_path: Path, key: Path, capsys
) -> None:
    rules = tmp_path / "rules.yaml"
    rules.write_text(SPECS.read_text().replace("goal_dist", "goal_distance"))
    campaign = write_campaign(tmp_path)
    campaign.write_text(campaign.read_text().replace(str(SPECS), str(rules)))
    err = refused(campaign, tmp_path / "run", key, capsys, "--executor", "inprocess")
    assert "rule 'timed_completion': signal 'goal_distance' is not recorded by backend" in err
    assert "goal_dist," in err  # what it does record


def test_a_rule_declaring_another_unit_than_the_backend_records_is_refused(
    tmp_path: Path, key: Path, capsys
) -> None:
    rules = tmp_path / "rules.yaml"
    rules.write_text(SPECS.read_text().replace("{goal_dist: m}", "{goal_dist: cm}"))
    campaign = write_campaign(tmp_path)
    campaign.write_text(campaign.read_text().replace(str(SPECS), str(rules)))
    err = refused(campaign, tmp_path / "run", key, capsys, "--executor", "inprocess")
    assert "signal 'goal_dist' is declared in 'cm', but backend" in err
    assert "records it in 'm'" in err


def test_a_varied_parameter_the_backend_does_not_take_is_refused(
    tmp_path: Path, key: Path, capsys
) -> None:
    campaign = write_campaign(tmp_path)
    campaign.write_text(campaign.read_text().replace("start_yaw:", "start_heading:"))
    err = refused(campaign, tmp_path / "run", key, capsys, "--executor", "inprocess")
    assert "test_cert.yaml:" in err
    assert "sampling.vary: backend 'pybullet/turtlebot3-nav' refuses" in err
    assert "start_heading" in err


def test_an_unreachable_ray_address_fails_in_seconds_naming_it(
    tmp_path: Path, key: Path, capsys
) -> None:
    campaign = write_campaign(tmp_path)
    err = refused(campaign, tmp_path / "run", key, capsys, "--address", "127.0.0.1:1")
    assert "cannot join the Ray cluster at 127.0.0.1:1: Connection refused" in err


def test_the_varied_parameters_are_not_tried_on_a_real_robot(tmp_path: Path) -> None:
    """A reset in the driver would move a real robot: for an env with a ``transport`` link
    (backends.robot) the vary check makes none; for a simulator it does."""
    from harness.campaign import load_campaign
    from harness.certification._preflight import _check_vary

    class LinkedEnv:
        transport: object = object()

        def __init__(self) -> None:
            self.resets: list[object] = []

        def reset(self, **kwargs: object) -> tuple[object, dict[str, object]]:
            self.resets.append(kwargs)
            return [0.0], {}

    class SimulatedEnv(LinkedEnv):
        transport = None

    campaign = load_campaign(write_campaign(tmp_path))
    robot, sim = LinkedEnv(), SimulatedEnv()
    _check_vary(campaign, robot)
    _check_vary(campaign, sim)
    assert robot.resets == []
    assert len(sim.resets) == 1
