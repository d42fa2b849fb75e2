"""harness.verdict._statement: provenance, subjects and the checks build_statement makes."""

from __future__ import annotations

import hashlib
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from pydantic import ValidationError
from verdict_runs import ENV, make_run

import harness
from harness._files import canonical_json
from harness.campaign import load_campaign
from harness.errors import PolicyError, VerificationError
from harness.provenance import code_identity
from harness.verdict import (
    SignedTrace,
    Statement,
    build_statement,
    collect_environment,
    decide,
    git_commit,
    policy_subject,
)

SHA = "ab" * 32


def test_git_commit_inside_and_outside_a_repository(tmp_path: Path) -> None:
    repo = Path(harness.__file__).parent
    inside = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True)
    expected = inside.stdout.decode().strip() if inside.returncode == 0 else None
    assert git_commit(repo) == expected
    assert git_commit(tmp_path) is None


def test_environment_reads_versions_without_importing_heavy_packages() -> None:
    code = (
        "import json, sys\n"
        "from harness.verdict import collect_environment\n"
        "env = collect_environment()\n"
        "print(json.dumps([env.model_dump(), [m for m in ('torch', 'ray', 'pybullet') "
        "if m in sys.modules]]))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    env, imported = json.loads(out.stdout)
    assert imported == []
    assert env["packages"]["numpy"] == __import__("numpy").__version__
    assert env["python"] == ".".join(map(str, sys.version_info[:3]))
    assert set(collect_environment().packages) >= {"torch", "ray", "pybullet", "stable-baselines3"}


def test_callable_policy_subject_is_its_whole_package(tmp_path: Path) -> None:
    (tmp_path / "c.yaml").write_text(
        "schema: 1\nname: c\npolicy: {kind: callable, target: 'json.decoder:JSONDecoder'}\n"
        "scenario: {backend: a/b}\nsampling: {rollouts: 1, seed: 0}\nspecs: {file: r.yaml}\n"
        "requirements: [{rule: x, min_satisfaction: 0.5}]\n"
    )
    campaign = load_campaign(tmp_path / "c.yaml")
    subject = policy_subject(campaign)
    package = Path(json.decoder.__file__).parent
    lines = [
        f"{hashlib.sha256(f.read_bytes()).hexdigest()}  {f.relative_to(package).as_posix()}\n"
        for f in sorted(package.rglob("*"), key=lambda f: f.relative_to(package).as_posix())
        if f.is_file() and "__pycache__" not in f.parts
    ]
    assert subject.name == "json.decoder:JSONDecoder"
    assert subject.sha256 == hashlib.sha256("".join(lines).encode()).hexdigest()
    missing = load_campaign(tmp_path / "c.yaml", ["policy.target=no_such_module_x:f"])
    with pytest.raises(PolicyError, match="no_such_module_x"):
        policy_subject(missing)
    gone = load_campaign(tmp_path / "c.yaml", ["policy={kind: torchscript, path: gone.pt}"])
    with pytest.raises(PolicyError, match=r"gone\.pt"):
        policy_subject(gone)


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    return make_run(tmp_path_factory.mktemp("st") / "run", Ed25519PrivateKey.generate()).campaign


def _build(campaign, **changes):  # type: ignore[no-untyped-def]
    results, outcome = decide(campaign.requirements, {"slow": (1, 1)}, incomplete=5)
    args = {
        "results": results,
        "outcome": outcome,
        "metrics": {"a": 1},
        "metrics_sha256": SHA,
        "traces": [SignedTrace(index=0, trace_id="rollout-0", sha256=SHA)],
        "environment": ENV,
        "batch": 4,
    }
    args.update(changes)
    return build_statement(campaign, **args)


def test_build_statement_records_what_it_is_given(campaign) -> None:  # type: ignore[no-untyped-def]
    st = _build(campaign, issued_at="2026-12-13T21:00:00Z", weights={"slow": 2.0})
    p = st.to_document()["predicate"]
    assert p["issued_at"] == "2026-12-13T21:00:00Z"
    assert p["rules"]["weights"] == {"slow": 2.0}
    assert p["metrics"] == {"digest": {"sha256": SHA}, "report": {"a": 1}}
    assert p["rollouts"] == {"planned": 6, "complete": 1, "incomplete": []}
    assert p["execution"] == {"batch": 4}
    assert p["code"] == code_identity().model_dump()
    assert "design" not in p  # a fixed design has none (absent, not null)
    assert p["campaign"]["source"]["text"] == campaign.source.read_text()
    assert "registry" not in p
    assert "earlier_runs" not in p
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", _build(campaign).predicate.issued_at)


def test_the_campaign_file_must_still_give_the_campaign(campaign, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    edited = campaign.source.read_bytes().replace(b"rollouts: 6", b"rollouts: 7")
    with pytest.raises(VerificationError, match="changed since it was loaded"):
        _build(campaign, campaign_bytes=edited)
    same = campaign.source.read_bytes().replace(b"seed: 7}", b"seed: 7 }")  # reformatted only
    assert _build(campaign, campaign_bytes=same).predicate.campaign.source.text.endswith(
        same.decode().splitlines()[-1] + "\n"
    )


def _trace(index: int, trace_id: str) -> SignedTrace:
    return SignedTrace(index=index, trace_id=trace_id, sha256=SHA)


@pytest.mark.parametrize(
    ("changes", "fragment"),
    [
        ({"metrics_sha256": "xyz"}, r"Digest\.sha256: expected a string matching pattern"),
        ({"traces": [_trace(0, "a"), _trace(0, "b")]}, "unique"),
        ({"metrics": {"x": float("nan")}}, "finite JSON"),
        ({"metrics": {"x": object()}}, "finite JSON"),
        ({"batch": 0}, r"ExecutionRecord\.batch: expected greater than or equal to 1, found 0"),
    ],
)
def test_build_statement_refuses_bad_input(campaign, changes, fragment: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(VerificationError, match=fragment):
        _build(campaign, **changes)


@pytest.mark.parametrize(
    ("trace_id", "sha256", "field"), [("../etc/passwd", SHA, "trace_id"), ("a", "0", "sha256")]
)
def test_a_signed_trace_is_checked_when_built(trace_id: str, sha256: str, field: str) -> None:
    with pytest.raises(ValidationError, match=field):
        SignedTrace(index=0, trace_id=trace_id, sha256=sha256)


DATA = Path(__file__).parent / "data"


@pytest.mark.parametrize("name", ["v2-sequential-statement.json", "v2-incomplete-statement.json"])
def test_statements_written_before_the_models_read_back_to_the_same_bytes(name: str) -> None:
    """Statements signed by the code before this model (a sequential design, incomplete
    rollouts, earlier runs) validate, and dump to exactly the bytes that were signed."""
    raw = (DATA / name).read_bytes()
    statement = Statement.model_validate_json(raw, strict=True)
    assert canonical_json(statement.to_document()) == raw
    assert (statement.predicate.design is not None) is ("sequential" in name)
