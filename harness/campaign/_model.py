"""The campaign file's models: each is the file format, its JSON Schema and the frozen value the
rest of the harness receives.

``Campaign.model_validate(data, context={"source": path, ...})`` (done by ``load_campaign``)
checks shapes, ranges and cross-field rules; relative paths resolve against the campaign file's
folder. ``model_dump(mode="json")`` is the effective campaign (defaults filled in, paths as
written) that the digest, ``campaign.json`` and the verdict hold.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping, Sequence
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import (
    AliasChoices,
    ConfigDict,
    Field,
    PrivateAttr,
    SerializerFunctionWrapHandler,
    ValidationInfo,
    WithJsonSchema,
    field_validator,
    model_serializer,
    model_validator,
)
from pydantic_core import PydanticCustomError

from harness._files import canonical_json, render_json
from harness._validation import suggest
from harness.campaign._sampling import (
    Bool,
    Design,
    Float,
    Int,
    Model,
    Param,
    ParamValue,
    RolloutSpec,
    Sampling,
    plan_rollouts,
)
from harness.errors import CampaignError
from harness.traces import MAX_STEPS

if TYPE_CHECKING:
    from harness.rules import RuleSet

__all__ = [
    "SCHEMA_ID",
    "SCHEMA_VERSION",
    "Campaign",
    "Execution",
    "PolicyKind",
    "PolicySpec",
    "Requirement",
    "Scenario",
    "SpecsRef",
    "campaign_json_schema",
    "campaign_json_schema_text",
]

#: The campaign file format version this harness reads and writes.
SCHEMA_VERSION = 1

#: ``$id`` of the exported JSON Schema.
SCHEMA_ID = "https://rover-harness.dev/schemas/campaign/v1.json"

#: The lowest confidence a requirement may state unless the campaign allows weak claims.
MIN_CONFIDENCE = 0.8

_NAME = r"^[A-Za-z0-9][A-Za-z0-9._-]*$"
_BACKEND = (
    r"^([A-Za-z0-9_.-]+/[A-Za-z0-9_.-]+"
    r"|[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*:[A-Za-z_][A-Za-z0-9_]*)$"
)
_TARGET = r"^[A-Za-z_][A-Za-z0-9_.]*:[A-Za-z_][A-Za-z0-9_]*$"


def _resolve(info: ValidationInfo, text: str) -> Path:
    """``text`` against the folder of the campaign file being validated (the working folder
    when there is none)."""
    source = (info.context or {}).get("source")
    base = Path(source).parent if source is not None else Path()
    return (base / Path(text).expanduser()).resolve()


class PolicyKind(Enum):
    """How a policy is loaded (see ``harness.policy.load_policy``)."""

    SB3 = "sb3"
    ONNX = "onnx"
    REMOTE = "remote"
    TORCHSCRIPT = "torchscript"
    CALLABLE = "callable"


class Trust(Enum):
    """Whether the policy's artifact may run code: ``data`` (the default) loads only formats read
    as data; ``code`` runs the artifact's code, in a sandbox (``harness.policy._sandbox``)."""

    DATA = "data"
    CODE = "code"


#: The keys each policy kind requires, then the ones it also allows (``trust`` is allowed for
#: every kind).
_POLICY_KEYS = {
    PolicyKind.SB3: (("algo", "path"), ("deterministic", "trust")),
    PolicyKind.ONNX: (("path",), ("deterministic", "trust")),
    PolicyKind.REMOTE: (("endpoint",), ("token_env", "tls_ca", "deadline_s", "trust")),
    PolicyKind.TORCHSCRIPT: (("path",), ("trust",)),
    PolicyKind.CALLABLE: (("target",), ("path", "trust")),
}


class PolicySpec(Model):
    """The policy under test; ``kind`` says which other keys it takes (``algo``, ``path`` and
    ``deterministic`` for sb3, ``path`` for torchscript, ``target`` for callable).

    In Python, ``path`` is the absolute path (resolved against the campaign file's folder) and
    ``path_text`` what the file said.
    """

    model_config = ConfigDict(
        serialize_by_alias=True,
        json_schema_extra={
            "oneOf": [
                {"properties": {"kind": {"const": kind.value}}, "required": ["kind", *required]}
                for kind, (required, _) in _POLICY_KEYS.items()
            ]
        },
    )
    kind: PolicyKind
    algo: str | None = Field(None, min_length=1, description="sb3: algorithm class, e.g. PPO.")
    path_text: str | None = Field(
        None, alias="path", min_length=1, description="Checkpoint, relative to the campaign file."
    )
    deterministic: Bool = Field(False, description="sb3: use the policy's deterministic action.")
    target: str | None = Field(
        None, pattern=_TARGET, description='callable: "module:function" importable at run time.'
    )
    endpoint: str | None = Field(
        None, min_length=1, description="remote: HOST:PORT of the vendor's policy server (gRPC)."
    )
    token_env: str | None = Field(
        None, min_length=1, description="remote: environment variable holding a bearer token."
    )
    tls_ca: str | None = Field(
        None,
        min_length=1,
        description="remote: CA certificate (PEM) for TLS, relative to the file.",
    )
    deadline_s: float | None = Field(
        None, gt=0, allow_inf_nan=False, description="remote: per-call deadline in seconds."
    )
    trust: Trust = Field(
        Trust.DATA, description="data: formats read as data only; code: run the artifact's code."
    )
    _path: Path | None = PrivateAttr(None)
    _tls_ca: Path | None = PrivateAttr(None)

    @model_validator(mode="after")
    def _keys_of_kind(self, info: ValidationInfo) -> PolicySpec:
        required, optional = _POLICY_KEYS[self.kind]
        given = {  # the keys the file gives a value
            PolicySpec.model_fields[n].alias or n
            for n in self.model_fields_set - {"kind"}
            if getattr(self, n) is not None
        }
        for key in sorted(set(required) - given):
            raise PydanticCustomError("missing_key", "required key is missing", {"key": key})
        for key in sorted(given - set(required) - set(optional)):
            allowed = ", ".join(sorted(("kind", *required, *optional)))
            raise PydanticCustomError(
                "unknown_key",
                f"unknown key {key!r} for kind {self.kind.value}; expected one of {allowed}",
                {"key": key},
            )
        if self.trust is Trust.CODE and self.kind in (PolicyKind.ONNX, PolicyKind.REMOTE):
            raise PydanticCustomError(
                "trust_code",
                f"trust: code is for formats that are code (sb3, torchscript, callable); "
                f"kind {self.kind.value} runs no code of the vendor's here",
                {"key": "trust"},
            )
        if self.path_text is not None:
            self._path = _resolve(info, self.path_text)
        if self.tls_ca is not None:
            self._tls_ca = _resolve(info, self.tls_ca)
        return self

    @model_serializer(mode="wrap")
    def _keys_of_kind_only(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        required, optional = _POLICY_KEYS[self.kind]
        keep = {"kind", *required, *optional} - ({"trust"} if self.trust is Trust.DATA else set())
        return {
            k: v for k, v in handler(self).items() if k in keep and (v is not None or k in required)
        }

    @property
    def path(self) -> Path | None:
        """The checkpoint's absolute path (``None`` for ``callable``)."""
        return self._path

    @property
    def options(self) -> dict[str, str | bool | float]:
        """Keyword options for ``load_policy(kind.value, path, **options)``: the kind's keys
        other than ``path`` (``tls_ca`` as an absolute path)."""
        required, optional = _POLICY_KEYS[self.kind]
        return {
            k: str(self._tls_ca) if k == "tls_ca" else getattr(self, k)
            for k in (*required, *optional)
            if k not in ("path", "trust") and getattr(self, k) is not None
        }


class Scenario(Model):
    """The backend and its fixed parameters (passed once to the environment factory).

    ``backend`` is a registered name (``"pybullet/turtlebot3-nav"``) or the ``"module:attr"``
    of a factory in an installed package (``harness.registry``); never a file path.
    """

    backend: str = Field(
        pattern=_BACKEND,
        description='Registered backend, e.g. "pybullet/x", or an installed factory '
        '"my_pkg.envs:make_env".',
    )
    params: dict[str, Param] = Field(
        default_factory=dict, description="Fixed parameters for the backend's make_env."
    )

    @field_validator("backend", mode="before")
    @classmethod
    def _not_a_file(cls, backend: object) -> object:
        from harness.registry import FILE_REFUSAL, is_file_path

        if isinstance(backend, str) and is_file_path(backend):
            raise PydanticCustomError("backend_file", FILE_REFUSAL.format(name=backend))
        return backend

    @field_validator("params")
    @classmethod
    def _sorted(cls, params: dict[str, ParamValue]) -> dict[str, ParamValue]:
        return dict(sorted(params.items()))


class SpecsRef(Model):
    """The rule file, with per-rule weight overrides.

    ``file`` is absolute; ``file_text`` keeps what the campaign file said (key ``file``).
    """

    model_config = ConfigDict(serialize_by_alias=True)
    file_text: str = Field(
        alias="file", min_length=1, description="Rule file, relative to the campaign file."
    )
    weights: dict[str, Annotated[Float, Field(gt=0.0)]] = Field(
        default_factory=dict, description="Rule id -> weight, replacing the rule file's weight."
    )
    _file: Path = PrivateAttr(Path())

    @field_validator("weights")
    @classmethod
    def _sorted(cls, weights: dict[str, float]) -> dict[str, float]:
        return dict(sorted(weights.items()))

    @model_validator(mode="after")
    def _resolve_file(self, info: ValidationInfo) -> SpecsRef:
        self._file = _resolve(info, self.file_text)
        return self

    @property
    def file(self) -> Path:
        """The rule file's absolute path."""
        return self._file


class Requirement(Model):
    """A satisfaction rate of at least ``threshold`` (θ), shown at ``confidence``: of one rule
    (``rule``), or of several rules together (``rules``, a joint requirement); certified when
    the one-sided lower bound at ``confidence`` reaches θ.

    The file spells θ ``threshold``; ``min_satisfaction``, its former spelling, is still read
    (``Campaign.deprecations`` names each use). The attribute and the effective campaign's JSON
    keep the name ``min_satisfaction``, so the digests of campaigns and verdicts do not depend
    on the spelling.

    A joint requirement is counted per rollout: a rollout satisfies it when it satisfies every
    rule listed (``rules: [a, b]``), or every rule of the rule file (``rules: all``). Its
    :attr:`name`, shown wherever the requirement is, is ``all`` or the rules joined by `` & ``
    (``a & b``); a one-rule requirement's name is its rule id.
    """

    model_config = ConfigDict(
        json_schema_extra={"oneOf": [{"required": ["rule"]}, {"required": ["rules"]}]}
    )
    rule: Annotated[str | None, WithJsonSchema({"type": "string", "minLength": 1})] = Field(
        None, min_length=1, description="Rule id in the rule file."
    )
    rules: Annotated[
        Literal["all"] | tuple[Annotated[str, Field(min_length=1)], ...] | None,
        WithJsonSchema(
            {
                "anyOf": [
                    {"const": "all"},
                    {
                        "type": "array",
                        "items": {"type": "string", "minLength": 1},
                        "minItems": 2,
                        "uniqueItems": True,
                    },
                ]
            }
        ),
    ] = Field(
        None,
        description=(
            "A joint requirement: rule ids (two or more) a rollout must all satisfy, or all "
            "(every rule of the rule file)."
        ),
    )
    min_satisfaction: Annotated[Float, Field(ge=0.0, le=1.0)] = Field(
        validation_alias=AliasChoices("threshold", "min_satisfaction"),
        description=(
            "Certification threshold θ on the satisfaction rate's lower bound (formerly "
            "min_satisfaction)."
        ),
    )
    confidence: Annotated[Float, Field(gt=0.0, lt=1.0)] = Field(
        0.95, description="One-sided confidence level."
    )

    @model_validator(mode="before")
    @classmethod
    def _one_spelling(cls, data: Any) -> Any:
        if isinstance(data, Mapping) and "threshold" in data and "min_satisfaction" in data:
            _refuse(
                ("min_satisfaction",),
                "expected one threshold, found both threshold and min_satisfaction (its former "
                "spelling); give threshold only",
            )
        return data

    @model_validator(mode="after")
    def _rule_or_rules(self) -> Requirement:
        for key in ("rule", "rules"):
            if key in self.model_fields_set and getattr(self, key) is None:
                raise PydanticCustomError(
                    key, "expected a value, found null; leave the key out instead", {"key": key}
                )
        if (self.rule is None) == (self.rules is None):
            raise PydanticCustomError(
                "rule_or_rules",
                "expected either rule (one rule id) or rules (a list of rule ids, or all), "
                f"found {'both' if self.rule is not None else 'neither'}",
                {"key": "rule"},
            )
        if isinstance(self.rules, tuple):
            if len(self.rules) < 2:
                raise PydanticCustomError(
                    "rules",
                    f"expected two rules or more (or all), found {list(self.rules)}; for one "
                    "rule write rule: ID",
                    {"key": "rules"},
                )
            twice = sorted({r for r in self.rules if self.rules.count(r) > 1})
            if twice:
                raise PydanticCustomError(
                    "rules", f"rule {twice[0]!r} is listed twice", {"key": "rules"}
                )
        return self

    @model_serializer(mode="wrap")
    def _one_of_rule_and_rules(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        doc: dict[str, Any] = handler(self)
        return {k: v for k, v in doc.items() if not (k in ("rule", "rules") and v is None)}

    @property
    def joint(self) -> bool:
        """Whether this is a requirement over several rules together."""
        return self.rules is not None

    @property
    def name(self) -> str:
        """The rule id, ``all``, or the listed rules joined by `` & ``.

        >>> Requirement(rules=("a", "b"), min_satisfaction=0.9).name
        'a & b'
        """
        if self.rule is not None:
            return self.rule
        return "all" if self.rules == "all" else " & ".join(self.rules or ())

    def rule_ids(self, known: Sequence[str]) -> tuple[str, ...]:
        """The rules a rollout must satisfy to satisfy this requirement; ``known`` is the rule
        file's ids, in its order (what ``all`` stands for).

        >>> Requirement(rules="all", min_satisfaction=0.9).rule_ids(["a", "b", "c"])
        ('a', 'b', 'c')
        """
        if self.rule is not None:
            return (self.rule,)
        return tuple(known) if self.rules == "all" else tuple(self.rules or ())


class Execution(Model):
    """How rollouts run; none of it changes the plan or the results."""

    workers: Literal["auto"] | Annotated[Int, Field(ge=1)] = Field(
        "auto", description='"auto" (one per CPU) or a count.'
    )
    rollout_timeout_s: Annotated[Float, Field(gt=0.0)] = Field(
        300.0, description="Wall time per rollout."
    )
    retries: Int = Field(2, ge=0, le=100, description="Re-runs of a rollout that crashed.")
    batch: Annotated[Int, Field(ge=1)] | None = Field(
        None, description="Robots per worker environment."
    )
    robots: tuple[Annotated[str, Field(pattern=_NAME)], ...] = Field(
        (),
        min_length=1,
        description=(
            "Real robots, one worker each: the worker of robot NAME needs the Ray resource "
            "robot:NAME and drives scenario.params.namespace = NAME, one rollout at a time."
        ),
    )
    on_incomplete: Literal["continue", "stop"] = Field(
        "continue",
        description=(
            "When a rollout does not complete (a crash, a timeout, a lost robot link): go on with "
            "the next ones, or stop the campaign and list the rest as not run."
        ),
    )

    @field_validator("workers", mode="before")
    @classmethod
    def _auto_or_count(cls, value: Any) -> Any:
        count = isinstance(value, int) and not isinstance(value, bool) and value > 0
        if value == "auto" or count:
            return value
        raise ValueError(f"expected 'auto' or an integer >= 1, found {value!r}")

    @model_validator(mode="before")
    @classmethod
    def _robots_run_one_at_a_time(cls, data: Any) -> Any:
        """``robots: null`` is no robots; robots run one rollout at a time (``batch`` 1)."""
        if not isinstance(data, dict):
            return data
        if "robots" in data and data["robots"] is None:
            data = {k: v for k, v in data.items() if k != "robots"}
        if data.get("robots") and data.get("batch") is None:
            data = {**data, "batch": 1}
        return data

    @model_validator(mode="after")
    def _check_robots(self) -> Execution:
        if not self.robots:
            return self
        if len(set(self.robots)) != len(self.robots):
            raise ValueError(f"robots: each robot once, found {list(self.robots)}")
        if self.batch != 1:
            raise ValueError(
                f"robots: one rollout at a time per robot needs batch: 1, found {self.batch}"
            )
        if self.workers not in ("auto", len(self.robots)):
            raise ValueError(
                f"robots: one worker per robot ({len(self.robots)}), found workers: {self.workers}"
            )
        return self

    @model_serializer(mode="wrap")
    def _without_defaults_added_later(
        self, handler: SerializerFunctionWrapHandler
    ) -> dict[str, Any]:
        doc: dict[str, Any] = handler(self)
        if not self.robots:  # left out, so that earlier campaigns keep their digest
            del doc["robots"]
        if self.on_incomplete == "continue":  # likewise
            del doc["on_incomplete"]
        return doc

    def resolved_workers(self) -> int:
        """Worker count to start: one per robot, the given number, or the CPU count (``auto``)."""
        if self.robots:
            return len(self.robots)
        return self.workers if isinstance(self.workers, int) else max(1, os.cpu_count() or 1)


class Certification(Model):
    """How the claim's error is spent across runs (``docs/sequential.md``, re-runs)."""

    runs: Annotated[Int, Field(ge=1, le=1000)] = Field(
        1,
        description=(
            "Runs of this policy and claim the error 1 - confidence is split over: each run is "
            "judged at (1 - confidence) / runs, and any run may certify until they are spent. "
            "Declare it before the first run."
        ),
    )


class Campaign(Model):
    """A certification campaign (rover-harness campaign file, schema 1), after ``--set``.

    Beside the file's keys it knows where it came from (set by ``load_campaign`` through the
    validation context): ``source`` (the file), ``source_bytes_digest`` (sha256 hex of its bytes
    as read), ``overrides`` (the ``--set`` texts) and ``locations`` (display key path such as
    ``sampling.rollouts`` -> 1-based line in the file).
    """

    model_config = ConfigDict(serialize_by_alias=True, title="rover-harness campaign")
    schema_version: Literal[1] = Field(alias="schema", description="Campaign format version.")
    name: str = Field(pattern=_NAME, description="Campaign name (used in run folder names).")
    policy: PolicySpec
    scenario: Scenario
    sampling: Sampling
    specs: SpecsRef
    requirements: tuple[Requirement, ...] = Field(min_length=1)
    execution: Execution = Field(default_factory=Execution)  # type: ignore[arg-type]
    certification: Certification = Field(
        default_factory=Certification,  # type: ignore[arg-type]
        exclude_if=lambda c: c.runs == 1,  # left out, so that earlier campaigns keep their digest
    )
    allow_weak_claims: Bool = Field(
        False,
        description=(
            "Allow requirements with confidence below 0.8 or a threshold of 0: claims so weak "
            "that a certificate would mislead. Recorded in the verdict."
        ),
    )
    _source: Path = PrivateAttr(Path())
    _source_bytes_digest: str = PrivateAttr("")
    _overrides: tuple[str, ...] = PrivateAttr(())
    _locations: Mapping[str, int] = PrivateAttr(default_factory=dict)

    @model_validator(mode="after")
    def _origin(self, info: ValidationInfo) -> Campaign:
        context = info.context or {}
        self._source = Path(context.get("source", ""))
        self._source_bytes_digest = context.get("source_bytes_digest", "")
        self._overrides = tuple(context.get("overrides", ()))
        self._locations = dict(context.get("locations", {}))
        return self

    @model_validator(mode="after")
    def _consistent(self, info: ValidationInfo) -> Campaign:
        """Rules across keys; the lines they refer to come from the context's ``locations``."""
        lines = (info.context or {}).get("locations", {})

        def line(path: str) -> str:
            return f" (line {lines[path]})" if path in lines else ""

        steps = self.scenario.params.get("max_steps")
        if steps is not None and (
            isinstance(steps, bool) or not isinstance(steps, int) or not 1 <= steps <= MAX_STEPS
        ):
            _refuse(
                ("scenario", "params", "max_steps"),
                f"expected an integer in 1..{MAX_STEPS} (the most steps a rollout may take), "
                f"found {steps!r}",
            )
        fixed = sorted(set(self.sampling.vary) & set(self.scenario.params))
        if fixed:
            _refuse(
                ("sampling", "vary", fixed[0]),
                "expected a parameter that scenario.params does not fix, found it fixed there"
                f"{line(f'scenario.params.{fixed[0]}')}; give it in one place",
            )
        # the same rule, or the same rules together, twice: which threshold holds?
        required = [
            frozenset(r.rules) if isinstance(r.rules, tuple) else r.name for r in self.requirements
        ]
        for i, req in enumerate(self.requirements):
            if required[i] in required[:i]:
                j = required.index(required[i])
                key = "rules" if req.joint else "rule"
                what = f"rules {req.name!r} together are" if req.joint else f"rule {req.name!r} is"
                _refuse(
                    ("requirements", i, key),
                    f"{what} already required by requirements[{j}]"
                    f"{line(f'requirements[{j}].{key}')}; give each rule one requirement",
                )
        if self.execution.on_incomplete == "stop" and self.sampling.design is Design.SEQUENTIAL:
            _refuse(
                ("execution", "on_incomplete"),
                "stop is not supported with sampling.design: sequential (the sequential walk "
                "decides on incomplete rollouts itself)",
            )
        # Claims so weak that a certificate would mislead (a confidence of 1e-6 certifies a 30 %
        # policy against 50 %; a threshold of 0 certifies 0 of 20) need allow_weak_claims.
        for i, r in enumerate(() if self.allow_weak_claims else self.requirements):
            if r.confidence < MIN_CONFIDENCE:
                key, problem = (
                    "confidence",
                    f"expected at least {MIN_CONFIDENCE}, found {r.confidence}",
                )
            elif r.min_satisfaction <= 0.0:
                former = f"requirements[{i}].min_satisfaction" in self.locations
                key, problem = (
                    "min_satisfaction" if former else "threshold",
                    "expected a threshold above 0 (0 certifies any policy), found 0",
                )
            else:
                continue
            _refuse(
                ("requirements", i, key),
                f"{problem}; a weaker claim needs `allow_weak_claims: true` in the campaign",
            )
        return self

    @property
    def source(self) -> Path:
        return self._source

    @property
    def source_bytes_digest(self) -> str:
        return self._source_bytes_digest

    @property
    def overrides(self) -> tuple[str, ...]:
        return self._overrides

    @property
    def deprecations(self) -> tuple[str, ...]:
        """One message per deprecated key the campaign file uses, with its line and new name."""
        return tuple(
            f"{self.source}:{line}: {path} is deprecated: the certification threshold is now "
            f"spelt {path.removesuffix('min_satisfaction')}threshold (θ, on the lower bound)"
            for path, line in self.locations.items()
            if path.startswith("requirements[") and path.endswith("].min_satisfaction")
        )

    @property
    def locations(self) -> Mapping[str, int]:
        return self._locations

    @property
    def digest(self) -> str:
        """sha256 (hex) of :func:`canonical_json` of ``model_dump(mode="json")``: the effective
        campaign, so an override changes it and reformatting the file does not."""
        return hashlib.sha256(canonical_json(self.model_dump(mode="json"))).hexdigest()

    def plan(self) -> tuple[RolloutSpec, ...]:
        """Every rollout with its seed and varied parameters (pure; independent of workers)."""
        return plan_rollouts(self.sampling)

    def load_rules(self) -> RuleSet:
        """The rule file ``specs.file`` with the campaign's weights, checked against it.

        Raises:
            CampaignError: the rule file cannot be read or is malformed (the message names this
                campaign's ``specs.file`` key and line, then the rule file's own error), or a
                required or re-weighted rule is not in it.
        """
        from harness.errors import HarnessError
        from harness.rules import load_rules

        try:
            ruleset = load_rules(self.specs.file)
        except HarnessError as err:
            raise CampaignError(
                f"{self._where('specs.file')}: specs.file: the rule file it names is unusable: "
                f"{err}"
            ) from err
        self.check_against(ruleset)
        return ruleset.with_weights(dict(self.specs.weights))

    def check_against(self, ruleset: RuleSet) -> None:
        """Check that every required and re-weighted rule exists in the loaded rule file, and
        that no two joint requirements name the same rules (``all`` and a list of every rule).

        Raises:
            CampaignError: naming the line of each unknown rule id, with a close match.
        """
        known = [r.id for r in ruleset.rules]
        problems: list[str] = []
        for i, req in enumerate(self.requirements):
            if req.rule is not None and req.rule not in known:
                problem = self._unknown_rule(f"requirements[{i}].rule", req.rule, known)
                if req.rule == "all":
                    problem += "; for every rule together write rules: all"
                problems.append(problem)
            elif isinstance(req.rules, tuple):
                for j, rule_id in enumerate(req.rules):
                    if rule_id not in known:
                        where = f"requirements[{i}].rules[{j}]"
                        problems.append(self._unknown_rule(where, rule_id, known))
            elif req.rules == "all" and "all" in known:
                problems.append(
                    f"{self._where(f'requirements[{i}].rules')}: requirements[{i}].rules: all "
                    f"would be named like the rule 'all' of {self.specs.file}; list the rules "
                    "instead"
                )
        together = [frozenset(r.rule_ids(known)) if r.joint else None for r in self.requirements]
        for i, rules in enumerate(together):
            if rules is not None and rules in together[:i]:
                problems.append(
                    f"{self._where(f'requirements[{i}].rules')}: requirements[{i}].rules: the "
                    f"same rules together as requirements[{together.index(rules)}]; give them "
                    "one requirement"
                )
        for rule_id in self.specs.weights:
            if rule_id not in known:
                problems.append(self._unknown_rule(f"specs.weights.{rule_id}", rule_id, known))
        if problems:
            raise CampaignError("\n".join(problems))

    def _where(self, path: str) -> str:
        line = self.locations.get(path)
        return f"{self.source}:{line}" if line else str(self.source)

    def _unknown_rule(self, path: str, rule_id: str, known: Sequence[str]) -> str:
        msg = (
            f"{self._where(path)}: {path}: expected a rule id defined in {self.specs.file}"
            f" ({', '.join(known) or 'none'}), found {rule_id!r}"
        )
        close = suggest(rule_id, known)
        return msg + (f"; did you mean {close!r}?" if close else "")


def _refuse(key: tuple[str | int, ...], message: str) -> None:
    raise PydanticCustomError("campaign", message, {"key": key})


def campaign_json_schema() -> dict[str, Any]:
    """The campaign file's JSON Schema (draft 2020-12).

    >>> campaign_json_schema()["properties"]["schema"]["const"]
    1
    """
    schema = Campaign.model_json_schema(by_alias=True, mode="validation")
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "$id": SCHEMA_ID, **schema}


def campaign_json_schema_text() -> str:
    """The schema as ``campaigns/schema/campaign.schema.json`` holds it (a test keeps the two
    equal); regenerate the file with::

        python -c "import harness.campaign as c; print(c.campaign_json_schema_text(), end='')" \\
            > campaigns/schema/campaign.schema.json
    """
    return render_json(campaign_json_schema()).decode("utf-8")
