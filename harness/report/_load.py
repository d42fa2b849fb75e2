"""Read a run directory into what the report shows: the verdict, the metrics, every rollout.

Everything comes from the archive alone (``docs/run-output.md``): ``verdict.json`` (its signed
statement, decoded; the signature is checked separately), ``metrics.json``, ``rules.yaml``,
``status.json`` and the Parquet traces. Each trace is read and each rule evaluated over it once
(``harness.stl.evaluate``): its path is decimated and only that small summary is kept, with the
whole trace of each rule's worst rollout, so a run of 1,000 rollouts x 800 steps fits in memory.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
import numpy.typing as npt

from harness import _runfolder as runfolder
from harness._files import load_json, read_regular
from harness.errors import ReportError
from harness.report._decimate import decimate
from harness.stl import Evaluation, Formula, evaluate

if TYPE_CHECKING:
    from harness.metrics import MetricsReport
    from harness.rules import Rule, RuleSet
    from harness.traces import Trace

__all__ = ["RolloutView", "RunView", "WorstRollout", "evaluate_rule", "load_run"]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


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
        policy_failed: the policy failed it (a violation of every rule, drawn without a trace:
            its partial trace is evidence, not evaluated).
        path: decimated ``(x, y)`` points, ``None`` when the trace has no position signals.
        violating: rule id -> per decimated segment, True where that rule is violated.
        intervals: rule id -> the violating intervals of the whole trace, as (start, end)
            times (:func:`time_intervals`).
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
    intervals: Mapping[str, list[tuple[float, float]]] = field(default_factory=dict)
    policy_failed: bool = False

    @property
    def complete(self) -> bool:
        return self.trace_id is not None


class WorstRollout(NamedTuple):
    """A rule's worst completed rollout (smallest robustness; ties: the first) and its trace."""

    rollout: RolloutView
    trace: Trace


@dataclass(frozen=True)
class RunView:
    """A run directory, read for the report (``worst``: rule id -> :class:`WorstRollout`)."""

    path: Path
    statement: Mapping[str, Any]
    keyid: str
    metrics_doc: Mapping[str, Any]
    metrics: MetricsReport | None
    ruleset: RuleSet
    rollouts: tuple[RolloutView, ...]
    arena: Any  # harness.report._arena.Arena | None
    worst: Mapping[str, WorstRollout]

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
    def population(self) -> str:
        """The sentence saying what the claim is about (``harness.campaign.population_claim``)."""
        from harness.campaign import PopulationRecord, population_claim

        record = self.predicate.get("population")
        return population_claim(None if record is None else PopulationRecord.model_validate(record))

    @property
    def retries(self) -> str:
        """The incomplete rollouts per cause and the rollouts that took other than one attempt,
        as one line (empty when there are none)."""
        rollouts = self.predicate.get("rollouts", {})
        causes = rollouts.get("incomplete_by_cause", {})
        rows = [
            *self.predicate.get("traces", {}).get("entries", []),
            *rollouts.get("policy_failed", []),
            *rollouts.get("incomplete", []),
        ]
        retried = sorted((r["index"], r["attempts"]) for r in rows if r.get("attempts", 1) != 1)
        parts = []
        if causes:
            parts.append("incomplete by cause: " + ", ".join(f"{c} {n}" for c, n in causes.items()))
        if retried:
            parts.append("attempts other than 1: " + ", ".join(f"{i} ({n})" for i, n in retried))
        return "; ".join(parts)

    @property
    def complete(self) -> tuple[RolloutView, ...]:
        return tuple(r for r in self.rollouts if r.complete)

    @property
    def incomplete(self) -> tuple[RolloutView, ...]:
        return tuple(r for r in self.rollouts if not r.complete and not r.policy_failed)

    @property
    def policy_failed(self) -> tuple[RolloutView, ...]:
        return tuple(r for r in self.rollouts if r.policy_failed)


def _read_json(path: Path) -> Any:
    try:
        return load_json(read_regular(path))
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
        statement = load_json(envelope.payload.decode("utf-8"))
        statement["predicate"]["campaign"]["name"]
    except (VerificationError, ValueError, KeyError, TypeError) as err:
        raise ReportError(f"{path}: not a rover-harness verdict: {err}") from err
    keyid = envelope.signatures[0].keyid if envelope.signatures else ""
    return statement, keyid


@lru_cache(maxsize=256)
def _in_samples(formula: Formula, dt: float | None) -> Formula:
    return formula if dt is None else formula.in_samples(dt)


def evaluate_rule(rule: Rule, trace: Trace) -> Evaluation:
    """A rule over a trace: robustness at t = 0, Boolean value and violating samples
    (``harness.stl.evaluate``; intervals in seconds converted with the trace's period)."""
    return evaluate(_in_samples(rule.formula, trace.dt), trace.signals, trace_id=trace.trace_id)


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
    max_points: int,
) -> RolloutView:
    """Evaluate one trace and keep only what the report draws."""
    from harness.metrics import trace_outcome

    rho: dict[str, float] = {}
    sat: dict[str, bool] = {}
    masks: dict[str, BoolArray] = {}
    for rule in ruleset.rules:
        rho[rule.id], sat[rule.id], masks[rule.id] = evaluate_rule(rule, trace)
    path: FloatArray | None = None
    violating: dict[str, BoolArray] = {}
    if "x" in trace.signals and "y" in trace.signals:
        keep = decimate(len(trace), list(masks.values()), max_points)
        path = np.column_stack([trace.signals["x"][keep], trace.signals["y"][keep]])
        violating = {rid: _segment_mask(m, keep) for rid, m in masks.items()}
    steps = trace.meta.get("steps")
    return RolloutView(
        index=index,
        seed=seed,
        trace_id=trace.trace_id,
        outcome=trace_outcome(trace),
        steps=int(steps) if isinstance(steps, int | float) else len(trace) - 1,
        params=_params(trace),
        rho=rho,
        satisfied=sat,
        path=path,
        violating=violating,
        intervals={rid: time_intervals(trace, m) for rid, m in masks.items()},
    )


def _segment_mask(mask: BoolArray, keep: npt.NDArray[np.intp]) -> BoolArray:
    """Per segment of the decimated path (kept sample j to j+1), whether the rule is violated
    at its start, and the last segment also when it is at the final sample (a collision that
    ends the episode is a violation at the last sample only)."""
    seg = mask[keep[:-1]]
    if seg.size and mask[keep[-1]]:
        seg[-1] = True
    return seg


def intervals(mask: BoolArray) -> list[tuple[int, int]]:
    """Runs of True as (first, last) indices.

    >>> intervals(np.array([True, True, False, True]))
    [(0, 1), (3, 3)]
    """
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) > 1)
    starts = np.concatenate([[idx[0]], idx[breaks + 1]])
    ends = np.concatenate([idx[breaks], [idx[-1]]])
    return [(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


def sample_times(trace: Trace) -> FloatArray:
    """The time of each sample: the ``t`` signal, else the index times the period (or 1)."""
    if "t" in trace.signals:
        return np.asarray(trace.signals["t"], dtype=np.float64)
    return np.arange(len(trace), dtype=np.float64) * (trace.dt or 1.0)


def time_intervals(trace: Trace, mask: BoolArray) -> list[tuple[float, float]]:
    """The violating intervals of ``mask`` as (start, end) times, each to the next sample."""
    t = sample_times(trace)
    last = len(t) - 1
    return [(float(t[a]), float(t[min(b + 1, last)])) for a, b in intervals(mask)]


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
    from harness.errors import HarnessError
    from harness.metrics import read_metrics
    from harness.report._arena import arena_for
    from harness.rules import load_rules
    from harness.traces import max_samples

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
    scenario = predicate.get("scenario", {})
    samples = max_samples(dict(scenario.get("params", {})))
    per_path = points_per_path(len(entries))
    rollouts, worst = _summaries(run, entries, seeds, ruleset, per_path, samples)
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
    for row in predicate.get("rollouts", {}).get("policy_failed", []):
        rollouts.append(
            RolloutView(
                index=int(row["index"]),
                seed=int(row["seed"]),
                trace_id=None,
                outcome="policy failed",
                steps=None,
                params={},
                reason=str(row.get("reason", "")),
                policy_failed=True,
            )
        )
    rollouts.sort(key=lambda r: r.index)
    return RunView(
        path=run,
        statement=statement,
        keyid=keyid,
        metrics_doc=metrics_doc,
        metrics=metrics,
        ruleset=ruleset,
        rollouts=tuple(rollouts),
        arena=arena_for(str(scenario.get("backend", "")), dict(scenario.get("params", {}))),
        worst=worst,
    )


def _summaries(
    run: Path,
    entries: Sequence[Mapping[str, Any]],
    seeds: Sequence[int],
    ruleset: RuleSet,
    per_path: int,
    samples: int,
) -> tuple[list[RolloutView], dict[str, WorstRollout]]:
    """Read and summarise the traces of ``entries`` (the statement's rows), in their order;
    keep each rule's worst rollout with its trace. A trace file past the reader's limits (more
    than ``samples`` rows, a decoded size over the cap) is shown as an unreadable rollout."""
    from harness.errors import HarnessError, TraceFileError
    from harness.verdict import read_trace

    out: list[RolloutView] = []
    worst: dict[str, WorstRollout] = {}
    for entry in entries:
        path = run / runfolder.trace_file(str(entry["trace_id"]))
        try:
            trace = read_trace(run, entry["trace_id"], samples=samples)  # a checked id, inside
        except TraceFileError as err:
            out.append(_unreadable(entry, seeds, err))
            continue
        except HarnessError as err:
            raise ReportError(str(err) if str(path) in str(err) else f"{path}: {err}") from err
        try:
            index = int(entry["index"])
            seed = seeds[index] if 0 <= index < len(seeds) else int(trace.meta.get("seed") or 0)
            rollout = summarise(trace, index, seed, ruleset, per_path)
        except HarnessError as err:
            raise ReportError(str(err) if str(path) in str(err) else f"{path}: {err}") from err
        out.append(rollout)
        for rid, rho in rollout.rho.items():
            held = worst.get(rid)
            if held is None or (rho, index) < (held.rollout.rho[rid], held.rollout.index):
                worst[rid] = WorstRollout(rollout, trace)
    return out, {rule.id: worst[rule.id] for rule in ruleset.rules if rule.id in worst}


def _unreadable(entry: Mapping[str, Any], seeds: Sequence[int], err: Exception) -> RolloutView:
    """A statement row whose trace file cannot be read within the limits, as the report shows
    it: not completed, with the reader's reason."""
    index = int(entry["index"])
    return RolloutView(
        index=index,
        seed=int(seeds[index]) if 0 <= index < len(seeds) else 0,
        trace_id=None,
        outcome="unreadable trace",
        steps=None,
        params={},
        reason=str(err),
    )


def read_full_trace(run: RunView, rollout: RolloutView) -> Trace:
    """The whole archived trace of a completed rollout."""
    from harness.traces import max_samples
    from harness.verdict import read_trace

    assert rollout.trace_id is not None
    samples = max_samples(dict(run.predicate.get("scenario", {}).get("params", {})))
    return read_trace(run.path, rollout.trace_id, samples=samples)
