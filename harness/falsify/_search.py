"""Falsification: search the scenario parameters for the lowest robustness of one rule.

**Search, not estimation.** The points depend on earlier outcomes, so the fraction of violating
rollouts says nothing about the policy's satisfaction rate: nothing here enters a verdict. What
a search gives is evidence of another kind — concrete counterexamples (robustness < 0), each
with its scenario parameters, seed and trace, replayable bit for bit.

The loop asks the optimiser for a generation of points in the unit cube, maps them to scenario
parameters (:class:`SearchSpace`), runs them as rollouts on the campaign's executor (work units
cut by plan index exactly as for a certification run: evaluation ``i`` runs in slot
``i mod batch`` of unit ``i // batch``), evaluates the rule on each trace and tells the
optimiser. ``falsification.json`` is rewritten after every generation, so a killed search keeps
what it found.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict

from harness.campaign import MAX_ROLLOUTS
from harness.errors import CampaignError, HarnessError
from harness.execution import RolloutResult, RolloutStatus, RolloutTask, RunDir, cut_units
from harness.falsify._optimisers import METHODS, Optimiser, default_population, make_optimiser
from harness.falsify._space import SearchSpace

if TYPE_CHECKING:
    from harness.campaign import Campaign
    from harness.execution import Executor
    from harness.rules import RuleSet

__all__ = [
    "FALSIFICATION_FILE",
    "FALSIFICATION_FORMAT",
    "FALSIFY_SPAWN_KEY",
    "NOTE",
    "Counterexample",
    "Evaluation",
    "Falsification",
    "FalsificationResult",
    "default_falsify_dir",
    "falsify",
]

FALSIFICATION_FORMAT: Final = "rover-harness/falsification/v1"
FALSIFICATION_FILE = "falsification.json"
#: Spawn key of the search's seed stream (apart from the campaign's rollouts and Sobol' keys).
FALSIFY_SPAWN_KEY = 0xFA15
NOTE = (
    "search, not estimation: these scenarios were chosen adaptively to make the rule fail; the "
    "share of violations among them is not an estimate of the policy's satisfaction rate and "
    "never enters a verdict"
)


class _Model(BaseModel):
    # ±inf robustness stays a float in a dump (JSON gets it as a string, _finite)
    model_config = ConfigDict(frozen=True, extra="forbid", ser_json_inf_nan="constants")


class Evaluation(_Model):
    """One rollout of the search."""

    index: int
    generation: int
    seed: int
    params: dict[str, Any]
    status: str
    robustness: float | None  # None when the rollout did not complete, or the policy failed it
    trace: str | None  # run-directory path of the trace
    error: str | None = None


class Counterexample(Evaluation):
    """A violating rollout, ranked by robustness, with its trace file's sha256."""

    rank: int
    trace_sha256: str


class Falsification(_Model):
    """``falsification.json``: the search's settings, then what it found so far."""

    format: Literal["rover-harness/falsification/v1"] = FALSIFICATION_FORMAT
    kind: Literal["search"] = "search"
    note: str = NOTE
    campaign: dict[str, str]  # name, digest
    policy: dict[str, str]  # sha256
    rule: str
    formula: str
    method: str
    library: str
    budget: int
    population: int
    seed: int
    seed_derivation: str
    batch: int
    slot_rule: str = "evaluation i runs in slot i mod batch of work unit i // batch"
    space: dict[str, Any]
    rollouts: int = 0
    first_violation: int | None = None
    counterexamples: tuple[Counterexample, ...] = ()
    evaluations: tuple[Evaluation, ...] = ()


@dataclass(frozen=True)
class FalsificationResult:
    run_dir: Path
    rule: str
    method: str
    evaluations: tuple[Evaluation, ...]

    @property
    def counterexamples(self) -> tuple[Evaluation, ...]:
        """Violating rollouts: those the policy failed (an exception, a late or malformed
        answer: a failure of every rule) first, then the lowest robustness (ties: earliest)."""
        bad = [e for e in self.evaluations if _violates(e)]
        return tuple(
            sorted(bad, key=lambda e: (e.robustness is not None, e.robustness or 0.0, e.index))
        )

    @property
    def first_violation(self) -> int | None:
        """Rollouts the search took to find its first counterexample (1-based)."""
        hits = [e.index for e in self.evaluations if _violates(e)]
        return min(hits) + 1 if hits else None


def _violates(e: Evaluation) -> bool:
    if e.status == RolloutStatus.POLICY_FAILED.value:
        return True
    return e.robustness is not None and e.robustness < 0


def default_falsify_dir(campaign: Campaign, root: Path = Path("runs")) -> Path:
    """``runs/<campaign name>-falsify/<UTC stamp>/`` (apart from the certification runs)."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    return root / f"{campaign.name}-falsify" / stamp


def _seeds(root: int, budget: int) -> list[int]:
    children = np.random.SeedSequence(root, spawn_key=(FALSIFY_SPAWN_KEY,)).spawn(budget + 1)
    return [int(c.generate_state(1)[0]) for c in children]


def falsify(
    campaign: Campaign,
    *,
    executor: Executor,
    out_dir: Path,
    rule: str | None = None,
    budget: int = 200,
    method: str = "cma",
    population: int | None = None,
    seed: int | None = None,
    stop_at_first: bool = False,
    on_generation: Callable[[FalsificationResult], None] | None = None,
) -> FalsificationResult:
    """Search ``campaign``'s ``sampling.vary`` space for violations of ``rule``.

    Args:
        rule: the rule id (default: the first requirement's rule; a joint one's first rule).
        budget: rollouts in total.
        method: ``cma``, ``cross-entropy`` or ``random``.
        population: rollouts per generation (default CMA-ES's ``4 + ⌊3 ln d⌋``).
        seed: root of the search's randomness (default: the campaign's ``sampling.seed``).
        stop_at_first: end the search after the generation that found a counterexample.

    Raises:
        CampaignError: nothing varies, an unknown rule, method or a budget below 1.
    """
    from harness.certification import worker_config
    from harness.verdict import policy_subject

    if method not in METHODS:
        raise CampaignError(f"--method: expected one of {', '.join(METHODS)}, found {method!r}")
    if not 1 <= budget <= MAX_ROLLOUTS:
        raise CampaignError(
            f"--budget: expected a number of rollouts in 1..{MAX_ROLLOUTS}, found {budget}"
        )
    if seed is not None and seed < 0:
        raise CampaignError(f"--seed: expected an integer >= 0, found {seed}")
    space = SearchSpace.of(campaign.sampling.vary)
    ruleset = campaign.load_rules()
    ids = [r.id for r in ruleset.rules]
    rule_id = rule or campaign.requirements[0].rule_ids(ids)[0]
    if rule_id not in ids:
        raise CampaignError(f"--rule: {rule_id!r} is not a rule of {campaign.specs.file}: {ids}")
    lam = default_population(space.dims) if population is None else population
    if not 1 <= lam <= budget:
        raise CampaignError(
            f"--population: expected rollouts per generation in 1..{budget} (the budget), "
            f"found {lam}"
        )
    root = campaign.sampling.seed if seed is None else seed
    seeds = _seeds(root, budget)
    config = worker_config(campaign)
    executor.prepare(config)  # refuses workers or a batch the executor cannot serve
    policy_sha = policy_subject(campaign).sha256
    run = RunDir.create(
        Path(out_dir),
        campaign_source=Path(campaign.source),
        campaign_digest=campaign.digest,
        campaign_content=campaign.model_dump(mode="json"),
        policy_sha256=policy_sha,
        rules_source=Path(campaign.specs.file),
    )
    optimiser = make_optimiser(method, space.dims, lam, seeds[-1])
    header = Falsification(
        campaign={"name": campaign.name, "digest": campaign.digest},
        policy={"sha256": policy_sha},
        rule=rule_id,
        formula=ruleset[rule_id].formula_text,
        method=method,
        library=optimiser.library,
        budget=budget,
        population=lam,
        seed=root,
        seed_derivation=(
            f"int(numpy.random.SeedSequence(seed, spawn_key=({FALSIFY_SPAWN_KEY},))"
            f".spawn(budget + 1)[i].generate_state(1)[0]); the last one seeds the optimiser"
        ),
        batch=config.batch,
        space={name: dist.model_dump(mode="json") for name, dist in space.vary.items()},
    )
    run.log(f"falsify: {method} on rule {rule_id}, budget {budget}, population {lam}")
    loop = _Loop(campaign, run, ruleset, ids.index(rule_id), header, seeds, space, optimiser)
    with executor:  # keeps Ray and its workers up across the generations
        result = loop.search(executor, budget, lam, stop_at_first, on_generation)
    run.log(
        f"falsify: done, {len(result.evaluations)} rollouts, {len(result.counterexamples)} "
        f"counterexamples (first after {result.first_violation})"
    )
    return result


@dataclass
class _Loop:
    campaign: Campaign
    run: RunDir
    ruleset: RuleSet
    column: int
    header: Falsification
    seeds: list[int]
    space: SearchSpace
    optimiser: Optimiser

    def search(
        self,
        executor: Executor,
        budget: int,
        lam: int,
        stop_at_first: bool,
        on_generation: Callable[[FalsificationResult], None] | None,
    ) -> FalsificationResult:
        from harness.certification import worker_config

        config = worker_config(self.campaign)
        evaluations: list[Evaluation] = []
        result = FalsificationResult(self.run.path, self.header.rule, self.header.method, ())
        generation = 0
        while len(evaluations) < budget:
            points = self.optimiser.ask()[: budget - len(evaluations)]
            start = len(evaluations)
            tasks = [
                RolloutTask(start + j, self.seeds[start + j], self.space.params(points[j]))
                for j in range(len(points))
            ]
            got: dict[int, RolloutResult] = {}
            executor.run(
                config,
                cut_units(tasks, config.batch),
                retries=self.campaign.execution.retries,
                timeout_s=self.campaign.execution.rollout_timeout_s,
                on_result=_collector(got),
                log=self.run.log,
            )
            batch = [
                _evaluate(self.run, self.ruleset, self.column, t, got.get(t.index), generation)
                for t in tasks
            ]
            evaluations.extend(batch)
            values = np.array([_penalised(e, evaluations) for e in batch])
            if len(points) == lam:  # a short last generation is not told (CMA-ES needs λ)
                self.optimiser.tell(points, values)
            result = FalsificationResult(
                self.run.path, result.rule, result.method, tuple(evaluations)
            )
            _write(self.run, self.header, result)
            if on_generation is not None:
                on_generation(result)
            generation += 1
            if stop_at_first and result.counterexamples:
                break
        return result


def _collector(into: dict[int, RolloutResult]) -> Callable[[RolloutResult], None]:
    def keep(result: RolloutResult) -> None:
        into[result.index] = result

    return keep


def _penalised(e: Evaluation, so_far: list[Evaluation]) -> float:
    """The value an optimiser sees: robustness; for a rollout the policy failed, below anything
    seen (the most interesting point: a violation of every rule); for an incomplete one, above
    anything seen (the infrastructure's fault says nothing of the policy)."""
    if e.robustness is not None and math.isfinite(e.robustness):
        return e.robustness
    seen = [
        x.robustness for x in so_far if x.robustness is not None and math.isfinite(x.robustness)
    ]
    if e.status == RolloutStatus.POLICY_FAILED.value:
        return (min(seen) if seen else 0.0) - 1.0
    return (max(seen) if seen else 0.0) + 1.0


def _evaluate(
    run: RunDir,
    ruleset: RuleSet,
    column: int,
    task: RolloutTask,
    result: RolloutResult | None,
    generation: int,
) -> Evaluation:
    from harness.metrics import evaluate

    params = dict(task.params)
    at: dict[str, Any] = {
        "index": task.index,
        "generation": generation,
        "seed": task.seed,
        "params": params,
    }
    failed = result is not None and result.status is RolloutStatus.POLICY_FAILED
    if failed and result is not None and result.trace is not None:
        record = run.persist(result)  # its partial trace: the counterexample's evidence
        run.log(f"falsify: rollout {task.index} seed {task.seed} failed by the policy {params}")
        return Evaluation(
            **at, status=result.status.value, robustness=None, trace=record.file, error=result.error
        )
    if result is None or not result.complete or result.trace is None:
        status = "missing" if result is None else result.status.value
        error = None if result is None else result.error
        return Evaluation(**at, status=status, robustness=None, trace=None, error=error)
    try:
        rho = float(evaluate(ruleset, [result.trace]).rho[0, column])
    except HarnessError as err:
        return Evaluation(**at, status="error", robustness=None, trace=None, error=str(err))
    record = run.persist(result)
    run.log(f"falsify: rollout {task.index} seed {task.seed} robustness {rho:.6g} {params}")
    return Evaluation(**at, status="ok", robustness=rho, trace=record.file)


def _write(run: RunDir, header: Falsification, result: FalsificationResult) -> None:
    ranked = tuple(
        Counterexample(**dict(e), rank=i + 1, trace_sha256=run.folder.sha256(str(e.trace)))
        for i, e in enumerate(result.counterexamples)
    )
    doc = header.model_copy(
        update={
            "rollouts": len(result.evaluations),
            "first_violation": result.first_violation,
            "counterexamples": ranked,
            "evaluations": result.evaluations,
        }
    )
    run.folder.write_json(FALSIFICATION_FILE, _finite(doc.model_dump(mode="json")))


def _finite(value: Any) -> Any:
    """Robustness can be ±inf (an empty window): JSON gets null and a string instead."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value
