"""What a reader of one rule over one trace asks: its value, its verdict and where it breaks.

:func:`evaluate` gives a formula's robustness at ``t = 0``, its Boolean value and the samples
that violate it, from one evaluation of the formula (or of its body, under a top-level ``G``)
wherever that gives the same values as :meth:`Formula.robustness` and
:meth:`Formula.satisfied`; :func:`thresholds` lists the constants each signal is compared with.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from functools import lru_cache
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from harness.stl import _ast as syntax
from harness.stl._formula import Formula
from harness.stl._offline import children

__all__ = ["Evaluation", "evaluate", "thresholds"]


class Evaluation(NamedTuple):
    """One formula over one trace.

    Attributes:
        robustness: at ``t = 0`` (equal to :meth:`Formula.robustness`).
        satisfied: the Boolean value at ``t = 0`` (equal to :meth:`Formula.satisfied`).
        violating: per sample, whether it violates the formula: for ``G body`` (unbounded),
            where the body's robustness is negative (the samples that break it); for any other
            formula, where the formula's own robustness is negative (from where on it can no
            longer hold). ``-inf`` counts as negative.
    """

    robustness: float
    satisfied: bool
    violating: npt.NDArray[np.bool_]


def _sign_faithful(node: syntax.Node) -> bool:
    """No ``iff`` in the core tree: the Boolean value is then the sign of the robustness
    wherever that is not 0 (``tests/harness/stl/test_semantics_properties.py``)."""
    return not isinstance(node, syntax.Iff) and all(_sign_faithful(kid) for kid in children(node))


@lru_cache(maxsize=256)
def _plan(formula: Formula) -> tuple[Formula, bool, bool]:
    """``(body, under_always, sign_faithful)``: the body of a top-level unbounded ``G`` (whose
    samples a violation names), else the formula itself; whether it was under ``G``; whether
    the core tree is sign-faithful. Kept, so that many traces are evaluated with one plan."""
    node, faithful = formula.node, _sign_faithful(formula.core)
    if isinstance(node, syntax.Always) and node.interval is None:
        return dataclasses.replace(formula, node=node.arg), True, faithful
    return formula, False, faithful


def evaluate(
    formula: Formula, signals: Mapping[str, object], *, trace_id: str | None = None
) -> Evaluation:
    """Evaluate ``formula`` (intervals in samples) over ``signals`` once.

    Under a top-level unbounded ``G``, the robustness is the minimum of the body's (the same
    number; at 0 the formula itself is evaluated, for the sign of the zero). The Boolean value
    is the sign of a non-zero robustness, except under ``iff`` (whose robustness is not
    sign-faithful) and at 0: there the Boolean semantics are evaluated.

    Raises:
        SpecError: the formula's intervals are in seconds (call ``in_samples(dt)`` first).
        MissingSignalError, NonFiniteSignalError, TraceError: on bad signals.

    >>> from harness.stl import parse
    >>> e = evaluate(parse("G(x > 1)"), {"x": [3.0, 0.5, 2.0]})
    >>> e.robustness, e.satisfied, e.violating.tolist()
    (-0.5, False, [False, True, False])
    """
    body, always, sign_faithful = _plan(formula)
    rho_trace = body.robustness_trace(signals, trace_id=trace_id)
    violating = np.asarray(rho_trace < 0, dtype=np.bool_)
    rho = float(rho_trace.min()) if always else float(rho_trace[0])
    if always and rho == 0.0:
        rho = formula.robustness(signals, trace_id=trace_id)
    if rho != 0.0 and sign_faithful:
        return Evaluation(rho, rho > 0.0, violating)
    return Evaluation(rho, formula.satisfied(signals, trace_id=trace_id), violating)


def _compared_signal(term: syntax.Term) -> tuple[str, bool] | None:
    """``(name, absolute)`` for a term that is a signal or the absolute value of one."""
    if isinstance(term, syntax.Signal):
        return term.name, False
    if isinstance(term, syntax.Abs) and isinstance(term.arg, syntax.Signal):
        return term.arg.name, True
    return None


def thresholds(formula: Formula) -> dict[str, list[float]]:
    """Signal -> the constants the formula compares it (or its absolute value, both signs)
    with, sorted; signals compared with no constant are left out.

    >>> from harness.stl import parse
    >>> thresholds(parse("G(abs(yaw_rate) < 0.2 and x > 1 + y)"))
    {'yaw_rate': [-0.2, 0.2]}
    """
    found: dict[str, set[float]] = {}

    def walk(node: object) -> None:
        if isinstance(node, syntax.Compare):
            for term, other in ((node.left, node.right), (node.right, node.left)):
                hit = _compared_signal(term)
                if hit is not None and isinstance(other, syntax.Const):
                    c = float(other.value)
                    found.setdefault(hit[0], set()).update({c, -c} if hit[1] else {c})
            return
        if dataclasses.is_dataclass(node):
            for f in dataclasses.fields(node):
                walk(getattr(node, f.name))

    walk(formula.node)
    return {name: sorted(values) for name, values in sorted(found.items())}
