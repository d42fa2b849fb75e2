"""The certification statement: an in-toto Statement v1 whose predicate says what was certified.

Predicate type ``https://rover-harness.dev/certification/v1``, version 2 (layout in
``docs/verdict-format.md``); the subject is the policy checkpoint with its sha256. The models
here are the statement's schema, the value :func:`build_statement` signs and the value
``verify`` reads: every key is required, unknown keys are refused, and a read statement is
validated strictly (a boolean is not a count). The campaign's content and the metrics report
are validated by their own readers (``harness.campaign``, ``harness.metrics``); here they are
JSON objects.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import platform
import re
import sys
import time
import weakref
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Final, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from harness._files import canonical_json, file_sha256, read_regular
from harness._validation import summary
from harness._version import __version__
from harness.campaign import (
    MAX_ROLLOUTS,
    Campaign,
    PolicyKind,
    PopulationRecord,
    ScenarioPopulation,
    Trust,
    population_record,
    rollout_seeds,
)
from harness.errors import PolicyError, VerificationError
from harness.provenance import CodeIdentity, code_identity, git_commit
from harness.registry import FACTORY_NAME
from harness.verdict._decide import Outcome, RequirementResult
from harness.verdict._sequential import DesignRecord

if TYPE_CHECKING:
    from harness.registry import EnvCode

__all__ = [
    "PREDICATE_TYPE",
    "PREDICATE_VERSION",
    "STATEMENT_TYPE",
    "Digest",
    "EarlierRun",
    "EnvCodeRecord",
    "Environment",
    "IncompleteCause",
    "IncompleteRollout",
    "PolicyFailedRollout",
    "Predicate",
    "RegisteredRun",
    "RegistryRecord",
    "SignedTrace",
    "Statement",
    "Subject",
    "VerifiedStatement",
    "build_statement",
    "check_trace_id",
    "collect_environment",
    "git_commit",
    "incomplete_by_cause",
    "issued_now",
    "policy_subject",
    "trace_manifest_digest",
]

STATEMENT_TYPE: Final = "https://in-toto.io/Statement/v1"
PREDICATE_TYPE: Final = "https://rover-harness.dev/certification/v1"
PREDICATE_VERSION: Final = 2

SEED_DERIVATION = "int(numpy.random.SeedSequence(seed).spawn(rollouts)[i].generate_state(1)[0])"
ENV_DIGEST_RULE = (
    "harness.policy.package_digest of the factory's top-level package folder: sha256 over lines "
    "'<sha256 of file bytes>  <relative path>\\n' for every file but __pycache__, sorted by "
    "path; of a single-module package, the module file's sha256"
)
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

_TRACE_ID = r"^[A-Za-z0-9_][A-Za-z0-9._-]*$"
_Sha256 = Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]
_Count = Annotated[int, Field(ge=0)]
_Rollouts = Annotated[int, Field(ge=1, le=MAX_ROLLOUTS)]
_Time = Annotated[str, Field(pattern=r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ$")]
_OutcomeText = Literal["certified", "not_certified", "inconclusive"]
#: Why a rollout is incomplete: the incomplete ``harness.execution.RolloutStatus`` values.
IncompleteCause = Literal["error", "link_lost", "crashed", "timeout", "stopped"]
#: Attempts a rollout took; 1 (no retry) is left out of the statement.
_Attempts = Annotated[int, Field(ge=0, le=101, exclude_if=lambda attempts: attempts == 1)]


def check_trace_id(value: object, what: str) -> str:
    """Trace ids name files under ``traces/``: no separators, no leading dot."""
    if not isinstance(value, str) or not re.fullmatch(_TRACE_ID, value):
        raise VerificationError(
            f"{what}: expected a trace id of letters, digits, '.', '_', '-', found {value!r:.80}"
        )
    return value


class _Model(BaseModel):
    # NaN/inf stay floats in a dump, so that canonical_json refuses them (JSON has neither)
    model_config = ConfigDict(frozen=True, extra="forbid", ser_json_inf_nan="constants")


class Digest(_Model):
    sha256: _Sha256


class Subject(_Model):
    """What the statement is about: a named artifact and its sha256."""

    name: Annotated[str, Field(min_length=1)]
    digest: Digest

    @property
    def sha256(self) -> str:
        return self.digest.sha256


class SignedTrace(_Model):
    """One trace as the verdict signs it: its rollout index, id and the sha256 of its Parquet file.

    Not the run folder's ``harness.execution.TraceRecord`` (the journal's and manifest's line,
    which also holds the seed, the file's path and the data digest): this is what is vouched for.
    """

    index: _Count
    trace_id: Annotated[str, Field(pattern=_TRACE_ID)]
    sha256: _Sha256
    attempts: _Attempts = 1


class IncompleteRollout(_Model):
    """A planned rollout that produced no usable trace: ``cause`` says which fault of the
    infrastructure (a backend error, a lost robot link, a crashed worker, a timeout, or the
    campaign stopped), ``reason`` the message, ``attempts`` how often it was tried. ``cause``
    is left out only by statements signed before it was recorded."""

    index: _Count
    seed: int
    reason: str
    cause: IncompleteCause | None = Field(None, exclude_if=lambda cause: cause is None)
    attempts: _Attempts = 1


class PolicyFailedRollout(_Model):
    """A planned rollout its policy failed (it raised, answered late or malformed, or its
    process died): a violation of every requirement. Its partial trace (the samples before the
    failing call) is ``traces/<trace_id>.parquet``, whose bytes hash to ``sha256``."""

    index: _Count
    seed: int
    trace_id: Annotated[str, Field(pattern=_TRACE_ID)]
    sha256: _Sha256
    reason: str
    attempts: _Attempts = 1


class EarlierRun(_Model):
    """What statements signed before the run registry listed as ``earlier_runs`` (verdicts of
    the same campaign name and policy found beside the run): read, never written."""

    run: str
    verdict: Digest
    outcome: _OutcomeText | None
    issued_at: str | None
    campaign_digest: _Sha256 | None


class RegisteredRun(_Model):
    """A run of the same subject and claim in the run registry (``harness.verdict`` registry):
    its id, when it was registered, its experiment's digest (claim, seed, rollouts, design,
    policy options), the error it spends per rule (``alpha``), whether it spends it (``false``:
    it repeats a registered experiment on a deterministic simulator) and its outcome as the
    registry knew it when this statement was signed (``null``: none recorded, such as a run
    aborted or still running)."""

    run: Annotated[str, Field(min_length=1, max_length=64)]
    registered_at: _Time
    experiment: _Sha256
    alpha: dict[str, Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]]
    spends: bool
    outcome: _OutcomeText | None


class RegistryRecord(_Model):
    """The run registry's account of this claim: ``claim`` is the digest of the subject and
    claim, ``run`` this run's id and ``line`` the sha256 of its registration line (the run
    folder's ``registration.jsonl``); ``registered`` every run of the claim registered up to
    this one (this one last), ``spent`` per rule the sum of ``alpha`` over those that spend,
    ``budget`` per rule the claim's ``α = 1 − confidence``, ``claim_confidence`` ``1 − spent``;
    ``runs`` the campaign's ``certification.runs``."""

    version: Literal[1]
    claim: Digest
    run: Annotated[str, Field(min_length=1, max_length=64)]
    line: Digest
    runs: Annotated[int, Field(ge=1)]
    budget: dict[str, Annotated[float, Field(gt=0.0, lt=1.0, allow_inf_nan=False)]]
    registered: Annotated[tuple[RegisteredRun, ...], Field(min_length=1)]
    spent: dict[str, Annotated[float, Field(ge=0.0, allow_inf_nan=False)]]
    claim_confidence: dict[str, Annotated[float, Field(allow_inf_nan=False)]]


class Environment(_Model):
    """Where the campaign ran: interpreter, platform and package versions."""

    python: str
    implementation: str
    platform: str
    machine: str
    packages: dict[str, str | None]


class EnvCodeRecord(_Model):
    """The code of a backend outside the harness (``harness.registry.env_code``): the scenario's
    backend, its factory ``module:attr``, the factory's top-level package and its digest, and
    the distribution (and version) that installed it (``None``: none did, e.g. ``PYTHONPATH``).
    The harness's own backends have none: ``code`` covers them."""

    backend: Annotated[str, Field(min_length=1)]
    factory: Annotated[str, Field(pattern=FACTORY_NAME)]
    package: Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")]
    digest: Digest
    distribution: str | None
    version: str | None
    rule: str = ENV_DIGEST_RULE


class HarnessRecord(_Model):
    name: Literal["rover-harness"]
    version: str
    git_commit: str | None


class CampaignSource(_Model):
    """The campaign file's bytes (as text) and digest; ``path`` is where the run read it (an
    absolute path on the machine that ran it, left out when the campaign came from text), the
    folder its relative paths (``policy.path``, ``specs.file``) were resolved against."""

    sha256: _Sha256
    text: str
    path: str | None = Field(None, exclude_if=lambda path: path is None)


class CampaignRecord(_Model):
    name: str
    digest: Digest
    source: CampaignSource
    overrides: tuple[str, ...]
    git_commit: str | None
    content: dict[str, Any]


class PolicyRecord(_Model):
    """The policy under test. ``trust`` is the campaign's ``policy.trust``; ``sandboxed`` is
    false when code ran under ``--unsandboxed``; ``bound`` is false for a remote policy, which
    no digest binds (only its observed actions are, in the traces). Defaults are left out of
    the statement."""

    kind: PolicyKind
    name: Annotated[str, Field(min_length=1)]
    digest: Digest
    trust: Trust = Field(Trust.DATA, exclude_if=lambda trust: trust is Trust.DATA)
    sandboxed: bool = Field(True, exclude_if=lambda sandboxed: sandboxed)
    bound: bool = Field(True, exclude_if=lambda bound: bound)


class ScenarioRecord(_Model):
    backend: str
    params: dict[str, Any]


class RulesRecord(_Model):
    file: str
    digest: Digest
    text: str
    weights: dict[str, Annotated[float, Field(ge=0.0, allow_inf_nan=False)]]


class SamplingRecord(_Model):
    strategy: str
    rollouts: _Rollouts
    seed: _Count
    seed_derivation: str
    seeds: tuple[int, ...]


class ExecutionRecord(_Model):
    batch: Annotated[int, Field(ge=1)]


class RolloutsRecord(_Model):
    """``complete`` counts the traces listed in ``traces``; ``policy_failed`` (left out when
    empty) the rollouts its policy failed, each counted in every requirement's ``n``;
    ``incomplete_by_cause`` (left out when nothing is incomplete) the incomplete ones per
    cause."""

    planned: _Rollouts
    complete: _Count
    incomplete: tuple[IncompleteRollout, ...]
    policy_failed: tuple[PolicyFailedRollout, ...] = Field((), exclude_if=lambda rows: not rows)
    incomplete_by_cause: dict[IncompleteCause, Annotated[int, Field(ge=1)]] = Field(
        default_factory=dict, exclude_if=lambda counts: not counts
    )


class MetricsRecord(_Model):
    digest: Digest
    report: dict[str, Any]


class TracesRecord(_Model):
    digest: Digest
    rule: str
    entries: tuple[SignedTrace, ...]


class Predicate(_Model):
    """The certification predicate; ``design`` only for a sequential design, ``env_code`` only
    for a backend outside the harness."""

    version: Literal[2]
    outcome: Outcome
    issued_at: _Time
    harness: HarnessRecord
    environment: Environment
    code: CodeIdentity
    env_code: EnvCodeRecord | None = Field(None, exclude_if=lambda env: env is None)
    campaign: CampaignRecord
    policy: PolicyRecord
    scenario: ScenarioRecord
    rules: RulesRecord
    sampling: SamplingRecord
    execution: ExecutionRecord
    requirements: Annotated[tuple[RequirementResult, ...], Field(min_length=1)]
    rollouts: RolloutsRecord
    metrics: MetricsRecord
    traces: TracesRecord
    registry: RegistryRecord | None = Field(None, exclude_if=lambda record: record is None)
    earlier_runs: tuple[EarlierRun, ...] | None = Field(
        default=None, exclude_if=lambda runs: runs is None
    )
    design: DesignRecord | None = Field(None, exclude_if=lambda design: design is None)
    population: PopulationRecord | None = Field(None, exclude_if=lambda record: record is None)


class Statement(_Model):
    """An in-toto Statement v1 with the certification predicate."""

    type_: Literal["https://in-toto.io/Statement/v1"] = Field(default=STATEMENT_TYPE, alias="_type")
    subject: Annotated[tuple[Subject, ...], Field(min_length=1)]
    predicateType: Literal["https://rover-harness.dev/certification/v1"] = PREDICATE_TYPE
    predicate: Predicate

    def to_document(self) -> dict[str, Any]:
        """The statement as JSON values (what is signed, in canonical JSON)."""
        return self.model_dump(mode="json", by_alias=True)


@dataclass(frozen=True)
class VerifiedStatement:
    """A statement read from a verdict, and the id of the key whose signature checked out
    (empty when it was read without checking one: ``read_unverified``)."""

    statement: Statement
    keyid: str

    @property
    def predicate(self) -> Predicate:
        return self.statement.predicate

    @property
    def subjects(self) -> tuple[Subject, ...]:
        return self.statement.subject

    @property
    def outcome(self) -> Outcome:
        return self.predicate.outcome

    @property
    def requirements(self) -> tuple[RequirementResult, ...]:
        return self.predicate.requirements

    @property
    def traces(self) -> tuple[SignedTrace, ...]:
        return self.predicate.traces.entries

    @property
    def incomplete(self) -> tuple[IncompleteRollout, ...]:
        return self.predicate.rollouts.incomplete

    @property
    def policy_failed(self) -> tuple[PolicyFailedRollout, ...]:
        return self.predicate.rollouts.policy_failed

    @property
    def archived(self) -> list[SignedTrace | PolicyFailedRollout]:
        """Every rollout with a trace in ``traces/``: the complete ones, then the partial
        traces of the policy-failed ones."""
        archived: list[SignedTrace | PolicyFailedRollout] = [*self.traces, *self.policy_failed]
        return archived


def trace_manifest_digest(traces: Sequence[SignedTrace]) -> str:
    """Digest of the trace archive: sha256 of the canonical JSON ``[[trace_id, sha256], ...]``.

    >>> a = SignedTrace(index=1, trace_id="r1", sha256="0" * 64)
    >>> b = SignedTrace(index=0, trace_id="r0", sha256="1" * 64)
    >>> trace_manifest_digest([a, b]) == trace_manifest_digest([b, a])
    True
    """
    entries = [[t.trace_id, t.sha256] for t in sorted(traces, key=lambda t: t.index)]
    return hashlib.sha256(canonical_json(entries)).hexdigest()


def incomplete_by_cause(rows: Sequence[IncompleteRollout]) -> dict[IncompleteCause, int]:
    """How many incomplete rollouts each cause left, in cause order (those without a cause,
    from statements signed before causes were recorded, are not counted).

    >>> row = IncompleteRollout(index=0, seed=1, reason="timeout: slow", cause="timeout")
    >>> incomplete_by_cause([row, row])
    {'timeout': 2}
    """
    counts: dict[IncompleteCause, int] = {}
    for row in sorted(rows, key=lambda r: r.cause or ""):
        if row.cause is not None:
            counts[row.cause] = counts.get(row.cause, 0) + 1
    return counts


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


#: Each loaded campaign's remote policy subject, as its server first described it.
_REMOTE_SUBJECTS: dict[int, Subject] = {}


def policy_subject(campaign: Campaign) -> Subject:
    """The policy as a subject: its checkpoint file, a callable's whole top-level package
    (``harness.policy.package_digest``, found and hashed without importing any of it), or for a
    remote policy the endpoint and the model its server claims (``Describe``: a claim, which
    binds nothing; ``PolicyRecord.bound`` is false).

    A remote subject's digest is the sha256 of its name, so it is no file's: its verdict can
    never pass for a verdict on the checkpoint the server claims to serve. The server is asked
    once per loaded campaign: the run's pre-flight asks, and its signature names the same claim
    even when the server is gone by then.
    """
    spec = campaign.policy
    if spec.kind is PolicyKind.REMOTE:
        key = id(campaign)
        if key not in _REMOTE_SUBJECTS:
            from harness.policy import remote_claim

            claim = remote_claim(dict(spec.options))
            name = f"remote {spec.endpoint} (claims {claim.name}, sha256 {claim.sha256})"
            _REMOTE_SUBJECTS[key] = Subject(
                name=name, digest=Digest(sha256=hashlib.sha256(name.encode()).hexdigest())
            )
            weakref.finalize(campaign, _REMOTE_SUBJECTS.pop, key, None)
        return _REMOTE_SUBJECTS[key]
    if spec.kind is PolicyKind.CALLABLE:
        from harness.policy import callable_root, package_digest

        assert spec.target is not None
        root = callable_root(spec.target, spec.path)
        try:
            return Subject(name=spec.target, digest=Digest(sha256=package_digest(root)))
        except OSError as err:
            raise PolicyError(f"{root}: cannot hash the callable's package: {err}") from err
    assert spec.path is not None
    try:
        return Subject(name=spec.path.name, digest=Digest(sha256=file_sha256(spec.path)))
    except OSError as err:
        raise PolicyError(f"{spec.path}: cannot hash the policy checkpoint: {err}") from err


def issued_now() -> str:
    """The current UTC time as a verdict records it (``2026-12-15T13:37:00Z``)."""
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _campaign_path(campaign: Campaign) -> str | None:
    """The campaign file's absolute path; ``None`` for a campaign parsed from text alone."""
    return None if str(campaign.source) in ("", ".") else str(campaign.source.absolute())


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
    policy_failed: Sequence[PolicyFailedRollout] = (),
    policy: Subject | None = None,
    rules_bytes: bytes | None = None,
    campaign_bytes: bytes | None = None,
    weights: Mapping[str, float] | None = None,
    environment: Environment | None = None,
    code: CodeIdentity | None = None,
    issued_at: str | None = None,
    registry: RegistryRecord | None = None,
    design: DesignRecord | None = None,
    sandboxed: bool = True,
    population: ScenarioPopulation | None = None,
    env_code: EnvCode | None = None,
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
        policy_failed: planned rollouts the policy failed (with their partial traces).
        policy: the subject; by default the checkpoint file named by the campaign.
        rules_bytes: the rule file as read; by default read from ``campaign.specs.file``.
        campaign_bytes: the campaign file as read (a run directory's copy); by default read
            from ``campaign.source``. With the overrides it must give ``campaign``.
        weights: effective rule weights; by default the campaign's ``specs.weights``.
        environment: by default :func:`collect_environment`.
        code: the code that produced the evidence; by default ``code_identity()``.
        issued_at: ``YYYY-MM-DDTHH:MM:SSZ``; by default now.
        registry: the run registry's account of this claim (every run of it registered up to
            this one, the error spent); ``None`` only for statements built outside a run.
        design: a sequential design's record (``docs/sequential.md``); omitted for fixed N.
        sandboxed: false when a ``trust: code`` policy ran under ``--unsandboxed`` (recorded
            only for ``trust: code``: a policy read as data needs no sandbox).
        population: what the backend declares it draws from each seed and holds fixed
            (``harness.campaign.declared_population``; ``None``: it declares nothing); the
            statement's ``population`` combines it with the campaign's ``sampling``.
        env_code: the code of a backend outside the harness (``harness.registry.env_code``),
            as the pre-flight found it; its distribution's version joins
            ``environment.packages``.
    """
    if len({t.index for t in traces}) != len(traces) or len({t.trace_id for t in traces}) != len(
        traces
    ):
        raise VerificationError("traces: rollout indices and trace ids must be unique")
    if rules_bytes is None:
        try:
            rules_bytes = read_regular(campaign.specs.file, what="a rule file")
        except OSError as err:
            raise VerificationError(f"{campaign.specs.file}: cannot read the rule file") from err
    text, text_sha256 = _campaign_source(campaign, campaign_bytes)
    subject = policy if policy is not None else policy_subject(campaign)
    sampling = campaign.sampling
    ordered = sorted(traces, key=lambda t: t.index)
    environment = environment if environment is not None else collect_environment()
    if env_code is not None and env_code.distribution is not None:
        packages = {**environment.packages, env_code.distribution: env_code.version}
        environment = environment.model_copy(update={"packages": packages})
    try:
        predicate = Predicate(
            version=PREDICATE_VERSION,
            outcome=outcome,
            issued_at=issued_at if issued_at is not None else issued_now(),
            harness=HarnessRecord(
                name="rover-harness",
                version=__version__,
                git_commit=git_commit(Path(__file__).resolve().parent),
            ),
            environment=environment,
            code=code if code is not None else code_identity(),
            env_code=None
            if env_code is None
            else EnvCodeRecord(
                backend=campaign.scenario.backend,
                factory=env_code.factory,
                package=env_code.package,
                digest=Digest(sha256=env_code.digest),
                distribution=env_code.distribution,
                version=env_code.version,
            ),
            campaign=CampaignRecord(
                name=campaign.name,
                digest=Digest(sha256=campaign.digest),
                source=CampaignSource(
                    sha256=text_sha256,
                    text=text,
                    path=_campaign_path(campaign),
                ),
                overrides=tuple(campaign.overrides),
                git_commit=git_commit(campaign.source),
                content=campaign.model_dump(mode="json"),
            ),
            policy=PolicyRecord(
                kind=campaign.policy.kind,
                name=subject.name,
                digest=subject.digest,
                trust=campaign.policy.trust,
                sandboxed=sandboxed or campaign.policy.trust is Trust.DATA,
                bound=campaign.policy.kind is not PolicyKind.REMOTE,
            ),
            scenario=ScenarioRecord.model_validate(campaign.scenario.model_dump(mode="json")),
            rules=RulesRecord(
                file=campaign.specs.file_text,
                digest=Digest(sha256=hashlib.sha256(rules_bytes).hexdigest()),
                text=rules_bytes.decode("utf-8", errors="replace"),
                weights=dict(weights or campaign.specs.weights),
            ),
            sampling=SamplingRecord(
                strategy=sampling.strategy.value,
                rollouts=sampling.rollouts,
                seed=sampling.seed,
                seed_derivation=SEED_DERIVATION,
                seeds=tuple(rollout_seeds(sampling.seed, sampling.rollouts)),
            ),
            execution=ExecutionRecord(batch=batch),
            requirements=tuple(results),
            rollouts=RolloutsRecord(
                planned=sampling.rollouts,
                complete=len(traces),
                incomplete=tuple(sorted(incomplete, key=lambda r: r.index)),
                policy_failed=tuple(sorted(policy_failed, key=lambda r: r.index)),
                incomplete_by_cause=incomplete_by_cause(incomplete),
            ),
            metrics=MetricsRecord(digest=Digest(sha256=metrics_sha256), report=dict(metrics)),
            traces=TracesRecord(
                digest=Digest(sha256=trace_manifest_digest(ordered)),
                rule=TRACE_MANIFEST_RULE,
                entries=tuple(ordered),
            ),
            registry=registry,
            design=design,
            population=population_record(sampling, population),
        )
        statement = Statement(subject=(subject,), predicate=predicate)
    except ValidationError as err:
        raise VerificationError(
            f"the statement to sign: {err.title}.{summary(err, Statement)}"
        ) from err
    try:
        canonical_json(statement.to_document())  # fail here, not at signing, on NaN/inf
    except (TypeError, ValueError) as err:
        raise VerificationError(f"the statement is not plain finite JSON: {err}") from err
    return statement
