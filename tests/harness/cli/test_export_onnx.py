"""``rover-harness export-onnx`` end to end: real SB3 checkpoints, torch's exporter and ONNX
Runtime."""

from __future__ import annotations

import hashlib
import os
import stat
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from harness.cli import main
from harness.errors import PolicyError
from harness.policy import ActionSpec, OnnxPolicy
from tests.harness.cli.json_doc import read_document

pytestmark = [pytest.mark.train]

ROOT = Path(__file__).resolve().parents[3]
POST_ZIP = ROOT / "models" / "turtlebot3_post.zip"


@pytest.mark.pybullet
@pytest.mark.slow
def test_the_post_zip_exports_in_full_agreement_to_the_shipped_bytes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "post.onnx"
    campaign = ROOT / "campaigns" / "turtlebot_cert_post.yaml"
    argv = ["export-onnx", str(POST_ZIP), "--out", str(out), "--campaign", str(campaign)]
    assert main([*argv, "--observations", "2000"]) == 0
    printed = capsys.readouterr().out
    assert "2000/2000 actions equal (observations from the campaign's env, seed 0)" in printed
    assert out.read_bytes() == (ROOT / "models" / "turtlebot3_post.onnx").read_bytes()
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o666 & ~umask
    assert sorted(p.name for p in tmp_path.iterdir()) == ["post.onnx"]  # no partial file left


@pytest.mark.slow
def test_an_export_that_disagrees_exits_1_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import torch

    import harness.cli._export_onnx as export

    exact = export._actor

    def negated(model: Any, path: Path, spec: Any) -> tuple[Any, str]:
        actor, output = exact(model, path, spec)

        class Negated(torch.nn.Module):
            def __init__(self) -> None:
                super().__init__()
                self.actor = actor

            def forward(self, obs: torch.Tensor) -> torch.Tensor:
                return -self.actor(obs)  # type: ignore[no-any-return]

        return Negated(), output

    monkeypatch.setattr(export, "_actor", negated)
    out = tmp_path / "bad.onnx"
    argv = ["export-onnx", str(POST_ZIP), "--out", str(out), "--observations", "500", "--json"]
    assert main(argv) == 1
    captured = capsys.readouterr()
    doc = read_document(captured.out, "export-onnx", 1)  # a document all the same
    assert (doc["written"], doc["sha256"], doc["out"]) == (False, None, str(out))
    assert (doc["observations"], doc["observations_from"], doc["seed"]) == (500, "checkpoint", 0)
    assert 0 <= doc["equal"] < 500
    assert doc["largest_difference"] > 0
    assert (
        captured.err == f"{500 - doc['equal']} action(s) differ from SB3's: {out} was not written\n"
    )
    assert list(tmp_path.iterdir()) == []


def test_bad_input_exits_2_naming_what_is_wrong(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = str(tmp_path / "m.onnx")
    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"not a zip")
    cases = [
        (["export-onnx", str(tmp_path / "none.zip"), "--out", out], "expected an SB3 checkpoint"),
        (["export-onnx", str(POST_ZIP), "--out", str(tmp_path / "m.pt")], "to end in .onnx"),
        (["export-onnx", str(POST_ZIP), "--out", str(tmp_path / "no" / "m.onnx")], "not exist"),
        (["export-onnx", str(POST_ZIP), "--out", out, "--observations", "0"], "--observations"),
        (["export-onnx", str(junk), "--out", out], r"junk.zip: expected a Stable-Baselines3"),
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        assert message in capsys.readouterr().err
    assert main([*cases[0][0], "--json"]) == 2
    captured = capsys.readouterr()
    assert (captured.out, cases[0][1] in captured.err) == ("", True)
    assert list(tmp_path.iterdir()) == [junk]


@pytest.mark.pybullet
def test_a_campaign_whose_env_is_not_the_models_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    kart = ROOT / "campaigns" / "kart_cert.yaml"
    out = tmp_path / "m.onnx"
    assert main(["export-onnx", str(POST_ZIP), "--out", str(out), "--campaign", str(kart)]) == 2
    err = capsys.readouterr().err
    assert f"takes observations of shape (26,), but {kart}'s env gives (19,)" in err
    assert not out.exists()


@pytest.mark.slow
def test_a_box_ppo_exports_its_clipped_mean_and_a_dqn_its_q_values(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import torch
    from stable_baselines3 import DQN, PPO

    pendulum_ppo = PPO("MlpPolicy", "Pendulum-v1", seed=0, device="cpu")
    with torch.no_grad():  # the mean of some observations beyond the bounds: clipped in-graph
        pendulum_ppo.policy.action_net.bias[:] = 1.9
        pendulum_ppo.policy.action_net.weight *= 50
    pendulum_ppo.save(tmp_path / "box.zip")
    DQN("MlpPolicy", "CartPole-v1", seed=0, device="cpu", buffer_size=100).save(tmp_path / "q.zip")
    box, q = tmp_path / "box.onnx", tmp_path / "q.onnx"
    assert main(["export-onnx", str(tmp_path / "box.zip"), "--out", str(box)]) == 0
    assert "10000/10000 actions equal within 1e-05" in capsys.readouterr().out
    assert main(["export-onnx", str(tmp_path / "q.zip"), "--out", str(q), "--json"]) == 0
    captured = capsys.readouterr()
    doc = read_document(captured.out, "export-onnx", 0)
    assert captured.err == ""
    assert (doc["written"], doc["out"], doc["model"]) == (True, str(q), str(tmp_path / "q.zip"))
    assert doc["sha256"] == hashlib.sha256(q.read_bytes()).hexdigest()
    assert (doc["output"], doc["action_spec"]) == ("q_values", str(ActionSpec.discrete(2)))
    assert doc["observations"] == doc["equal"] == 10000
    assert (doc["tolerance"], doc["campaign"]) == (None, None)
    assert 0 <= doc["largest_difference"] < 1e-3

    pendulum = ActionSpec.box([-2.0], [2.0])
    policy = OnnxPolicy(box, deterministic=True, action_spec=pendulum, observation_shape=(3,))
    obs = np.random.default_rng(0).uniform(-8, 8, (1000, 3)).astype(np.float32)
    expected, _ = PPO.load(tmp_path / "box.zip", device="cpu").predict(obs, deterministic=True)
    assert 0 < int((expected == 2.0).sum()) < len(obs)
    np.testing.assert_allclose(policy.predict(obs), expected, rtol=1e-5, atol=1e-5)
    assert OnnxPolicy(q, deterministic=True, action_spec=ActionSpec.discrete(2)) is not None
    with pytest.raises(PolicyError, match=r"q\.onnx: the model gives a DQN's Q-values"):
        OnnxPolicy(q, action_spec=ActionSpec.discrete(2))


def test_an_out_path_that_is_a_fifo_or_a_symlink_is_left_as_it_was(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import os

    from harness.cli import main

    fifo, link, target = tmp_path / "f.onnx", tmp_path / "l.onnx", tmp_path / "mine.txt"
    os.mkfifo(fifo)
    target.write_text("the user's")
    link.symlink_to(target)
    for out, kind in ((fifo, "a FIFO"), (link, "a symbolic link")):
        argv = ["export-onnx", str(POST_ZIP), "--out", str(out), "--observations", "20"]
        assert main(argv) == 2
        assert f"expected a regular file (or none) to replace, found {kind}" in (
            capsys.readouterr().err
        )
    assert fifo.is_fifo()
    assert link.is_symlink()
    assert target.read_text() == "the user's"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.onnx", "l.onnx", "mine.txt"]
