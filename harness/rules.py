"""Rule files (``specs/*.yaml``): weighted STL rules with their robustness bands.

A rule file (``schema: 1``, documented in ``docs/rule-files.md``) is validated with pydantic at
the edge and turned into frozen values: a :class:`RuleSet` of :class:`Rule`. Every problem is a
:class:`~harness.errors.RuleFileError` naming the file, the line and the key path
(``rules[1].formula``); misspelt keys get a "did you mean" hint, and formula syntax errors point
at the line and column inside the file.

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

import difflib
import hashlib
import math
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from enum import Enum
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from harness._validation import explain
from harness._yaml import KeyPath, Problem, YamlDocument, YamlLoadError, format_key_path, load_yaml
from harness.errors import RuleFileError, SpecError

if TYPE_CHECKING:
    from harness.stl import Formula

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


class Band(Enum):
    """Qualitative colour of a robustness metric, as in the paper's tables."""

    RED = "red"  #: poor performance / severe violation
    ORANGE = "orange"  #: marginal performance / moderate violation
    YELLOW = "yellow"  #: good performance / mild violation


@dataclass(frozen=True)
class BandLimits:
    """Limits of one metric's bands: red ``x < red_below``, yellow ``x > yellow_above``.

    Values in the closed interval ``[red_below, yellow_above]`` are orange, as in the paper's
    footnotes (TurtleBot TRV: red < -0.2, orange [-0.2, -0.01], yellow > -0.01).

    >>> lim = BandLimits(red_below=-0.2, yellow_above=-0.01)
    >>> [lim.classify(x).value for x in (-0.3, -0.2, -0.01, 0.0)]
    ['red', 'orange', 'orange', 'yellow']
    """

    red_below: float
    yellow_above: float

    def __post_init__(self) -> None:
        if not self.red_below <= self.yellow_above:
            raise ValueError(
                f"red_below ({self.red_below}) must not exceed yellow_above ({self.yellow_above})"
            )

    def classify(self, value: float) -> Band:
        """The band of ``value``."""
        if value < self.red_below:
            return Band.RED
        if value > self.yellow_above:
            return Band.YELLOW
        return Band.ORANGE


@dataclass(frozen=True)
class Bands:
    """Band limits per metric. ``trv`` classifies the *mean* robustness (see docs)."""

    trv: BandLimits
    lrv: BandLimits
    avrv: BandLimits


@dataclass(frozen=True)
class RecommendationThresholds:
    """Parameters of the recommendation rules (``docs/metrics-format.md``).

    Attributes:
        min_satisfaction: below this satisfaction rate violations are "frequent" and policy
            improvement is recommended.
        edge_case_ratio: ``LRV <= edge_case_ratio * AVRV`` is how "LRV << AVRV" is read: the
            worst trace is at least this many times as negative as the average violation.
        rare_violation_rate: a violation rate at or below this counts as "rare".
    """

    min_satisfaction: float = 0.5
    edge_case_ratio: float = 2.0
    rare_violation_rate: float = 0.05


@dataclass(frozen=True)
class Rule:
    """One weighted STL rule of a rule file."""

    id: str
    name: str
    description: str
    formula_text: str
    formula: Formula
    weight: float
    signals: Mapping[str, str]
    bands: Bands
    thresholds: RecommendationThresholds
    time_unit: TimeUnit = "samples"


@dataclass(frozen=True)
class RuleSet:
    """The rules of one file, in file order.

    Attributes:
        schema: the file's schema version.
        scenario: what the rules are about (``turtlebot3-nav``).
        rules: the rules in file order.
        source: the file, or ``None`` when built in memory.
        digest: SHA-256 hex of the file's bytes (provenance).
        weight_overrides: weights replaced by :meth:`with_weights` (empty when none), kept so
            provenance can say the file's weights were not the ones used.
    """

    schema: int
    scenario: str
    rules: tuple[Rule, ...]
    source: Path | None
    digest: str
    weight_overrides: Mapping[str, float] = field(default_factory=dict)

    @property
    def ids(self) -> tuple[str, ...]:
        """Rule ids in file order."""
        return tuple(r.id for r in self.rules)

    def __getitem__(self, rule_id: str) -> Rule:
        for rule in self.rules:
            if rule.id == rule_id:
                return rule
        raise KeyError(_unknown_ids_message([rule_id], self.ids))

    def __iter__(self) -> Iterator[Rule]:
        return iter(self.rules)

    def __len__(self) -> int:
        return len(self.rules)

    def with_weights(self, weights: Mapping[str, float]) -> RuleSet:
        """A copy with some rule weights replaced (e.g. from ``--weights id=w``).

        Raises:
            SpecError: a rule id is unknown (the message lists the known ids) or a weight is
                not a positive finite number.
        """
        unknown = [k for k in weights if k not in self.ids]
        if unknown:
            raise SpecError(_unknown_ids_message(unknown, self.ids), source=self._where())
        for key, w in weights.items():
            if not (isinstance(w, int | float) and math.isfinite(w) and w > 0):
                raise SpecError(
                    f"weight of rule {key!r} must be a positive number, found {w!r}",
                    source=self._where(),
                )
        rules = tuple(
            replace(r, weight=float(weights[r.id])) if r.id in weights else r for r in self.rules
        )
        merged = dict(self.weight_overrides) | {k: float(v) for k, v in weights.items()}
        return replace(self, rules=rules, weight_overrides=MappingProxyType(merged))

    def _where(self) -> str:
        return str(self.source) if self.source else "<rules>"


def _unknown_ids_message(unknown: list[str], known: tuple[str, ...]) -> str:
    hints = []
    for key in unknown:
        close = difflib.get_close_matches(key, known, n=1)
        hints.append(f"{key!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
    return f"unknown rule id {', '.join(hints)}; known rule ids: {', '.join(known)}"


# --- the file schema (pydantic, at the edge only) ----------------------------------------------


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


Finite = Annotated[float, Field(allow_inf_nan=False)]


class _BandLimitsModel(_Model):
    red_below: Finite
    yellow_above: Finite

    @field_validator("yellow_above")
    @classmethod
    def _ordered(cls, v: float, info: Any) -> float:
        red = info.data.get("red_below")
        if red is not None and red > v:
            raise ValueError(f"yellow_above ({v}) must be >= red_below ({red})")
        return v


class _BandsModel(_Model):
    trv: _BandLimitsModel | None = None
    lrv: _BandLimitsModel | None = None
    avrv: _BandLimitsModel | None = None


class _ThresholdsModel(_Model):
    min_satisfaction: Annotated[float, Field(ge=0.0, le=1.0)] | None = None
    edge_case_ratio: Annotated[float, Field(ge=1.0, allow_inf_nan=False)] | None = None
    rare_violation_rate: Annotated[float, Field(ge=0.0, le=1.0)] | None = None


class _DefaultsModel(_Model):
    weight: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 1.0
    time_unit: TimeUnit = "samples"
    bands: _BandsModel = _BandsModel()
    thresholds: _ThresholdsModel = _ThresholdsModel()


class _RuleModel(_Model):
    id: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z_][A-Za-z0-9_.-]*$")]
    name: Annotated[str, Field(min_length=1)]
    description: str = ""
    formula: Annotated[str, Field(min_length=1)]
    weight: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] | None = None
    signals: dict[str, str]
    bands: _BandsModel = _BandsModel()
    thresholds: _ThresholdsModel = _ThresholdsModel()
    time_unit: TimeUnit | None = None


class _FileModel(_Model):
    schema_: Annotated[int, Field(alias="schema")]
    scenario: Annotated[str, Field(min_length=1)]
    description: str = ""
    defaults: _DefaultsModel = _DefaultsModel()
    rules: Annotated[list[_RuleModel], Field(min_length=1)]


#: Recommendation threshold names (the keys of ``thresholds:``).
_THRESHOLD_NAMES = tuple(_ThresholdsModel.model_fields)


# --- loading -----------------------------------------------------------------------------------


def _error(path: Path, doc: YamlDocument, loc: KeyPath, message: str) -> RuleFileError:
    where = doc.position(loc)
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
    first = explain(errors[0], _FileModel)
    explained: set[KeyPath] = set()  # the key a misspelling stands for is not a second problem
    if errors[0]["type"] == "extra_forbidden" and first.suggestion:
        explained.add((*first.path[:-1], first.suggestion))
    more = sum(1 for e in errors[1:] if explain(e, _FileModel).path not in explained)
    msg = first.message + (f" [and {more} more problem(s)]" if more else "")
    return _error(path, doc, first.path, msg)


def _limits(m: _BandLimitsModel | None, fallback: BandLimits | None) -> BandLimits | None:
    return BandLimits(m.red_below, m.yellow_above) if m is not None else fallback


def _bands(rule: _BandsModel, file: _BandsModel) -> Bands | str:
    out: dict[str, BandLimits] = {}
    for metric in ("trv", "lrv", "avrv"):
        lim = _limits(getattr(rule, metric), _limits(getattr(file, metric), None))
        if lim is None:
            return metric
        out[metric] = lim
    return Bands(**out)


def _thresholds(rule: _ThresholdsModel, file: _ThresholdsModel) -> RecommendationThresholds:
    base = RecommendationThresholds()
    values = {
        name: next(
            (v for v in (getattr(rule, name), getattr(file, name)) if v is not None),
            getattr(base, name),
        )
        for name in _THRESHOLD_NAMES
    }
    return RecommendationThresholds(**values)


def load_rules(path: str | os.PathLike[str]) -> RuleSet:
    """Load and validate a rule file.

    Raises:
        RuleFileError: the file cannot be read, is not YAML, has an unknown schema version,
            a misspelt or missing key, a malformed formula, or a formula signal that the rule
            does not declare. The message names the file, line and key path.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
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
    try:
        model = _FileModel.model_validate(data)
    except ValidationError as err:
        raise _validation_error(p, doc, err) from err
    rules = tuple(_build_rule(p, doc, i, m, model) for i, m in enumerate(model.rules))
    ids = [r.id for r in rules]
    for i, rid in enumerate(ids):
        if rid in ids[:i]:
            raise _error(p, doc, ("rules", i, "id"), f"duplicate rule id {rid!r}")
    return RuleSet(
        schema=model.schema_,
        scenario=model.scenario,
        rules=rules,
        source=p,
        digest=hashlib.sha256(raw).hexdigest(),
    )


def _build_rule(path: Path, doc: YamlDocument, index: int, m: _RuleModel, f: _FileModel) -> Rule:
    from harness.stl import parse

    loc: KeyPath = ("rules", index)
    bands = _bands(m.bands, f.defaults.bands)
    if isinstance(bands, str):
        raise _error(
            path,
            doc,
            (*loc, "bands"),
            f"no {bands!r} band limits: give them in defaults.bands or in this rule's bands",
        )
    time_unit: TimeUnit = m.time_unit or f.defaults.time_unit
    try:
        formula = parse(
            m.formula, source=f"{path}:{format_key_path((*loc, 'formula'))}", time_unit=time_unit
        )
    except SpecError as err:
        at = doc.value_start((*loc, "formula"))
        if at is not None and err.line is not None and err.column is not None:
            flines = m.formula.splitlines()
            offset = sum(len(s) + 1 for s in flines[: err.line - 1]) + err.column - 1
            at = doc.offset_position((*loc, "formula"), offset)
        line, col = at if at is not None else (None, None)
        raise RuleFileError(
            f"{format_key_path((*loc, 'formula'))}: {err.message}",
            text=doc.text,
            line=line,
            column=col,
            source=str(path),
        ) from err
    undeclared = sorted(set(formula.signals) - set(m.signals))
    if undeclared:
        raise _error(
            path,
            doc,
            (*loc, "formula"),
            f"formula uses signal(s) {', '.join(undeclared)} not declared in signals "
            f"(declared: {', '.join(sorted(m.signals)) or 'none'})",
        )
    return Rule(
        id=m.id,
        name=m.name,
        description=m.description.strip(),
        formula_text=m.formula.strip(),
        formula=formula,
        weight=float(m.weight if m.weight is not None else f.defaults.weight),
        signals=MappingProxyType(dict(m.signals)),
        bands=bands,
        thresholds=_thresholds(m.thresholds, f.defaults.thresholds),
        time_unit=time_unit,
    )
