"""``rover-harness ledger list|show``: every line verified, dates, outcomes, k/n, run folders."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from harness.cli import main
from tests.harness.test_nightly import ROOT, Night

pytestmark = [pytest.mark.pybullet, pytest.mark.train]


@pytest.fixture(scope="module")
def ledger_night(tmp_path_factory: pytest.TempPathFactory) -> Night:
    from harness.verdict import generate_keypair

    night = Night(tmp_path_factory.mktemp("ledger"))
    night.ckpts.mkdir()
    shutil.copy(ROOT / "models" / "turtlebot3_pre.zip", night.ckpts / "a_pre.zip")
    shutil.copy(ROOT / "specs" / "turtlebot3.yaml", night.rules)
    generate_keypair(night.key.parent)
    assert main(night.argv()) == 1
    return night


def pub(night: Night) -> str:
    return str(night.key.with_suffix(".pub"))


def test_list_prints_date_checkpoint_outcome_counts_and_run_folder(
    ledger_night: Night, capsys: pytest.CaptureFixture[str]
) -> None:
    capsys.readouterr()
    assert main(["ledger", "list", str(ledger_night.ledger), "--key", pub(ledger_night)]) == 0
    out = capsys.readouterr().out.splitlines()
    run = next((ledger_night.root / "runs").glob("a_pre-*"))
    assert out[0].split()[0] == "1"
    issued = out[0].split()[1]
    assert issued.startswith("20")
    assert issued.endswith("Z")
    assert "'a_pre.zip' (b86dd08b24ba)" in out[0]
    assert "NOT_CERTIFIED" in out[0]
    assert "timed_completion 0/2, dont_linger_near_obstacle 2/2" in out[0]
    assert "claim level 0.95 (1 registered run(s))" in out[0]
    assert out[0].endswith(str(run))
    assert out[-1] == "1 lines checked: 1 verdicts verified, 0 invalid lines, 0 regressions"


def test_show_prints_every_requirement_and_the_digests_of_the_key(
    ledger_night: Night, capsys: pytest.CaptureFixture[str]
) -> None:
    from harness.provenance import code_identity

    capsys.readouterr()
    argv = ["ledger", "show", str(ledger_night.ledger), "--key", pub(ledger_night), "--line", "1"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert f"code        {code_identity().digest}" in out
    assert "  timed_completion 0/2 lower bound 0.000 at 95% vs 0.5: failed" in out
    assert "checkpoint  'a_pre.zip' (sha256 b86dd08b24ba" in out
    assert "registry    claim level 0.95 (1 registered run(s))" in out


def test_a_line_that_does_not_verify_is_listed_invalid_and_fails_the_command(
    ledger_night: Night, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    forged = tmp_path / "ledger.intoto.jsonl"
    good = ledger_night.ledger.read_text().splitlines()[0]
    envelope = json.loads(good)
    envelope["signatures"][0]["sig"] = "A" * 86 + "=="
    forged.write_text(good + "\n" + json.dumps(envelope) + "\n" + '"/dev/zero"\n')
    capsys.readouterr()
    assert main(["ledger", "list", str(forged), "--key", pub(ledger_night)]) == 1
    captured = capsys.readouterr()
    assert "   2  INVALID  breaks the chain: " in captured.out
    assert "invalid signature" in captured.out
    assert "   3  INVALID  breaks the chain: expected a DSSE envelope object" in captured.out
    assert "3 lines checked: 1 verdicts verified, 2 invalid lines" in captured.out


def test_a_ledger_that_is_not_a_regular_file_is_refused(
    ledger_night: Night, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    link = tmp_path / "zero.intoto.jsonl"
    link.symlink_to("/dev/zero")
    assert main(["ledger", "list", str(link), "--key", pub(ledger_night)]) == 2
    assert "found a character device" in capsys.readouterr().err
