"""Read a run directory into what the report shows: the verdict, the metrics, every rollout.

Everything comes from the archive alone (``docs/run-output.md``): ``verdict.json`` (its signed
statement, decoded; the signature is checked separately), ``metrics.json``, ``rules.yaml``,
``status.json`` and the Parquet traces. Each trace is read once: its rules are evaluated at
every sample (``robustness_trace``) to find the violating segments, its path is decimated, and
only that small summary is kept, so a run of 1,000 rollouts x 800 steps fits in memory easily.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

import numpy as np
import numpy.typing as npt

from harness import _runfolder as runfolder
from harness._files import read_regular
from harness.errors import ReportError
from harness.report._decimate import decimate
from harness.stl import Formula, _offline
from harness.stl import _ast as A

if TYPE_CHECKING:
    from harness.metrics import MetricsReport
    from harness.rules import Rule, RuleSet
    from harness.traces import Trace

__all__ = [
    "RolloutView",
    "RunView",
    "body_formula",
    "load_run",
    "load_run_beside",
    "violation_mask",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
T = TypeVar("T")


@dataclass(frozen=True)
class RolloutView:
    """One planned rollout as the report shows it.

    Attributes:
        index, seed: its place in the plan and its seed.
        trace_id: the archived trace (``None`` when it did not complete).
        outcome: goal / collision / timeout (from the trace), or the executor's status.
        steps: control steps taken (``None`` without a trace).
        params: the scenario parameters it ran with (the varied ones, and the goal).
        rho: rule id -> robustness at t = 0; ``satisfied``: rule id -> Boolean verdict.
        reason: why it did not complete (``None`` when it did).
        path: decimated ``(x, y)`` points, ``None`` when the trace has no position signals.
        violating: rule id -> per decimated segment, True where that rule is violated.
        violated_samples: rule id -> samples where the rule is violated (before decimation).
    """

    index: int
    seed: int
    trace_id: str | None
    outcome: str
    steps: int | None
    params: Mapping[str, Any]
    rho: Mapping[str, float] = field(default_factory=dict)
    satisfied: Mapping[str, bool] = field(default_factory=dict)
    reason: str | None = None
    path: FloatArray | None = None
    violating: Mapping[str, BoolArray] = field(default_factory=dict)
    violated_samples: Mapping[str, int] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return self.trace_id is not None

    @property
    def passed(self) -> bool | None:
        """Every rule satisfied (``None`` when the rollout did not complete)."""
        return None if not self.complete else all(self.satisfied.values())


@dataclass(frozen=True)
class RunView:
    """A run directory, read for the report."""

    path: Path
    statement: Mapping[str, Any]
    keyid: str
    metrics_doc: Mapping[str, Any]
    metrics: MetricsReport | None
    ruleset: RuleSet
    rollouts: tuple[RolloutView, ...]
    arena: Any  # harness.report._arena.Arena | None

    @property
    def predicate(self) -> Mapping[str, Any]:
        return self.statement["predicate"]  # type: ignore[no-any-return]

    @property
    def name(self) -> str:
        return str(self.predicate["campaign"]["name"])

    @property
    def outcome(self) -> str:
        return str(self.predicate["outcome"])

    @property
    def complete(self) -> tuple[RolloutView, ...]:
        return tuple(r for r in self.rollouts if r.complete)

    @property
    def incomplete(self) -> tuple[RolloutView, ...]:
        return tuple(r for r in self.rollouts if not r.complete)


def _read_json(path: Path) -> Any:
    try:
        return json.loads(read_regular(path))
    except FileNotFoundError as err:
        raise ReportError(f"{path}: missing; is {path.parent} a finished run directory?") from err
    except (OSError, UnicodeDecodeError) as err:
        raise ReportError(f"{path}: cannot read it: {err}") from err
    except json.JSONDecodeError as err:
        raise ReportError(
            f"{path}: invalid JSON at line {err.lineno} column {err.colno}: {err.msg}"
        ) from err


def read_statement(run_dir: Path) -> tuple[Mapping[str, Any], str]:
    """The in-toto statement of ``verdict.json`` (decoded, not verified) and its key id."""
    from harness.errors import VerificationError
    from harness.verdict import read_envelope

    path = run_dir / runfolder.VERDICT
    doc = _read_json(path)
    try:
        envelope = read_envelope(doc, source=str(path))
        statement = json.loads(envelope.payload.decode("utf-8"))
        statement["predicate"]["campaign"]["name"]
    except (VerificationError, ValueError, KeyError, TypeError) as err:
        raise ReportError(f"{path}: not a rover-harness verdict: {err}") from err
    keyid = envelope.signatures[0].keyid if envelope.signatures else ""
    return statement, keyid


def body_formula(rule: Rule) -> Formula:
    """What "violating here" means for a rule: the body of a top-level unbounded ``G``
    (negative at the samples that break it), else the whole formula (negative from where on
    it can no longer hold)."""
    node = rule.formula.node
    if isinstance(node, A.Always) and node.interval is None:
        return Formula(
            text=f"body of {rule.id}",
            node=node.arg,
            time_unit=rule.formula.time_unit,
            source=rule.formula.source,
        )
    return rule.formula


def violation_mask(formula: Formula, trace: Trace) -> BoolArray:
    """Samples where ``formula``'s robustness is negative (``-inf`` included)."""
    f = (
        formula
        if formula.time_unit == "samples" or trace.dt is None
        else formula.in_samples(trace.dt)
    )
    rho = f.robustness_trace(trace.signals, trace_id=trace.trace_id)
    return np.asarray(rho < 0, dtype=np.bool_)


def _sign_faithful(node: A.Node) -> bool:
    """No ``iff`` in the formula: its Boolean value is then the sign of its robustness wherever
    that is not 0 (``tests/harness/stl/test_semantics_properties.py``)."""
    if isinstance(node, A.Iff):
        return False
    return all(_sign_faithful(kid) for kid in _offline.children(node))


def _verdicts(rule: Rule, body: Formula, trace: Trace) -> tuple[float, bool, BoolArray]:
    """A rule's robustness, Boolean value and :func:`violation_mask` on ``trace``, from one
    evaluation where that gives the same values: the body's robustness trace gives the mask;
    the rule's robustness is its first sample (the body is the rule) or its minimum (the rule
    is ``G body``: the same number, since a minimum is one of the values; at 0 the rule is
    evaluated, for the sign of a zero); the Boolean value is the sign of a non-zero robustness
    (no ``iff``), else the Boolean semantics."""
    f = rule.formula if trace.dt is None else rule.formula.in_samples(trace.dt)
    signals, tid = trace.signals, trace.trace_id
    b = body if body.time_unit == "samples" or trace.dt is None else body.in_samples(trace.dt)
    trace_rho = b.robustness_trace(signals, trace_id=tid)
    mask = np.asarray(trace_rho < 0, dtype=np.bool_)
    node = rule.formula.node
    if body.node is node:  # the body is the rule
        rho = float(trace_rho[0])
    elif isinstance(node, A.Always) and node.interval is None and body.node is node.arg:
        rho = float(trace_rho.min())
        if rho == 0.0:
            rho = f.robustness(signals, trace_id=tid)
    else:  # a body of another shape: the rule evaluated on its own
        rho = f.robustness(signals, trace_id=tid)
    if rho != 0.0 and _sign_faithful(f.core):
        return rho, rho > 0.0, mask
    return rho, f.satisfied(signals, trace_id=tid), mask


def _params(trace: Trace) -> dict[str, Any]:
    params: dict[str, Any] = {
        k: list(v) if isinstance(v, tuple) else v for k, v in trace.params.items()
    }
    goal = _goal(trace)
    if goal is not None and "goal" not in params:
        params["goal"] = [round(goal[0], 3), round(goal[1], 3)]
    return params


def _goal(trace: Trace) -> tuple[float, float] | None:
    """The goal, from the first sample: pose plus distance and heading to the goal."""
    s = trace.signals
    if not {"x", "y", "yaw", "goal_dist", "goal_heading"} <= set(s):
        return None
    x, y, yaw, d, h = (float(s[k][0]) for k in ("x", "y", "yaw", "goal_dist", "goal_heading"))
    return x + d * math.cos(yaw + h), y + d * math.sin(yaw + h)


def summarise(
    trace: Trace,
    index: int,
    seed: int,
    ruleset: RuleSet,
    bodies: Mapping[str, Formula],
    max_points: int,
) -> RolloutView:
    """Evaluate one trace and keep only what the report draws."""
    from harness.metrics import trace_outcome

    rho: dict[str, float] = {}
    sat: dict[str, bool] = {}
    masks: dict[str, BoolArray] = {}
    for rule in ruleset.rules:
        rho[rule.id], sat[rule.id], masks[rule.id] = _verdicts(rule, bodies[rule.id], trace)
    path: FloatArray | None = None
    violating: dict[str, BoolArray] = {}
    if "x" in trace.signals and "y" in trace.signals:
        keep = decimate(len(trace), list(masks.values()), max_points)
        path = np.column_stack([trace.signals["x"][keep], trace.signals["y"][keep]])
        violating = {rid: m[keep[:-1]] for rid, m in masks.items()}
    steps = trace.meta.get("steps")
    return RolloutView(
        index=index,
        seed=seed,
        trace_id=trace.trace_id,
        outcome=trace_outcome(trace).value,
        steps=int(steps) if isinstance(steps, int | float) else len(trace) - 1,
        params=_params(trace),
        rho=rho,
        satisfied=sat,
        path=path,
        violating=violating,
        violated_samples={rid: int(m.sum()) for rid, m in masks.items()},
    )


def points_per_path(n_rollouts: int, budget: int = 60_000) -> int:
    """How many points each drawn path keeps: all of a short run's, fewer as runs grow.

    >>> points_per_path(4), points_per_path(1000)
    (2000, 60)
    """
    return max(60, min(2000, budget // max(1, n_rollouts)))


def load_run(run_dir: str | Path) -> RunView:
    """Read a finished run directory.

    Raises:
        ReportError: a file the report needs is missing or malformed (the message names it).
    """
    return load_run_beside(run_dir, lambda: None)[0]


class KnownSummaries(Protocol):
    """What :func:`load_run_beside` asks of summaries made while the run went on
    (:class:`harness.report.Summaries`)."""

    rules_sha256: str | None

    def get(
        self, trace_id: str, sha256: str, index: int, seed: int | None, per_path: int
    ) -> RolloutView | None: ...


def load_run_beside(
    run_dir: str | Path,
    beside: Callable[[], T],
    summaries: KnownSummaries | None = None,
) -> tuple[RunView, T]:
    """:func:`load_run`, and ``beside()`` run with the second half of the traces (in a forked
    child where :mod:`harness.report._parallel` can: the report's two cores).

    ``summaries``: traces already summarised while the run went on; one is taken only for a
    trace whose signed SHA-256 it was made from, with this rule file and path budget.
    """
    from harness._files import file_sha256
    from harness.errors import HarnessError
    from harness.metrics import read_metrics
    from harness.report._arena import arena_for
    from harness.report._parallel import both
    from harness.rules import load_rules

    run = Path(run_dir)
    if not run.is_dir():
        raise ReportError(f"{run}: no such run directory")
    statement, keyid = read_statement(run)
    predicate = statement["predicate"]
    metrics_doc = _read_json(run / runfolder.METRICS)
    try:
        weights = dict(predicate.get("rules", {}).get("weights", {}))
        ruleset = load_rules(run / runfolder.RULES).with_weights(weights)
        metrics = read_metrics(metrics_doc) if metrics_doc.get("rules") else None
    except HarnessError as err:
        raise ReportError(f"{run}: {err}") from err
    seeds = list(predicate.get("sampling", {}).get("seeds", []))
    entries = list(predicate.get("traces", {}).get("entries", []))
    per_path = points_per_path(len(entries))
    known: list[RolloutView] = []
    if summaries is not None and summaries.rules_sha256 == file_sha256(run / runfolder.RULES):
        todo = []
        for entry in entries:
            index = int(entry["index"])
            seed = seeds[index] if 0 <= index < len(seeds) else None
            made = summaries.get(
                str(entry["trace_id"]), str(entry.get("sha256")), index, seed, per_path
            )
            if made is None:
                todo.append(entry)
            else:
                known.append(made)
        entries = todo
    half = (len(entries) + 1) // 2

    def views(part: list[Mapping[str, Any]]) -> list[RolloutView]:
        return _summaries(run, part, seeds, ruleset, per_path)

    first, (second, other) = both(
        lambda: views(entries[:half]), lambda: (views(entries[half:]), beside())
    )
    rollouts = known + first + second
    for row in predicate.get("rollouts", {}).get("incomplete", []):
        reason = str(row.get("reason", ""))
        rollouts.append(
            RolloutView(
                index=int(row["index"]),
                seed=int(row["seed"]),
                trace_id=None,
                outcome=f"not completed ({reason.partition(':')[0] or 'error'})",
                steps=None,
                params={},
                reason=reason,
            )
        )
    rollouts.sort(key=lambda r: r.index)
    scenario = predicate.get("scenario", {})
    view = RunView(
        path=run,
        statement=statement,
        keyid=keyid,
        metrics_doc=metrics_doc,
        metrics=metrics,
        ruleset=ruleset,
        rollouts=tuple(rollouts),
        arena=arena_for(str(scenario.get("backend", "")), dict(scenario.get("params", {}))),
    )
    return view, other


def _summaries(
    run: Path,
    entries: Sequence[Mapping[str, Any]],
    seeds: Sequence[int],
    ruleset: RuleSet,
    per_path: int,
) -> list[RolloutView]:
    """Read and summarise the traces of ``entries`` (the statement's rows), in their order."""
    from harness.errors import HarnessError
    from harness.traces import read_parquet

    bodies = {r.id: body_formula(r) for r in ruleset.rules}
    out: list[RolloutView] = []
    for entry in entries:
        path = run / runfolder.trace_file(entry["trace_id"])
        try:
            trace = read_parquet(path)
            index = int(entry["index"])
            seed = seeds[index] if 0 <= index < len(seeds) else int(trace.meta.get("seed") or 0)
            out.append(summarise(trace, index, seed, ruleset, bodies, per_path))
        except HarnessError as err:
            raise ReportError(str(err) if str(path) in str(err) else f"{path}: {err}") from err
    return out


def read_full_trace(run: RunView, rollout: RolloutView) -> Trace:
    """The whole archived trace of one rollout (for the worst-rollout plots)."""
    from harness.traces import read_parquet

    assert rollout.trace_id is not None
    return read_parquet(run.path / runfolder.trace_file(rollout.trace_id))


def worst_rollouts(run: RunView) -> dict[str, RolloutView]:
    """Rule id -> the completed rollout with the smallest robustness for it (ties: first)."""
    out: dict[str, RolloutView] = {}
    for rule in run.ruleset.rules:
        ranked = sorted(run.complete, key=lambda r: (r.rho[rule.id], r.index))
        if ranked:
            out[rule.id] = ranked[0]
    return out
