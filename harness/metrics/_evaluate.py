"""Evaluate a rule set over traces: the N x m robustness matrix of the paper."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from harness.errors import SpecError, TraceError
from harness.rules import Rule, RuleSet
from harness.traces import Trace

__all__ = ["RobustnessMatrix", "evaluate"]


class RobustnessMatrix(NamedTuple):
    """Robustness and Boolean satisfaction of N traces (rows) against m rules (columns).

    ``rho`` may hold ±inf where a window reaches past a trace's end; ``satisfied`` comes from
    the Boolean semantics, so a robustness of exactly 0 is classified by the formula, not by sign.
    ``policy_failed`` names the rollouts whose policy failed (no row: no robustness value);
    each counts as a violation of every rule (in each rule's ``n``, never in its satisfied).
    """

    rho: npt.NDArray[np.float64]
    satisfied: npt.NDArray[np.bool_]
    trace_ids: tuple[str, ...]
    rule_ids: tuple[str, ...]
    policy_failed: tuple[str, ...] = ()

    def counts(self) -> dict[str, tuple[int, int]]:
        """Rule id -> (satisfied, n): the rows that satisfy it, of the rows and the
        policy-failed rollouts.

        >>> m = RobustnessMatrix(np.zeros((1, 1)), np.ones((1, 1), bool), ("a",), ("r",), ("b",))
        >>> m.counts()
        {'r': (1, 2)}
        """
        n = len(self.trace_ids) + len(self.policy_failed)
        return {rid: (int(self.satisfied[:, j].sum()), n) for j, rid in enumerate(self.rule_ids)}

    def joint_counts(self, rule_ids: Sequence[str]) -> tuple[int, int]:
        """(satisfied, n) of the rules together: the rows that satisfy every rule of
        ``rule_ids``, of the rows and the policy-failed rollouts.

        >>> sat = np.array([[True, True], [True, False], [False, True]])
        >>> RobustnessMatrix(np.zeros((3, 2)), sat, ("a", "b", "c"), ("r", "s")).joint_counts(
        ...     ["r", "s"])
        (1, 3)
        """
        columns = [self.rule_ids.index(r) for r in rule_ids]
        k = int(np.count_nonzero(self.satisfied[:, columns].all(axis=1)))
        return k, len(self.trace_ids) + len(self.policy_failed)


def _groups(rule: Rule, traces: Sequence[Trace]) -> dict[float | None, list[int]]:
    """Row indices per sampling period (one group, key ``None``, for rules in samples)."""
    groups: dict[float | None, list[int]] = {}
    for i, trace in enumerate(traces):
        if rule.time_unit == "seconds" and trace.dt is None:
            raise TraceError(
                f"trace {trace.trace_id!r}, rule {rule.id!r}: the rule is written in seconds but "
                "the trace has no uniform sampling period (dt); give it a uniform time column"
            )
        groups.setdefault(None if rule.time_unit == "samples" else trace.dt, []).append(i)
    return groups


def evaluate(ruleset: RuleSet, traces: Sequence[Trace]) -> RobustnessMatrix:
    """Robustness (at t = 0) and satisfaction of every trace against every rule.

    Rules in seconds are converted to samples per trace with ``formula.in_samples(trace.dt)``;
    traces sharing a dt share one converted formula and one batch call.

    Raises:
        TraceError: a trace lacks a signal, holds a NaN, or has no dt for a seconds rule; the
            message names the trace id and the rule id.
    """
    from harness.stl import robustness_batch, satisfied_batch

    ids = tuple(t.trace_id for t in traces)
    if len(set(ids)) != len(ids):
        dupes = sorted({i for i in ids if ids.count(i) > 1})
        raise TraceError(f"trace ids must be unique, found duplicates: {', '.join(dupes)}")
    n, m = len(traces), len(ruleset.rules)
    rho = np.empty((n, m), dtype=np.float64)
    sat = np.empty((n, m), dtype=np.bool_)
    for j, rule in enumerate(ruleset.rules):
        for dt, rows in _groups(rule, traces).items():
            batch = [traces[i] for i in rows]
            try:
                formula = rule.formula if dt is None else rule.formula.in_samples(dt)
            except SpecError as err:  # e.g. a window shorter than one sample period
                raise TraceError(
                    f"trace {batch[0].trace_id!r}, rule {rule.id!r}: cannot convert the rule to "
                    f"samples of dt = {dt} s: {err.message}"
                ) from err
            try:
                rho[rows, j] = robustness_batch(formula, batch)
                sat[rows, j] = satisfied_batch(formula, batch)
            except TraceError as err:  # the batch names the trace; add the rule
                raise _with_rule(err, rule) from err
    return RobustnessMatrix(rho=rho, satisfied=sat, trace_ids=ids, rule_ids=ruleset.ids)


def _with_rule(err: TraceError, rule: Rule) -> TraceError:
    message = f"rule {rule.id!r}: {err}"
    try:
        return type(err)(message)
    except TypeError:  # a subclass with another constructor: keep the base class
        return TraceError(message)
