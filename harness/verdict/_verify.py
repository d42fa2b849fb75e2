"""Verify a verdict: its signature and statement, then the run folder's archive behind it.

Run folder layout (``docs/verdict-format.md``): ``verdict.json`` (the DSSE envelope),
``metrics.json``, and ``traces/<trace_id>.parquet`` for every archived trace.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from harness.campaign import Requirement, canonical_json, rollout_seeds
from harness.errors import HarnessError, VerificationError
from harness.verdict._decide import (
    Outcome,
    RequirementResult,
    RequirementStatus,
    decide,
)
from harness.verdict._dsse import IN_TOTO_PAYLOAD_TYPE, Envelope, verify_payload
from harness.verdict._files import file_sha256
from harness.verdict._keys import load_public_key
from harness.verdict._sequential import check_design_record, decide_sequential, is_sequential
from harness.verdict._statement import (
    PREDICATE_TYPE,
    PREDICATE_VERSION,
    STATEMENT_TYPE,
    IncompleteRollout,
    Subject,
    TraceRecord,
    check_sha256,
    check_trace_id,
    trace_manifest_digest,
)

__all__ = [
    "METRICS_FILE",
    "TRACES_DIR",
    "TRACE_SUFFIX",
    "VERDICT_FILE",
    "Reevaluate",
    "RunVerification",
    "VerifiedStatement",
    "trace_path",
    "verify_envelope",
    "verify_run_dir",
]

VERDICT_FILE = "verdict.json"
METRICS_FILE = "metrics.json"
TRACES_DIR = "traces"
TRACE_SUFFIX = ".parquet"

_PREDICATE_FAMILY = PREDICATE_TYPE.rsplit("/", 1)[0] + "/"


def trace_path(run_dir: str | Path, trace_id: str) -> Path:
    """Where a run folder archives one trace: ``traces/<trace_id>.parquet``."""
    return Path(run_dir) / TRACES_DIR / f"{check_trace_id(trace_id, 'trace id')}{TRACE_SUFFIX}"


@dataclass(frozen=True)
class VerifiedStatement:
    """A statement whose signature checked out, with the predicate's key fields typed."""

    statement: Mapping[str, Any]
    keyid: str
    subjects: tuple[Subject, ...]
    outcome: Outcome
    requirements: tuple[RequirementResult, ...]
    incomplete: tuple[IncompleteRollout, ...]
    traces: tuple[TraceRecord, ...]
    trace_manifest_sha256: str
    metrics_sha256: str
    metrics: Mapping[str, Any]
    campaign_digest: str
    campaign: Mapping[str, Any]

    @property
    def predicate(self) -> Mapping[str, Any]:
        return self.statement["predicate"]  # type: ignore[no-any-return]


@dataclass(frozen=True)
class RunVerification:
    """Result of :func:`verify_run_dir`: ``ok`` only when ``reasons`` is empty."""

    ok: bool
    reasons: tuple[str, ...]
    statement: VerifiedStatement | None = None


#: Re-evaluation hook: ``(run_dir, statement) -> mismatch reasons`` (empty when all agree).
Reevaluate = Callable[[Path, VerifiedStatement], Sequence[str]]


def _strict_json(data: bytes, what: str) -> Any:
    def pairs(items: list[tuple[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, value in items:
            if key in out:
                raise VerificationError(f"{what}: duplicate key {key!r}")
            out[key] = value
        return out

    def constant(name: str) -> Any:
        raise VerificationError(f"{what}: expected finite numbers, found {name}")

    try:
        return json.loads(data.decode("utf-8"), object_pairs_hook=pairs, parse_constant=constant)
    except UnicodeDecodeError as err:
        raise VerificationError(f"{what}: expected UTF-8 JSON, found byte {err.start}") from err
    except json.JSONDecodeError as err:
        raise VerificationError(
            f"{what}: invalid JSON at line {err.lineno} column {err.colno}: {err.msg}"
        ) from err


def _field(obj: Any, key: str, kind: type | tuple[type, ...], what: str) -> Any:
    if not isinstance(obj, Mapping) or key not in obj:
        raise VerificationError(f"{what}: expected key {key!r}")
    value = obj[key]
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise VerificationError(f"{what}.{key}: expected {kind}, found {value!r:.60}")
    return value


def _public(key: Ed25519PublicKey | Ed25519PrivateKey | str | Path) -> Ed25519PublicKey:
    if isinstance(key, Ed25519PrivateKey):
        return key.public_key()
    return key if isinstance(key, Ed25519PublicKey) else load_public_key(key)


def verify_envelope(
    envelope_or_path: Mapping[str, Any] | str | Path,
    public_key_or_path: Ed25519PublicKey | Ed25519PrivateKey | str | Path,
) -> VerifiedStatement:
    """Check a verdict's envelope, signature and statement.

    Raises:
        SignatureError: the signature is not valid for this key (with the reason).
        VerificationError: the envelope, payload type, statement or predicate is malformed.
    """
    if isinstance(envelope_or_path, str | Path):
        source = str(envelope_or_path)
        try:
            raw = Path(envelope_or_path).read_bytes()
        except OSError as err:
            raise VerificationError(f"{source}: cannot read verdict: {err.strerror}") from err
        data = _strict_json(raw, source)
    else:
        source, data = "envelope", envelope_or_path
    envelope = Envelope.from_json(data, source=source)
    if envelope.payload_type != IN_TOTO_PAYLOAD_TYPE:
        raise VerificationError(
            f"{source}: payloadType: expected {IN_TOTO_PAYLOAD_TYPE!r}, "
            f"found {envelope.payload_type!r}"
        )
    keyid = verify_payload(envelope, _public(public_key_or_path), source=source)
    statement = _strict_json(envelope.payload, f"{source}: payload")
    return _parse_statement(statement, keyid, source)


def _parse_statement(st: Any, keyid: str, source: str) -> VerifiedStatement:
    what = f"{source}: statement"
    kind = _field(st, "_type", str, what)
    if kind != STATEMENT_TYPE:
        raise VerificationError(f"{what}._type: expected {STATEMENT_TYPE!r}, found {kind!r}")
    ptype = _field(st, "predicateType", str, what)
    if ptype != PREDICATE_TYPE:
        known = "an unsupported version" if ptype.startswith(_PREDICATE_FAMILY) else "unknown"
        raise VerificationError(
            f"{what}.predicateType: expected {PREDICATE_TYPE!r}, found {ptype!r} ({known})"
        )
    pred = _field(st, "predicate", dict, what)
    what = f"{what}.predicate"
    version = _field(pred, "version", int, what)
    if version != PREDICATE_VERSION:
        raise VerificationError(
            f"{what}.version: unsupported predicate version {version}; "
            f"this rover-harness reads version {PREDICATE_VERSION}"
        )
    subjects = []
    for i, s in enumerate(_field(st, "subject", list, f"{source}: statement")):
        digest = _field(s, "digest", dict, f"{source}: subject[{i}]")
        sha = check_sha256(digest.get("sha256"), f"{source}: subject[{i}].digest.sha256")
        subjects.append(Subject(_field(s, "name", str, f"{source}: subject[{i}]"), sha))
    if not subjects:
        raise VerificationError(f"{source}: statement.subject: expected at least one subject")
    try:
        outcome = Outcome(_field(pred, "outcome", str, what))
    except ValueError as err:
        raise VerificationError(f"{what}.outcome: unknown outcome {pred['outcome']!r}") from err
    traces_obj = _field(pred, "traces", dict, what)
    traces = tuple(
        TraceRecord(
            _field(t, "index", int, f"{what}.traces.entries[{i}]"),
            check_trace_id(t.get("trace_id"), f"{what}.traces.entries[{i}].trace_id"),
            check_sha256(t.get("sha256"), f"{what}.traces.entries[{i}].sha256"),
        )
        for i, t in enumerate(_field(traces_obj, "entries", list, f"{what}.traces"))
    )
    metrics = _field(pred, "metrics", dict, what)
    rollouts = _field(pred, "rollouts", dict, what)
    campaign = _field(pred, "campaign", dict, what)
    return VerifiedStatement(
        statement=st,
        keyid=keyid,
        subjects=tuple(subjects),
        outcome=outcome,
        requirements=tuple(
            _parse_result(r, f"{what}.requirements[{i}]")
            for i, r in enumerate(_field(pred, "requirements", list, what))
        ),
        incomplete=tuple(
            IncompleteRollout(
                _field(r, "index", int, f"{what}.rollouts.incomplete[{i}]"),
                _field(r, "seed", int, f"{what}.rollouts.incomplete[{i}]"),
                _field(r, "reason", str, f"{what}.rollouts.incomplete[{i}]"),
            )
            for i, r in enumerate(_field(rollouts, "incomplete", list, f"{what}.rollouts"))
        ),
        traces=traces,
        trace_manifest_sha256=check_sha256(
            _field(traces_obj, "digest", dict, f"{what}.traces").get("sha256"),
            f"{what}.traces.digest.sha256",
        ),
        metrics_sha256=check_sha256(
            _field(metrics, "digest", dict, f"{what}.metrics").get("sha256"),
            f"{what}.metrics.digest.sha256",
        ),
        metrics=_field(metrics, "report", dict, f"{what}.metrics"),
        campaign_digest=check_sha256(
            _field(campaign, "digest", dict, f"{what}.campaign").get("sha256"),
            f"{what}.campaign.digest.sha256",
        ),
        campaign=_field(campaign, "content", dict, f"{what}.campaign"),
    )


def _parse_result(r: Any, what: str) -> RequirementResult:
    try:
        status = RequirementStatus(_field(r, "status", str, what))
    except ValueError as err:
        raise VerificationError(f"{what}.status: unknown status {r['status']!r}") from err
    return RequirementResult(
        rule=_field(r, "rule", str, what),
        threshold=float(_field(r, "threshold", (int, float), what)),
        confidence=float(_field(r, "confidence", (int, float), what)),
        k=_field(r, "k", int, what),
        n=_field(r, "n", int, what),
        lower_bound=float(_field(r, "lower_bound", (int, float), what)),
        status=status,
    )


def _digests(vs: VerifiedStatement) -> list[str]:
    """Digests the predicate states about its own content."""
    reasons = []
    if trace_manifest_digest(vs.traces) != vs.trace_manifest_sha256:
        reasons.append("traces.digest does not match the listed trace entries")
    if hashlib.sha256(canonical_json(vs.campaign)).hexdigest() != vs.campaign_digest:
        reasons.append("campaign.digest does not match the embedded campaign content")
    rules = vs.predicate.get("rules", {})
    text, digest = rules.get("text"), rules.get("digest", {}).get("sha256")
    if not isinstance(text, str) or hashlib.sha256(text.encode()).hexdigest() != digest:
        reasons.append("rules.digest does not match the embedded rule text")
    sampling = vs.predicate.get("sampling", {})
    try:
        seeds = list(rollout_seeds(int(sampling["seed"]), int(sampling["rollouts"])))
    except (KeyError, TypeError, ValueError):
        return [*reasons, "sampling: expected integer seed and rollouts"]
    if sampling.get("seeds") != seeds:
        reasons.append("sampling.seeds are not the seeds the root seed derives")
    return reasons


def _consistency(vs: VerifiedStatement) -> list[str]:
    """Re-derive what the signer derived: digests, requirements and the decision."""
    reasons = _digests(vs)
    wanted = [
        (r.get("rule"), r.get("min_satisfaction"), r.get("confidence"))
        for r in vs.campaign.get("requirements", [])
        if isinstance(r, Mapping)
    ]
    if [(r.rule, r.threshold, r.confidence) for r in vs.requirements] != wanted:
        reasons.append("requirements differ from the campaign's requirements")
    reqs = [Requirement(r.rule, r.threshold, r.confidence) for r in vs.requirements]
    counts = {r.rule: (r.k, r.n) for r in vs.requirements}
    try:
        if is_sequential(vs.predicate):
            planned = int(vs.predicate.get("sampling", {}).get("rollouts", -1))
            reasons += check_design_record(reqs, vs.predicate["design"], planned)
            results, outcome = decide_sequential(
                reqs, counts, vs.predicate["design"], incomplete=len(vs.incomplete)
            )
        else:
            results, outcome = decide(reqs, counts, incomplete=len(vs.incomplete))
    except VerificationError as err:
        return [*reasons, f"requirements cannot be re-decided: {err}"]
    for got, want in zip(vs.requirements, results, strict=True):
        if got.status is not want.status or not math.isclose(
            got.lower_bound, want.lower_bound, rel_tol=1e-9, abs_tol=1e-12
        ):
            reasons.append(
                f"requirement {got.rule!r}: recorded {got.status.value} with lower bound "
                f"{got.lower_bound}, but k={got.k}, n={got.n} give {want.status.value} "
                f"with {want.lower_bound}"
            )
    if outcome is not vs.outcome:
        reasons.append(
            f"outcome {vs.outcome.value} does not follow from the requirements ({outcome.value})"
        )
    return reasons


def _archive(run: Path, vs: VerifiedStatement) -> list[str]:
    reasons = []
    for t in vs.traces:
        path = trace_path(run, t.trace_id)
        try:
            digest = file_sha256(path)
        except OSError:
            reasons.append(f"{path}: archived trace {t.trace_id!r} (rollout {t.index}) is missing")
            continue
        if digest != t.sha256:
            reasons.append(
                f"{path}: trace {t.trace_id!r} changed: sha256 {digest}, verdict lists {t.sha256}"
            )
    listed = {trace_path(run, t.trace_id).name for t in vs.traces}
    folder = run / TRACES_DIR
    extra = (
        sorted(p.name for p in folder.iterdir() if p.name not in listed) if folder.is_dir() else []
    )
    if extra:
        reasons.append(f"{folder}: files not listed in the verdict: {', '.join(extra)}")
    metrics_path = run / METRICS_FILE
    try:
        raw = metrics_path.read_bytes()
    except OSError:
        return [*reasons, f"{metrics_path}: metrics file is missing"]
    digest = hashlib.sha256(raw).hexdigest()
    if digest != vs.metrics_sha256:
        reasons.append(f"{metrics_path}: sha256 {digest}, verdict lists {vs.metrics_sha256}")
    else:
        try:
            if _strict_json(raw, str(metrics_path)) != vs.metrics:
                reasons.append(f"{metrics_path}: differs from the metrics embedded in the verdict")
        except VerificationError as err:
            reasons.append(str(err))
    return reasons


def verify_run_dir(
    run_dir: str | Path,
    public_key: Ed25519PublicKey | Ed25519PrivateKey | str | Path,
    *,
    reevaluate: Reevaluate | None = None,
    policy_path: str | Path | None = None,
) -> RunVerification:
    """Verify ``run_dir/verdict.json`` and every file of the archive it vouches for.

    Checks, in order: the envelope and signature; that the manifest digest and the outcome follow
    from what the predicate lists; every trace file's sha256 (and no unlisted trace files); the
    metrics file's sha256 and content; the policy file's sha256 when ``policy_path`` is given;
    then, when the archive is intact, ``reevaluate(run_dir, statement)`` whose returned mismatch
    reasons fail the verification.
    """
    run = Path(run_dir)
    try:
        vs = verify_envelope(run / VERDICT_FILE, public_key)
    except VerificationError as err:
        return RunVerification(ok=False, reasons=(str(err),))
    reasons = _consistency(vs) + _archive(run, vs)
    if policy_path is not None:
        try:
            digest = file_sha256(policy_path)
        except OSError as err:
            reasons.append(f"{policy_path}: cannot read the policy: {err.strerror}")
        else:
            if all(s.sha256 != digest for s in vs.subjects):
                reasons.append(f"{policy_path}: sha256 {digest} is not the verdict's subject")
    if reevaluate is not None and not reasons:
        try:
            reasons.extend(str(r) for r in reevaluate(run, vs))
        except HarnessError as err:
            reasons.append(f"re-evaluation failed: {err}")
    return RunVerification(ok=not reasons, reasons=tuple(reasons), statement=vs)
