"""harness.verdict._verify: a verdict checks out, and any changed byte is caught with a reason."""

from __future__ import annotations

import base64
import hashlib
import json
import shutil
from pathlib import Path

import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from verdict_runs import Run, make_run

from harness._files import canonical_json
from harness.errors import SignatureError, VerificationError
from harness.metrics import evaluate
from harness.rules import load_rules
from harness.traces import read_parquet
from harness.verdict import (
    PREDICATE_TYPE,
    STATEMENT_TYPE,
    Outcome,
    VerifiedStatement,
    keyid,
    sign_statement,
    trace_manifest_digest,
    verify_envelope,
    verify_run_dir,
    write_verdict,
)


@pytest.fixture(scope="module")
def signing_key() -> Ed25519PrivateKey:
    return Ed25519PrivateKey.generate()


@pytest.fixture
def run(tmp_path: Path, signing_key: Ed25519PrivateKey) -> Run:
    return make_run(tmp_path / "run", signing_key)


def test_statement_layout(run: Run) -> None:
    vs = verify_envelope(run.path / "verdict.json", run.key.public_key())
    payload = base64.b64decode(run.envelope["payload"])  # type: ignore[arg-type]
    st = json.loads(payload)
    assert st["_type"] == STATEMENT_TYPE
    assert st["predicateType"] == PREDICATE_TYPE
    assert canonical_json(vs.statement.to_document()) == payload
    assert vs.keyid == keyid(run.key.public_key())
    (subject,) = vs.subjects
    assert subject.name == "policy.pt"
    assert subject.sha256 == hashlib.sha256((run.path / "policy.pt").read_bytes()).hexdigest()
    p = st["predicate"]
    assert p["version"] == 2
    assert p["campaign"]["digest"]["sha256"] == run.campaign.digest
    assert p["campaign"]["content"] == run.campaign.model_dump(mode="json")
    assert p["rules"]["text"] == (run.path / "rules.yaml").read_text()
    assert p["sampling"]["seeds"] == [r.seed for r in run.campaign.plan()]
    assert p["scenario"]["backend"] == "unit/slow"
    assert p["environment"]["packages"] == {"numpy": "2.0.0", "torch": None}
    assert p["harness"]["version"]
    assert len(vs.traces) == 6
    assert p["traces"]["digest"]["sha256"] == trace_manifest_digest(vs.traces)
    (req,) = vs.requirements
    assert (req.rule, req.threshold, req.confidence, req.k, req.n) == ("slow", 0.5, 0.9, 4, 6)
    assert vs.outcome is Outcome(p["outcome"])


def test_verify_accepts_a_mapping_and_only_the_canonical_base64(run: Run) -> None:
    env = dict(run.envelope)
    assert isinstance(verify_envelope(env, run.key.public_key()), VerifiedStatement)
    payload = base64.b64decode(env["payload"])  # type: ignore[arg-type]
    env["payload"] = base64.urlsafe_b64encode(payload).decode().rstrip("=")
    with pytest.raises(VerificationError, match="standard padded base64"):
        verify_envelope(env, run.key.public_key())


def test_wrong_key_is_a_signature_error(run: Run) -> None:
    with pytest.raises(SignatureError, match="no signature by key"):
        verify_envelope(run.path / "verdict.json", Ed25519PrivateKey.generate().public_key())
    env = dict(run.envelope)
    env["signatures"] = [{"keyid": "", "sig": env["signatures"][0]["sig"]}]  # type: ignore[index]
    with pytest.raises(SignatureError, match="invalid signature"):
        verify_envelope(env, Ed25519PrivateKey.generate().public_key())


def test_every_flipped_byte_of_the_verdict_fails(run: Run) -> None:
    path = run.path / "verdict.json"
    good = path.read_bytes()
    public = run.key.public_key()
    # Every byte of the envelope's frame and signature, and every 11th byte of the payload.
    positions = sorted({*range(120), *range(0, len(good), 11), *range(len(good) - 200, len(good))})
    for i in positions:
        for mask in (0x01, 0x20):
            bad = bytearray(good)
            bad[i] ^= mask
            path.write_bytes(bytes(bad))
            with pytest.raises(VerificationError) as err:
                verify_envelope(path, public)
            assert str(err.value), f"byte {i} ^ {mask:#x} gave no reason"
    path.write_bytes(good)
    assert verify_run_dir(run.path, public).ok


def test_run_dir_verifies(run: Run) -> None:
    result = verify_run_dir(run.path, run.key.public_key(), policy_path=run.path / "policy.pt")
    assert result.ok, result.reasons
    assert result.reasons == ()
    assert result.statement is not None


@pytest.mark.parametrize("position", [0, 7, 100, 400, -17, -1])
def test_a_flipped_byte_in_an_archived_trace_fails(run: Run, position: int) -> None:
    path = run.path / "traces" / "rollout-00003.parquet"
    data = bytearray(path.read_bytes())
    data[position] ^= 0x01
    path.write_bytes(bytes(data))
    result = verify_run_dir(run.path, run.key.public_key())
    assert not result.ok
    assert any("rollout-00003" in r and "changed" in r for r in result.reasons)


def test_missing_extra_and_metrics_tampering_are_reported(run: Run) -> None:
    (run.path / "traces" / "rollout-00001.parquet").unlink()
    shutil.copy(run.path / "traces" / "rollout-00000.parquet", run.path / "traces" / "x.parquet")
    metrics = run.path / "metrics.json"
    metrics.write_bytes(metrics.read_bytes().replace(b'"n": 6', b'"n": 7'))
    reasons = verify_run_dir(run.path, run.key.public_key()).reasons
    assert any("rollout-00001" in r and "missing" in r for r in reasons)
    assert any("not listed" in r and "x.parquet" in r for r in reasons)
    assert any("metrics.json" in r and "sha256" in r for r in reasons)


def test_wrong_policy_file_is_reported(run: Run, tmp_path: Path) -> None:
    other = tmp_path / "other.pt"
    other.write_bytes(b"another policy")
    reasons = verify_run_dir(run.path, run.key.public_key(), policy_path=other).reasons
    assert any("not the verdict's subject" in r for r in reasons)


def test_a_resigned_but_inconsistent_outcome_is_caught(run: Run) -> None:
    st = json.loads(base64.b64decode(run.envelope["payload"]))  # type: ignore[arg-type]
    st["predicate"]["outcome"] = (
        "not_certified" if st["predicate"]["outcome"] == "certified" else "certified"
    )
    write_verdict(run.path / "verdict.json", sign_statement(st, run.key))
    reasons = verify_run_dir(run.path, run.key.public_key()).reasons
    assert any("does not follow from the requirements" in r for r in reasons)


@pytest.mark.parametrize(
    ("edit", "fragment"),
    [
        (lambda p: p["campaign"]["content"].update(name="other"), "campaign.digest"),
        (lambda p: p["rules"].update(text="rules: []"), "rules.digest"),
        (lambda p: p["sampling"]["seeds"].reverse(), "sampling.seeds"),
        (lambda p: p["traces"]["entries"].pop(), "traces.digest"),
        (lambda p: p["requirements"][0].update(threshold=0.1), "requirements: the verdict says"),
        (lambda p: p["requirements"][0].update(k=6), "recorded failed"),
    ],
)
def test_resigned_predicates_must_be_self_consistent(run: Run, edit, fragment: str) -> None:  # type: ignore[no-untyped-def]
    st = json.loads(base64.b64decode(run.envelope["payload"]))  # type: ignore[arg-type]
    edit(st["predicate"])
    write_verdict(run.path / "verdict.json", sign_statement(st, run.key))
    reasons = verify_run_dir(run.path, run.key.public_key()).reasons
    assert any(fragment in r for r in reasons), reasons


def _reevaluate(run_dir: Path, vs: VerifiedStatement) -> list[str]:
    """Re-evaluate the archived traces against the archived rules; compare with the verdict."""
    rules = load_rules(run_dir / "rules.yaml")
    traces = [read_parquet(run_dir / "traces" / f"{t.trace_id}.parquet") for t in vs.traces]
    matrix = evaluate(rules, traces)
    out = []
    for req in vs.requirements:
        k = int(matrix.satisfied[:, list(matrix.rule_ids).index(req.rule)].sum())
        if k != req.k:
            out.append(f"rule {req.rule}: re-evaluation gives k={k}, verdict says {req.k}")
    return out


def test_reevaluation_hook_mismatches_fail(run: Run) -> None:
    assert verify_run_dir(run.path, run.key.public_key(), reevaluate=_reevaluate).ok
    rules = run.path / "rules.yaml"
    rules.write_text(rules.read_text().replace("speed < 1.0", "speed < 0.5"))
    result = verify_run_dir(run.path, run.key.public_key(), reevaluate=_reevaluate)
    assert not result.ok
    assert any("re-evaluation gives" in r for r in result.reasons)


@pytest.mark.parametrize(
    ("edit", "fragment"),
    [
        (lambda st: st.update(_type="https://in-toto.io/Statement/v0.1"), "_type"),
        (lambda st: st.update(predicateType=PREDICATE_TYPE[:-1] + "2"), "unsupported version"),
        (lambda st: st.update(predicateType="https://example.com/x"), "unknown"),
        (lambda st: st["predicate"].update(version=3), "unsupported predicate version 3"),
        (lambda st: st["predicate"].update(version=1), "lack the code identity"),
        (
            lambda st: st.update(subject=[]),
            r"subject: expected a list with at least 1 item",
        ),
        (
            lambda st: st["predicate"].update(outcome="great"),
            "predicate.outcome: expected one of certified, not_",
        ),
        (
            lambda st: st["predicate"]["traces"]["entries"][0].update(trace_id="../x"),
            r"traces.entries\[0\].trace_id",
        ),
    ],
)
def test_statements_we_do_not_read_are_refused(run: Run, edit, fragment: str) -> None:  # type: ignore[no-untyped-def]
    st = json.loads(base64.b64decode(run.envelope["payload"]))  # type: ignore[arg-type]
    edit(st)
    with pytest.raises(VerificationError, match=fragment):
        verify_envelope(sign_statement(st, run.key), run.key)  # type: ignore[arg-type]


def test_wrong_payload_type_and_duplicate_keys(run: Run) -> None:
    env = dict(run.envelope)
    env["payloadType"] = "application/json"
    with pytest.raises(VerificationError, match="payloadType"):
        verify_envelope(env, run.key.public_key())
    path = run.path / "verdict.json"
    text = path.read_text()
    path.write_text(text.replace('"payloadType"', '"payload": "e30=", "payloadType"', 1))
    with pytest.raises(VerificationError, match="duplicate key 'payload'"):
        verify_envelope(path, run.key.public_key())


def test_missing_verdict_is_a_reason(tmp_path: Path, run: Run) -> None:
    result = verify_run_dir(tmp_path, run.key.public_key())
    assert not result.ok
    assert "cannot read verdict" in result.reasons[0]


DATA = Path(__file__).parent / "data"


def test_a_run_written_before_the_models_still_verifies(tmp_path: Path) -> None:
    """A run folder signed by the code before the statement models (key: bytes 0..31)."""
    run = tmp_path / "run"
    shutil.copytree(DATA / "v2-run", run)
    key = Ed25519PrivateKey.from_private_bytes(bytes(range(32)))
    result = verify_run_dir(run, key.public_key(), reevaluate=_reevaluate)
    assert result.ok, result.reasons
    assert result.statement is not None
    assert result.statement.outcome is Outcome.NOT_CERTIFIED  # 4 of 6 at 0.9
    payload = base64.b64decode(json.loads((run / "verdict.json").read_bytes())["payload"])
    assert canonical_json(result.statement.statement.to_document()) == payload
