"""The README's main job: the shipped pre and post campaigns, run and verified as demo.sh does."""

from __future__ import annotations

from pathlib import Path

import pytest

from harness.cli import main
from harness.verdict import generate_keypair

pytestmark = [pytest.mark.slow, pytest.mark.ray, pytest.mark.pybullet, pytest.mark.train]

ROOT = Path(__file__).resolve().parents[2]


def test_the_main_job_certifies_post_not_pre_and_both_verify(tmp_path: Path, capsys) -> None:
    keys = generate_keypair(tmp_path / "keys")
    expected = {"turtlebot_cert": 1, "turtlebot_cert_post": 0}  # NOT_CERTIFIED, CERTIFIED
    for name, status in expected.items():
        out = tmp_path / name
        argv = ["run", str(ROOT / "campaigns" / f"{name}.yaml"), "--out", str(out), "--quiet"]
        assert main([*argv, "--key", str(keys.private_path)]) == status
        capsys.readouterr()
        assert main(["verify", str(out), "--key", str(keys.public_path)]) == 0
        assert capsys.readouterr().out.startswith(f"VALID   {out}")
