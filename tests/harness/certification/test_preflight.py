"""Pre-flight: a bad key, policy, rule signal or varied parameter stops the run before any
folder or worker exists (``rover-harness run`` exits 2 naming it)."""

from __future__ import annotations

import json
import re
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
    assert "sampling.vary.start_heading: backend 'pybullet/turtlebot3-nav' has no reset " in err
    assert "it declares ['goal', 'start', 'start_yaw'] (reset_options)" in err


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


CART_SRC = ROOT / "examples" / "own_env" / "src"

CART_CAMPAIGN = """\
schema: 1
name: cart_preflight
policy:
  kind: callable
  target: {target}
  path: {path}
  trust: code
scenario:
  backend: {backend}
sampling:
  rollouts: 3
  seed: 1
  vary:
    {vary}: {{uniform: [-1.0, 1.0]}}
specs:
  file: {specs}
requirements:
  - {{rule: no_wall_contact, threshold: 0.5, confidence: 0.8}}
execution: {{workers: 1, batch: 3}}
"""


@pytest.fixture
def cart(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """A campaign on the example's cart env, named by its factory (``module:attr``) from the
    example's source folder put on the import path, as PYTHONPATH would."""
    monkeypatch.syspath_prepend(str(CART_SRC))
    monkeypatch.syspath_prepend(str(tmp_path / "lib"))
    (tmp_path / "lib").mkdir()

    def write(
        *,
        vary: str = "target",
        backend: str = "cart_env.envs:make_cart",
        policy: str = "want = -1.5 * obs[:, 0] - 2.0 * obs[:, 1]\n    "
        "return np.where(want > 0.05, 2, np.where(want < -0.05, 0, 1))",
    ) -> Path:
        name = "pol_" + re.sub(r"\W", "_", tmp_path.name)  # unique: an unsandboxed run imports it
        pkg = tmp_path / name
        pkg.mkdir(exist_ok=True)
        (pkg / "__init__.py").write_text(f"import numpy as np\n\ndef act(obs):\n    {policy}\n")
        path = tmp_path / "cart.yaml"
        specs = ROOT / "examples" / "own_env" / "specs" / "cart.yaml"
        path.write_text(
            CART_CAMPAIGN.format(
                target=f"{name}:act", path=pkg, backend=backend, vary=vary, specs=specs
            )
        )
        return path

    return write


def test_a_callable_of_one_observation_is_refused_before_any_rollout(
    tmp_path: Path, key: Path, capsys, cart
) -> None:
    """In the sandbox's child, where it will run: a function that unpacks one observation
    fails on the batch of one row; the run stops, exit 2, no run folder, no verdict."""
    campaign = cart(policy="error, velocity, margin = obs\n    return 2 if error < 0 else 0")
    argv = ["--executor", "inprocess"]
    err = refused(campaign, tmp_path / "run", key, capsys, *argv)
    assert "callable policies get a batch of shape (K, obs_dim); found " in err
    assert "on a batch of shape (1, 3)" in err


def test_a_callable_of_one_observation_is_refused_in_a_ray_worker_before_any_rollout(
    tmp_path: Path, key: Path, capsys, cart, monkeypatch: pytest.MonkeyPatch
) -> None:
    """On Ray the policy is called in a started worker, where its rollouts run (this process
    never calls a callable meant for workers): the same exit 2 and message, and no run folder.
    The run starts its own local Ray, whose workers import the env from PYTHONPATH as a user's
    would."""
    import os

    import ray

    assert not ray.is_initialized()
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(CART_SRC), os.environ["PYTHONPATH"]]))
    campaign = cart(policy="error, velocity, margin = obs\n    return 2 if error < 0 else 0")
    err = refused(campaign, tmp_path / "run", key, capsys, "--executor", "ray", "--workers", "1")
    assert "callable policies get a batch of shape (K, obs_dim); found " in err
    assert "on a batch of shape (1, 3)" in err
    assert not ray.is_initialized()  # the run's Ray stopped with it


def test_a_callable_that_indexes_one_observation_is_refused(
    tmp_path: Path, key: Path, capsys, cart
) -> None:
    """``obs[0]`` is a row of a batch of one, and so three actions for one observation."""
    campaign = cart(policy="return np.where(obs[0] > 0, 0, 2)")
    err = refused(campaign, tmp_path / "run", key, capsys, "--executor", "inprocess")
    assert "callable policies get a batch of shape (K, obs_dim); found " in err
    assert "expected 1 actions, found shape (3,)" in err


def test_a_vary_key_the_env_does_not_declare_is_refused_with_the_closest(
    tmp_path: Path, key: Path, capsys, cart
) -> None:
    err = refused(cart(vary="tgt"), tmp_path / "run", key, capsys, "--executor", "inprocess")
    assert "cart.yaml:14: sampling.vary.tgt: backend 'cart_env.envs:make_cart' has no reset " in err
    assert "(did you mean 'target'?); it declares ['start', 'target'] (reset_options)" in err


PLAIN_ENV = """\
import gymnasium
import numpy as np

SIGNALS = {"margin": 1.0, "speed": 0.0, "error": 0.0}


class Plain(gymnasium.Env):
    signal_units = {"margin": "m", "speed": "m/s", "error": "m"}
    dt = 0.1

    def __init__(self):
        self.observation_space = gymnasium.spaces.Box(-10.0, 10.0, (3,), np.float32)
        self.action_space = gymnasium.spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.steps = 0
        return np.zeros(3, np.float32), {"signals": SIGNALS, "outcome": "running"}

    def step(self, action):
        self.steps += 1
        done = self.steps >= 3
        info = {"signals": SIGNALS, "outcome": "parked" if done else "running"}
        return np.zeros(3, np.float32), 0.0, done, False, info


def make(params):
    return Plain()
"""


def test_an_env_that_declares_no_reset_options_runs_with_a_warning(
    tmp_path: Path, key: Path, capsys, caplog, cart
) -> None:
    (tmp_path / "lib" / "plain_cart.py").write_text(PLAIN_ENV)
    campaign = cart(backend="plain_cart:make")
    out = tmp_path / "run"
    argv = ["run", str(campaign), "--out", str(out), "--key", str(key), "--quiet"]
    assert main([*argv, "--executor", "inprocess", "--unsandboxed"]) == 0
    said = "backend 'plain_cart:make' declares no reset_options, so sampling.vary keys ['target']"
    assert said in (out / "run.log").read_text()
    assert any(said in r.getMessage() for r in caplog.records if r.levelname == "WARNING")
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["outcomes"]["parked"] == 3  # the env's own outcome name


def test_a_declared_env_runs_without_the_warning(tmp_path: Path, key: Path, caplog, cart) -> None:
    out = tmp_path / "run"
    argv = ["run", str(cart()), "--out", str(out), "--key", str(key), "--quiet"]
    assert main([*argv, "--executor", "inprocess", "--unsandboxed"]) == 0
    assert "reset_options" not in (out / "run.log").read_text()
    assert not [r for r in caplog.records if r.levelname == "WARNING"]
