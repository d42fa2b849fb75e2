"""Verify a verdict: its signature and statement, then the run folder's archive behind it.

Run folder layout (``docs/verdict-format.md``): ``verdict.json`` (the DSSE envelope),
``metrics.json``, ``traces/<trace_id>.parquet`` for every archived trace, and the folders
``manifest.json`` lists as attached to a trace (``traces/<trace_id>.rosbag2/``: a rosbag2).
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey
from pydantic import ValidationError

from harness import _runfolder as runfolder
from harness._files import MAX_TRACE_BYTES, load_json, read_regular, render_json
from harness._validation import summary
from harness.errors import HarnessError, PolicyError, TraceFileError, VerificationError
from harness.verdict._checks import check_statement
from harness.verdict._dsse import IN_TOTO_PAYLOAD_TYPE, read_envelope, verify_payload
from harness.verdict._keys import load_public_key
from harness.verdict._statement import (
    PREDICATE_TYPE,
    PREDICATE_VERSION,
    STATEMENT_TYPE,
    Statement,
    VerifiedStatement,
    check_trace_id,
)

__all__ = [
    "RUN_FILES",
    "Reevaluate",
    "RunVerification",
    "missing_run_files",
    "read_trace",
    "read_unverified",
    "trace_path",
    "verify_envelope",
    "verify_run_dir",
    "verify_verdict",
]

if TYPE_CHECKING:
    from harness.traces import Trace

_PREDICATE_FAMILY = PREDICATE_TYPE.rsplit("/", 1)[0] + "/"


def trace_path(run_dir: str | Path, trace_id: str) -> Path:
    """Where a run folder archives one trace: ``traces/<trace_id>.parquet``."""
    return Path(run_dir) / runfolder.trace_file(check_trace_id(trace_id, "trace id"))


def read_trace(run_dir: str | Path, trace_id: str, *, samples: int | None = None) -> Trace:
    """The archived trace ``trace_id``, read inside the run folder without following a link;
    ``samples``: the most rows it may hold (``harness.traces.max_samples`` of its campaign).

    Raises:
        VerificationError: ``trace_id`` is not a trace id (it names no file under ``traces/``).
        TraceFileError: the file is missing, a link, FIFO or device (refused, never followed),
            or not a rover trace.
    """
    from harness.traces import read_parquet

    rel = runfolder.trace_file(check_trace_id(trace_id, "trace id"))
    path = Path(run_dir) / rel
    try:
        with runfolder.RunFolder.open(run_dir) as folder:
            data = folder.read(rel, max_bytes=MAX_TRACE_BYTES, what="a trace")
    except OSError as err:
        raise TraceFileError(f"{path}: cannot read the trace: {err.strerror or err}") from err
    return (
        read_parquet(path, data) if samples is None else read_parquet(path, data, samples=samples)
    )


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
        return load_json(data.decode("utf-8"), object_pairs_hook=pairs, parse_constant=constant)
    except UnicodeDecodeError as err:
        raise VerificationError(f"{what}: expected UTF-8 JSON, found byte {err.start}") from err
    except json.JSONDecodeError as err:
        raise VerificationError(
            f"{what}: invalid JSON at line {err.lineno} column {err.colno}: {err.msg}"
        ) from err


def _public(key: Ed25519PublicKey | Ed25519PrivateKey | str | Path) -> Ed25519PublicKey:
    if isinstance(key, Ed25519PrivateKey):
        return key.public_key()
    return key if isinstance(key, Ed25519PublicKey) else load_public_key(key)


def _read(path: str | Path) -> Any:
    """A verdict file as strict JSON."""
    try:
        raw = read_regular(path, what="a verdict")
    except OSError as err:
        raise VerificationError(f"{path}: cannot read verdict: {err.strerror or err}") from err
    return _strict_json(raw, str(path))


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
        source, data = str(envelope_or_path), _read(envelope_or_path)
    else:
        source, data = "envelope", envelope_or_path
    envelope = read_envelope(data, source=source)
    if envelope.payloadType != IN_TOTO_PAYLOAD_TYPE:
        raise VerificationError(
            f"{source}: payloadType: expected {IN_TOTO_PAYLOAD_TYPE!r}, "
            f"found {envelope.payloadType!r}"
        )
    keyid = verify_payload(envelope, _public(public_key_or_path), source=source)
    return _parse_statement(envelope.payload, keyid, source)


def read_unverified(path: str | Path) -> VerifiedStatement:
    """Read a verdict's statement WITHOUT checking its signature (for reproduction tools that
    say so; ``keyid`` is empty). The schema is still checked.

    Raises:
        VerificationError: the file is not a well-formed verdict.
    """
    envelope = read_envelope(_read(path), source=str(path))
    return _parse_statement(envelope.payload, "", str(path))


def _parse_statement(payload: bytes, keyid: str, source: str) -> VerifiedStatement:
    """The statement of a payload: its type and version first (each with its own message),
    then the whole schema."""
    document = _strict_json(payload, f"{source}: payload")
    what = f"{source}: statement"
    head = document if isinstance(document, dict) else {}
    kind, ptype = head.get("_type"), head.get("predicateType")
    if kind != STATEMENT_TYPE:
        raise VerificationError(f"{what}._type: expected {STATEMENT_TYPE!r}, found {kind!r}")
    if ptype != PREDICATE_TYPE:
        family = isinstance(ptype, str) and ptype.startswith(_PREDICATE_FAMILY)
        raise VerificationError(
            f"{what}.predicateType: expected {PREDICATE_TYPE!r}, found {ptype!r} "
            f"({'an unsupported version' if family else 'unknown'})"
        )
    version = head["predicate"].get("version") if isinstance(head.get("predicate"), dict) else None
    if version != PREDICATE_VERSION:
        v1 = " (version 1 verdicts lack the code identity and the campaign file: re-run)"
        raise VerificationError(
            f"{what}.predicate.version: unsupported predicate version {version!r}; "
            f"this rover-harness reads version {PREDICATE_VERSION}" + (v1 if version == 1 else "")
        )
    try:
        statement = Statement.model_validate_json(payload, strict=True)
    except ValidationError as err:
        raise VerificationError(
            f"{source}: the signed statement does not follow the predicate schema: "
            + summary(err, Statement)
        ) from err
    return VerifiedStatement(statement, keyid)


def _archive(run: Path, vs: VerifiedStatement) -> list[str]:
    try:
        folder = runfolder.RunFolder.open(run)
    except OSError as err:
        return [f"{run}: cannot open the run folder: {err.strerror or err}"]
    with folder:
        return _archive_in(folder, vs)


def _archive_in(folder: runfolder.RunFolder, vs: VerifiedStatement) -> list[str]:
    """The archive's problems; every file read inside the folder, never through a link."""
    run = folder.path
    reasons = []
    for t in vs.archived:  # the complete traces, then the partial ones
        path = trace_path(run, t.trace_id)
        try:
            digest = folder.sha256(runfolder.trace_file(t.trace_id))
        except FileNotFoundError:
            reasons.append(f"{path}: archived trace {t.trace_id!r} (rollout {t.index}) is missing")
            continue
        except OSError as err:
            reasons.append(
                f"{err.filename or path}: archived trace {t.trace_id!r} (rollout {t.index}) "
                f"cannot be read: {err.strerror or err}"
            )
            continue
        if digest != t.sha256:
            reasons.append(
                f"{path}: trace {t.trace_id!r} changed: sha256 {digest}, verdict lists {t.sha256}"
            )
    listed = {trace_path(run, t.trace_id).name for t in vs.archived}
    attached, folders = _attachments(folder, vs)
    reasons += attached
    listed |= folders
    traces = run / runfolder.TRACES
    try:
        extra = [n for n in folder.listdir(runfolder.TRACES) if n not in listed]
    except FileNotFoundError:
        extra = []
    except OSError as err:
        extra = []
        reasons.append(f"{err.filename or traces}: {err.strerror or err}")
    if extra:
        reasons.append(f"{traces}: files not listed in the verdict: {', '.join(extra)}")
    metrics_path = run / runfolder.METRICS
    try:
        raw = folder.read(runfolder.METRICS, what="a metrics file")
    except FileNotFoundError:
        return [*reasons, f"{metrics_path}: metrics file is missing"]
    except OSError as err:
        return [*reasons, f"{metrics_path}: cannot read the metrics file: {err.strerror or err}"]
    digest = hashlib.sha256(raw).hexdigest()
    metrics = vs.predicate.metrics
    if digest != metrics.digest.sha256:
        reasons.append(f"{metrics_path}: sha256 {digest}, verdict lists {metrics.digest.sha256}")
    else:
        try:
            if _strict_json(raw, str(metrics_path)) != metrics.report:
                reasons.append(f"{metrics_path}: differs from the metrics embedded in the verdict")
        except VerificationError as err:
            reasons.append(str(err))
    return reasons


def _registration(run: Path, vs: VerifiedStatement) -> list[str]:
    """The run folder's ``registration.jsonl`` is the line the registry block names."""
    from harness.verdict._chain import line_digest

    record = vs.predicate.registry
    if record is None:
        return []
    path = run / runfolder.REGISTRATION
    try:
        digest = line_digest(read_regular(path, max_bytes=1 << 16, what="a registration"))
    except OSError:
        return [f"{path}: the run's registration line is missing (the verdict names one)"]
    if digest != record.line.sha256:
        return [f"{path}: sha256 {digest}, the verdict's registry.line is {record.line.sha256}"]
    return []


def _attachments(folder: runfolder.RunFolder, vs: VerifiedStatement) -> tuple[list[str], set[str]]:
    """Every folder ``manifest.json`` attaches to a trace, checked file by file."""
    from harness.execution import check_attachments

    path = folder.path / runfolder.MANIFEST
    try:
        manifest = _strict_json(folder.read(runfolder.MANIFEST, what="a manifest"), str(path))
    except OSError:
        return [], set()  # missing_run_files names it
    except VerificationError as err:
        return [str(err)], set()
    return check_attachments(folder, manifest, (t.trace_id for t in vs.traces), str(path))


def canonical_form(path: Path, raw: bytes) -> list[str]:
    """A verdict file must be byte for byte what ``write_verdict`` writes: bytes outside the
    signed payload (whitespace, key order) cannot change unnoticed either."""
    try:
        doc = load_json(raw)
        expected = render_json(doc)
    except (UnicodeDecodeError, json.JSONDecodeError, TypeError, ValueError):
        return []  # not JSON: verify_envelope gives the precise reason
    if raw == expected:
        return []
    at = next(
        (i for i, (a, b) in enumerate(zip(raw, expected, strict=False)) if a != b),
        min(len(raw), len(expected)),
    )
    return [f"{path}: not in the form rover-harness writes (bytes differ at offset {at})"]


def verify_verdict(
    verdict: str | Path,
    public_key: Ed25519PublicKey | Ed25519PrivateKey | str | Path,
    *,
    campaign_file: Path | None = None,
) -> RunVerification:
    """Verify a verdict file on its own: signature, schema, form, and self-consistency.

    Everything the statement says must follow from what else it says (``_checks``): a lone
    verdict cannot claim an outcome its own counts do not give, nor a campaign its embedded
    campaign file does not give. Problems in the embedded campaign file are reported at
    ``<verdict>#campaign.source.text:<line>`` (or at ``campaign_file``, when given).
    """
    path = Path(verdict)
    try:
        vs = verify_envelope(path, public_key)
        raw = read_regular(path, what="a verdict")
    except (VerificationError, OSError) as err:
        return RunVerification(ok=False, reasons=(str(err),))
    embedded = campaign_file or Path(f"{path.absolute()}#campaign.source.text")
    reasons = canonical_form(path, raw) + check_statement(vs, where=embedded)
    return RunVerification(ok=not reasons, reasons=tuple(reasons), statement=vs)


#: What a run directory holds besides the verdict (``docs/run-output.md``).
RUN_FILES = (*runfolder.RECORDS, runfolder.METRICS, f"{runfolder.TRACES}/")


def missing_run_files(run_dir: Path) -> list[str]:
    """The files of a run directory that are not there (``traces/`` must be a folder); a link
    in a file's place is not the file."""
    run = Path(run_dir)

    def present(name: str) -> bool:
        try:
            mode = os.lstat(run / name.rstrip("/")).st_mode
        except OSError:
            return False
        return stat.S_ISDIR(mode) if name.endswith("/") else stat.S_ISREG(mode)

    return [name for name in RUN_FILES if not present(name)]


def verify_run_dir(
    run_dir: str | Path,
    public_key: Ed25519PublicKey | Ed25519PrivateKey | str | Path,
    *,
    reevaluate: Reevaluate | None = None,
    policy_path: str | Path | None = None,
) -> RunVerification:
    """Verify ``run_dir/verdict.json`` and every file of the archive it vouches for.

    Checks, in order: the verdict on its own (:func:`verify_verdict`); that the run directory
    is complete; every trace file's sha256, a policy-failed rollout's partial trace's too (and
    no unlisted trace files); the metrics file's sha256 and content; the policy file's sha256
    when ``policy_path`` is given; then, when all that holds, ``reevaluate(run_dir, statement)``
    whose returned mismatch reasons fail it.
    """
    run = Path(run_dir)
    lone = verify_verdict(run / runfolder.VERDICT, public_key)
    vs = lone.statement
    if vs is None:
        return lone
    reasons = list(lone.reasons)
    missing = missing_run_files(run)
    if missing:
        reasons.append(f"{run}: the run directory is incomplete: missing {', '.join(missing)}")
    reasons += _archive(run, vs) + _registration(run, vs)
    if policy_path is not None:
        from harness.policy import package_digest

        try:
            digest = package_digest(policy_path)  # a checkpoint file, or a callable's package
        except PolicyError as err:
            reasons.append(str(err))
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
