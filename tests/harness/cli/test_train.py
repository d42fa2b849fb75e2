"""``rover-harness train`` end to end (a real, very short PPO run)."""

from __future__ import annotations

import pytest

from harness.cli import main
from harness.policy import SB3Policy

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


def test_steps_that_are_not_whole_rollouts_are_rounded_up_and_the_command_says_so(tmp_path, capsys):
    out = tmp_path / "m.zip"
    argv = ["train", "--reward", "post", "--seed", "3", "--steps", "100", "--out", str(out)]
    argv += ["--n-envs", "2", "--n-steps", "32", "--batch-size", "64", "--no-progress"]
    assert main(argv) == 0
    printed = capsys.readouterr().out.splitlines()
    assert printed[0] == (
        "training 128 steps: PPO learns from whole rollouts of n_steps 32 x n_envs 2 = 64 "
        "steps, so --steps 100 is rounded up"
    )
    assert any(line.startswith(f"{out}: 128 steps (128 in all)") for line in printed)


def test_train_command_rejects_bad_input(tmp_path, capsys):
    base = ["train", "--reward", "pre", "--seed", "1", "--steps", "10"]
    assert main([*base, "--out", str(tmp_path / "m.pt")]) == 2
    assert "expected --out to end in .zip" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([*base, "--out", "x.zip", "--reward-term", "w=abc"])
    assert "expected term=number" in capsys.readouterr().err
