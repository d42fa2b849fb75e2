"""Typed campaign values: what the rest of the harness receives once a file is validated."""

from __future__ import annotations

import difflib
import hashlib
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from harness._files import canonical_json
from harness.campaign._sampling import ParamValue, RolloutSpec, Sampling, plan_rollouts
from harness.errors import CampaignError

if TYPE_CHECKING:
    from harness.rules import RuleSet

__all__ = [
    "SCHEMA_VERSION",
    "Campaign",
    "Execution",
    "PolicyKind",
    "PolicySpec",
    "Requirement",
    "Scenario",
    "SpecsRef",
]

#: The campaign file format version this harness reads and writes.
SCHEMA_VERSION = 1


class PolicyKind(Enum):
    """How a policy is loaded (see ``harness.policy.load_policy``)."""

    SB3 = "sb3"
    TORCHSCRIPT = "torchscript"
    CALLABLE = "callable"


@dataclass(frozen=True)
class PolicySpec:
    """The policy under test.

    ``path`` is absolute (resolved against the campaign file's folder); ``path_text`` keeps what
    the file said. ``algo`` and ``deterministic`` apply to ``sb3``, ``target`` to ``callable``.
    """

    kind: PolicyKind
    path: Path | None = None
    path_text: str | None = None
    algo: str | None = None
    deterministic: bool = False
    target: str | None = None

    @property
    def options(self) -> dict[str, str | bool]:
        """Keyword options for ``load_policy(kind.value, path, **options)``."""
        if self.kind is PolicyKind.SB3:
            assert self.algo is not None
            return {"algo": self.algo, "deterministic": self.deterministic}
        if self.kind is PolicyKind.CALLABLE:
            assert self.target is not None
            return {"target": self.target}
        return {}

    def to_json(self) -> dict[str, object]:
        out: dict[str, object] = {"kind": self.kind.value}
        if self.kind is PolicyKind.SB3:
            out.update(algo=self.algo, path=self.path_text, deterministic=self.deterministic)
        elif self.kind is PolicyKind.TORCHSCRIPT:
            out["path"] = self.path_text
        else:
            out["target"] = self.target
        return out


@dataclass(frozen=True)
class Scenario:
    """The backend and its fixed parameters (passed once to the environment factory)."""

    backend: str
    params: Mapping[str, ParamValue]

    def to_json(self) -> dict[str, object]:
        return {
            "backend": self.backend,
            "params": {k: _json_param(v) for k, v in sorted(self.params.items())},
        }


@dataclass(frozen=True)
class SpecsRef:
    """The rule file, with per-rule weight overrides."""

    file: Path
    file_text: str
    weights: Mapping[str, float]

    def to_json(self) -> dict[str, object]:
        return {"file": self.file_text, "weights": dict(sorted(self.weights.items()))}


@dataclass(frozen=True)
class Requirement:
    """A rule must be satisfied with rate ``>= min_satisfaction`` at ``confidence``."""

    rule: str
    min_satisfaction: float
    confidence: float = 0.95

    def to_json(self) -> dict[str, object]:
        return {
            "rule": self.rule,
            "min_satisfaction": self.min_satisfaction,
            "confidence": self.confidence,
        }


@dataclass(frozen=True)
class Execution:
    """How rollouts run; none of it changes the plan or the results."""

    workers: int | None = None  # None: "auto"
    rollout_timeout_s: float = 300.0
    retries: int = 2
    batch: int | None = None
    robots: tuple[str, ...] = ()  # real robots, one worker (and Ray resource robot:NAME) each
    on_incomplete: str = "continue"  # or "stop": the first incomplete rollout ends the campaign

    def resolved_workers(self) -> int:
        """Worker count to start: one per robot, the given number, or the CPU count (``auto``)."""
        if self.robots:
            return len(self.robots)
        return self.workers if self.workers is not None else max(1, os.cpu_count() or 1)

    def to_json(self) -> dict[str, object]:
        out: dict[str, object] = {
            "workers": "auto" if self.workers is None else self.workers,
            "rollout_timeout_s": self.rollout_timeout_s,
            "retries": self.retries,
            "batch": self.batch,
        }
        if self.robots:  # absent otherwise, so that earlier campaigns keep their digest
            out["robots"] = list(self.robots)
        if self.on_incomplete != "continue":  # likewise
            out["on_incomplete"] = self.on_incomplete
        return out


class _RuleLike(Protocol):
    @property
    def id(self) -> str: ...


class RuleSetLike(Protocol):
    """What :meth:`Campaign.check_against` needs from ``harness.rules.RuleSet``."""

    @property
    def rules(self) -> Sequence[_RuleLike]: ...


@dataclass(frozen=True)
class Campaign:
    """A validated campaign file (after ``--set`` overrides).

    Attributes:
        digest: sha256 (hex) of :func:`canonical_json` of :meth:`to_json` — the effective
            campaign, so an override changes it and reformatting the file does not.
        source_bytes_digest: sha256 (hex) of the file's bytes as read.
        locations: display key path (``sampling.rollouts``) -> 1-based line in the file.
    """

    schema: int
    name: str
    policy: PolicySpec
    scenario: Scenario
    sampling: Sampling
    specs: SpecsRef
    requirements: tuple[Requirement, ...]
    execution: Execution
    source: Path
    source_bytes_digest: str
    allow_weak_claims: bool = False
    overrides: tuple[str, ...] = ()
    locations: Mapping[str, int] = field(default_factory=dict, compare=False, repr=False)

    @property
    def digest(self) -> str:
        return hashlib.sha256(canonical_json(self.to_json())).hexdigest()

    def to_json(self) -> dict[str, object]:
        """The effective campaign as a JSON document (paths as written, defaults filled in)."""
        return {
            "schema": self.schema,
            "name": self.name,
            "policy": self.policy.to_json(),
            "scenario": self.scenario.to_json(),
            "sampling": self.sampling.to_json(),
            "specs": self.specs.to_json(),
            "requirements": [r.to_json() for r in self.requirements],
            "execution": self.execution.to_json(),
            "allow_weak_claims": self.allow_weak_claims,
        }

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
            line = self.locations.get("specs.file")
            where = f"{self.source}:{line}" if line else str(self.source)
            raise CampaignError(
                f"{where}: specs.file: the rule file it names is unusable: {err}"
            ) from err
        self.check_against(ruleset)
        return ruleset.with_weights(dict(self.specs.weights))

    def check_against(self, ruleset: RuleSetLike) -> None:
        """Check that every required and re-weighted rule exists in the loaded rule file.

        Raises:
            CampaignError: naming the line of the first unknown rule id, with a close match.
        """
        known = [r.id for r in ruleset.rules]
        problems: list[str] = []
        for i, req in enumerate(self.requirements):
            if req.rule not in known:
                problems.append(self._unknown_rule(f"requirements[{i}].rule", req.rule, known))
        for rule_id in self.specs.weights:
            if rule_id not in known:
                problems.append(self._unknown_rule(f"specs.weights.{rule_id}", rule_id, known))
        if problems:
            raise CampaignError("\n".join(problems))

    def _unknown_rule(self, path: str, rule_id: str, known: Sequence[str]) -> str:
        line = self.locations.get(path)
        where = f"{self.source}:{line}" if line else str(self.source)
        msg = (
            f"{where}: {path}: expected a rule id defined in {self.specs.file}"
            f" ({', '.join(known) or 'none'}), found {rule_id!r}"
        )
        close = difflib.get_close_matches(rule_id, known, n=1)
        return msg + (f"; did you mean {close[0]!r}?" if close else "")


def _json_param(value: ParamValue) -> object:
    return list(value) if isinstance(value, tuple) else value
