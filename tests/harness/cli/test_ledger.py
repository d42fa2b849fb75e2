"""``rover-harness ledger list|show``: every line verified, dates, outcomes, k/n, run folders."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest

from harness.cli import main
from tests.harness.cli.json_doc import read_document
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


# -- ledger list|show --json ---------------------------------------------------------------------


def ledger_json(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    capsys.readouterr()
    status = main(["ledger", *argv, "--json"])
    out, err = capsys.readouterr()
    return status, out, err


def test_list_json_holds_every_line_its_entries_and_the_counts(
    ledger_night: Night, capsys: pytest.CaptureFixture[str]
) -> None:
    from harness.verdict import file_sha256

    status, out, err = ledger_json(
        capsys, "list", str(ledger_night.ledger), "--key", pub(ledger_night)
    )
    doc = read_document(out, "ledger list", 0)
    assert (status, err) == (0, "")
    (line,) = doc["lines"]
    assert (line["line"], line["valid"], line["reason"]) == (1, True, None)
    (entry,) = line["entries"]
    run = next((ledger_night.root / "runs").glob("a_pre-*"))
    metrics = json.loads((run / "metrics.json").read_text())
    assert entry["checkpoint"] == "a_pre.zip"
    assert entry["policy_sha256"] == file_sha256(ledger_night.ckpts / "a_pre.zip")
    assert entry["outcome"] == "NOT_CERTIFIED"
    assert entry["issued_at"].endswith("Z")
    assert entry["run_folder"] == str(run)
    assert entry["registry"] == {"claim_level": 0.95, "registered_runs": 1}
    counts = {r["rule"]: (r["k"], r["n"]) for r in entry["requirements"]}
    assert counts["timed_completion"] == (0, 2)
    for rule, (k, n) in counts.items():  # the k/n the run's metrics.json holds
        assert (metrics["rules"][rule]["satisfied"], metrics["rules"][rule]["n"]) == (k, n)
    assert (doc["regressions"], doc["checked"], doc["verified"], doc["invalid"]) == ([], 1, 1, [])


@pytest.fixture
def worse_ledger(ledger_night: Night, tmp_path: Path) -> Path:
    """The night's ledger, then a verdict of another checkpoint doing worse on
    dont_linger_near_obstacle (signed with the ledger's key), then a line that is no verdict."""
    from harness.nightly import append_to_ledger
    from harness.verdict import load_private_key
    from tests.harness.cli.forgery import redecide, resign

    ledger = tmp_path / "ledger.intoto.jsonl"
    shutil.copy(ledger_night.ledger, ledger)
    verdict = tmp_path / "verdict.json"
    shutil.copy(next((ledger_night.root / "runs").glob("a_pre-*")) / "verdict.json", verdict)

    def other_and_worse(st: dict[str, Any]) -> None:
        st["subject"][0] = {"name": "b.zip", "digest": {"sha256": "b" * 64}}
        p = st["predicate"]
        counts = {r["rule"]: (r["k"], r["n"]) for r in p["requirements"]}
        counts["dont_linger_near_obstacle"] = (1, 2)
        redecide(p, counts, incomplete=0)

    resign(verdict, load_private_key(ledger_night.key), other_and_worse)
    append_to_ledger(ledger, verdict, load_private_key(ledger_night.key))
    with ledger.open("a") as f:
        f.write('"/dev/zero"\n')
    return ledger


def test_list_json_of_a_regression_and_an_invalid_line_exits_1_with_the_document(
    ledger_night: Night, worse_ledger: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status, out, err = ledger_json(capsys, "list", str(worse_ledger), "--key", pub(ledger_night))
    doc = read_document(out, "ledger list", 1)
    assert (status, err) == (1, "")
    assert [(x["line"], x["valid"]) for x in doc["lines"]] == [(1, True), (2, True), (3, False)]
    assert doc["lines"][1]["entries"][0]["checkpoint"] == "b.zip"
    assert doc["lines"][1]["entries"][0]["run_folder"] is None  # no run folder holds it
    reason = "breaks the chain: expected a DSSE envelope object"
    assert doc["lines"][2]["reason"].startswith(reason)
    assert doc["lines"][2]["entries"] == []
    (regression,) = doc["regressions"]
    assert regression["rule"] == "dont_linger_near_obstacle"
    assert regression["before"]["line"] == 1
    assert regression["before"]["checkpoint"] == "a_pre.zip"
    assert regression["after"] == {"line": 2, "checkpoint": "b.zip", "policy_sha256": "b" * 64}
    assert (regression["was"]["k"], regression["now"]["k"]) == (2, 1)
    assert (doc["checked"], doc["verified"]) == (3, 2)
    assert doc["invalid"] == [{"line": 3, "reason": doc["lines"][2]["reason"]}]


def test_show_json_holds_the_chosen_verdict_in_full_and_the_invalid_lines_on_stderr(
    ledger_night: Night, worse_ledger: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from harness.provenance import code_identity

    status, out, err = ledger_json(capsys, "show", str(worse_ledger), "--key", pub(ledger_night))
    doc = read_document(out, "ledger show", 1)
    assert status == 1
    assert "INVALID line 3: breaks the chain" in err
    entry = doc["entry"]
    assert (entry["line"], entry["checkpoint"], entry["code"]) == (
        2,
        "b.zip",
        code_identity().digest,
    )
    dont_linger = next(r for r in entry["requirements"] if r["rule"] == "dont_linger_near_obstacle")
    assert (dont_linger["k"], dont_linger["n"], dont_linger["threshold"]) == (1, 2, 0.5)
    assert len(doc["regressions"]) == 1
    status, out, _ = ledger_json(
        capsys, "show", str(worse_ledger), "--key", pub(ledger_night), "--line", "1"
    )
    assert read_document(out, "ledger show", 1)["entry"]["checkpoint"] == "a_pre.zip"


def test_json_of_a_missing_ledger_prints_nothing_on_stdout(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = str(tmp_path / "missing.intoto.jsonl")
    for action in ("list", "show"):
        status, out, err = ledger_json(capsys, action, missing, "--key", str(tmp_path / "k.pub"))
        assert (status, out) == (2, "")
        assert "no such ledger" in err
