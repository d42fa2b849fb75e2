"""Nightly certification: new checkpoints are certified once, the ledger is verified."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from harness.cli import main
from harness.errors import VerificationError
from harness.nightly import read_ledger
from harness.verdict import generate_keypair, load_public_key

ROOT = Path(__file__).resolve().parents[2]
CAMPAIGN = ROOT / "campaigns" / "turtlebot_cert.yaml"
SMALL = ["--set", "sampling.rollouts=2", "--set", "scenario.params.max_steps=30"]

pytestmark = [pytest.mark.pybullet, pytest.mark.train]


@pytest.fixture
def setup(tmp_path: Path) -> tuple[Path, Path, list[str]]:
    ckpts = tmp_path / "checkpoints"
    ckpts.mkdir()
    shutil.copy(ROOT / "models" / "turtlebot3_pre.zip", ckpts / "a_pre.zip")
    shutil.copy(ROOT / "models" / "turtlebot3_post.zip", ckpts / "b_post.zip")
    key = generate_keypair(tmp_path / "key").private_path
    ledger = tmp_path / "ledger.intoto.jsonl"
    argv = ["nightly", str(CAMPAIGN), "--checkpoints", str(ckpts), "--ledger", str(ledger)]
    argv += ["--out", str(tmp_path / "runs"), "--key", str(key), "--executor", "inprocess"]
    return ckpts, ledger, [*argv, *SMALL]


def test_each_new_checkpoint_is_certified_once(
    setup: tuple[Path, Path, list[str]], capsys: pytest.CaptureFixture[str]
) -> None:
    ckpts, ledger, argv = setup
    key = Path(argv[argv.index("--key") + 1])
    status = main(argv)
    assert status in (0, 1, 3)
    entries = read_ledger(ledger, load_public_key(key))
    assert [Path(e.policy).name for e in entries] == ["a_pre.zip", "b_post.zip"]
    assert len({e.policy_sha256 for e in entries}) == 2
    assert "2 new checkpoints" in capsys.readouterr().out

    # Same bytes under a new name: already certified, nothing runs; the ledger is unchanged.
    shutil.copy(ckpts / "a_pre.zip", ckpts / "c_copy.zip")
    before = ledger.read_bytes()
    assert main(argv) == 0
    assert "0 new checkpoints" in capsys.readouterr().out
    assert ledger.read_bytes() == before


def test_a_tampered_ledger_line_stops_the_job(
    setup: tuple[Path, Path, list[str]], capsys: pytest.CaptureFixture[str]
) -> None:
    ckpts, ledger, argv = setup
    (ckpts / "b_post.zip").unlink()
    main(argv)
    envelope = json.loads(ledger.read_text().splitlines()[0])
    envelope["payload"] = envelope["payload"][:-8] + "AAAAAAA="
    ledger.write_text(json.dumps(envelope) + "\n")
    key = Path(argv[argv.index("--key") + 1])
    with pytest.raises(VerificationError, match=r"ledger.intoto.jsonl:1: not a valid verdict"):
        read_ledger(ledger, load_public_key(key))
    capsys.readouterr()
    assert main(argv) == 2
    assert "ledger.intoto.jsonl:1" in capsys.readouterr().err
