"""The scenario population a claim is about: what varies from rollout to rollout, how each
rollout's scenario is drawn, and what stays fixed.

Two parts make it. The **env** says what it draws itself from a rollout's seed and what it holds
fixed, through one optional method (the Gymnasium way: a method of the env, nothing to
register)::

    def scenario_population(self, varied: frozenset[str]) -> ScenarioPopulation: ...

``varied`` names the reset options the campaign sets per rollout (``sampling.vary``), which the
env then does not draw itself. The **campaign** adds what ``sampling.vary`` draws and how the
rollouts are drawn (``strategy``). :func:`population_record` combines both into the
:class:`PopulationRecord` a verdict signs; an env without the method gives a record that says
its population is not declared. ``docs/campaign-format.md`` describes both parts.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from typing import Annotated, Any, Literal

from pydantic import Field, ValidationError

from harness._text import printable
from harness.campaign._sampling import Choice, Grid, Model, ParamValue, Sampling, Strategy, Uniform
from harness.errors import BackendConfigError

__all__ = [
    "PopulationRecord",
    "ScenarioDraw",
    "ScenarioPopulation",
    "Varied",
    "declared_population",
    "describe_population",
    "population_claim",
    "population_record",
]

_Text = Annotated[str, Field(min_length=1, max_length=500)]
_Name = Annotated[str, Field(min_length=1, max_length=100)]
_Size = Annotated[int, Field(ge=1)]


class ScenarioDraw(Model):
    """One part of the scenario an env draws from each rollout's seed.

    ``values`` is how many values it can take when it is ``finite`` (``None``: finite, but the
    number depends on something varied, such as the start); ``description`` says which values
    and how likely each is (``"a point of the 0.1 m grid ..., each equally likely"``).
    """

    name: _Name
    kind: Literal["finite", "continuous"]
    values: _Size | None = None
    description: _Text


class ScenarioPopulation(Model):
    """What an env declares about its scenarios: what it draws from each rollout's seed
    (``draws``) and what is the same in every rollout (``fixed``, in words)."""

    draws: tuple[ScenarioDraw, ...] = Field((), max_length=64)
    fixed: tuple[_Text, ...] = Field((), max_length=64)


class Varied(Model):
    """One part of the scenario that varies: drawn by the ``env`` from the rollout's seed, or
    by the ``campaign`` (``sampling.vary``)."""

    name: _Name
    by: Literal["env", "campaign"]
    kind: Literal["finite", "continuous"]
    values: _Size | None
    description: _Text


class PopulationRecord(Model):
    """The population a verdict's claim is about (``docs/verdict-format.md``).

    ``declared`` is false when the env declares nothing (its draws are then unknown: only the
    campaign's are listed); ``size`` is the number of distinct scenarios when every varied part
    is finite with a known number of values (``None`` otherwise); ``strategy`` how the rollouts
    are drawn from it: ``random`` independently, with replacement; ``sobol`` as scrambled Sobol
    points (not independent); ``grid`` each grid cell in turn.
    """

    declared: bool
    strategy: Literal["random", "sobol", "grid"]
    size: _Size | None
    varies: tuple[Varied, ...]
    fixed: tuple[_Text, ...]


def declared_population(env: Any, varied: Collection[str]) -> ScenarioPopulation | None:
    """Ask ``env`` (or the env it wraps) for its :class:`ScenarioPopulation`; ``None`` when it
    has no ``scenario_population`` method.

    Raises:
        BackendConfigError: the method raised, or returned something that is not a population.
    """
    for holder in (env, getattr(env, "unwrapped", None)):
        method = getattr(holder, "scenario_population", None)
        if method is None:
            continue
        try:
            return ScenarioPopulation.model_validate(method(frozenset(varied)))
        except ValidationError as err:
            raise BackendConfigError(
                f"the env's scenario_population() returned no valid population: {err}"
            ) from err
        except Exception as err:
            raise BackendConfigError(f"the env's scenario_population() failed: {err!r}") from err
    return None


def _shown(value: ParamValue) -> str:
    if isinstance(value, tuple):
        return "(" + ", ".join(_shown(v) for v in value) + ")"
    return f"{value:g}" if isinstance(value, float) else repr(value)


def _campaign_part(name: str, dist: Uniform | Choice | Grid) -> Varied:
    if isinstance(dist, Uniform):
        low, high = dist.uniform
        if isinstance(low, tuple):
            assert isinstance(high, tuple)
            box = " x ".join(f"[{lo:g}, {hi:g})" for lo, hi in zip(low, high, strict=True))
            text = f"uniform over the box {box}"
        else:
            text = f"uniform on [{low:g}, {high:g})"
        return Varied(name=name, by="campaign", kind="continuous", values=None, description=text)
    values = dist.choice if isinstance(dist, Choice) else dist.grid
    listed = ", ".join(_shown(v) for v in values[:10]) + (", ..." if len(values) > 10 else "")
    how = "each equally likely" if isinstance(dist, Choice) else "a grid axis"
    text = f"one of {len(values)} values ({listed}), {how}"
    return Varied(name=name, by="campaign", kind="finite", values=len(values), description=text)


def population_record(sampling: Sampling, declared: ScenarioPopulation | None) -> PopulationRecord:
    """The population of a campaign whose env declared ``declared`` (``None``: nothing).

    >>> from harness.campaign import Uniform
    >>> s = Sampling(rollouts=10, seed=1, vary={"start_yaw": Uniform(uniform=(-3.0, 3.0))})
    >>> describe_population(population_record(s, None))
    'start_yaw uniform on [-3, 3) (set by the campaign); what else the env draws from the seed \
is not declared by the env; the rollouts drawn independently, with replacement'
    """
    own = declared.draws if declared is not None else ()
    varies = [
        Varied(name=d.name, by="env", kind=d.kind, values=d.values, description=d.description)
        for d in own
    ]
    varies += [_campaign_part(name, dist) for name, dist in sampling.vary.items()]
    known = declared is not None and all(v.kind == "finite" and v.values for v in varies)
    size = math.prod(v.values or 1 for v in varies) if known else None
    return PopulationRecord(
        declared=declared is not None,
        strategy=sampling.strategy.value,
        size=size,
        varies=tuple(varies),
        fixed=declared.fixed if declared is not None else (),
    )


_STRATEGY = {
    Strategy.RANDOM.value: "the rollouts drawn independently, with replacement",
    Strategy.SOBOL.value: "the rollouts drawn as scrambled Sobol points (not independently)",
    Strategy.GRID.value: "the rollouts taking the grid cells in turn",
}


def describe_population(record: PopulationRecord) -> str:
    """The population in one phrase, to follow "a rollout drawn from" (verify, the report and
    the pytest plugin print it)."""
    parts = []
    for v in record.varies:
        by = "from the rollout's seed" if v.by == "env" else "set by the campaign"
        parts.append(f"{v.name} {v.description} ({by})")
    if not record.declared:
        what = "what else the env draws" if parts else "what the env draws"
        parts.append(f"{what} from the seed is not declared by the env")
    elif not parts:
        parts.append("a single scenario (nothing varies)")
    text = "; ".join(parts)
    if record.size is not None and record.varies:
        text = f"{record.size:,} scenarios: {text}"
    if record.fixed:
        text += "; fixed: " + ", ".join(record.fixed)
    return f"{text}; {_STRATEGY[record.strategy]}"


def population_claim(record: PopulationRecord | None) -> str:
    """The sentence ``verify``, the report and the pytest plugin print about what a verdict's
    claim is about; ``None`` is the population of a verdict signed before it was recorded.
    What the env declared is shown escaped (``harness._text.printable``): a terminal shows it
    as text, never as control sequences."""
    if record is None:
        return "the population the claim is about is not recorded (signed before it was)"
    return f"the claim is about a rollout drawn from: {printable(describe_population(record))}"
