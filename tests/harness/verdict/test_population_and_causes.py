"""A statement's population and its incomplete rollouts' causes must follow from what it says
(``harness.verdict._checks``), and ``verify`` prints the population in one sentence."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from verdict_runs import ENV, make_run

from harness.cli import main
from harness.verdict import (
    IncompleteRollout,
    SignedTrace,
    Statement,
    VerifiedStatement,
    build_statement,
    decide,
)
from harness.verdict._checks import check_statement

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def signing_key() -> Ed25519PrivateKey:
    return Ed25519PrivateKey.generate()


def _public_pem(key: Ed25519PrivateKey, folder: Path) -> Path:
    path = folder / "rover.pub"
    path.write_bytes(
        key.public_key().public_bytes(
            serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo
        )
    )
    return path


def _with_incomplete(tmp_path: Path, signing_key: Ed25519PrivateKey) -> Statement:
    """A statement of six rollouts, two of them incomplete (a crash, a timeout)."""
    campaign = make_run(tmp_path / "run", signing_key).campaign
    plan = campaign.plan()
    traces = [
        SignedTrace(index=s.index, trace_id=f"rollout-{s.index:05d}", sha256="0" * 64)
        for s in plan[:4]
    ]
    incomplete = [
        IncompleteRollout(
            index=4, seed=plan[4].seed, reason="crashed: worker died", cause="crashed", attempts=3
        ),
        IncompleteRollout(index=5, seed=plan[5].seed, reason="timeout: slow", cause="timeout"),
    ]
    metrics = {"format": "unit", "rules": {"slow": {"satisfied": 3, "n": 4}}}
    results, outcome = decide(campaign.requirements, {"slow": (3, 4)}, incomplete=2)
    return build_statement(
        campaign,
        results=results,
        outcome=outcome,
        metrics=metrics,
        metrics_sha256=hashlib.sha256(b"m").hexdigest(),
        traces=traces,
        incomplete=incomplete,
        batch=1,
        environment=ENV,
    )


def _reasons(document: dict) -> list[str]:
    statement = Statement.model_validate_json(json.dumps(document), strict=True)
    return check_statement(VerifiedStatement(statement, ""))


def test_incomplete_rollouts_are_counted_per_cause_with_their_attempts(
    tmp_path: Path, signing_key: Ed25519PrivateKey
) -> None:
    document = _with_incomplete(tmp_path, signing_key).to_document()
    rollouts = document["predicate"]["rollouts"]
    assert rollouts["incomplete_by_cause"] == {"crashed": 1, "timeout": 1}
    assert [(r["cause"], r.get("attempts")) for r in rollouts["incomplete"]] == [
        ("crashed", 3),
        ("timeout", None),  # one attempt: left out
    ]
    assert _reasons(document) == []


def test_a_cause_that_is_not_the_one_its_reason_names_is_refused(
    tmp_path: Path, signing_key: Ed25519PrivateKey
) -> None:
    document = _with_incomplete(tmp_path, signing_key).to_document()
    document["predicate"]["rollouts"]["incomplete"][0]["cause"] = "stopped"
    document["predicate"]["rollouts"]["incomplete_by_cause"] = {"stopped": 1, "timeout": 1}
    assert _reasons(document) == [
        "incomplete rollout 4: cause stopped, reason 'crashed: worker died'"
    ]


def test_counts_per_cause_that_are_not_the_listed_rollouts_are_refused(
    tmp_path: Path, signing_key: Ed25519PrivateKey
) -> None:
    document = _with_incomplete(tmp_path, signing_key).to_document()
    document["predicate"]["rollouts"]["incomplete_by_cause"] = {"timeout": 2}
    [reason] = _reasons(document)
    assert reason.startswith("rollouts.incomplete_by_cause is {'timeout': 2}")


def test_a_population_the_campaign_does_not_give_is_refused(
    tmp_path: Path, signing_key: Ed25519PrivateKey
) -> None:
    document = _with_incomplete(tmp_path, signing_key).to_document()
    population = document["predicate"]["population"]
    assert population == {
        "declared": False,  # the unit backend declares nothing
        "strategy": "random",
        "size": None,
        "varies": [],
        "fixed": [],
    }
    population["declared"] = True  # claims a single scenario (nothing varies)
    [reason] = _reasons(document)
    assert reason.startswith("population: the verdict says")


def test_verify_says_what_the_claim_is_about(
    tmp_path: Path, signing_key: Ed25519PrivateKey, capsys: pytest.CaptureFixture[str]
) -> None:
    run = make_run(tmp_path / "run", signing_key)
    alone = tmp_path / "alone" / "verdict.json"
    alone.parent.mkdir()
    shutil.copy(run.path / "verdict.json", alone)
    assert main(["verify", str(alone), "--key", str(_public_pem(signing_key, tmp_path))]) == 0
    out = capsys.readouterr().out
    assert (
        "the claim is about a rollout drawn from: what the env draws from the seed is not "
        "declared by the env; the rollouts drawn independently, with replacement\n"
    ) in out


def test_a_verdict_signed_before_populations_says_it_records_none(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    alone = tmp_path / "verdict.json"
    shutil.copy(DATA / "v2-run" / "verdict.json", alone)
    key = Ed25519PrivateKey.from_private_bytes(bytes(range(32)))
    assert main(["verify", str(alone), "--key", str(_public_pem(key, tmp_path))]) == 0
    out = capsys.readouterr().out
    assert "the population the claim is about is not recorded (signed before it was)" in out
