"""``rover-harness train`` end to end (a real, very short PPO run)."""

from __future__ import annotations

import hashlib
from dataclasses import asdict
from pathlib import Path

import pytest

from harness.cli import main
from harness.policy import SB3Policy
from harness.training import PPOSettings
from tests.harness.cli.json_doc import read_document

pytestmark = [pytest.mark.train, pytest.mark.pybullet]


def test_train_command_writes_a_checkpoint(tmp_path, capsys):
    out = tmp_path / "m.zip"
    argv = ["train", "--reward", "post", "--seed", "3", "--steps", "128", "--out", str(out)]
    argv += ["--n-envs", "1", "--n-steps", "64", "--batch-size", "64", "--no-progress"]
    argv += ["--reward-term", "ang_change_weight=0.5", "--param", "max_steps=200"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert f"{out}: 128 steps (128 in all)" in printed
    assert "machine:" in printed
    assert SB3Policy(out).algo == "PPO"


def test_json_prints_the_run_and_the_rounding_note_goes_to_stderr(tmp_path, capsys):
    import stable_baselines3

    out = tmp_path / "m.zip"
    argv = ["train", "--reward", "post", "--seed", "3", "--steps", "100", "--out", str(out)]
    argv += ["--n-envs", "2", "--n-steps", "32", "--batch-size", "64", "--json"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [
        "training 128 steps: PPO learns from whole rollouts of n_steps 32 x n_envs 2 = 64 "
        "steps, so --steps 100 is rounded up"
    ]  # and no progress bar, though --no-progress was not given
    doc = read_document(captured.out, "train", 0)
    assert doc["checkpoint"] == str(out)
    assert doc["sha256"] == hashlib.sha256(out.read_bytes()).hexdigest()
    assert (doc["env"], doc["reward"], doc["seed"]) == ("pybullet/turtlebot3-nav", "post", 3)
    assert (doc["steps_asked"], doc["steps"], doc["total_timesteps"]) == (100, 128, 128)
    assert doc["ppo"] == {
        **asdict(PPOSettings()),
        "net_arch": [64, 64],
        "n_steps": 32,
        "batch_size": 64,
    }
    assert doc["init"] is None
    assert doc["elapsed_s"] > 0
    assert doc["machine"].endswith(f"stable-baselines3 {stable_baselines3.__version__}")


def test_train_command_rejects_bad_input(tmp_path, capsys):
    base = ["train", "--reward", "pre", "--seed", "1", "--steps", "10"]
    assert main([*base, "--out", str(tmp_path / "m.pt")]) == 2
    assert "expected --out to end in .zip" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([*base, "--out", "x.zip", "--reward-term", "w=abc"])
    assert "expected term=number" in capsys.readouterr().err
    assert main([*base, "--out", str(tmp_path / "m.pt"), "--json"]) == 2
    captured = capsys.readouterr()
    assert (captured.out, "expected --out to end in .zip" in captured.err) == ("", True)


CART_SRC = Path(__file__).resolve().parents[3] / "examples" / "own_env" / "src"


def test_train_on_a_users_env_with_a_reward_it_names(tmp_path, capsys, monkeypatch):
    """The env's factory (``module:attr``) receives ``--reward`` as its ``reward`` parameter."""
    monkeypatch.syspath_prepend(str(CART_SRC))
    out = tmp_path / "cart.zip"
    argv = ["train", "--env", "cart_env.envs:make_cart", "--reward", "sparse", "--seed", "0"]
    argv += ["--steps", "50", "--n-envs", "1", "--n-steps", "64", "--batch-size", "64"]
    assert main([*argv, "--no-progress", "--out", str(out)]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].startswith("training 64 steps: ")  # the rounding, said on stdout
    assert printed[1].startswith(f"{out}: 64 steps")
    assert SB3Policy(out).observation_shape == (3,)


@pytest.mark.parametrize(
    ("env", "said"),
    [
        (
            "cart_env.envs:make_cart",
            "cart: unknown reward 'pre'; this env names ['shaped', 'sparse']",
        ),
        (
            "pybullet/turtlebot3-nav",
            "unknown reward preset 'bogus'; expected one of ['post', 'pre']",
        ),
    ],
)
def test_train_refuses_a_reward_the_env_does_not_name(tmp_path, capsys, monkeypatch, env, said):
    monkeypatch.syspath_prepend(str(CART_SRC))
    reward = "bogus" if env.startswith("pybullet") else "pre"
    argv = ["train", "--env", env, "--reward", reward, "--seed", "0", "--steps", "64"]
    assert main([*argv, "--n-envs", "1", "--out", str(tmp_path / "m.zip")]) == 2
    assert said in capsys.readouterr().err
    assert not (tmp_path / "m.zip").exists()
