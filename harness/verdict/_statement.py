"""The certification statement: an in-toto Statement v1 whose predicate says what was certified.

Predicate type ``https://rover-harness.dev/certification/v1`` (layout in
``docs/verdict-format.md``); the subject is the policy checkpoint with its sha256.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
import platform
import re
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from harness._files import canonical_json, read_regular
from harness._version import __version__
from harness.campaign import Campaign, PolicyKind, rollout_seeds
from harness.errors import PolicyError, VerificationError
from harness.provenance import CodeIdentity, code_identity
from harness.verdict._decide import Outcome, RequirementResult
from harness.verdict._files import file_sha256
from harness.verdict._history import EarlierRun

__all__ = [
    "PREDICATE_TYPE",
    "PREDICATE_VERSION",
    "SEED_DERIVATION",
    "STATEMENT_TYPE",
    "TRACE_MANIFEST_RULE",
    "Environment",
    "IncompleteRollout",
    "SignedTrace",
    "Statement",
    "Subject",
    "build_statement",
    "collect_environment",
    "git_commit",
    "issued_now",
    "policy_subject",
    "trace_manifest_digest",
]

STATEMENT_TYPE = "https://in-toto.io/Statement/v1"
PREDICATE_TYPE = "https://rover-harness.dev/certification/v1"
PREDICATE_VERSION = 2

SEED_DERIVATION = "int(numpy.random.SeedSequence(seed).spawn(rollouts)[i].generate_state(1)[0])"
TRACE_MANIFEST_RULE = (
    "sha256(canonical_json([[trace_id, sha256], ...] sorted by rollout index)); "
    "sha256 of each trace = sha256 of the bytes of traces/<trace_id>.parquet"
)

#: Packages whose versions a verdict records (absent ones as null), never imported.
PACKAGES = (
    "numpy",
    "scipy",
    "pyarrow",
    "pydantic",
    "cryptography",
    "gymnasium",
    "pybullet",
    "torch",
    "ray",
    "stable-baselines3",
    "rtamt",
    "eclipse-zenoh",
    "stable-retro",
)

_HEX64 = re.compile(r"[0-9a-f]{64}")
_TRACE_ID = re.compile(r"[A-Za-z0-9_][A-Za-z0-9._-]*")


def check_sha256(value: object, what: str) -> str:
    if not isinstance(value, str) or not _HEX64.fullmatch(value):
        raise VerificationError(f"{what}: expected a sha256 hex digest, found {value!r:.80}")
    return value


def check_trace_id(value: object, what: str) -> str:
    """Trace ids name files under ``traces/``: no separators, no leading dot."""
    if not isinstance(value, str) or not _TRACE_ID.fullmatch(value):
        raise VerificationError(
            f"{what}: expected a trace id of letters, digits, '.', '_', '-', found {value!r:.80}"
        )
    return value


@dataclass(frozen=True)
class Subject:
    """What the statement is about: a named artifact and its sha256."""

    name: str
    sha256: str

    def to_json(self) -> dict[str, object]:
        return {"name": self.name, "digest": {"sha256": self.sha256}}


@dataclass(frozen=True)
class SignedTrace:
    """One trace as the verdict signs it: its rollout index, id and the sha256 of its Parquet file.

    Not the run folder's ``harness.execution.TraceRecord`` (the journal's and manifest's line,
    which also holds the seed, the file's path and the data digest): this is what is vouched for.
    """

    index: int
    trace_id: str
    sha256: str

    def to_json(self) -> dict[str, object]:
        return {"index": self.index, "trace_id": self.trace_id, "sha256": self.sha256}


@dataclass(frozen=True)
class IncompleteRollout:
    """A planned rollout that produced no usable trace (crash, timeout)."""

    index: int
    seed: int
    reason: str

    def to_json(self) -> dict[str, object]:
        return {"index": self.index, "seed": self.seed, "reason": self.reason}


def trace_manifest_digest(traces: Sequence[SignedTrace]) -> str:
    """Digest of the trace archive: sha256 of the canonical JSON ``[[trace_id, sha256], ...]``.

    >>> a = SignedTrace(1, "r1", "0" * 64); b = SignedTrace(0, "r0", "1" * 64)
    >>> trace_manifest_digest([a, b]) == trace_manifest_digest([b, a])
    True
    """
    entries = [[t.trace_id, t.sha256] for t in sorted(traces, key=lambda t: t.index)]
    return hashlib.sha256(canonical_json(entries)).hexdigest()


@dataclass(frozen=True)
class Environment:
    """Where the campaign ran: interpreter, platform and package versions."""

    python: str
    implementation: str
    platform: str
    machine: str
    packages: Mapping[str, str | None]

    def to_json(self) -> dict[str, object]:
        return {
            "python": self.python,
            "implementation": self.implementation,
            "platform": self.platform,
            "machine": self.machine,
            "packages": dict(sorted(self.packages.items())),
        }


def _version(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def collect_environment() -> Environment:
    """Read versions from package metadata (importing none of the heavy packages)."""
    return Environment(
        python=platform.python_version(),
        implementation=sys.implementation.name,
        platform=platform.platform(),
        machine=platform.machine(),
        packages={name: _version(name) for name in PACKAGES},
    )


def git_commit(path: str | Path) -> str | None:
    """``git rev-parse HEAD`` of the repository holding ``path``; None when there is none."""
    from harness.provenance import git_output

    folder = Path(path)
    out = git_output(folder if folder.is_dir() else folder.parent, "rev-parse", "HEAD")
    commit = (out or "").strip()
    return commit if re.fullmatch(r"[0-9a-f]{40,64}", commit) else None


def policy_subject(campaign: Campaign) -> Subject:
    """The policy as a subject: its checkpoint file, or the module file of a callable."""
    spec = campaign.policy
    if spec.kind is PolicyKind.CALLABLE:
        assert spec.target is not None
        module = spec.target.partition(":")[0]
        try:
            found = importlib.util.find_spec(module)
        except (ImportError, ValueError) as err:
            raise PolicyError(f"policy target {spec.target!r}: cannot find {module!r}") from err
        if found is None or not found.origin or not Path(found.origin).is_file():
            raise PolicyError(f"policy target {spec.target!r}: module {module!r} has no file")
        return Subject(spec.target, file_sha256(found.origin))
    assert spec.path is not None
    try:
        return Subject(spec.path.name, file_sha256(spec.path))
    except OSError as err:
        raise PolicyError(f"{spec.path}: cannot hash the policy checkpoint: {err}") from err


@dataclass(frozen=True)
class Statement:
    """An in-toto Statement v1 with the certification predicate (a JSON mapping)."""

    subject: tuple[Subject, ...]
    predicate: Mapping[str, Any]
    predicate_type: str = PREDICATE_TYPE

    def to_json(self) -> dict[str, Any]:
        return {
            "_type": STATEMENT_TYPE,
            "subject": [s.to_json() for s in self.subject],
            "predicateType": self.predicate_type,
            "predicate": dict(self.predicate),
        }


def issued_now() -> str:
    """The current UTC time as a verdict records it (``2026-12-15T13:37:00Z``)."""
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _campaign_source(campaign: Campaign, source: bytes | None) -> tuple[str, str]:
    """The campaign file's text and sha256; the text must give this very campaign.

    A verifier re-derives the effective campaign from this text and the overrides, so a text
    that gives another campaign (the file edited since it was loaded) is refused here.
    """
    from harness.campaign import parse_campaign
    from harness.errors import CampaignError

    if source is None:
        try:
            source = read_regular(campaign.source, what="a campaign file")
        except OSError as err:
            raise VerificationError(f"{campaign.source}: cannot read the campaign file") from err
    try:
        text = source.decode("utf-8")
        again = parse_campaign(text, source=Path(campaign.source), overrides=campaign.overrides)
    except (UnicodeDecodeError, CampaignError) as err:
        raise VerificationError(f"{campaign.source}: the campaign file no longer loads") from err
    if again.digest != campaign.digest:
        raise VerificationError(
            f"{campaign.source}: the campaign file changed since it was loaded (it now gives "
            f"digest {again.digest}, not {campaign.digest})"
        )
    return text, hashlib.sha256(source).hexdigest()


def build_statement(
    campaign: Campaign,
    *,
    results: Sequence[RequirementResult],
    outcome: Outcome,
    metrics: Mapping[str, Any],
    metrics_sha256: str,
    traces: Sequence[SignedTrace],
    batch: int,
    incomplete: Sequence[IncompleteRollout] = (),
    policy: Subject | None = None,
    rules_bytes: bytes | None = None,
    campaign_bytes: bytes | None = None,
    weights: Mapping[str, float] | None = None,
    environment: Environment | None = None,
    code: CodeIdentity | None = None,
    issued_at: str | None = None,
    earlier_runs: Sequence[EarlierRun] = (),
    design: Mapping[str, Any] | None = None,
) -> Statement:
    """Assemble the certification statement for a finished campaign.

    Args:
        campaign: the effective campaign (content and digest are embedded).
        results: from :func:`decide`; ``outcome`` likewise.
        metrics: the metrics JSON of ``harness.metrics`` (embedded as given).
        metrics_sha256: sha256 of the ``metrics.json`` bytes written to the run folder.
        traces: every archived trace (sha256 of its ``traces/<id>.parquet`` bytes).
        batch: the effective ``execution.batch`` the rollouts ran with (slot and batch move
            a rollout's signals in the last bits, so a replay needs it).
        incomplete: planned rollouts without a usable trace.
        policy: the subject; by default the checkpoint file named by the campaign.
        rules_bytes: the rule file as read; by default read from ``campaign.specs.file``.
        campaign_bytes: the campaign file as read (a run directory's copy); by default read
            from ``campaign.source``. With the overrides it must give ``campaign``.
        weights: effective rule weights; by default the campaign's ``specs.weights``.
        environment: by default :func:`collect_environment`.
        code: the code that produced the evidence; by default ``code_identity()``.
        issued_at: ``YYYY-MM-DDTHH:MM:SSZ``; by default now.
        earlier_runs: other verdicts of this campaign and policy beside the run.
        design: a sequential design's record (``docs/sequential.md``); omitted for fixed N.
    """
    check_sha256(metrics_sha256, "metrics_sha256")
    for t in traces:
        check_trace_id(t.trace_id, f"trace {t.index}")
        check_sha256(t.sha256, f"trace {t.trace_id}")
    if len({t.index for t in traces}) != len(traces) or len({t.trace_id for t in traces}) != len(
        traces
    ):
        raise VerificationError("traces: rollout indices and trace ids must be unique")
    if rules_bytes is None:
        try:
            rules_bytes = read_regular(campaign.specs.file, what="a rule file")
        except OSError as err:
            raise VerificationError(f"{campaign.specs.file}: cannot read the rule file") from err
    if batch < 1:
        raise VerificationError(f"batch: expected the effective batch (>= 1), found {batch}")
    text, text_sha256 = _campaign_source(campaign, campaign_bytes)
    subject = policy if policy is not None else policy_subject(campaign)
    env = environment if environment is not None else collect_environment()
    s = campaign.sampling
    harness_dir = Path(__file__).resolve().parent
    predicate: dict[str, Any] = {
        "version": PREDICATE_VERSION,
        "outcome": outcome.value,
        "issued_at": issued_at if issued_at is not None else issued_now(),
        "harness": {
            "name": "rover-harness",
            "version": __version__,
            "git_commit": git_commit(harness_dir),
        },
        "environment": env.to_json(),
        "code": (code if code is not None else code_identity()).to_json(),
        "campaign": {
            "name": campaign.name,
            "digest": {"sha256": campaign.digest},
            "source": {"sha256": text_sha256, "text": text},
            "overrides": list(campaign.overrides),
            "git_commit": git_commit(campaign.source),
            "content": campaign.model_dump(mode="json"),
        },
        "policy": {"kind": campaign.policy.kind.value, **subject.to_json()},
        "scenario": campaign.scenario.model_dump(mode="json"),
        "rules": {
            "file": campaign.specs.file_text,
            "digest": {"sha256": hashlib.sha256(rules_bytes).hexdigest()},
            "text": rules_bytes.decode("utf-8", errors="replace"),
            "weights": dict(sorted((weights or campaign.specs.weights).items())),
        },
        "sampling": {
            "strategy": s.strategy.value,
            "rollouts": s.rollouts,
            "seed": s.seed,
            "seed_derivation": SEED_DERIVATION,
            "seeds": list(rollout_seeds(s.seed, s.rollouts)),
        },
        "execution": {"batch": batch},
        "requirements": [r.to_json() for r in results],
        "rollouts": {
            "planned": s.rollouts,
            "complete": len(traces),
            "incomplete": [r.to_json() for r in sorted(incomplete, key=lambda r: r.index)],
        },
        "metrics": {"digest": {"sha256": metrics_sha256}, "report": dict(metrics)},
        "traces": {
            "digest": {"sha256": trace_manifest_digest(traces)},
            "rule": TRACE_MANIFEST_RULE,
            "entries": [t.to_json() for t in sorted(traces, key=lambda t: t.index)],
        },
        "earlier_runs": [r.to_json() for r in earlier_runs],
    }
    if design is not None:
        predicate["design"] = dict(design)
    try:
        canonical_json(predicate)  # fail here, not at signing, on NaN/inf or non-JSON values
    except (TypeError, ValueError) as err:
        raise VerificationError(f"the statement is not plain finite JSON: {err}") from err
    return Statement(subject=(subject,), predicate=predicate)
