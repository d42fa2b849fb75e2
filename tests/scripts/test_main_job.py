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
    # the collision requirement (docs/reproduction.md): pre collides in 11 of the 100 rollouts,
    # post in 12, which meets θ 0.8 at 95 % (lower bound 0.813); the paper's rules decide pre
    import base64
    import json

    for name, (k, status) in {
        "turtlebot_cert": (89, "passed"),
        "turtlebot_cert_post": (88, "passed"),
    }.items():
        doc = json.loads((tmp_path / name / "verdict.json").read_text())
        predicate = json.loads(base64.b64decode(doc["payload"]))["predicate"]
        req = {r["rule"]: r for r in predicate["requirements"]}["no_collision"]
        assert (req["k"], req["n"], req["threshold"], req["status"]) == (k, 100, 0.8, status)
        assert round(req["lower_bound"], 3) == (0.824 if k == 89 else 0.813)
        assert predicate["metrics"]["report"]["outcomes"]["collision"] == 100 - k
