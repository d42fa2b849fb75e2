"""The campaign file's schema (pydantic, used only at the edge) and its conversion to values.

The pydantic models check shapes, ranges and cross-field rules and give the JSON Schema; nothing
outside this package sees them: :func:`to_campaign` turns a validated model into frozen
dataclasses with absolute paths.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, field_validator, model_validator

from harness.campaign._sampling import (
    MAX_ROLLOUTS,
    Choice,
    Design,
    Distribution,
    Grid,
    ParamValue,
    Sampling,
    Strategy,
    Uniform,
)
from harness.campaign._values import (
    Campaign,
    Execution,
    PolicyKind,
    PolicySpec,
    Requirement,
    Scenario,
    SpecsRef,
)

_CONFIG = ConfigDict(extra="forbid", strict=True, frozen=True)

_NAME = r"^[A-Za-z0-9][A-Za-z0-9._-]*$"
_BACKEND = r"^[A-Za-z0-9_.-]+/[A-Za-z0-9_.-]+$"
_TARGET = r"^[A-Za-z_][A-Za-z0-9_.]*:[A-Za-z_][A-Za-z0-9_]*$"

Finite = Annotated[float, Field(allow_inf_nan=False)]
Probability = Annotated[float, Field(ge=0.0, le=1.0)]


class Sb3PolicyModel(BaseModel):
    """A stable-baselines3 zip checkpoint."""

    model_config = _CONFIG
    kind: Literal["sb3"]
    algo: str = Field(min_length=1, description="SB3 algorithm class, e.g. PPO, DQN, SAC.")
    path: str = Field(min_length=1, description="Checkpoint .zip, relative to the campaign file.")
    deterministic: bool = Field(False, description="Use the policy's deterministic action.")


class TorchScriptPolicyModel(BaseModel):
    """A TorchScript module mapping an observation batch to an action batch."""

    model_config = _CONFIG
    kind: Literal["torchscript"]
    path: str = Field(min_length=1, description="TorchScript file, relative to the campaign file.")


class CallablePolicyModel(BaseModel):
    """A Python callable (or Policy factory) named ``module:function``."""

    model_config = _CONFIG
    kind: Literal["callable"]
    target: str = Field(pattern=_TARGET, description='"module:function" importable at run time.')


PolicyModel = Annotated[
    Sb3PolicyModel | TorchScriptPolicyModel | CallablePolicyModel, Field(discriminator="kind")
]


def _param_value(value: Any, what: str) -> ParamValue:
    if isinstance(value, str | int):  # bool is an int
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{what} must be finite, found {value!r}")
        return value
    if isinstance(value, list) and value:
        items = [_param_value(v, what) for v in value]
        if any(isinstance(v, tuple) for v in items):
            raise ValueError(f"{what}: expected a scalar or a flat list, found {value!r}")
        return tuple(items)  # type: ignore[arg-type]
    raise ValueError(
        f"{what}: expected a number, string, boolean or non-empty flat list, found {value!r}"
    )


def _check_param(value: Any) -> Any:
    _param_value(value, "value")
    return value


class ScenarioModel(BaseModel):
    """The backend and its fixed parameters."""

    model_config = _CONFIG
    backend: str = Field(pattern=_BACKEND, description='Registered backend, e.g. "pybullet/x".')
    params: dict[str, Annotated[Any, AfterValidator(_check_param)]] = Field(
        default_factory=dict, description="Fixed parameters for the backend's make_env."
    )


def _vector(value: Any, what: str) -> tuple[float, ...]:
    if isinstance(value, bool) or not isinstance(value, int | float | list):
        raise ValueError(f"{what}: expected a number or a list of numbers, found {value!r}")
    items = value if isinstance(value, list) else [value]
    if not items or not all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in items
    ):
        raise ValueError(f"{what}: expected finite numbers, found {value!r}")
    return tuple(float(v) for v in items)


class DistributionModel(BaseModel):
    """Exactly one of ``uniform``, ``choice`` or ``grid``."""

    model_config = ConfigDict(
        extra="forbid",
        strict=True,
        frozen=True,
        json_schema_extra={"minProperties": 1, "maxProperties": 1},
    )
    uniform: list[Any] | None = Field(
        None, description="[low, high] for a float, or [[low...], [high...]] for a vector."
    )
    choice: list[Any] | None = Field(None, description="Values drawn with equal probability.")
    grid: list[Any] | None = Field(None, description="Values of one grid axis (strategy grid).")

    @model_validator(mode="after")
    def _one_kind(self) -> DistributionModel:
        given = [k for k in ("uniform", "choice", "grid") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(
                "expected exactly one of 'uniform', 'choice', 'grid', "
                f"found {', '.join(repr(g) for g in given) or 'none'}"
            )
        self.to_distribution()
        return self

    def to_distribution(self) -> Distribution:
        if self.uniform is not None:
            if len(self.uniform) != 2:
                raise ValueError(f"uniform: expected [low, high], found {self.uniform!r}")
            low = _vector(self.uniform[0], "uniform low")
            high = _vector(self.uniform[1], "uniform high")
            vector = isinstance(self.uniform[0], list)
            if vector != isinstance(self.uniform[1], list) or len(low) != len(high):
                raise ValueError(f"uniform: low and high must have one shape, found {self.uniform}")
            if any(lo > hi for lo, hi in zip(low, high, strict=True)):
                raise ValueError(f"uniform: expected low <= high, found {self.uniform!r}")
            return Uniform(low, high, vector=vector)
        values = self.choice if self.choice is not None else self.grid
        kind = "choice" if self.choice is not None else "grid"
        if not values:
            raise ValueError(f"{kind}: expected a non-empty list of values")
        items = tuple(_param_value(v, kind) for v in values)
        return Choice(items) if kind == "choice" else Grid(items)


class SamplingModel(BaseModel):
    """How many rollouts, from which root seed, and which scenario parameters vary."""

    model_config = _CONFIG
    rollouts: int = Field(
        ge=1, le=MAX_ROLLOUTS, description="Rollouts to plan (the maximum, when sequential)."
    )
    design: Literal["fixed", "sequential"] = Field(
        "fixed", description="fixed: run every rollout; sequential: stop once settled."
    )
    seed: int = Field(ge=0, description="Root of every rollout seed (numpy SeedSequence).")
    strategy: Literal["random", "sobol", "grid"] = Field("random", description="Sampler.")
    vary: dict[str, DistributionModel] = Field(
        default_factory=dict, description="Scenario parameter -> distribution, per rollout."
    )

    @model_validator(mode="after")
    def _grid_rules(self) -> SamplingModel:
        grids = [k for k, d in self.vary.items() if d.grid is not None]
        others = [k for k, d in self.vary.items() if d.grid is None]
        if self.strategy == "grid":
            if others:
                raise ValueError(
                    f"strategy 'grid' expects every vary entry to be a grid, found {others}"
                )
            cells = math.prod(len(d.grid or ()) for d in self.vary.values())
            if self.rollouts % cells:
                raise ValueError(
                    f"strategy 'grid' expects rollouts to be a multiple of the {cells} grid "
                    f"cells, found rollouts={self.rollouts}"
                )
        elif grids:
            raise ValueError(
                f"grid values ({', '.join(grids)}) need strategy 'grid', "
                f"found strategy {self.strategy!r}"
            )
        return self


class SpecsModel(BaseModel):
    """The rule file and per-rule weight overrides."""

    model_config = _CONFIG
    file: str = Field(min_length=1, description="Rule file, relative to the campaign file.")
    weights: dict[str, Annotated[Finite, Field(gt=0.0)]] = Field(
        default_factory=dict, description="Rule id -> weight, replacing the rule file's weight."
    )


class RequirementModel(BaseModel):
    """A satisfaction-rate requirement on one rule."""

    model_config = _CONFIG
    rule: str = Field(min_length=1, description="Rule id in the rule file.")
    min_satisfaction: Probability = Field(description="Required satisfaction rate.")
    confidence: float = Field(0.95, gt=0.0, lt=1.0, description="One-sided confidence level.")


class ExecutionModel(BaseModel):
    """How rollouts run (changes neither the plan nor the results)."""

    model_config = _CONFIG
    workers: Any = Field(
        "auto",
        json_schema_extra={"anyOf": [{"const": "auto"}, {"type": "integer", "minimum": 1}]},
        description='"auto" (one per CPU) or a count.',
    )
    rollout_timeout_s: Finite = Field(300.0, gt=0.0, description="Wall time per rollout.")
    retries: int = Field(2, ge=0, le=100, description="Re-runs of a rollout that crashed.")
    batch: int | None = Field(None, ge=1, description="Robots per worker environment.")
    robots: list[Annotated[str, Field(pattern=_NAME)]] | None = Field(
        None,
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

    @model_validator(mode="after")
    def _check_robots(self) -> ExecutionModel:
        if self.robots is None:
            return self
        if len(set(self.robots)) != len(self.robots):
            raise ValueError(f"robots: each robot once, found {self.robots}")
        if self.batch not in (None, 1):
            raise ValueError(
                f"robots: one rollout at a time per robot needs batch: 1, found {self.batch}"
            )
        if self.workers not in ("auto", len(self.robots)):
            raise ValueError(
                f"robots: one worker per robot ({len(self.robots)}), found workers: {self.workers}"
            )
        return self

    @field_validator("workers")
    @classmethod
    def _check_workers(cls, value: Any) -> Any:
        count = isinstance(value, int) and not isinstance(value, bool) and value > 0
        if value == "auto" or count:
            return value
        raise ValueError(f"expected 'auto' or an integer >= 1, found {value!r}")


class CampaignModel(BaseModel):
    """A certification campaign (rover-harness campaign file, schema 1)."""

    model_config = ConfigDict(
        extra="forbid",
        strict=True,
        frozen=True,
        title="rover-harness campaign",
        populate_by_name=False,
    )
    schema_version: Literal[1] = Field(alias="schema", description="Campaign format version.")
    name: str = Field(pattern=_NAME, description="Campaign name (used in run folder names).")
    policy: PolicyModel
    scenario: ScenarioModel
    sampling: SamplingModel
    specs: SpecsModel
    requirements: list[RequirementModel] = Field(min_length=1)
    execution: ExecutionModel = Field(default_factory=ExecutionModel)  # type: ignore[arg-type]
    allow_weak_claims: bool = Field(
        False,
        description=(
            "Allow requirements with confidence below 0.8 or a threshold of 0: claims so weak "
            "that a certificate would mislead. Recorded in the verdict."
        ),
    )


def _resolve(base: Path, text: str) -> Path:
    return (base / Path(text).expanduser()).resolve()


def to_campaign(
    model: CampaignModel,
    *,
    source: Path,
    source_bytes_digest: str,
    overrides: tuple[str, ...],
    locations: dict[str, int],
) -> Campaign:
    """Build the typed :class:`Campaign` from a validated model; paths become absolute."""
    base = source.parent
    pol = model.policy
    if isinstance(pol, Sb3PolicyModel):
        policy = PolicySpec(
            PolicyKind.SB3, _resolve(base, pol.path), pol.path, pol.algo, pol.deterministic
        )
    elif isinstance(pol, TorchScriptPolicyModel):
        policy = PolicySpec(PolicyKind.TORCHSCRIPT, _resolve(base, pol.path), pol.path)
    else:
        policy = PolicySpec(PolicyKind.CALLABLE, target=pol.target)
    s = model.sampling
    sampling = Sampling(
        rollouts=s.rollouts,
        seed=s.seed,
        strategy=Strategy(s.strategy),
        vary={k: s.vary[k].to_distribution() for k in sorted(s.vary)},
        design=Design(s.design),
    )
    ex = model.execution
    return Campaign(
        schema=model.schema_version,
        name=model.name,
        policy=policy,
        scenario=Scenario(
            model.scenario.backend,
            {k: _param_value(v, k) for k, v in sorted(model.scenario.params.items())},
        ),
        sampling=sampling,
        specs=SpecsRef(
            _resolve(base, model.specs.file),
            model.specs.file,
            {k: float(v) for k, v in sorted(model.specs.weights.items())},
        ),
        requirements=tuple(
            Requirement(r.rule, float(r.min_satisfaction), float(r.confidence))
            for r in model.requirements
        ),
        execution=Execution(
            workers=None if ex.workers == "auto" else int(ex.workers),
            rollout_timeout_s=float(ex.rollout_timeout_s),
            retries=ex.retries,
            batch=1 if ex.robots else ex.batch,
            robots=tuple(ex.robots or ()),
            on_incomplete=ex.on_incomplete,
        ),
        allow_weak_claims=model.allow_weak_claims,
        source=source,
        source_bytes_digest=source_bytes_digest,
        overrides=overrides,
        locations=locations,
    )
