"""Rule files (``specs/*.yaml``): weighted STL rules with their robustness bands.

A rule file (``schema: 1``, documented in ``docs/rule-files.md``) is validated into frozen
pydantic models that are both the file format and the values the harness uses: a
:class:`RuleSet` of :class:`Rule`, each rule with the file's ``defaults`` filled in and its
formula parsed. Every problem is a :class:`~harness.errors.RuleFileError` naming the file, the
line and the key path (``rules[1].formula``); misspelt keys get a "did you mean" hint, and
formula syntax errors point at the line and column inside the file.

>>> import textwrap, tempfile, pathlib
>>> text = textwrap.dedent('''
...     schema: 1
...     scenario: demo
...     defaults:
...       bands:
...         trv: {red_below: -1, yellow_above: 0}
...         lrv: {red_below: -10, yellow_above: -5}
...         avrv: {red_below: -10, yellow_above: -5}
...     rules:
...       - id: speed
...         name: Speed limit
...         formula: G(speed < 90)
...         signals: {speed: kph}
... ''')
>>> path = pathlib.Path(tempfile.mkdtemp()) / "demo.yaml"
>>> _ = path.write_text(text)
>>> rules = load_rules(path)
>>> rules["speed"].weight, rules["speed"].bands.trv.classify(-2.0).value
(1.0, 'red')
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Iterator, Mapping
from enum import Enum
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    AliasChoices,
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from harness._files import read_regular
from harness._validation import explain, suggest
from harness._yaml import KeyPath, Problem, YamlDocument, YamlLoadError, format_key_path, load_yaml
from harness.errors import RuleFileError, SpecError
from harness.stl import Formula, parse

__all__ = [
    "SCHEMA_VERSION",
    "Band",
    "BandLimits",
    "Bands",
    "RecommendationThresholds",
    "Rule",
    "RuleSet",
    "load_rules",
]

#: The rule-file schema version this loader reads.
SCHEMA_VERSION = 1

TimeUnit = Literal["samples", "seconds"]
Metric = Literal["trv", "lrv", "avrv"]
Finite = Annotated[float, Field(allow_inf_nan=False)]
Weight = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Band(Enum):
    """Qualitative colour of a robustness metric, as in the paper's tables."""

    RED = "red"  #: poor performance / severe violation
    ORANGE = "orange"  #: marginal performance / moderate violation
    YELLOW = "yellow"  #: good performance / mild violation


class BandLimits(_Model):
    """Limits of one metric's bands: red ``x < red_below``, yellow ``x > yellow_above``.

    Values in the closed interval ``[red_below, yellow_above]`` are orange, as in the paper's
    footnotes (TurtleBot TRV: red < -0.2, orange [-0.2, -0.01], yellow > -0.01).

    >>> lim = BandLimits(red_below=-0.2, yellow_above=-0.01)
    >>> [lim.classify(x).value for x in (-0.3, -0.2, -0.01, 0.0)]
    ['red', 'orange', 'orange', 'yellow']
    """

    red_below: Finite
    yellow_above: Finite

    @field_validator("yellow_above")
    @classmethod
    def _ordered(cls, v: float, info: ValidationInfo) -> float:
        red = info.data.get("red_below")
        if red is not None and red > v:
            raise ValueError(f"yellow_above ({v}) must be >= red_below ({red})")
        return v

    def classify(self, value: float) -> Band:
        """The band of ``value``."""
        if value < self.red_below:
            return Band.RED
        if value > self.yellow_above:
            return Band.YELLOW
        return Band.ORANGE


class Bands(_Model):
    """Band limits per metric. ``trv`` classifies the *mean* robustness (see docs)."""

    trv: BandLimits
    lrv: BandLimits
    avrv: BandLimits


class RecommendationThresholds(_Model):
    """Parameters of the recommendation rules (``docs/metrics-format.md``).

    Attributes:
        recommend_improvement_below: below this observed satisfaction rate violations are
            "frequent" and policy improvement is recommended (a recommendation, not the
            campaign's certification threshold; formerly spelt ``min_satisfaction``, still
            read: :attr:`RuleSet.deprecations` names each use).
        edge_case_ratio: ``LRV <= edge_case_ratio * AVRV`` is how "LRV << AVRV" is read: the
            worst trace is at least this many times as negative as the average violation.
        rare_violation_rate: a violation rate at or below this counts as "rare".
    """

    recommend_improvement_below: Annotated[float, Field(ge=0.0, le=1.0)] = Field(
        default=0.5,
        validation_alias=AliasChoices("recommend_improvement_below", "min_satisfaction"),
    )
    edge_case_ratio: Annotated[float, Field(ge=1.0, allow_inf_nan=False)] = 2.0
    rare_violation_rate: Annotated[float, Field(ge=0.0, le=1.0)] = 0.05


class Rule(_Model):
    """One weighted STL rule of a rule file (``formula`` given as text is parsed)."""

    model_config = ConfigDict(arbitrary_types_allowed=True)
    id: str = Field(min_length=1, pattern=r"^[A-Za-z_][A-Za-z0-9_.-]*$")
    name: str = Field(min_length=1)
    description: str = ""
    time_unit: TimeUnit = "samples"
    formula: Formula
    weight: Weight = 1.0
    signals: dict[str, str]
    bands: Bands
    thresholds: RecommendationThresholds = RecommendationThresholds()

    @field_validator("description")
    @classmethod
    def _strip(cls, text: str) -> str:
        return text.strip()

    @field_validator("formula", mode="before")
    @classmethod
    def _parse(cls, value: Any, info: ValidationInfo) -> Any:
        if not isinstance(value, str):
            return value
        if not value:
            raise ValueError("expected a formula, found ''")
        return parse(value, time_unit=info.data.get("time_unit", "samples"))

    @property
    def formula_text(self) -> str:
        """The formula as the file wrote it (surrounding whitespace removed)."""
        return self.formula.text.strip()


class _Defaults(_Model):
    """What every rule of the file inherits unless it says otherwise."""

    weight: Weight = 1.0
    time_unit: TimeUnit = "samples"
    bands: dict[Metric, BandLimits] = {}
    thresholds: RecommendationThresholds = RecommendationThresholds()


class RuleSet(_Model):
    """The rules of one file, in file order (with the file's defaults filled in).

    Beside the file's keys it knows where it came from (set by :func:`load_rules` through the
    validation context):

    Attributes:
        source: the file, or ``None`` when built in memory.
        digest: SHA-256 hex of the file's bytes (provenance).
        weight_overrides: weights replaced by :meth:`with_weights` (empty when none), kept so
            provenance can say the file's weights were not the ones used.
    """

    schema_version: int = Field(alias="schema")
    scenario: str = Field(min_length=1)
    description: str = ""
    defaults: _Defaults = _Defaults()
    rules: tuple[Rule, ...] = Field(min_length=1)
    _source: Path | None = PrivateAttr(None)
    _digest: str = PrivateAttr("")
    _weight_overrides: Mapping[str, float] = PrivateAttr(default_factory=dict)
    _deprecations: tuple[str, ...] = PrivateAttr(())

    @field_validator("rules", mode="before")
    @classmethod
    def _with_defaults(cls, rules: Any, info: ValidationInfo) -> Any:
        """Each rule with the file's defaults where it gives none, its formula parsed as
        ``source:rules[i].formula``."""
        defaults = info.data.get("defaults")
        if not isinstance(rules, list) or defaults is None:
            return rules
        source = (info.context or {}).get("source")
        out = []
        for i, raw in enumerate(rules):
            if isinstance(raw, dict):
                raw = _rule_with_defaults(raw, defaults, i, source)
            out.append(raw)
        return out

    @model_validator(mode="after")
    def _origin(self, info: ValidationInfo) -> RuleSet:
        context = info.context or {}
        self._source = context.get("source")
        self._digest = context.get("digest", "")
        self._deprecations = tuple(context.get("deprecations", ()))
        return self

    @property
    def source(self) -> Path | None:
        return self._source

    @property
    def digest(self) -> str:
        return self._digest

    @property
    def weight_overrides(self) -> Mapping[str, float]:
        return self._weight_overrides

    @property
    def deprecations(self) -> tuple[str, ...]:
        """One message per deprecated key the file uses, with its line and new name."""
        return self._deprecations

    @property
    def ids(self) -> tuple[str, ...]:
        """Rule ids in file order."""
        return tuple(r.id for r in self.rules)

    def __getitem__(self, rule_id: str) -> Rule:
        for rule in self.rules:
            if rule.id == rule_id:
                return rule
        raise KeyError(_unknown_ids_message([rule_id], self.ids))

    def __iter__(self) -> Iterator[Rule]:  # type: ignore[override]
        return iter(self.rules)

    def __len__(self) -> int:
        return len(self.rules)

    def with_weights(self, weights: Mapping[str, float]) -> RuleSet:
        """A copy with some rule weights replaced (e.g. from ``--weights id=w``).

        Raises:
            SpecError: a rule id is unknown (the message lists the known ids) or a weight is
                not a positive finite number.
        """
        where = str(self.source) if self.source else "<rules>"
        unknown = [k for k in weights if k not in self.ids]
        if unknown:
            raise SpecError(_unknown_ids_message(unknown, self.ids), source=where)
        for key, w in weights.items():
            if not (isinstance(w, int | float) and math.isfinite(w) and w > 0):
                raise SpecError(
                    f"weight of rule {key!r} must be a positive number, found {w!r}", source=where
                )
        rules = tuple(
            r.model_copy(update={"weight": float(weights[r.id])}) if r.id in weights else r
            for r in self.rules
        )
        copy = self.model_copy(update={"rules": rules})
        copy._weight_overrides = dict(self.weight_overrides) | {
            k: float(v) for k, v in weights.items()
        }
        return copy


#: Former spellings of keys still read (``RuleSet.deprecations`` names each use).
_FORMER = {"min_satisfaction": "recommend_improvement_below"}


def _rule_with_defaults(
    raw: dict[str, Any], defaults: _Defaults, index: int, source: Path | None
) -> dict[str, Any]:
    at = ("rules", index)
    rule = dict(raw)
    for key in ("weight", "time_unit"):
        if rule.get(key) is None:
            rule[key] = getattr(defaults, key)
    bands = rule.get("bands", {})
    if isinstance(bands, dict):
        rule["bands"] = {m: lim.model_dump() for m, lim in defaults.bands.items()} | bands
        for metric in ("trv", "lrv", "avrv"):
            if metric not in rule["bands"] and set(bands) <= {"trv", "lrv", "avrv"}:
                raise PydanticCustomError(
                    "missing_bands",
                    f"no {metric!r} band limits: give them in defaults.bands or in this "
                    "rule's bands",
                    {"key": (index, "bands")},
                )
    thresholds = rule.get("thresholds", {})
    if isinstance(thresholds, dict):
        own = {_FORMER.get(k, k): v for k, v in thresholds.items()}
        rule["thresholds"] = defaults.thresholds.model_dump(exclude_unset=True) | own
    formula, unit = rule.get("formula"), rule["time_unit"]
    if isinstance(formula, str) and formula and unit in ("samples", "seconds"):
        label = f"{source}:{format_key_path((*at, 'formula'))}"
        try:
            rule["formula"] = parse(formula, source=label, time_unit=unit)
        except SpecError as err:
            offset = None  # of the token in the formula text
            if err.line is not None and err.column is not None:
                lines = formula.splitlines()[: err.line - 1]
                offset = sum(len(s) + 1 for s in lines) + err.column - 1
            raise PydanticCustomError(
                "formula", err.message, {"key": (index, "formula"), "offset": offset}
            ) from err
    return rule


def _unknown_ids_message(unknown: list[str], known: tuple[str, ...]) -> str:
    hints = []
    for key in unknown:
        close = suggest(key, known)
        hints.append(f"{key!r}" + (f" (did you mean {close!r}?)" if close else ""))
    return f"unknown rule id {', '.join(hints)}; known rule ids: {', '.join(known)}"


# --- loading -----------------------------------------------------------------------------------


def _error(
    path: Path, doc: YamlDocument, loc: KeyPath, message: str, offset: int | None = None
) -> RuleFileError:
    """The error at ``loc``, or at character ``offset`` of its text (a formula's bad token)."""
    where = doc.position(loc) if offset is None else doc.offset_position(loc, offset)
    line, col = where if where else (None, None)
    return RuleFileError(
        f"{format_key_path(loc)}: {message}", text=doc.text, line=line, column=col, source=str(path)
    )


def _yaml_error(path: Path, text: str, err: YamlLoadError) -> RuleFileError:
    # the shared loader words duplicate and non-string keys the way rule files always did
    where = "not valid YAML" if err.kind is Problem.SYNTAX else format_key_path(err.path)
    return RuleFileError(
        f"{where}: {err.problem}", text=text, line=err.line, column=err.column, source=str(path)
    )


def _validation_error(path: Path, doc: YamlDocument, err: ValidationError) -> RuleFileError:
    # a misspelt key also makes the right key "missing": report the misspelling first
    errors = sorted(err.errors(include_url=False), key=lambda e: e["type"] != "extra_forbidden")
    first = explain(errors[0], RuleSet)
    explained: set[KeyPath] = set()  # the key a misspelling stands for is not a second problem
    if errors[0]["type"] == "extra_forbidden" and first.suggestion:
        explained.add((*first.path[:-1], first.suggestion))
    more = sum(1 for e in errors[1:] if explain(e, RuleSet).path not in explained)
    msg = first.message + (f" [and {more} more problem(s)]" if more else "")
    return _error(path, doc, first.path, msg, (errors[0].get("ctx") or {}).get("offset"))


def load_rules(path: str | os.PathLike[str]) -> RuleSet:
    """Load and validate a rule file.

    Raises:
        RuleFileError: the file cannot be read, is not YAML, has an unknown schema version,
            a misspelt or missing key, a malformed formula, or a formula signal that the rule
            does not declare. The message names the file, line and key path.
    """
    p = Path(path)
    try:
        raw = read_regular(p, what="a rule file")
    except OSError as err:
        raise RuleFileError(f"cannot read rule file: {err.strerror or err}", source=str(p)) from err
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise RuleFileError(f"rule file is not UTF-8 text: {err}", source=str(p)) from err
    try:
        doc = load_yaml(text, source=p)
    except YamlLoadError as err:
        raise _yaml_error(p, text, err) from err
    data = doc.data
    if not isinstance(data, dict):
        raise _error(p, doc, (), "a rule file must be a mapping with schema, scenario, rules")
    if type(data.get("schema")) is not int or data.get("schema") != SCHEMA_VERSION:
        found = data.get("schema", "<missing>")
        raise _error(
            p,
            doc,
            ("schema",),
            f"unsupported rule-file schema version {found!r}; this loader reads schema: "
            f"{SCHEMA_VERSION}",
        )
    deprecations = [
        f"{p}:{at.line}: {format_key_path(path)} is deprecated: the recommendation threshold "
        f"is now spelt {format_key_path((*path[:-1], 'recommend_improvement_below'))}"
        for path, at in sorted(doc.positions.items(), key=lambda item: item[1].line)
        if path[-2:] == ("thresholds", "min_satisfaction")
    ]
    context = {"source": p, "digest": hashlib.sha256(raw).hexdigest(), "deprecations": deprecations}
    try:
        ruleset = RuleSet.model_validate(data, context=context)
    except ValidationError as err:
        raise _validation_error(p, doc, err) from err
    for i, rule in enumerate(ruleset.rules):
        if rule.id in ruleset.ids[:i]:
            raise _error(p, doc, ("rules", i, "id"), f"duplicate rule id {rule.id!r}")
        undeclared = sorted(set(rule.formula.signals) - set(rule.signals))
        if undeclared:
            raise _error(
                p,
                doc,
                ("rules", i, "formula"),
                f"formula uses signal(s) {', '.join(undeclared)} not declared in signals "
                f"(declared: {', '.join(sorted(rule.signals)) or 'none'})",
            )
    return ruleset
